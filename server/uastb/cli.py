"""Command line: ``uastb simulate`` (headless mission) and the other entry points as they land."""

from __future__ import annotations

import argparse
import json
import os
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

    if args.transport == "direct":
        if args.capture:
            print("uastb: --capture needs --transport inproc or xmpp", file=sys.stderr)
            return 2
        sim = Simulation(scenario, seed=args.seed)
        summary = sim.run(until_s=args.until, progress=progress)
    else:
        sim, summary = _simulate_on_wire(args, scenario, progress)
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


def _cmd_batch(args: argparse.Namespace) -> int:
    from uastb import batch
    from uastb.scenario.loader import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.scenario)
        vary = batch.parse_vary(args.vary or [])
        if args.workers is not None and args.workers < 1:
            raise batch.BatchError("--workers must be at least 1")
        result = batch.run(
            scenario,
            vary,
            args.runs,
            Path(args.out),
            until_s=args.until,
            workers=args.workers,
            cluster=args.cluster,
            progress=sys.stdout.isatty() and not args.quiet,
            source=str(args.scenario),
        )
    except (ScenarioError, OSError, batch.BatchError) as exc:
        print(f"uastb: {exc}", file=sys.stderr)
        return 2
    failed = sum(r["error"] is not None for r in result.rows)
    if not args.quiet:
        print(
            f"{len(result.rows)} runs ({failed} failed) in {result.wall_s:.1f} s"
            + (" — interrupted" if result.interrupted else "")
        )
        if not result.parquet:
            print("(results.parquet skipped: pyarrow is not installed)")
        for p in result.paths:
            print(f"wrote {p}")
    return 130 if result.interrupted else 0


def _xmpp_or_inproc(consequence: str) -> str:
    """'xmpp' when Prosody is installed; otherwise say so plainly and fall back to 'inproc'."""
    from uastb.comms.prosody import prosody_available

    if prosody_available():
        return "xmpp"
    print(
        f"uastb: Prosody is not installed (Debian package 'prosody'); {consequence}",
        file=sys.stderr,
    )
    return "inproc"


_ACCOUNTS_HELP = (
    "file of 'entity password' lines (e.g. 'uav1 s3cret'), mode 0600 (or env "
    "UASTB_XMPP_ACCOUNTS; env UASTB_XMPP_PASSWORD is for every account the file does not name)"
)


class _RemovedPassword(argparse.Action):
    """``--xmpp-password`` is gone: a password on a command line is every local user's."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(
            "uastb: --xmpp-password was removed (any local user can read a command line): "
            "use --xmpp-accounts FILE (mode 0600) or env UASTB_XMPP_PASSWORD",
            file=sys.stderr,
        )
        raise SystemExit(2)


def _add_tls_arguments(parser: argparse.ArgumentParser) -> None:
    """--xmpp-tls and --xmpp-ca: how a data-link client secures its stream (comms.clienttls)."""
    parser.add_argument(
        "--xmpp-tls",
        choices=["auto", "off", "optional", "required"],
        default="auto",
        help="STARTTLS to the XMPP server: auto (default) = off on loopback, required "
        "elsewhere; required = no login without TLS (a server with c2s_require_encryption, "
        "ejabberd's default); optional = when offered; off = plaintext",
    )
    parser.add_argument(
        "--xmpp-ca",
        metavar="FILE",
        help="PEM certificate or CA to trust for the XMPP server's TLS certificate (e.g. a "
        "self-signed one) instead of the system's CAs",
    )


def _external_xmpp(args: argparse.Namespace):
    """The external XMPP server the --xmpp-* arguments name (runtime.ExternalXmpp);
    CredentialsError when its accounts file is unsafe or malformed."""
    from uastb.runtime import ExternalXmpp

    return ExternalXmpp.from_credentials(
        args.xmpp_host,
        args.xmpp_port,
        args.xmpp_domain,
        args.xmpp_accounts,
        tls_mode=args.xmpp_tls,
        ca_file=args.xmpp_ca,
    )


def _simulate_on_wire(args: argparse.Namespace, scenario, progress):
    import asyncio

    from uastb.comms.wire import entity_name
    from uastb.runtime import CredentialsError, entities, run_mission

    transport = args.transport
    external = None
    remote = {int(x) for x in args.remote_agents.split(",") if x.strip()}
    if transport == "xmpp" and args.xmpp_host:
        try:
            external = _external_xmpp(args)
        except CredentialsError as exc:
            print(f"uastb: {exc}", file=sys.stderr)
            raise SystemExit(2) from None
        missing = external.missing(entity_name(e) for e in entities(scenario) if e not in remote)
        if missing:
            print(
                f"uastb: no XMPP password for {', '.join(missing)}: name them in the "
                "--xmpp-accounts file (or env UASTB_XMPP_ACCOUNTS), or set UASTB_XMPP_PASSWORD",
                file=sys.stderr,
            )
            raise SystemExit(2)
    elif transport == "xmpp":
        transport = _xmpp_or_inproc("using the in-process bus instead")
    if remote and not (transport == "xmpp" and external is not None):
        print(
            "uastb: --remote-agents needs --transport xmpp and --xmpp-host (the agent "
            "processes must reach the same server)",
            file=sys.stderr,
        )
        raise SystemExit(2)
    try:
        sim, summary, info = asyncio.run(
            run_mission(
                scenario,
                transport=transport,
                seed=args.seed,
                until_s=args.until,
                capture=Path(args.capture) if args.capture else None,
                external=external,
                progress=progress,
                remote_agents=remote,
            )
        )
    except RuntimeError as exc:  # e.g. an agent process that never came
        if not remote:
            raise
        print(f"uastb: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    if not args.quiet and info.get("server"):
        print(
            f"XMPP server {info['server']} ({'managed' if info.get('managed') else 'external'})",
            file=sys.stderr,
        )
    return sim, summary


def _cmd_agent(args: argparse.Namespace) -> int:
    import asyncio
    import logging

    from uastb.comms.remote import AgentRefused, new_agent_key, run_agent
    from uastb.comms.xmpp import XmppConnectError, XmppSettings, XmppTransport
    from uastb.runtime import CredentialsError
    from uastb.scenario.loader import ScenarioError, load_scenario

    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    try:
        scenario = load_scenario(args.scenario)
    except (ScenarioError, OSError) as exc:
        print(f"uastb: {exc}", file=sys.stderr)
        return 2
    if args.uav not in {u.id for u in scenario.uavs}:
        print(f"uastb: scenario {scenario.name} has no UAV {args.uav}", file=sys.stderr)
        return 2
    name = f"uav{args.uav}"
    try:
        server = _external_xmpp(args)
        password = server.password_for(name)
    except CredentialsError as exc:
        print(
            f"uastb: {exc} (give --xmpp-accounts FILE with a '{name} PASSWORD' line, or env "
            "UASTB_XMPP_PASSWORD)"
            if "no XMPP password" in str(exc)
            else f"uastb: {exc}",
            file=sys.stderr,
        )
        return 2
    key = new_agent_key()
    settings = XmppSettings(
        host=args.xmpp_host,
        port=args.xmpp_port,
        domain=args.xmpp_domain,
        password_for=lambda _name: password,
        resource=f"agent-{key:08x}",  # its own: a second agent never kicks the first off
        tls=server.tls,
    )
    transport = XmppTransport(name, settings)
    try:
        stats = asyncio.run(
            run_agent(scenario, args.uav, transport, key=key, idle_timeout_s=args.idle_timeout)
        )
    except XmppConnectError as exc:
        print(f"uastb: {exc}", file=sys.stderr)
        return 2
    except AgentRefused as exc:
        print(f"uastb: {exc}", file=sys.stderr)
        return 3
    print(json.dumps({"uav": args.uav, **stats}))
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    # a certificate given is checked before anything is loaded or touched (one line, exit 2)
    try:
        tls = _given_tls(args)
    except ValueError as exc:
        print(f"uastb: {exc}", file=sys.stderr)
        return 2

    import asyncio
    import logging
    import secrets

    import uvicorn

    from uastb.comms.supervisor import reap_orphans
    from uastb.portal.app import create_app, pid_dir, sessions_scratch_dir, tune_interpreter
    from uastb.portal.db import DB_FILENAME, Database
    from uastb.portal.deps import PortalSettings
    from uastb.portal.sessions import SessionError, SessionParams
    from uastb.portal.users_cli import bootstrap_instructor

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    data_dir = Path(args.data_dir or os.environ.get("UASTB_DATA_DIR") or "data").resolve()
    _private_data_dir(data_dir)
    # before anything touches the data: one server per data dir, and the port must be free
    lock = _lock_data_dir(data_dir)
    if lock is None:
        print(f"uastb: another `uastb serve` is using {data_dir}", file=sys.stderr)
        return 2
    try:
        sock = _listen(args.host, args.port)
    except OSError as exc:
        print(
            f"uastb: cannot listen on {args.host}:{args.port}: {exc.strerror or exc}"
            " (is the test bed already running? choose another port with --port)",
            file=sys.stderr,
        )
        return 2
    if args.tls_self_signed:
        try:
            tls = _self_signed_tls(data_dir, args.host)
        except (ValueError, OSError) as exc:
            print(f"uastb: cannot make a self-signed certificate: {exc}", file=sys.stderr)
            sock.close()
            lock.close()
            return 2
    # the children of a crashed run of this data dir (checked to be ours), its stale folders
    reap_orphans(pid_dir(data_dir), data_dir, [sessions_scratch_dir(data_dir)])
    key_file = data_dir / "secret.key"
    if not key_file.exists():
        key_file.write_text(secrets.token_hex(32))
        key_file.chmod(0o600)
    settings = PortalSettings(
        data_dir=data_dir,
        secret_key=key_file.read_text().strip(),
        cookie_secure=tls is not None,  # over https the session cookie is never sent in clear
    )
    password = bootstrap_instructor(Database(data_dir / DB_FILENAME))
    transport = args.transport
    if transport == "xmpp":
        transport = _xmpp_or_inproc("sessions use the in-process bus")
    app = create_app(settings)
    tune_interpreter()
    manager = app.state.sessions
    url = f"{'https' if tls else 'http'}://{_url_host(args.host)}:{args.port}"

    async def main() -> None:
        allow = args.forwarded_allow_ips
        config = uvicorn.Config(
            app,
            host=args.host,
            port=args.port,
            log_level="warning",
            # the live picture is sent to every client: compressing it per connection cost as
            # much CPU as the rest of the send (benchmarks/bench_live.py)
            ws_per_message_deflate=False,
            proxy_headers=bool(allow),  # client addresses (login throttle) from X-Forwarded-For
            forwarded_allow_ips=allow or None,
            # uvicorn wraps the socket bound above in TLS (its create_server(sock=, ssl=))
            ssl_certfile=str(tls.cert_path) if tls else None,
            ssl_keyfile=str(tls.key_path) if tls else None,
        )
        server = uvicorn.Server(config)
        if args.scenario:
            try:
                sess = manager.create(
                    "instructor",
                    SessionParams(
                        scenario=args.scenario,
                        name=f"{args.scenario} (started by serve)",
                        transport=transport,
                        time_scale=args.time_scale,
                    ),
                )
                await sess.start()
            except SessionError as exc:
                print(f"uastb: {exc}", file=sys.stderr)
                raise SystemExit(2) from None
            print(
                f"session {sess.id}: {args.scenario} running over {transport} "
                f"at {args.time_scale:g}x real time"
            )
        if password is not None:
            print(
                f"first run: created user 'instructor' with password {password} (shown once;"
                f" change it with `{_prog()} users --data-dir {data_dir} passwd instructor`)"
            )
        serving = asyncio.create_task(server.serve(sockets=[sock]))
        while not server.started and not serving.done():
            await asyncio.sleep(0.05)  # print the URL once it answers
        if server.started:
            if tls is not None:
                for line in _tls_lines(tls):
                    print(line)
            elif not _loopback(args.host):
                print(
                    "note: over plain http, browsers on other PCs get no microphone (voice is"
                    " listen-only there); --tls-self-signed serves https"
                )
            print(f"UAS test bed portal at {url}  (API: {url}/docs)", flush=True)
        await serving

    try:
        asyncio.run(main())
    except (KeyboardInterrupt, asyncio.CancelledError):
        pass  # Ctrl-C: uvicorn has shut down; uvicorn re-raises the signal it caught
    finally:
        sock.close()
        lock.close()
    return 0


def _given_tls(args: argparse.Namespace):
    """The TLS identity of --tls-cert/--tls-key, checked (a pair, readable, not expired), or
    None; ValueError (TlsError) with one line saying what is wrong."""
    if bool(args.tls_cert) != bool(args.tls_key):
        raise ValueError(
            "--tls-cert FILE and --tls-key FILE go together (a certificate and its key)"
        )
    if not args.tls_cert:
        return None
    if args.tls_self_signed:
        raise ValueError("either --tls-self-signed or --tls-cert/--tls-key, not both")
    from uastb import tlscert

    return tlscert.load(Path(args.tls_cert), Path(args.tls_key))


def _self_signed_tls(data_dir: Path, host: str):
    """The self-signed identity kept in DATA/tls (made on the first run, made anew near its end
    or when --host names an address it does not cover)."""
    from uastb import tlscert
    from uastb.comms.chat import ChatSettings

    chat = ChatSettings.from_env()  # the chat server uses this certificate too: one to compare
    names = [*tlscert.default_names(host), *tlscert.default_names(chat.host), chat.domain]
    return tlscert.kept_self_signed(data_dir / "tls", list(dict.fromkeys(names)))


def _tls_lines(tls) -> list[str]:
    """What serve prints of its certificate: where it is, its names, and the fingerprint users
    compare with what their browser shows before they accept a self-signed certificate."""
    kind = "self-signed certificate" if tls.self_signed else "certificate"
    names = ", ".join(tls.names) or "no subjectAltName"
    return [
        f"TLS: {kind} {tls.cert_path} for {names} (valid until {tls.not_after:%Y-%m-%d})",
        f"TLS: SHA-256 fingerprint {tls.fingerprint_sha256}"
        " (compare it with the one your browser shows for the page)",
    ]


def _loopback(host: str) -> bool:
    """Whether ``host`` is reachable from this machine only (a browser there is a secure
    context even over http)."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _url_host(host: str) -> str:
    """``host`` as written in a URL (an IPv6 address in brackets)."""
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def _listen(host: str, port: int):
    """A listening TCP socket on (host, port), bound before anything starts (uvicorn serves it)."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(2048)
    except OSError:
        sock.close()
        raise
    sock.set_inheritable(True)
    return sock


def _lock_data_dir(data_dir: Path):
    """An exclusive lock on the data dir (an open file, held while serving); None if taken."""
    import fcntl

    handle = (data_dir / ".serve.lock").open("w")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return handle


def _prog() -> str:
    """How this command was invoked (for hints): the uastb executable's path."""
    return sys.argv[0] if sys.argv and sys.argv[0].endswith("uastb") else "uastb"


def _private_data_dir(data_dir: Path) -> None:
    """The data dir is its owner's alone (0700; files 0600, as everything this process writes
    from now on: accounts database, recordings, secret key, XMPP accounts)."""
    from uastb.private import make_private_tree

    os.umask(0o077)
    data_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    make_private_tree(data_dir)


def _cmd_users(args: argparse.Namespace) -> int:
    from uastb.portal.users_cli import users_main

    os.umask(0o077)  # the accounts database it may create is its owner's alone
    extra = ["--data-dir", args.data_dir] if args.data_dir else []
    return users_main([*extra, *args.rest])


def _cmd_stanag_decode(args: argparse.Namespace) -> int:
    from uastb.stanag.codec import StanagError
    from uastb.stanag.pcap import read_pcap
    from uastb.stanag.wrapper import decode_datagram, format_id

    try:
        records = read_pcap(Path(args.pcap).read_bytes())
    except (OSError, StanagError) as exc:
        print(f"uastb: {args.pcap}: {exc}", file=sys.stderr)
        return 2
    bad = 0
    for rec in records:
        try:
            envs = decode_datagram(rec.datagram)
        except StanagError as exc:
            bad += 1
            print(json.dumps({"t_s": rec.t_s, "error": str(exc)}))
            continue
        for env in envs:
            print(
                json.dumps(
                    {
                        "t_s": rec.t_s,
                        "source": format_id(env.source_id),
                        "destination": format_id(env.destination_id),
                        "message": env.number,
                        "values": env.values,
                    },
                    default=str,
                )
            )
    return 1 if bad else 0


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
    sim.add_argument(
        "--transport",
        choices=("direct", "inproc", "xmpp"),
        default="direct",
        help="direct: in-memory domain messages (fastest); inproc: STANAG datagrams on an "
        "in-process bus; xmpp: STANAG datagrams over XMPP (a managed Prosody unless --xmpp-host)",
    )
    sim.add_argument("--capture", help="write every STANAG datagram to this pcap file")
    sim.add_argument("--xmpp-host", help="use this external XMPP server instead of a managed one")
    sim.add_argument("--xmpp-port", type=int, default=5222)
    sim.add_argument("--xmpp-domain", default="localhost")
    sim.add_argument("--xmpp-accounts", metavar="FILE", help=_ACCOUNTS_HELP)
    _add_tls_arguments(sim)
    sim.add_argument("--xmpp-password", action=_RemovedPassword, help=argparse.SUPPRESS)
    sim.add_argument(
        "--remote-agents",
        default="",
        help="comma-separated UAV ids whose agents run as `uastb agent` processes (needs "
        "--transport xmpp --xmpp-host)",
    )
    sim.set_defaults(func=_cmd_simulate)
    bat = sub.add_parser(
        "batch",
        help="what-if batch: fly a grid of scenario variants x N seeds headless, in parallel, "
        "and write a results table, a per-variant summary and comparison plots",
    )
    bat.add_argument("scenario", help="scenario XML file")
    bat.add_argument(
        "--vary",
        action="append",
        metavar="KEY=V1,V2,...",
        help="vary KEY over these values (repeatable; the grid is every combination). Keys: "
        "n_uavs, cruise_mps, sensor_radius_m, telemetry_rate_hz, link_latency_s, link_loss, "
        "link_range_m, schedule (cyclic/random), switch_period_s, obstacle_radius_m, "
        "obstacle_shift_m, seed, or SECTION.FIELD (sim, planner, control, links, sensing)",
    )
    bat.add_argument("--runs", type=int, default=1, help="runs per variant (seeds base + 0…N-1)")
    bat.add_argument("--out", required=True, help="output directory")
    bat.add_argument("--until", type=float, default=None, help="stop each run at this sim time")
    bat.add_argument("--workers", type=int, default=None, help="worker processes (default: CPUs)")
    bat.add_argument(
        "--cluster", default=None, help="run on a cluster: dask://HOST:PORT or ray://HOST:PORT"
    )
    bat.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    bat.set_defaults(func=_cmd_batch)
    agent = sub.add_parser("agent", help="run one UAV's onboard agent in this process over XMPP")
    agent.add_argument("--scenario", required=True)
    agent.add_argument("--uav", type=int, required=True)
    agent.add_argument("--xmpp-host", default="127.0.0.1")
    agent.add_argument("--xmpp-port", type=int, default=5222)
    agent.add_argument("--xmpp-domain", default="localhost")
    agent.add_argument("--xmpp-accounts", metavar="FILE", help=_ACCOUNTS_HELP)
    _add_tls_arguments(agent)
    agent.add_argument("--xmpp-password", action=_RemovedPassword, help=argparse.SUPPRESS)
    agent.add_argument(
        "--idle-timeout",
        type=float,
        default=120.0,
        help="stop when the simulator is silent this long (s)",
    )
    agent.set_defaults(func=_cmd_agent)
    serve = sub.add_parser("serve", help="run the training portal with its simulation server")
    serve.add_argument(
        "--data-dir",
        default=None,
        help="accounts, recordings, secrets (default: $UASTB_DATA_DIR, else ./data)",
    )
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument(
        "--scenario", default="kabul", help="start a session of this bundled scenario ('' for none)"
    )
    serve.add_argument("--transport", choices=("inproc", "xmpp"), default="xmpp")
    serve.add_argument("--time-scale", type=float, default=1.0)
    serve.add_argument(
        "--forwarded-allow-ips",
        default="",
        help="behind a reverse proxy: its address(es), comma-separated; client addresses are "
        "then taken from X-Forwarded-For (the login throttle counts per client)",
    )
    serve.add_argument(
        "--tls-cert",
        metavar="FILE",
        help="serve https with this PEM certificate (chain); needs --tls-key",
    )
    serve.add_argument("--tls-key", metavar="FILE", help="the PEM private key of --tls-cert")
    serve.add_argument(
        "--tls-self-signed",
        action="store_true",
        help="serve https with a self-signed certificate made into DATA/tls and kept across "
        "restarts (its SHA-256 fingerprint is printed); browsers of other PCs need https for "
        "the microphone",
    )
    serve.set_defaults(func=_cmd_serve)
    users = sub.add_parser(
        "users",
        help="manage portal accounts: add NAME --role ROLE | list | "
        "passwd NAME (passwords on stdin)",
    )
    users.add_argument("--data-dir", default=None, help="default: $UASTB_DATA_DIR, else ./data")
    users.add_argument("rest", nargs=argparse.REMAINDER)
    users.set_defaults(func=_cmd_users)
    stanag = sub.add_parser("stanag", help="STANAG 4586 tools")
    ssub = stanag.add_subparsers(dest="stanag_command", required=True)
    dec = ssub.add_parser("decode", help="print the messages of a pcap capture as JSON lines")
    dec.add_argument("pcap")
    dec.set_defaults(func=_cmd_stanag_decode)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:  # output piped into head & co.
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
