"""``occtrack bench TARGET``: benchmarks that print figures (speed goals live here, not in tests).

``planner`` is defined here; other modules (``occtrack.pfuclt.commands``,
``server.commands``) attach their targets to the same parent (:func:`occtrack.cli.command_group`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    from occtrack.cli import command_group

    targets = command_group(subparsers, "bench", "benchmarks that print figures (not timed tests)")
    planner = targets.add_parser(
        "planner",
        help="time of a full MPC step against the team size, IPOPT as reference",
        description="Median and 90th percentile of a full MPC step for each team size, with IPOPT "
        "(and optionally CasADi's sqpmethod) solving the same problems from the same starts.",
    )
    planner.add_argument("--quads", default="1,3,5,10", help="comma-separated team sizes (default 1,3,5,10)")
    planner.add_argument("--horizon", type=int, default=2, help="planning horizon in steps (default 2)")
    planner.add_argument("--steps", type=int, default=40, help="closed-loop MPC steps per team size (default 40)")
    planner.add_argument("--seed", type=int, default=0, help="seed of each closed-loop simulation: target path, initial estimate and noise (default 0)")
    planner.add_argument("--reference", default="ipopt", help="comma-separated references: ipopt, casadi-sqp, or none (default ipopt)")
    planner.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the figures to this JSON file (default: print only)")
    planner.set_defaults(handler=run_bench_planner)


def _int_list(text: str, option: str) -> list[int]:
    from occtrack.errors import InputError

    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{option}: expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise InputError(f"{option}: expected positive integers, got {text!r}")
    return values


def run_bench_planner(args: argparse.Namespace) -> int:
    from occtrack.errors import InputError
    from solvers.bench import bench_team, format_row

    sizes = _int_list(args.quads, "--quads")
    references = tuple(r.strip() for r in args.reference.split(",") if r.strip() and r.strip() != "none")
    unknown = set(references) - {"ipopt", "casadi-sqp"}
    if unknown:
        raise InputError(f"--reference: unknown {sorted(unknown)} (ipopt, casadi-sqp, none)")
    if args.horizon < 1 or args.steps < 1:
        raise InputError("--horizon and --steps: must be >= 1")
    rows = []
    for n in sizes:
        row = bench_team(n, args.horizon, args.steps, args.seed, references)
        print(format_row(row), flush=True)
        rows.append(row)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"benchmark": "planner", "results": rows}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0
