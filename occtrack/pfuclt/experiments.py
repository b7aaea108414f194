"""``occtrack experiment pfuclt-fig2 | pfuclt-fig3 | pfuclt-fig4 | pfuclt-failures | pfuclt-robustness``.

Each command reproduces one experiment of Ahmad, Lawless & Lima (T-RO 2017) in simulation,
writes ``DIR/<name>.json``, ``DIR/<name>.md`` (the tables, also printed) and its figures in
``DIR`` (default ``runs/pfuclt-<name>``, apart from the planner experiments' ``runs/<name>``),
and shows a tqdm progress bar over the estimator runs. Defaults follow the paper; ``--runs``,
``--duration`` and ``--robots`` make quick smoke runs. The computations are in
:mod:`occtrack.pfuclt.experiment_runs`, the figures in :mod:`occtrack.pfuclt.experiment_plots`,
the tables in :mod:`occtrack.pfuclt.experiment_tables`.

The ``experiment`` parent command is shared: :func:`register` joins an existing ``experiment``
parser if another module made one (the same pattern as ``bench``). Only the standard library is
imported here; numpy and matplotlib are imported inside the handlers.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from occtrack.commands.groups import quiet_option, seed
from occtrack.errors import InputError
from occtrack.pfuclt.arguments import positive
from occtrack.pfuclt.choices import RobotRecovery, values


def _ints(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError("robot counts must be at least 1")
    return values


def _names(allowed):
    def parse(text: str) -> tuple[str, ...]:
        values = tuple(v.strip() for v in text.split(",") if v.strip())
        bad = [v for v in values if v not in allowed]
        if bad or not values:
            raise argparse.ArgumentTypeError(f"unknown method(s) {bad or text!r}; choose from {', '.join(allowed)}")
        return values

    return parse


def _nested(subparsers):
    from occtrack.commands.groups import command_group

    return command_group(subparsers, "experiment", "the papers' experiments (JSON, Markdown, figures)", metavar="NAME")


def _out_options(p, name: str) -> None:
    """``--out`` (default ``runs/pfuclt-<name>``, apart from the planner's ``runs/<name>``), ``--overwrite``
    and ``--quiet``."""
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs") / f"pfuclt-{name}",
        help=f"output folder for the JSON, the Markdown and the figures (default runs/pfuclt-{name}); a folder "
        "that holds an earlier run is refused unless --overwrite",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace an earlier run of this experiment in --out (default off)"
    )
    quiet_option(p)


def _common(p, name: str, runs: int, duration: float, particles: int) -> None:
    _out_options(p, name)
    p.add_argument("--runs", type=int, default=runs, help=f"runs (filter seeds) per dataset (default {runs})")
    p.add_argument("--duration", type=positive, default=duration, help=f"dataset length, s (default {duration:g})")
    p.add_argument("--particles", type=int, default=particles, help=f"particles M (default {particles})")
    p.add_argument("--seed", type=seed, default=0, help="base seed of datasets and filters (default 0)")


def register(subparsers) -> None:
    nested = _nested(subparsers)
    f2 = nested.add_parser(
        "pfuclt-fig2",
        help="paper Fig. 2: PF-UCLT vs independent PFs with every fusion",
        description="Section V-A: 4 robots, landmark range 2 m, object range unlimited, no "
        "occlusions, one dataset, PF-UCLT and independent PFs (M = 300) run --runs "
        "times; object estimates of the independent PFs fused by average, "
        "weight-sum, inverse-trace, best and best-inverse-trace.",
    )
    _common(f2, "fig2", 10, 480.0, 300)
    f2.add_argument("--robots", type=int, default=4, help="N (default 4)")
    f2.set_defaults(handler=_fig2, experiment_name="pfuclt-fig2")

    f3 = nested.add_parser(
        "pfuclt-fig3",
        help="paper Fig. 3: time per iteration against N",
        description="Section V-B1: N = 2..10, unbounded range, without (A) and with (B) "
        "occlusions, --datasets datasets x --runs runs per N, M = 250.",
    )
    _common(f3, "fig3", 2, 60.0, 250)
    f3.add_argument("--robots", type=_ints, default=(2, 3, 4, 5, 6, 7, 8, 9, 10), help="N values (default 2,...,10)")
    f3.add_argument("--datasets", type=int, default=3, help="datasets per N (default 3)")
    f3.add_argument(
        "--methods",
        type=_names(("pfuclt", "naive", "ekf")),
        default=("pfuclt", "naive"),
        help="comma-separated methods (default pfuclt,naive)",
    )
    f3.set_defaults(handler=_fig3, experiment_name="pfuclt-fig3")

    f4 = nested.add_parser(
        "pfuclt-fig4",
        help="paper Fig. 4: accuracy against N, PF-UCLT and naive PF",
        description="Section V-B2: N = 2..10, range 3 m, occlusions, --datasets datasets x "
        "--runs runs per N, M = 250, PF-UCLT and the naive joint PF.",
    )
    _common(f4, "fig4", 2, 60.0, 250)
    f4.add_argument("--robots", type=_ints, default=(2, 3, 4, 5, 6, 7, 8, 9, 10), help="N values (default 2,...,10)")
    f4.add_argument("--datasets", type=int, default=10, help="datasets per N (default 10)")
    f4.add_argument(
        "--methods",
        type=_names(("pfuclt", "naive", "ekf")),
        default=("pfuclt", "naive"),
        help="comma-separated methods (default pfuclt,naive)",
    )
    f4.set_defaults(handler=_fig4, experiment_name="pfuclt-fig4")

    ff = nested.add_parser(
        "pfuclt-failures",
        help="paper Figs. 6-9 in simulation: communication/vision failures",
        description="Section VI-B on a simulated 4-robot dataset: robot 1 runs the filter; "
        "permanent and temporary communication and vision failures of 1, 2 and 3 "
        "teammates at the paper's times (80/85/92 s, temporary until 112-128 s; "
        "scaled down for datasets shorter than 360 s).",
    )
    _common(ff, "failures", 1, 360.0, 250)
    ff.add_argument(
        "--methods",
        type=_names(("pfuclt", "mmgo", "ekf", "naive")),
        default=("pfuclt", "mmgo"),
        help="comma-separated methods (default pfuclt,mmgo, the paper's comparison)",
    )
    ff.add_argument("--mmgo-stride", type=int, default=1, metavar="K", help="mmgo node stride (default 1)")
    ff.add_argument(
        "--robot-recovery",
        default=RobotRecovery.LANDMARKS.value,
        choices=values(RobotRecovery),
        help="PF methods: re-localise lost robots from their landmarks (default) or not",
    )
    ff.set_defaults(handler=_failures, experiment_name="pfuclt-failures")

    fr = nested.add_parser(
        "pfuclt-robustness",
        help="PF-UCLT and the baselines against misstated noise, outliers and a biased teammate",
        description="Robot and object median errors of pfuclt, naive, independent (best fusion) and ekf "
        "against the acceleration std given to the filters (true 2 m/s^2), the fraction of gross "
        "outliers, misstated odometry alphas and a teammate worse than stated; generated 40 s datasets.",
    )
    _out_options(fr, "robustness")
    fr.add_argument("--datasets", type=int, default=3, help="datasets per condition (default 3)")
    fr.add_argument("--robots", type=_ints, default=(4,), help="team sizes N (default 4)")
    fr.add_argument("--duration", type=positive, default=40.0, help="dataset length, s (default 40)")
    fr.add_argument("--particles", type=int, default=250, help="particles M (default 250)")
    fr.add_argument("--seed", type=seed, default=0, help="base seed of datasets and filters (default 0)")
    fr.add_argument(
        "--methods",
        type=_names(("pfuclt", "naive", "independent", "ekf")),
        default=("pfuclt", "naive", "independent", "ekf"),
        help="comma-separated methods (default pfuclt,naive,independent,ekf)",
    )
    fr.add_argument(
        "--sweeps",
        type=_names(("acceleration", "outliers", "odometry", "biased")),
        default=("acceleration", "outliers", "odometry", "biased"),
        help="comma-separated sweeps (default acceleration,outliers,odometry,biased)",
    )
    fr.set_defaults(handler=_robustness, runs=1, experiment_name="pfuclt-robustness")


def _check(args) -> None:
    if args.runs < 1:
        raise InputError("--runs: must be at least 1")
    if not (args.duration > 0 and math.isfinite(args.duration)):
        raise InputError("--duration: must be a positive number of seconds")
    if args.particles < 1:
        raise InputError("--particles: must be at least 1")
    if getattr(args, "datasets", 1) < 1:
        raise InputError("--datasets: must be at least 1")
    robots = getattr(args, "robots", 1)
    if isinstance(robots, int) and robots < 1:
        raise InputError("--robots: must be at least 1")
    if getattr(args, "mmgo_stride", 1) < 1:
        raise InputError("--mmgo-stride: must be at least 1")


class _Progress:
    def __init__(self, total: int, desc: str, enabled: bool):
        self.bar = None
        if enabled:
            import sys

            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="run", file=sys.stderr)

    def __call__(self) -> None:
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


#: Each experiment's files (its JSON and Markdown stem, then its figures), removed by --overwrite.
OUTPUTS = {
    "pfuclt-fig2": ("fig2", "fig2.png"),
    "pfuclt-fig3": ("fig3", "fig3.png"),
    "pfuclt-fig4": ("fig4", "fig4.png"),
    "pfuclt-failures": ("failures", "fig[6-9].png"),
    "pfuclt-robustness": ("robustness", "robustness_*.png"),
}


def _prepare(args) -> None:
    from occtrack.outputs import prepare_output_folder

    stem, figures = OUTPUTS[args.experiment_name]
    prepare_output_folder(args.out, "--out", args.overwrite, patterns=(f"{stem}.json", f"{stem}.md", figures))


def _write(out: Path, name: str, report: dict, figures: list[Path]) -> None:
    """``<name>.json`` and ``<name>.md`` in ``out``; the Markdown is printed too."""
    from occtrack.pfuclt.experiment_tables import TABLES

    report["figures"] = [p.name for p in figures]
    (out / f"{name}.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    markdown = TABLES[name](report)
    (out / f"{name}.md").write_text(markdown, encoding="utf-8")
    print(markdown)
    print(f"wrote {out / (name + '.json')}, {name}.md and {', '.join(p.name for p in figures)}")


def _fig2(args) -> int:
    _check(args)
    from occtrack.pfuclt.experiment_plots import plot_fig2
    from occtrack.pfuclt.experiment_runs import Fig2Settings, run_fig2

    s = Fig2Settings(
        robots=args.robots, duration=args.duration, runs=args.runs, particles=args.particles, seed=args.seed
    )
    _prepare(args)
    bar = _Progress(2 * s.runs, "pfuclt-fig2", not args.quiet)
    try:
        report, samples = run_fig2(s, bar)
    finally:
        bar.close()
    fig = plot_fig2(samples, report["robots"], args.out / "fig2.png")
    _write(args.out, "fig2", report, [fig])
    return 0


def _fig3(args) -> int:
    _check(args)
    from occtrack.pfuclt.experiment_plots import plot_fig3
    from occtrack.pfuclt.experiment_runs import FIG3_SUBEXPERIMENTS, Fig3Settings, run_fig3

    s = Fig3Settings(
        robots=args.robots,
        datasets=args.datasets,
        runs=args.runs,
        duration=args.duration,
        particles=args.particles,
        methods=args.methods,
        seed=args.seed,
    )
    _prepare(args)
    total = len(FIG3_SUBEXPERIMENTS) * len(s.robots) * s.datasets * s.runs * len(s.methods)
    bar = _Progress(total, "pfuclt-fig3", not args.quiet)
    try:
        report, samples = run_fig3(s, bar)
    finally:
        bar.close()
    fig = plot_fig3(samples["rows"], samples["fits"], args.out / "fig3.png")
    _write(args.out, "fig3", report, [fig])
    return 0


def _fig4(args) -> int:
    _check(args)
    from occtrack.pfuclt.experiment_plots import plot_fig4
    from occtrack.pfuclt.experiment_runs import Fig4Settings, run_fig4

    s = Fig4Settings(
        robots=args.robots,
        datasets=args.datasets,
        runs=args.runs,
        duration=args.duration,
        particles=args.particles,
        methods=args.methods,
        seed=args.seed,
    )
    _prepare(args)
    bar = _Progress(len(s.robots) * s.datasets * s.runs * len(s.methods), "pfuclt-fig4", not args.quiet)
    try:
        report, samples = run_fig4(s, bar)
    finally:
        bar.close()
    fig = plot_fig4(samples, list(s.robots), args.out / "fig4.png")
    _write(args.out, "fig4", report, [fig])
    return 0


def _failures(args) -> int:
    _check(args)
    from occtrack.pfuclt.experiment_plots import plot_failures
    from occtrack.pfuclt.experiment_runs import FAILURE_FIGURES, FailureSettings, failure_run_count, run_failures

    s = FailureSettings(
        duration=args.duration,
        runs=args.runs,
        particles=args.particles,
        methods=args.methods,
        seed=args.seed,
        mmgo_stride=args.mmgo_stride,
        robot_recovery=args.robot_recovery,
    )
    _prepare(args)
    bar = _Progress(failure_run_count(s), "pfuclt-failures", not args.quiet)
    try:
        report, samples = run_failures(s, bar)
    finally:
        bar.close()
    figs = [plot_failures(samples[sc], report["robots"], sc, args.out / f"{FAILURE_FIGURES[sc]}.png") for sc in samples]
    _write(args.out, "failures", report, figs)
    return 0


def _robustness(args) -> int:
    _check(args)
    from occtrack.pfuclt.experiment_plots import plot_robustness
    from occtrack.pfuclt.experiment_robustness import RobustnessSettings, run_count, run_robustness

    s = RobustnessSettings(
        robots=args.robots,
        datasets=args.datasets,
        duration=args.duration,
        particles=args.particles,
        seed=args.seed,
        methods=args.methods,
        sweeps=args.sweeps,
    )
    _prepare(args)
    bar = _Progress(run_count(s), "pfuclt-robustness", not args.quiet)
    try:
        report = run_robustness(s, bar)
    finally:
        bar.close()
    figs = [plot_robustness(name, data, args.out / f"robustness_{name}.png") for name, data in report["sweeps"].items()]
    _write(args.out, "robustness", report, figs)
    return 0
