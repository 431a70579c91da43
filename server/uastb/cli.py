"""Command line: ``uastb simulate`` (headless mission) and the other entry points as they land."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _cmd_simulate(args: argparse.Namespace) -> int:
    from uastb.scenario.loader import ScenarioError, load_scenario
    from uastb.sim.outputs import write_outputs
    from uastb.sim.simulation import Simulation

    try:
        scenario = load_scenario(args.scenario)
    except (ScenarioError, OSError) as exc:
        print(f"uastb: {exc}", file=sys.stderr)
        return 2
    sim = Simulation(scenario, seed=args.seed)
    limit = args.until if args.until is not None else scenario.sim.duration_s
    bar = None
    progress = None
    if sys.stderr.isatty() and not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=round(limit), unit="sim s", desc=scenario.name, file=sys.stderr)

        def progress(t_s: float, _limit: float, s: Simulation) -> None:
            bar.n = round(t_s)
            ph = s.gcs.phase
            bar.set_postfix_str(ph.spec.kind if ph is not None else "done", refresh=False)
            bar.refresh()

    summary = sim.run(until_s=args.until, progress=progress)
    if bar is not None:
        bar.n = round(sim.t_s)
        bar.close()
    paths = write_outputs(sim, summary.metrics, Path(args.out))
    if not args.quiet:
        keys = (
            "coverage_fraction",
            "min_uav_separation_m",
            "min_obstacle_clearance_m",
            "targets_found",
            "targets_total",
            "formation_rms_error_m",
            "formation_converge_s",
            "planner_fallbacks",
            "sim_seconds",
            "wall_seconds",
            "real_time_factor",
            "mission_complete",
        )
        print(json.dumps({k: summary.metrics[k] for k in keys}, indent=2))
        for p in paths:
            print(f"wrote {p}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uastb", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser(
        "simulate", help="fly a scenario headless and write metrics, tracks, plots"
    )
    sim.add_argument("scenario", help="scenario XML file (e.g. scenarios/kabul.xml)")
    sim.add_argument("--out", required=True, help="output directory")
    sim.add_argument("--until", type=float, default=None, help="stop at this sim time (s)")
    sim.add_argument("--seed", type=int, default=None, help="random seed (default: scenario's)")
    sim.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    sim.set_defaults(func=_cmd_simulate)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
