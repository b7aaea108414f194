"""``occtrack serve planner | estimator | router | agent``: the Zenoh services (see ``docs/protocol.md``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from occtrack.commands.groups import seed
from server import agent_command, bench_command, record_command, view_command
from server.config import DEFAULT_ENDPOINT
from server.signals import serve_until_signal as _serve_until_signal


def register(subparsers) -> None:
    serve = subparsers.add_parser(
        "serve",
        help="run a Zenoh service (planner, estimator, router)",
        description="Run an occtrack service over Eclipse Zenoh. Sessions are loopback-only with scouting off "
        "unless --config says otherwise.",
    )
    services = serve.add_subparsers(dest="service", metavar="SERVICE")
    planner = services.add_parser(
        "planner",
        help="plan for any number of teams: queryable <prefix>/<team>/plan, streams <prefix>/<team>/belief and "
        "/measurements -> cmd (+ estimate)",
        description="Serve the belief-space planners over Zenoh. Stops cleanly on SIGINT or SIGTERM.",
    )
    _add_zenoh_options(planner, DEFAULT_PLANNER_ENDPOINT)
    planner.add_argument(
        "--idle-release",
        type=float,
        default=300.0,
        metavar="S",
        help="release a team's planner and token after S seconds without traffic (default 300)",
    )
    planner.add_argument(
        "--max-payload-bytes",
        type=int,
        default=None,
        metavar="N",
        help="refuse requests larger than N bytes (default 1048576)",
    )
    planner.add_argument(
        "--max-teams",
        type=int,
        default=64,
        metavar="N",
        help="teams served at once (default 64); a new team beyond evicts the least recently used team idle for "
        "--evict-idle seconds, else gets busy",
    )
    planner.add_argument(
        "--evict-idle",
        type=float,
        default=10.0,
        metavar="S",
        help="a team idle for S seconds may be evicted to make room for a new one (default 10)",
    )
    planner.add_argument(
        "--seed", type=seed, default=0, help="seed of the planners' random generators, >= 0 (default 0)"
    )
    planner.add_argument(
        "--state",
        type=Path,
        default=None,
        metavar="PATH",
        help="keep each measurement-mode team's belief, options and last plan in the SQLite database PATH "
        "(written every 0.5 s and on shutdown) and resume from it after a restart or a takeover (default: off)",
    )
    planner.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="planning processes: N > 1 runs N workers that share the teams by the sharding rule, behind a router "
        "session of this process on the --listen endpoints (default: the cores this process may use; 1 with "
        "--config or --record, or on one core)",
    )
    record_command.add_record_options(
        planner,
        "record what each team received and sent for Foxglove: scenes, estimates, commands, solver statistics, "
        "each team on /<team>/... topics (docs/visualisation.md; needs pip install 'occtrack[viz]'); with --workers "
        "N > 1 one file per worker, FILE_w<k>.mcap (default: no recording)",
    )
    planner.set_defaults(handler=run_planner)
    _register_estimator(services)
    _register_router(services)
    agent_command.register(services, _add_zenoh_options)
    serve.set_defaults(handler=lambda args: _no_service(serve))
    bench_command.register(subparsers)
    view_command.register(subparsers)


DEFAULT_PLANNER_ENDPOINT = DEFAULT_ROUTER_ENDPOINT = DEFAULT_ENDPOINT
DEFAULT_ESTIMATOR_ENDPOINT = "tcp/127.0.0.1:7448"


def _add_zenoh_options(parser: argparse.ArgumentParser, default_endpoint: str, router: bool = False) -> None:
    """--config, --listen, --connect (and --mode, --prefix for services), --log-level."""
    mode = "router" if router else "peer"
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="ZENOH.json5",
        help=f"Zenoh config file; replaces the safe default ({mode}, listen {default_endpoint}, no scouting) entirely",
    )
    parser.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"listen endpoint, e.g. {default_endpoint} (repeatable; default {default_endpoint}, none with "
        "--mode client; overrides the config's)",
    )
    parser.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint to connect to (repeatable; overrides the config's). To go through `occtrack serve router`, "
        "use --mode client too: with gossip off, peers do not reach each other through a router"
        if not router
        else "endpoint to connect to, e.g. another router (repeatable; overrides the config's)",
    )
    if not router:
        parser.add_argument(
            "--mode",
            default=None,
            choices=("peer", "client"),
            help="session mode of the built-in config (default peer); client: connect to a router given by "
            "--connect and listen nowhere",
        )
        parser.add_argument("--prefix", default="occtrack", help="key expression prefix (default occtrack)")
    parser.add_argument(
        "--log-level",
        default="WARNING",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="log level (default WARNING)",
    )


def _where(settings) -> str:
    """``listening on A, B`` (and ``connected to C``) as the session's config says."""
    from server.config import configured_endpoints

    listen, connect = configured_endpoints(settings)
    text = f"listening on {', '.join(listen) if listen else 'nothing'}"
    return text + (f", connected to {', '.join(connect)}" if connect else "")


def _register_estimator(services) -> None:
    est = services.add_parser(
        "estimator",
        help="robot K's PF-UCLT instance: <prefix>/<team>/robot/*/{odom,landmarks,target,sync} -> robot/<K>/estimate",
        description="Run one PF-UCLT instance (the paper's decentralised design: one per robot) over Zenoh. "
        "Stops cleanly on SIGINT or SIGTERM.",
    )
    est.add_argument("--team", required=True, help="team name")
    est.add_argument("--robot", type=int, required=True, help="id of the robot this instance runs on")
    est.add_argument(
        "--map", type=Path, required=True, metavar="landmarks.csv", help="landmark map (id,x,y; docs/pfuclt.md)"
    )
    est.add_argument(
        "--meta",
        type=Path,
        default=None,
        metavar="meta.json",
        help="team, priors and noise (docs/pfuclt.md; default: meta.json beside --map)",
    )
    est.add_argument("--particles", type=int, default=250, help="M (default 250)")
    est.add_argument(
        "--method",
        default="pfuclt",
        choices=("pfuclt", "naive"),
        help="estimator: pfuclt (Algorithm 1) or naive (joint PF without rearrangement) (default pfuclt)",
    )
    est.add_argument("--seed", type=seed, default=0, help="seed of the filter's random generator, >= 0 (default 0)")
    est.add_argument(
        "--latency",
        type=float,
        default=0.5,
        metavar="S",
        help="wall seconds of silence after which a robot is not waited for (default 0.5)",
    )
    est.add_argument(
        "--state",
        type=Path,
        default=None,
        metavar="PATH",
        help="keep the particle set in the SQLite database PATH (every 1 s and on shutdown) and start from it "
        "after a restart (default: off)",
    )
    record_command.add_record_options(
        est,
        "record what this instance received and sent for Foxglove: the robot messages, the robots, landmarks, "
        "particles and object after each iteration (docs/visualisation.md; needs pip install 'occtrack[viz]') "
        "(default: no recording)",
    )
    _add_zenoh_options(est, DEFAULT_ESTIMATOR_ENDPOINT)
    est.set_defaults(handler=run_estimator)


def _register_router(services) -> None:
    router = services.add_parser(
        "router",
        help="a bare Zenoh router: the hub robots, estimators and stations connect to (the pip package has no zenohd)",
        description="Run a Zenoh session in router mode and nothing else, e.g. the TLS + access-control hub of "
        "server/configs/tls_acl_estimator_hub.json5. Stops cleanly on SIGINT or SIGTERM.",
    )
    _add_zenoh_options(router, DEFAULT_ROUTER_ENDPOINT, router=True)
    router.set_defaults(handler=run_router)


def run_router(args: argparse.Namespace) -> int:
    """Open the router session, print one ready line, wait for a signal, close the session."""
    import logging
    import sys

    from server.config import open_session, service_settings

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    settings = service_settings(
        args.config, args.listen, args.connect, None if args.config else "router", DEFAULT_ROUTER_ENDPOINT
    )

    def run(stop) -> int:
        try:
            session = open_session(settings)
        except ConnectionError as exc:
            from occtrack.errors import InputError

            raise InputError(f"router: {exc}") from None
        try:
            print(f"occtrack router: {_where(settings)}, zid {session.zid()}", flush=True)
            while not stop.wait(0.2):
                pass
        finally:
            session.close()
        return 0

    code = _serve_until_signal(run)
    print("occtrack router stopped", file=sys.stderr, flush=True)
    return code


def _no_service(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def run_estimator(args: argparse.Namespace) -> int:
    import logging
    import sys

    from server.config import service_settings
    from server.estimator_service import EstimatorSettings, load_team, serve

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    record_command.check_record_option(args.record, args.overwrite_record)
    meta, landmarks = load_team(args.meta or args.map.parent / "meta.json", args.map)
    settings = EstimatorSettings(
        prefix=args.prefix,
        team=args.team,
        robot=args.robot,
        particles=args.particles,
        method=args.method,
        seed=args.seed,
        latency_s=args.latency,
        state_path=args.state,
        record=args.record,
        overwrite_record=args.overwrite_record,
    )
    zenoh_settings = service_settings(args.config, args.listen, args.connect, args.mode, DEFAULT_ESTIMATOR_ENDPOINT)

    started = []

    def on_ready(service) -> None:
        started.append(service)
        print(
            f"occtrack estimator service: robot {args.robot} of team {args.team} ({len(meta.robots)} robots), "
            f"{_where(zenoh_settings)}, zid {service.session.zid()}",
            flush=True,
        )

    try:
        stats = _serve_until_signal(lambda stop: serve(zenoh_settings, settings, meta, landmarks, stop, on_ready))
    except ConnectionError as exc:  # e.g. the listen port is in use
        from occtrack.errors import InputError

        raise InputError(f"estimator service: {exc}") from None
    errors = ", ".join(f"{code} {count}" for code, count in sorted(stats.errors.items())) or "none"
    print(
        f"occtrack estimator service stopped: {stats.messages} messages, {stats.iterations} iterations, "
        f"{stats.late} late, errors: {errors}",
        file=sys.stderr,
        flush=True,
    )
    record_command.print_recording(started)
    return 0


def run_planner(args: argparse.Namespace) -> int:
    import logging
    import sys

    from server.config import service_settings
    from server.planner_service import ServiceSettings, serve
    from server.schema import DEFAULT_MAX_PAYLOAD_BYTES
    from server.workers import default_workers, worker_record_path

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    args.workers = default_workers(args)
    if args.record is not None and args.workers > 1:  # one file per worker
        for k in range(args.workers):
            record_command.check_record_option(worker_record_path(args.record, k), args.overwrite_record)
    else:
        record_command.check_record_option(args.record, args.overwrite_record)
    settings = ServiceSettings(
        prefix=args.prefix,
        idle_release_s=args.idle_release,
        max_payload_bytes=args.max_payload_bytes or DEFAULT_MAX_PAYLOAD_BYTES,
        max_teams=args.max_teams,
        evict_idle_s=args.evict_idle,
        seed=args.seed,
        state_path=args.state,
        record=args.record if args.workers == 1 else None,
        overwrite_record=args.overwrite_record and args.workers == 1,
    )
    zenoh_settings = service_settings(args.config, args.listen, args.connect, args.mode, DEFAULT_PLANNER_ENDPOINT)
    if args.workers != 1:
        return _run_workers(args, settings, zenoh_settings)

    started = []

    def on_ready(service) -> None:
        started.append(service)
        print(
            f"occtrack planner service: prefix {settings.prefix}, {_where(zenoh_settings)}, zid "
            f"{service.session.zid()}",
            flush=True,
        )

    try:
        stats = _serve_until_signal(lambda stop: serve(zenoh_settings, settings, stop, on_ready))
    except ConnectionError as exc:  # e.g. the listen port is in use
        from occtrack.errors import InputError

        raise InputError(f"planner service: {exc}") from None
    errors = ", ".join(f"{code} {count}" for code, count in sorted(stats.errors.items())) or "none"
    print(
        f"occtrack planner service stopped: {stats.replies} plan replies, {stats.cmds} cmds, "
        f"{stats.beliefs} beliefs ({stats.beliefs_dropped} dropped as stale), errors: {errors}",
        file=sys.stderr,
        flush=True,
    )
    record_command.print_recording(started)
    return 0


def _run_workers(args: argparse.Namespace, settings, zenoh_settings) -> int:
    import sys

    from occtrack.errors import InputError
    from server.workers import serve_workers

    if args.config is not None:
        raise InputError("--workers: more than 1 needs the built-in config (not --config)")

    def on_ready(zids) -> None:
        print(
            f"occtrack planner service: prefix {settings.prefix}, {_where(zenoh_settings)}, {args.workers} workers, "
            f"zid {' '.join(zids)}",
            flush=True,
        )

    try:
        code = _serve_until_signal(lambda stop: serve_workers(args, zenoh_settings, stop, on_ready))
    except ConnectionError as exc:
        raise InputError(f"planner service: {exc}") from None
    print(f"occtrack planner service stopped: {args.workers} workers", file=sys.stderr, flush=True)
    return code
