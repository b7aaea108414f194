"""The planners' sub-commands: ``occtrack bench planner`` (speed goals live in benchmarks, not
in tests). Contributed to ``occtrack`` through the entry-point group ``occtrack.commands``;
other packages attach their targets to the same ``bench`` parent
(:func:`occtrack.commands.groups.bench_targets`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    from occtrack.commands.groups import bench_targets

    targets = bench_targets(subparsers)
    planner = targets.add_parser(
        "planner",
        help="time of a full MPC step against the team size, IPOPT as reference",
        description="Median and 90th percentile of a full MPC step for each team size, with IPOPT "
        "(and optionally CasADi's sqpmethod) solving the same problems from the same starts.",
    )
    planner.add_argument("--quads", default="1,3,5,10", help="comma-separated team sizes (default 1,3,5,10)")
    planner.add_argument("--horizon", type=int, default=2, help="planning horizon in steps (default 2)")
    planner.add_argument("--steps", type=int, default=40, help="closed-loop MPC steps per team size (default 40)")
    from occtrack.commands.groups import seed

    planner.add_argument(
        "--seed",
        type=seed,
        default=0,
        help="seed of each closed-loop simulation: target path, initial estimate and noise (default 0)",
    )
    planner.add_argument(
        "--reference", default="ipopt", help="comma-separated references: ipopt, casadi-sqp, or none (default ipopt)"
    )
    planner.add_argument(
        "--pruning",
        choices=("on", "off", "auto"),
        default="auto",
        help="pair pruning (docs/planner.md): on, off, or auto (on from 10 quadrotors; default auto)",
    )
    planner.add_argument(
        "--layout",
        choices=("auto", "ring", "grid"),
        default="auto",
        help="start layout of the team: ring, grid, or auto (ring up to 10 quadrotors, grid above; default auto)",
    )
    planner.add_argument(
        "--decentralised",
        action="store_true",
        help="also plan the same team with the decentralised planner and report each quadrotor's own step time "
        "against the centralised step (docs/planner.md; default off)",
    )
    planner.add_argument(
        "--rounds", type=int, default=2, help="best-response rounds of --decentralised, >= 1 (default 2)"
    )
    planner.add_argument(
        "--best-response-iterations",
        type=int,
        default=None,
        metavar="N",
        help="most SQP iterations of one best response of --decentralised, >= 0; 0: the SQP's own limit "
        "(default: the scenarios' planner.best_response_iterations)",
    )
    planner.add_argument(
        "--subproblem",
        choices=("embed", "bounds"),
        default="embed",
        help="how --decentralised holds the teammates' controls: as constants (embed) or by equal bounds of the "
        "joint problem (bounds; default embed)",
    )
    planner.add_argument(
        "--json",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the figures to this JSON file (default: print only)",
    )
    planner.set_defaults(handler=run_bench_planner)


def run_bench_planner(args: argparse.Namespace) -> int:
    from occtrack.commands.groups import int_list
    from occtrack.errors import InputError
    from solvers.bench import Reference, bench_team, format_row

    sizes = int_list(args.quads, "--quads")
    names = [r.strip() for r in args.reference.split(",") if r.strip() and r.strip() != "none"]
    unknown = sorted(set(names) - set(Reference))
    if unknown:
        raise InputError(f"--reference: unknown {unknown} ({', '.join(Reference)}, none)")
    references = tuple(map(Reference, names))
    if args.horizon < 1 or args.steps < 1:
        raise InputError("--horizon and --steps: must be >= 1")
    # Callers may build the namespace without the decentralised options (they are off then).
    decentralised = getattr(args, "decentralised", False)
    rounds, subproblem = getattr(args, "rounds", 2), getattr(args, "subproblem", "embed")
    if not 1 <= rounds <= 100:
        raise InputError(f"--rounds: must be in [1, 100], got {rounds}")
    iterations = getattr(args, "best_response_iterations", None)
    if iterations is not None and not 0 <= iterations <= 1000:
        raise InputError(f"--best-response-iterations: must be in [0, 1000], got {iterations}")
    rows = []
    for n in sizes:
        row = bench_team(n, args.horizon, args.steps, args.seed, references, args.pruning, args.layout)
        if decentralised:
            from solvers.bench import bench_decentralised

            row.update(
                bench_decentralised(
                    n, args.horizon, args.steps, args.seed, rounds, row["pruning"], args.layout, subproblem, iterations
                )
            )
            row["decentralised_agent_time_ratio"] = row["decentralised_agent_ms_median"] / row["step_ms_median"]
            row["decentralised_agent_cpu_ratio"] = row["decentralised_agent_cpu_ms_median"] / row["step_cpu_ms_median"]
        print(format_row(row), flush=True)
        rows.append(row)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"benchmark": "planner", "results": rows}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0
