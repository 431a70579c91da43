"""What-if batches: a grid of scenario variants × seeds flown headless in parallel, then tabled.

A batch varies named knobs (``KNOBS``) or any scalar field of a scenario section
(``planner.safety_margin_m``); every combination of the varied values is flown ``runs`` times with
seeds base + run index (base = the scenario's seed, or the varied ``seed``). All variant scenarios
are built and validated before anything flies, so a bad key or value costs nothing. Each run is
``Simulation(scenario, seed).run(until_s)`` and its ``RunSummary.metrics`` (the same figures
``uastb simulate`` writes to metrics.json), flattened to scalars. Runs go to worker processes
(spawn), or to a Dask / Ray cluster; a failed run is a row with its error, not the end of the batch.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from uastb.scenario.customise import Customisation, CustomisationError, customise
from uastb.scenario.schema import Scenario


class BatchError(ValueError):
    """A batch that cannot be run as asked (unknown key, bad value, missing cluster package …)."""


# -- knobs -------------------------------------------------------------------------------------
def _number(cast: Callable[[str], float | int], lo: float, hi: float = math.inf, *, open_lo=False):
    """Parser of a number in [lo, hi] (lo excluded when ``open_lo``)."""

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            kind = "an integer" if cast is int else "a number"
            raise BatchError(f"{text!r} is not {kind}") from None
        if not math.isfinite(value) or value < lo or (open_lo and value == lo) or value > hi:
            left = "(" if open_lo else "["
            raise BatchError(f"{text!r} is outside {left}{lo:g}, {hi:g}]")
        return value

    return parse


def _choice(*options: str):
    def parse(text: str):
        if text not in options:
            raise BatchError(f"{text!r} is not one of {', '.join(options)}")
        return text

    return parse


def _range_or_none(text: str):
    return None if text.lower() == "none" else _number(float, 0.0, open_lo=True)(text)


@dataclass(frozen=True)
class Knob:
    """A named what-if key: how its values are parsed and what it changes."""

    parse: Callable[[str], object]
    help: str


KNOBS: dict[str, Knob] = {
    "n_uavs": Knob(_number(int, 1), "fly only the first N UAVs (sensing matrices, slots cut)"),
    "cruise_mps": Knob(_number(float, 0.0, open_lo=True), "cruise and initial speed of all UAVs"),
    "sensor_radius_m": Knob(_number(float, 0.0, open_lo=True), "sensor footprint of all UAVs"),
    "telemetry_rate_hz": Knob(_number(float, 0.0, open_lo=True), "state reports per second"),
    "link_latency_s": Knob(_number(float, 0.0, 10.0), "data-link delay (s)"),
    "link_loss": Knob(_number(float, 0.0, 0.999), "data-link loss probability per message"),
    "link_range_m": Knob(_range_or_none, "data-link range (m; 'none' = unlimited)"),
    "schedule": Knob(_choice("cyclic", "random"), "order of the sensing matrices S_k"),
    "switch_period_s": Knob(_number(float, 0.0, open_lo=True), "sensing-matrix switch period"),
    "obstacle_radius_m": Knob(_number(float, 0.0, open_lo=True), "radius of every obstacle"),
    "obstacle_shift_m": Knob(
        _number(float, 0.0), "move each obstacle this far in a random direction (drawn per seed)"
    ),
    "seed": Knob(_number(int, 0), "base seed of the runs (run k flies seed + k)"),
}
"""Named keys; besides these, ``SECTION.FIELD`` sets a scalar field of a scenario section."""

SECTIONS = ("sim", "planner", "control", "links", "sensing")
_SESSION_KEYS = {
    "n_uavs": "n_uavs",
    "cruise_mps": "cruise_mps",
    "sensor_radius_m": "sensor_radius_m",
    "telemetry_rate_hz": "telemetry_rate_hz",
    "link_latency_s": "link_latency_s",
    "link_loss": "link_loss",
}
"""Knobs applied by ``scenario.customise`` (knob → Customisation field)."""


def _section_field(key: str) -> tuple[str, str]:
    """``SECTION.FIELD`` → its parts, if the section exists and has that field."""
    section, _, name = key.partition(".")
    if section not in SECTIONS:
        raise BatchError(f"unknown key {key!r}: {_known_keys()}")
    model = Scenario.model_fields[section].annotation
    model = next((a for a in getattr(model, "__args__", (model,)) if a is not type(None)), model)
    if name not in model.model_fields or key == "sim.seed":
        raise BatchError(
            f"unknown key {key!r}: {section} has fields {', '.join(model.model_fields)}"
            + (" (vary 'seed' instead of sim.seed)" if key == "sim.seed" else "")
        )
    return section, name


def _known_keys() -> str:
    return f"known keys are {', '.join(KNOBS)} and SECTION.FIELD for SECTION in {SECTIONS}"


def _raw_value(text: str):
    """A dotted key's value: int, float, None ('none') or the text; pydantic checks the rest."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return None if text.lower() == "none" else text


def parse_vary(items: Sequence[str]) -> dict[str, tuple]:
    """``["key=v1,v2", …]`` → {key: (v1, v2)} with parsed values, in the order given."""
    vary: dict[str, tuple] = {}
    for item in items:
        key, eq, values = item.partition("=")
        key = key.strip()
        if not eq or not key or not values.strip():
            raise BatchError(f"--vary {item!r}: expected KEY=V1,V2,…")
        if key in vary:
            raise BatchError(f"--vary {key} given twice")
        if key in KNOBS:
            parse = KNOBS[key].parse
        elif "." in key:
            _section_field(key)
            parse = _raw_value
        else:
            raise BatchError(f"unknown key {key!r}: {_known_keys()}")
        parsed = []
        for text in values.split(","):
            try:
                parsed.append(parse(text.strip()))
            except BatchError as exc:
                raise BatchError(f"--vary {key}: {exc}") from None
        vary[key] = tuple(parsed)
    return vary


# -- variant scenarios -------------------------------------------------------------------------
@dataclass(frozen=True)
class RunTask:
    """One run of a batch: its place in the grid, its seed and its (validated) scenario."""

    index: int
    variant: tuple[tuple[str, object], ...]
    run: int
    seed: int
    scenario: Scenario
    until_s: float | None


def apply_variant(scenario: Scenario, variant: dict, seed: int) -> Scenario:
    """The scenario with one grid point applied (``seed`` draws the obstacle shifts)."""
    changes = {_SESSION_KEYS[k]: v for k, v in variant.items() if k in _SESSION_KEYS}
    if changes:
        try:
            scenario = customise(scenario, Customisation(**changes))
        except CustomisationError as exc:
            cause = exc.__cause__
            text = _fmt_invalid(cause) if isinstance(cause, ValidationError) else str(exc)
            raise BatchError(f"{_fmt_variant(variant)}: {text}") from None
    data = scenario.model_dump(exclude_unset=True)
    for key, value in variant.items():
        if key in ("schedule", "switch_period_s"):
            if scenario.sensing is None:
                raise BatchError(f"{key}: scenario {scenario.name} has no <sensing> section")
            data["sensing"][key] = value
        elif key == "link_range_m":
            data.setdefault("links", {})["range_m"] = value
        elif key == "obstacle_radius_m":
            for ob in data.get("obstacles", []):
                ob["radius_m"] = value
        elif key == "obstacle_shift_m":
            _shift_obstacles(scenario, data.get("obstacles", []), value, seed)
        elif "." in key:
            section, name = _section_field(key)
            data.setdefault(section, {})[name] = value
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise BatchError(f"{_fmt_variant(variant)}: {_fmt_invalid(exc)}") from None


def _fmt_invalid(exc: ValidationError) -> str:
    """A validation failure in one line per distinct fault (at most three)."""
    faults = dict.fromkeys(
        f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()[:3]
    )
    return "not a valid scenario: " + "; ".join(faults)


def _shift_obstacles(scenario: Scenario, obstacles: list[dict], shift_m: float, seed: int) -> None:
    """Move every obstacle centre by ``shift_m`` metres in a uniform random direction.

    The directions come from their own generator seeded by (seed, 0x0B57), independent of the
    simulation's streams; the same seed moves the obstacles the same way in every variant.
    """
    if not obstacles or shift_m == 0.0:
        return
    frame = scenario.frame()
    angle = np.random.default_rng([seed, 0x0B57]).uniform(0.0, 2.0 * math.pi, len(obstacles))
    for ob, a in zip(obstacles, angle, strict=True):
        c = ob["center"]
        x, y = frame.to_local(c["lon_deg"], c["lat_deg"])
        lon, lat = frame.to_geodetic(x + shift_m * math.cos(a), y + shift_m * math.sin(a))
        ob["center"] = {"lon_deg": float(lon), "lat_deg": float(lat)}


def _fmt_variant(variant: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in variant.items()) or "base scenario"


def make_tasks(
    scenario: Scenario, vary: dict[str, tuple], runs: int, until_s: float | None = None
) -> list[RunTask]:
    """Every grid point × run, each scenario built and validated now (errors before any run)."""
    if runs < 1:
        raise BatchError("--runs must be at least 1")
    keys = list(vary)
    tasks = []
    for values in itertools.product(*(vary[k] for k in keys)):
        variant = dict(zip(keys, values, strict=True))
        base = variant.get("seed", scenario.sim.seed)
        for run in range(runs):
            seed = int(base) + run
            sc = apply_variant(scenario, variant, seed)
            tasks.append(RunTask(len(tasks), tuple(variant.items()), run, seed, sc, until_s))
    return tasks


# -- one run -----------------------------------------------------------------------------------
_SKIP_METRICS = {"scenario", "seed", "wall_seconds"}


def flatten_metrics(metrics: dict, target_ids: Sequence[str]) -> dict:
    """The scalar figures of a RunSummary's metrics; 'a/b' formations and target times split out."""
    out: dict = {}
    for key, value in metrics.items():
        if key in _SKIP_METRICS:
            continue
        if key == "formations_converged":
            done, _, total = str(value).partition("/")
            out["formations_converged"] = int(done)
            out["formations_total"] = int(total)
        elif key == "target_found_s":
            for tid in target_ids:
                t = value.get(tid)
                out[f"found_s_{tid}"] = None if t is None else round(float(t), 2)
        elif value is None or isinstance(value, bool | int | float | str | np.generic):
            out[key] = value.item() if isinstance(value, np.generic) else value
    return out


def run_task(task: RunTask) -> dict:
    """Fly one run; its table row (variant, run, seed, metrics, wall_s, error). Never raises."""
    wall0 = time.perf_counter()
    try:
        from uastb.sim.simulation import Simulation

        sim = Simulation(task.scenario, seed=task.seed)
        metrics = sim.run(until_s=task.until_s).metrics
    except Exception as exc:  # a failed run is recorded, the batch goes on
        return error_row(task, exc, time.perf_counter() - wall0)
    row = _row_head(task)
    row.update(flatten_metrics(metrics, [t.id for t in task.scenario.targets]))
    row["error"] = None
    row["wall_s"] = round(time.perf_counter() - wall0, 3)
    return row


def _row_head(task: RunTask) -> dict:
    return {"_index": task.index, **dict(task.variant), "run": task.run, "seed": task.seed}


def error_row(task: RunTask, exc: BaseException, wall_s: float | None = None) -> dict:
    """The row of a run that failed (in the simulation, or its worker died)."""
    where = ""
    tb = traceback.extract_tb(exc.__traceback__)
    if tb:
        where = f" ({Path(tb[-1].filename).name}:{tb[-1].lineno})"
    row = _row_head(task)
    row["error"] = f"{type(exc).__name__}: {exc}{where}"
    row["wall_s"] = None if wall_s is None else round(wall_s, 3)
    return row


# -- executors ---------------------------------------------------------------------------------
def _iter_local(tasks: Sequence[RunTask], workers: int) -> Iterator[dict]:
    if workers <= 1:
        for task in tasks:
            yield run_task(task)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    finished = False
    try:
        futures = {pool.submit(run_task, t): t for t in tasks}
        yield from _results(as_completed(futures), futures)
        finished = True
    finally:
        if not finished:  # interrupted: stop the runs in flight rather than wait for them
            for proc in list((pool._processes or {}).values()):
                proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)


def _results(done: Iterator, task_of: dict) -> Iterator[dict]:
    """Rows of finished futures; a future that raised (its worker died …) is a failed run."""
    for fut in done:
        try:
            yield fut.result()
        except Exception as exc:
            yield error_row(task_of[fut], exc)


def _iter_dask(tasks: Sequence[RunTask], address: str) -> Iterator[dict]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise BatchError(
            "--cluster dask://… needs the 'distributed' package: pip install 'dask[distributed]'"
        ) from None
    client = Client(address)
    try:
        futures = client.map(run_task, list(tasks), pure=False)
        yield from _results(as_completed(futures), dict(zip(futures, tasks, strict=True)))
    finally:
        client.close()


def _iter_ray(tasks: Sequence[RunTask], address: str) -> Iterator[dict]:
    try:
        import ray
    except ImportError:
        raise BatchError("--cluster ray://… needs the 'ray' package: pip install 'ray'") from None
    ray.init(address=address)
    try:
        remote = ray.remote(run_task)
        task_of = {remote.remote(t): t for t in tasks}
        pending = list(task_of)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(done[0])
            except Exception as exc:
                yield error_row(task_of[done[0]], exc)
    finally:
        ray.shutdown()


def check_cluster(cluster: str | None) -> None:
    """Refuse a malformed --cluster address before anything runs."""
    if cluster is None:
        return
    import importlib.util

    scheme, sep, rest = cluster.partition("://")
    if scheme not in ("dask", "ray") or not sep or not rest:
        raise BatchError(f"--cluster {cluster!r}: expected dask://HOST:PORT or ray://HOST:PORT")
    package = {"dask": "distributed", "ray": "ray"}[scheme]
    if importlib.util.find_spec(package) is None:
        raise BatchError(
            f"--cluster {scheme}://… needs the '{package}' package "
            f"(pip install '{'dask[distributed]' if scheme == 'dask' else 'ray'}')"
        )


def run_batch(
    tasks: Sequence[RunTask],
    *,
    workers: int | None = None,
    cluster: str | None = None,
    progress: bool = False,
) -> tuple[list[dict], bool]:
    """Run every task (local processes, or the Dask/Ray cluster at ``cluster``).

    Returns the rows in task order and whether the batch was interrupted (Ctrl-C: the rows
    finished so far are returned).
    """
    check_cluster(cluster)
    if cluster is None:
        source = _iter_local(tasks, workers or os.cpu_count() or 1)
    elif cluster.startswith("dask://"):
        source = _iter_dask(tasks, "tcp://" + cluster.removeprefix("dask://"))
    else:
        source = _iter_ray(tasks, cluster)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="run", desc="batch", file=sys.stdout)
    rows: list[dict] = []
    interrupted = False
    try:
        for row in source:
            rows.append(row)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(failed=sum(r["error"] is not None for r in rows), refresh=False)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        source.close()
        if bar is not None:
            bar.close()
    rows.sort(key=lambda r: r["_index"])
    for r in rows:
        del r["_index"]
    return rows, interrupted


# -- tables ------------------------------------------------------------------------------------
def columns(rows: Sequence[dict], keys: Sequence[str]) -> list[str]:
    """Varied keys, run, seed, the metrics (first-seen order), wall_s, error."""
    head = [*keys, "run", "seed"]
    tail = ["wall_s", "error"]
    seen = dict.fromkeys(head)
    for r in rows:
        seen.update(dict.fromkeys(k for k in r if k not in tail))
    return [*seen, *tail]


def numeric_metrics(rows: Sequence[dict], keys: Sequence[str]) -> list[str]:
    """Metric columns whose values are all numbers or booleans (None allowed), plus wall_s."""
    out = []
    for col in columns(rows, keys):
        if col in (*keys, "run", "seed", "error"):
            continue
        vals = [r.get(col) for r in rows if r.get(col) is not None]
        if vals and all(isinstance(v, bool | int | float) for v in vals):
            out.append(col)
    return out


def _finite(values) -> np.ndarray:
    a = np.array([float(v) for v in values if v is not None], dtype=float)
    return a[np.isfinite(a)]


def summarise(rows: Sequence[dict], keys: Sequence[str]) -> list[dict]:
    """Per variant: runs, failed, and mean/std (sample, n ≥ 2)/min/max of each numeric metric.

    Statistics are over the successful runs' finite values (an infinite separation — one UAV —
    or a missing figure is left out).
    """
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    metrics = numeric_metrics(rows, keys)
    out = []
    for values, members in groups.items():
        ok = [r for r in members if r["error"] is None]
        rec: dict = dict(zip(keys, values, strict=True))
        rec["runs"] = len(members)
        rec["failed"] = len(members) - len(ok)
        for m in metrics:
            a = _finite(r.get(m) for r in (ok if m != "wall_s" else members))
            rec[f"{m}_mean"] = float(a.mean()) if len(a) else None
            rec[f"{m}_std"] = float(a.std(ddof=1)) if len(a) >= 2 else None
            rec[f"{m}_min"] = float(a.min()) if len(a) else None
            rec[f"{m}_max"] = float(a.max()) if len(a) else None
        out.append(rec)
    return out


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


def write_csv(rows: Sequence[dict], cols: Sequence[str], path: Path) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in cols])
    return path


def write_parquet(rows: Sequence[dict], cols: Sequence[str], path: Path) -> Path | None:
    """results.parquet when pyarrow is installed (else None)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    table = pa.table({c: _arrow_column([r.get(c) for r in rows]) for c in cols})
    pq.write_table(table, path)
    return path


def _arrow_column(values: list) -> list:
    """A column of ints and floats mixed (600 and 900.5) becomes all floats for Arrow."""
    kinds = {type(v) for v in values if v is not None}
    if kinds == {int, float}:
        return [None if v is None else float(v) for v in values]
    return values


# -- plots -------------------------------------------------------------------------------------
def plot_comparisons(rows: Sequence[dict], vary: dict[str, tuple], out_dir: Path) -> list[Path]:
    """plots/<metric>_vs_<key>.png: mean ± std (and every run) of each metric against each key.

    One series per combination of the other keys; keys with a single value and metrics equal in
    every run are not plotted.
    """
    from matplotlib.figure import Figure

    keys = list(vary)
    spread = {k: v for k, v in vary.items() if len(set(v)) > 1}
    ok = [r for r in rows if r["error"] is None]
    paths = []
    out_dir.mkdir(parents=True, exist_ok=True)
    for metric in numeric_metrics(ok, keys):
        if len({r.get(metric) for r in ok}) <= 1:
            continue
        for key in spread:
            fig = Figure(figsize=(6.4, 4.2), dpi=100)
            _plot_one(fig.subplots(), ok, spread, key, metric)
            p = out_dir / f"{_safe(metric)}_vs_{_safe(key)}.png"
            fig.savefig(p, bbox_inches="tight")
            paths.append(p)
    return paths


def _plot_one(ax, rows: Sequence[dict], vary: dict[str, tuple], key: str, metric: str) -> None:
    xs = list(dict.fromkeys(vary[key]))
    others = [k for k in vary if k != key]
    combos = list(itertools.product(*(dict.fromkeys(vary[k]) for k in others)))
    width = 0.5 / max(1, len(combos))
    for c, combo in enumerate(combos):
        offset = (c - (len(combos) - 1) / 2) * width
        means, stds, pos = [], [], []
        for i, x in enumerate(xs):
            sel = [
                r
                for r in rows
                if r[key] == x and all(r[k] == v for k, v in zip(others, combo, strict=True))
            ]
            a = _finite(r.get(metric) for r in sel)
            if not len(a):
                continue
            ax.plot(np.full(len(a), i + offset), a, ".", color=f"C{c}", alpha=0.35, ms=5)
            pos.append(i + offset)
            means.append(a.mean())
            stds.append(a.std(ddof=1) if len(a) >= 2 else 0.0)
        label = ", ".join(f"{k}={v}" for k, v in zip(others, combo, strict=True)) or None
        ax.errorbar(pos, means, yerr=stds, fmt="o-", color=f"C{c}", capsize=4, label=label)
    ax.set_xticks(range(len(xs)), [_cell(x) for x in xs])
    ax.set_xlabel(key)
    ax.set_ylabel(metric)
    ax.set_title(f"{metric} against {key} (mean ± std over runs)", fontsize=10)
    ax.grid(True, lw=0.3)
    if others:
        ax.legend(fontsize=7)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)


# -- the whole batch ---------------------------------------------------------------------------
@dataclass(frozen=True)
class BatchResult:
    rows: list[dict]
    paths: list[Path]
    wall_s: float
    interrupted: bool
    parquet: bool


def write_results(
    rows: Sequence[dict], vary: dict[str, tuple], out_dir: Path, meta: dict
) -> tuple[list[Path], bool]:
    """results.csv (+ .parquet), summary.csv, batch.json and plots/ in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    keys = list(vary)
    cols = columns(rows, keys)
    paths = [write_csv(rows, cols, out_dir / "results.csv")]
    pq = write_parquet(rows, cols, out_dir / "results.parquet")
    if pq is not None:
        paths.append(pq)
    summary = summarise(rows, keys)
    scols = list(dict.fromkeys(k for rec in summary for k in rec))
    paths.append(write_csv(summary, scols, out_dir / "summary.csv"))
    meta_path = out_dir / "batch.json"
    meta_path.write_text(json.dumps(meta, indent=2, default=str) + "\n")
    paths.append(meta_path)
    paths += plot_comparisons(rows, vary, out_dir / "plots")
    return paths, pq is not None


def run(
    scenario: Scenario,
    vary: dict[str, tuple],
    runs: int,
    out_dir: Path,
    *,
    until_s: float | None = None,
    workers: int | None = None,
    cluster: str | None = None,
    progress: bool = False,
    source: str = "",
) -> BatchResult:
    """Build, validate, fly and write a whole batch (BatchError before anything flies)."""
    check_cluster(cluster)
    tasks = make_tasks(scenario, vary, runs, until_s)
    wall0 = time.perf_counter()
    rows, interrupted = run_batch(tasks, workers=workers, cluster=cluster, progress=progress)
    wall = time.perf_counter() - wall0
    meta = {
        "scenario": source or scenario.name,
        "vary": {k: list(v) for k, v in vary.items()},
        "runs": runs,
        "until_s": until_s,
        "workers": None if cluster else (workers or os.cpu_count()),
        "cluster": cluster,
        "tasks": len(tasks),
        "completed": len(rows),
        "failed": sum(r["error"] is not None for r in rows),
        "interrupted": interrupted,
        "wall_s": round(wall, 3),
    }
    paths, parquet = write_results(rows, vary, out_dir, meta)
    return BatchResult(rows, paths, wall, interrupted, parquet)
