"""``occtrack bench service``: the command line of :mod:`server.bench`."""

from __future__ import annotations

import argparse
from pathlib import Path

from occtrack.commands.planner_help import method_help


def register(subparsers) -> None:
    """``occtrack bench service``, attached to the shared ``bench`` command."""
    from occtrack.commands.groups import bench_targets

    nested = bench_targets(subparsers)
    b = nested.add_parser(
        "service",
        help="round trip of `plan` over loopback Zenoh beside the in-process planner, and throughput with 10 teams",
        description="Starts a planning service in this process on a free loopback port, sends the same "
        "requests through a PlannerClient and to an in-process planner, and prints the median and "
        "99th percentile of both and the overhead; then the throughput with --teams teams at once.",
    )
    b.add_argument(
        "--method",
        default="chain",
        help=method_help("chain: planning time is negligible, so the figures show the transport"),
    )
    b.add_argument("--requests", type=int, default=500, help="requests for the round-trip figures (default 500)")
    b.add_argument(
        "--teams",
        type=_counts("--teams"),
        default=[10],
        metavar="N[,N...]",
        help="teams served at once for the throughput (default 10; a list with --workers)",
    )
    b.add_argument(
        "--workers",
        type=_counts("--workers"),
        default=None,
        metavar="W[,W...]",
        help="instead: plans/s and latency for each worker count and each --teams, the service as "
        "`serve planner --workers W` in a child process (e.g. --method ours --workers 1,2 --teams 1,5,20)",
    )
    b.add_argument(
        "--with-record",
        action="store_true",
        help="with --workers: run each row also with `serve planner --record` into a temporary file (what "
        "recording costs the service)",
    )
    b.add_argument(
        "--sharding-cost",
        action="store_true",
        help="instead: what the sharding's wildcard declarations cost (one instance; two with every team owned by "
        "the first; two sharing the teams), behind a router, each instance in a child process",
    )
    b.add_argument("--seconds", type=float, default=3.0, help="duration of the throughput run (default 3)")
    b.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the figures as JSON")
    b.add_argument(
        "--deadline-ms",
        type=float,
        default=None,
        metavar="MS",
        help="every throughput request carries deadline_ms MS; prints how replies kept it (lateness per outcome)",
    )
    b.add_argument(
        "--service-process",
        action="store_true",
        help="run the throughput's service as `occtrack serve planner` in a child process (default: in this process)",
    )
    b.set_defaults(handler=run_bench_service)


def _counts(option: str):
    """An argparse type: ``"1,5,20"`` -> ``[1, 5, 20]`` (each >= 1)."""

    def parse(text: str) -> list[int]:
        try:
            values = [int(part) for part in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option}: {text!r} must be integers separated by commas") from None
        if not values or min(values) < 1:
            raise argparse.ArgumentTypeError(f"{option}: {text!r} must be integers >= 1")
        return values

    return parse


def run_bench_service(args: argparse.Namespace) -> int:
    from occtrack.errors import InputError
    from server.bench import bench_service

    if args.deadline_ms is not None and not args.deadline_ms > 0:
        raise InputError(f"--deadline-ms: must be > 0 ms, got {args.deadline_ms:g}")
    if args.sharding_cost:
        from server.bench_sharding import bench_sharding_cost

        if args.workers is not None or args.with_record or len(args.teams) != 1:
            raise InputError("--sharding-cost: takes one --teams count, not --workers or --with-record")
        bench_sharding_cost(args.method, args.teams[0], args.seconds, args.json)
        return 0
    if args.workers is not None:
        from server.bench import bench_workers

        if args.with_record:
            from occtrack.recording.available import require_viz

            require_viz("--with-record")
        bench_workers(args.method, args.workers, args.teams, args.seconds, args.json, args.with_record)
        return 0
    if args.with_record:
        raise InputError("--with-record: only with --workers")
    if len(args.teams) != 1:
        raise InputError("--teams: a list needs --workers (one number otherwise)")
    bench_service(
        args.method, args.requests, args.teams[0], args.seconds, args.json, args.deadline_ms, not args.service_process
    )
    return 0
