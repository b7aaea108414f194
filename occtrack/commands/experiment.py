"""``occtrack experiment NAME``: the papers' experiments, each writing JSON, Markdown and figures.

The planner experiments of Hausman et al. 2016 (``table1``, ``fig4``, ``fig6``, ``fig7``)
are defined here; other modules (``occtrack.pfuclt.commands``) attach theirs to the same
parent (:func:`occtrack.commands.groups.experiment_names`). Planners are named, and found
through :mod:`occtrack.sim.planner_registry`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from occtrack.commands.groups import quiet_option, seed

PLANNER_EXPERIMENTS = {
    "table1": "Table I: 3 quadrotors x {figure8, spiral, random_walk, random_walk_persistent} x {ours, no-occlusion, "
    "random, lattice, level-based, hover}, 95 %% intervals and paired differences",
    "fig4": "Fig. 4: planning horizons 2, 5, 10 (figure eight)",
    "fig6": "Fig. 6: 1, 3 and 5 quadrotors (figure eight)",
    "fig7": "Fig. 7: with and without occlusion reasoning on the three trajectories",
}


def register(subparsers) -> None:
    from occtrack.commands.groups import experiment_names

    names = experiment_names(subparsers)
    for name, description in PLANNER_EXPERIMENTS.items():
        sub = names.add_parser(name, help=description, description=description.replace("%%", "%"))
        sub.add_argument(
            "--runs", type=int, default=10, help="seeded runs per cell; run k uses seed S + k (default 10)"
        )
        sub.add_argument("--seed", type=seed, default=0, help="seed S of the first run, >= 0 (default 0)")
        sub.add_argument("--steps", type=int, default=None, help="steps per run (default: the scenario's)")
        sub.add_argument("--out", type=Path, default=Path("runs") / name, help=f"output folder (default runs/{name})")
        _overwrite_option(sub)
        sub.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
        quiet_option(sub)
        _set_option(sub)
        if name == "table1":
            sub.add_argument(
                "--samples",
                type=int,
                default=None,
                help="candidates of the sampling planners (default: calibrated to the SQP's step time)",
            )
            sub.add_argument(
                "--pruning",
                choices=("on", "off", "auto"),
                default=None,
                help="planner.pruning of every scenario: pair pruning on, off or auto (default: the scenario's)",
            )
            sub.add_argument(
                "--methods",
                default="ours,no-occlusion,random,lattice,level-based,hover",
                help="comma-separated planners, one column each (default ours,no-occlusion,random,lattice,level-based,"
                "hover)",
            )
        sub.set_defaults(handler=run_experiment, experiment_name=name)
    _register_robustness(names)
    _register_decentralised(names)
    _register_occluders(names)


def _register_occluders(names) -> None:
    description = (
        "static occluders: ours and no-occlusion on a scenario with [[occluders]] and without them; tracking "
        "error and, per quadrotor, how often the target was behind a wall in its view (docs/planner.md)"
    )
    sub = names.add_parser("occluders", help=description, description=description)
    sub.add_argument(
        "--scenario", default="wall_loop", help="scenario with [[occluders]], name or TOML file (default wall_loop)"
    )
    sub.add_argument("--runs", type=int, default=10, help="seeded runs per cell; run k uses seed S + k (default 10)")
    sub.add_argument("--seed", type=seed, default=0, help="seed S of the first run, >= 0 (default 0)")
    sub.add_argument("--steps", type=int, default=None, help="steps per run (default: the scenario's)")
    sub.add_argument(
        "--methods",
        default="ours,no-occlusion",
        help="comma-separated planners; the first is compared with each other per seed (default ours,no-occlusion)",
    )
    sub.add_argument(
        "--out", type=Path, default=Path("runs") / "occluders", help="output folder (default runs/occluders)"
    )
    _overwrite_option(sub)
    sub.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    quiet_option(sub)
    sub.set_defaults(handler=run_occluders_experiment)


def run_occluders_experiment(args: argparse.Namespace) -> int:
    from occtrack.errors import InputError
    from occtrack.experiments.occluders import OccluderOptions, run_occluder_experiment
    from occtrack.scenario import load_scenario
    from occtrack.sim.planner_registry import check_planner_name

    if args.runs < 1 or args.workers < 1 or (args.steps is not None and args.steps < 1):
        raise InputError("--runs, --workers and --steps: must be >= 1")
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    if not methods:
        raise InputError("--methods: give at least one name")
    for method in methods:
        check_planner_name(method, "--methods")
    if not load_scenario(args.scenario).occluders:
        raise InputError(f"--scenario {args.scenario}: has no [[occluders]]")
    _prepare(args, "occluders")
    options = OccluderOptions(args.scenario, args.runs, args.seed, args.steps, args.workers, args.quiet, methods)
    payload = run_occluder_experiment(args.out, options)
    print((args.out / "occluders.md").read_text())
    print(f"wrote {args.out}/occluders.json, occluders.md and {len(payload['figures'])} figures")
    return 0


def _register_decentralised(names) -> None:
    description = (
        "decentralised planning (each quadrotor plans for itself) at K = 1, 2, 4 rounds and 10, 30, 50 %% plan "
        "loss against the centralised ours: figure8, spiral, random_walk x 3 and 10 quadrotors"
    )
    sub = names.add_parser("decentralised", help=description, description=description.replace("%%", "%"))
    sub.add_argument("--runs", type=int, default=10, help="seeded runs per cell; run k uses seed S + k (default 10)")
    sub.add_argument("--seed", type=seed, default=0, help="seed S of the first run, >= 0 (default 0)")
    sub.add_argument("--steps", type=int, default=None, help="steps per run (default: the scenario's)")
    sub.add_argument(
        "--out", type=Path, default=Path("runs") / "decentralised", help="output folder (default runs/decentralised)"
    )
    sub.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    sub.add_argument(
        "--trajectories",
        default="figure8,spiral,random_walk",
        help="comma-separated scenario names (default figure8,spiral,random_walk)",
    )
    sub.add_argument("--teams", default="3,10", help="comma-separated team sizes (default 3,10)")
    sub.add_argument("--quiet", action="store_true", help="no progress bar")
    sub.set_defaults(handler=run_decentralised_experiment)


def run_decentralised_experiment(args: argparse.Namespace) -> int:
    from occtrack.commands.groups import int_list
    from occtrack.errors import InputError
    from occtrack.experiments.decentralised import DecentralisedExperimentOptions, run_decentralised_experiment
    from occtrack.scenario import load_scenario
    from occtrack.sim.planner_registry import check_planner_name

    if args.runs < 1 or args.workers < 1 or (args.steps is not None and args.steps < 1):
        raise InputError("--runs, --workers and --steps: must be >= 1")
    trajectories = tuple(t.strip() for t in args.trajectories.split(",") if t.strip())
    if not trajectories:
        raise InputError("--trajectories: give at least one name")
    for trajectory in trajectories:
        load_scenario(trajectory)  # refuse an unknown name before any work
    teams = tuple(int_list(args.teams, "--teams"))
    for method in ("ours", "decentralised"):
        check_planner_name(method)
    options = DecentralisedExperimentOptions(
        args.runs, args.seed, args.steps, args.workers, args.quiet, trajectories, teams
    )
    payload = run_decentralised_experiment(args.out, options)
    print((args.out / "decentralised.md").read_text())
    print(f"wrote {args.out}/decentralised.json, decentralised.md and {len(payload['figures'])} figures")
    return 0


def _register_robustness(names) -> None:
    description = (
        "target losses and re-acquisition: figure8, spiral, figure8_fast, zigzag x ours, no-occlusion, random, "
        "lattice, level-based, chain, hover"
    )
    sub = names.add_parser("robustness", help=description, description=description)
    sub.add_argument("--runs", type=int, default=30, help="seeded runs per cell; run k uses seed S + k (default 30)")
    sub.add_argument("--seed", type=seed, default=0, help="seed S of the first run, >= 0 (default 0)")
    sub.add_argument("--steps", type=int, default=None, help="steps per run (default: the scenario's)")
    sub.add_argument(
        "--out", type=Path, default=Path("runs") / "robustness", help="output folder (default runs/robustness)"
    )
    _overwrite_option(sub)
    sub.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    sub.add_argument(
        "--trajectories",
        default="figure8,spiral,figure8_fast,zigzag",
        help="comma-separated scenario names (default figure8,spiral,figure8_fast,zigzag)",
    )
    sub.add_argument(
        "--methods",
        default="ours,no-occlusion,random,lattice,level-based,chain,hover",
        help="comma-separated planners (default ours,no-occlusion,random,lattice,level-based,chain,hover)",
    )
    _set_option(sub)
    quiet_option(sub)
    sub.set_defaults(handler=run_robustness_experiment)


def _set_option(parser) -> None:
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a scenario key in every scenario, TOML value, e.g. planner.visibility_margin_time=0.3 "
        "(repeatable; default none)",
    )


def _overwrite_option(parser) -> None:
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier run of this experiment in --out (its JSON, Markdown and figures); without it "
        "such a folder is refused (default off)",
    )


def _prepare(args, name: str) -> None:
    """Refuse (or, with --overwrite, clear) an --out that holds an earlier run of experiment ``name``."""
    from occtrack.outputs import prepare_output_folder

    patterns = (f"{name}.json", f"{name}.md", f"{name}_*.png") + (("fig8_topology.png",) if name == "table1" else ())
    prepare_output_folder(args.out, "--out", args.overwrite, patterns=patterns)


def parse_overrides(items: list[str]) -> tuple[tuple[str, object], ...]:
    """``KEY=VALUE`` pairs of ``--set`` with TOML values (``0.3``, ``true``, ``[1, 2]``, ``"x"``)."""
    import tomllib

    from occtrack.errors import InputError

    pairs = []
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--set {item!r}: expected KEY=VALUE, e.g. planner.horizon=5")
        try:
            parsed = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raise InputError(f"--set {item!r}: {value.strip()!r} is not a TOML value") from None
        pairs.append((key.strip(), parsed))
    return tuple(pairs)


def run_robustness_experiment(args: argparse.Namespace) -> int:
    from occtrack.errors import InputError
    from occtrack.experiments.robustness import RobustnessOptions, run_robustness
    from occtrack.scenario import load_scenario
    from occtrack.sim.planner_registry import check_planner_name

    if args.runs < 1 or args.workers < 1 or (args.steps is not None and args.steps < 1):
        raise InputError("--runs, --workers and --steps: must be >= 1")
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    trajectories = tuple(t.strip() for t in args.trajectories.split(",") if t.strip())
    if not methods or not trajectories:
        raise InputError("--methods and --trajectories: give at least one name")
    for method in methods:
        check_planner_name(method, "--methods")
    overrides = parse_overrides(args.set)
    from occtrack.experiments.planner_runs import with_overrides

    for trajectory in trajectories:
        with_overrides(load_scenario(trajectory), overrides)  # refuse a bad key before any work
    _prepare(args, "robustness")
    options = RobustnessOptions(
        args.runs, args.seed, args.steps, args.workers, args.quiet, trajectories, methods, overrides
    )
    payload = run_robustness(args.out, options)
    print((args.out / "robustness.md").read_text())
    print(f"wrote {args.out}/robustness.json, robustness.md and {len(payload['figures'])} figures")
    return 0


def run_experiment(args: argparse.Namespace) -> int:
    from occtrack.errors import InputError
    from occtrack.experiments.planner_paper import EXPERIMENTS, ExperimentOptions

    if args.runs < 1 or args.workers < 1 or (args.steps is not None and args.steps < 1):
        raise InputError("--runs, --workers and --steps: must be >= 1")
    options = ExperimentOptions(
        runs=args.runs,
        seed=args.seed,
        steps=args.steps,
        workers=args.workers,
        samples=getattr(args, "samples", None),
        quiet=args.quiet,
        pruning=getattr(args, "pruning", None),
        overrides=parse_overrides(args.set),
    )
    from occtrack.experiments.planner_paper import check_overrides

    check_overrides(args.experiment_name, options)  # refuse a bad key before any work
    kwargs = {}
    if args.experiment_name == "table1":
        from occtrack.sim.planner_registry import planner_factories, planner_names

        methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
        unknown = [m for m in methods if m not in planner_factories()]
        if unknown or not methods:
            raise InputError(f"--methods: unknown planner(s) {unknown} (known: {', '.join(planner_names())})")
        kwargs["methods"] = methods
    _prepare(args, args.experiment_name)
    payload = EXPERIMENTS[args.experiment_name](args.out, options, **kwargs)
    print((args.out / f"{args.experiment_name}.md").read_text())
    print(
        f"wrote {args.out}/{args.experiment_name}.json, {args.experiment_name}.md and {len(payload['figures'])} figures"
    )
    return 0
