"""``occtrack serve planner``: the Zenoh planning service (see ``docs/protocol.md``)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    serve = subparsers.add_parser(
        "serve",
        help="run a Zenoh service (planner)",
        description="Run an occtrack service over Eclipse Zenoh. Sessions are loopback-only with scouting off unless --config says otherwise.",
    )
    services = serve.add_subparsers(dest="service", metavar="SERVICE")
    planner = services.add_parser(
        "planner",
        help="plan for any number of teams: queryable <prefix>/<team>/plan, stream <prefix>/<team>/belief -> cmd",
        description="Serve the belief-space planners over Zenoh. Stops cleanly on SIGINT or SIGTERM.",
    )
    planner.add_argument("--config", type=Path, default=None, metavar="ZENOH.json5", help="Zenoh config file; replaces the safe default (peer, listen tcp/127.0.0.1:7447, no scouting) entirely")
    planner.add_argument("--listen", action="append", default=None, metavar="ENDPOINT", help="listen endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; overrides the config's)")
    planner.add_argument("--connect", action="append", default=None, metavar="ENDPOINT", help="endpoint to connect to, e.g. a router (repeatable; overrides the config's)")
    planner.add_argument("--prefix", default="occtrack", help="key expression prefix (default occtrack)")
    planner.add_argument("--idle-release", type=float, default=300.0, metavar="S", help="release a team's planner and token after S seconds without traffic (default 300)")
    planner.add_argument("--max-payload-bytes", type=int, default=None, metavar="N", help="refuse requests larger than N bytes (default 1048576)")
    planner.add_argument("--max-teams", type=int, default=64, metavar="N", help="teams served at once (default 64)")
    planner.add_argument("--seed", type=int, default=0, help="seed of the planners' random generators (default 0)")
    planner.add_argument("--log-level", default="WARNING", choices=("DEBUG", "INFO", "WARNING", "ERROR"), help="log level (default WARNING)")
    planner.set_defaults(handler=run_planner)
    serve.set_defaults(handler=lambda args: _no_service(serve))


def _no_service(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def run_planner(args: argparse.Namespace) -> int:
    import logging
    import signal
    import sys
    import threading

    from server.config import service_settings
    from server.planner_service import ServiceSettings, serve
    from server.schema import DEFAULT_MAX_PAYLOAD_BYTES

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    settings = ServiceSettings(
        prefix=args.prefix,
        idle_release_s=args.idle_release,
        max_payload_bytes=args.max_payload_bytes or DEFAULT_MAX_PAYLOAD_BYTES,
        max_teams=args.max_teams,
        seed=args.seed,
    )
    zenoh_settings = service_settings(args.config, args.listen, args.connect)
    stop = threading.Event()

    def on_signal(signum, frame) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}

    def on_ready(service) -> None:
        endpoints = args.listen or (["(from --config)"] if args.config else ["tcp/127.0.0.1:7447"])
        print(f"occtrack planner service: prefix {settings.prefix}, listening on {', '.join(endpoints)}, zid {service.session.zid()}", flush=True)

    try:
        stats = serve(zenoh_settings, settings, stop, on_ready)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    errors = ", ".join(f"{code} {count}" for code, count in sorted(stats.errors.items())) or "none"
    print(
        f"occtrack planner service stopped: {stats.replies} plan replies, {stats.cmds} cmds, "
        f"{stats.beliefs} beliefs ({stats.beliefs_dropped} dropped as stale), errors: {errors}",
        file=sys.stderr,
        flush=True,
    )
    return 0
