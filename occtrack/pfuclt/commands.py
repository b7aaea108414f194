"""Sub-commands ``generate-dataset`` and ``estimate`` (PF-UCLT, issue 4).

Only argparse and the standard library are imported here; numpy and the estimator are
imported inside the handlers so that ``occtrack --help`` stays instant.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from occtrack.errors import InputError

# Kept in sync with occtrack.pfuclt.runner.METHODS and baselines.independent.FUSIONS, which
# import numpy; this module must stay import-light.
METHODS = ("pfuclt", "naive", "independent", "ekf", "mmgo")
FUSIONS = ("average", "weight-sum", "inverse-trace", "best", "best-inverse-trace")


def _floats(count: int | None, what: str, nonnegative: bool = False):
    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what}: expected comma-separated numbers, got {text!r}") from None
        if count is not None and len(values) != count:
            raise argparse.ArgumentTypeError(f"{what}: expected {count} numbers, got {len(values)}")
        if not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"{what}: numbers must be finite")
        if nonnegative and any(v < 0 for v in values):
            raise argparse.ArgumentTypeError(f"{what}: numbers must be >= 0 (they scale variances), got {text!r}")
        return values
    return parse


def _range(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a distance in m or 'inf', got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError("range must be positive")
    return value


def register(subparsers) -> None:
    g = subparsers.add_parser(
        "generate-dataset", help="simulate a PF-UCLT team dataset (robots, landmarks, a 3-D object)",
        description="Simulate a PF-UCLT dataset folder (paper Section V). Defaults: 12 x 9 m field, "
                    "10 landmarks, odometry 33 Hz, observations 16.5 Hz, range 3.5 m, occlusions on.")
    g.add_argument("--robots", type=int, required=True, help="number of robots N (required)")
    g.add_argument("--duration", type=float, required=True, metavar="S", help="length of the dataset, s (required)")
    g.add_argument("--seed", type=int, required=True, help="seed of the numpy random Generator (required)")
    g.add_argument("--out", type=Path, required=True, help="dataset folder to write (required)")
    g.add_argument("--field", type=_floats(4, "--field"), default=(-6.0, 6.0, -4.5, 4.5),
                   metavar="XMIN,XMAX,YMIN,YMAX",
                   help="field bounds, m (default -6,6,-4.5,4.5); negative values work as they are: "
                        "--field -5,5,-3.5,3.5 or --field=-5,5,-3.5,3.5")
    g.add_argument("--landmarks", type=int, default=10, help="number of landmarks (default 10)")
    g.add_argument("--obs-range", type=_range, default=None, metavar="M",
                   help="observation range of both landmarks and the object, m, or 'inf' for unlimited "
                        "(default 3.5); --landmark-range and --target-range, when given, take precedence")
    g.add_argument("--landmark-range", type=_range, default=None, metavar="M",
                   help="landmark range, m, or 'inf' (default: --obs-range, else 3.5)")
    g.add_argument("--target-range", type=_range, default=None, metavar="M",
                   help="object range, m, or 'inf' (default: --obs-range, else 3.5)")
    g.add_argument("--occlusions", action=argparse.BooleanOptionalAction, default=True,
                   help="robots hide landmarks and the object from each other (default on)")
    g.add_argument("--odom-rate", type=float, default=33.0, metavar="HZ", help="odometry rate, Hz (default 33)")
    g.add_argument("--obs-rate", type=float, default=16.5, metavar="HZ",
                   help="observation rate, Hz; odom-rate / obs-rate must be an integer (default 16.5)")
    g.add_argument("--odometry-alphas", type=_floats(4, "--odometry-alphas", nonnegative=True), default=None, metavar="A1,A2,A3,A4",
                   help="Table 5.6 alphas, variance form (rad^2/rad^2, rad^2/m^2, m^2/m^2, m^2/rad^2; "
                        "default 2.25e-4,0.01,0.25,1e-6)")
    g.add_argument("--noise-scale", type=float, default=1.0,
                   help="factor on every observation noise std, dimensionless (default 1)")
    g.add_argument("--target-accel-std", type=float, default=2.0, metavar="M/S2",
                   help="true object horizontal acceleration std, m/s^2 (default 2)")
    g.add_argument("--filter-accel-std", type=float, default=60.0, metavar="M/S2",
                   help="target_accel_std written to meta.json for the filter, m/s^2 (default 60)")
    g.set_defaults(handler=_generate)

    e = subparsers.add_parser(
        "estimate", help="run PF-UCLT (or a baseline) on a dataset folder",
        description="Run an estimator on a dataset as robot K would (paper Algorithm 1) and write "
                    "est_robots.csv, est_target.csv and summary.json.")
    e.add_argument("dataset", type=Path, help="dataset folder")
    e.add_argument("--method", default="pfuclt", choices=METHODS,
                   help="pfuclt (Algorithm 1; the default), naive (joint PF without rearrangement), independent "
                        "(one PF per robot, fused), ekf (joint EKF) or mmgo (offline least squares, MMG-O)")
    e.add_argument("--fusion", default="average", choices=FUSIONS,
                   help="independent: how the robots' object estimates are fused (paper V-A; default average)")
    e.add_argument("--ekf-object-model", default="random-acceleration",
                   choices=("random-acceleration", "constant-velocity"),
                   help="ekf: object model (default random-acceleration, the PFs' model)")
    e.add_argument("--mmgo-stride", type=int, default=1, metavar="K",
                   help="mmgo: every K-th observation time stamp is a trajectory node (default 1)")
    e.add_argument("--mmgo-iterations", type=int, default=50, metavar="N",
                   help="mmgo: at most N Levenberg-Marquardt iterations (default 50)")
    e.add_argument("--robot", type=int, default=None,
                   help="id of the robot running the filter (default: the first of meta.json's robots)")
    e.add_argument("--particles", type=int, default=250, help="number of particles M (default 250)")
    e.add_argument("--seed", type=int, default=0, help="seed of the numpy random Generator (default 0)")
    e.add_argument("--out", type=Path, required=True, help="output folder (required)")
    e.add_argument("--drop-comm", action="append", default=[], metavar="ROBOT:T0-T1",
                   help="remove all of a teammate's data in [T0, T1] s (T1 may be 'end'); repeatable (default: none)")
    e.add_argument("--drop-vision", action="append", default=[], metavar="ROBOT:T0-T1",
                   help="remove a robot's observations in [T0, T1] s (T1 may be 'end'); repeatable (default: none)")
    e.add_argument("--odometry-model", default="variance", choices=("variance", "linear-std"),
                   help="variance (Table 5.6, meta.json alphas; the default) or linear-std (authors' code)")
    e.add_argument("--odometry-alphas", type=_floats(4, "--odometry-alphas", nonnegative=True), default=None, metavar="A1,A2,A3,A4",
                   help="alphas for all robots instead of meta.json's (default: meta.json's; with linear-std "
                        "0.015,0.1,0.5,0.001)")
    e.add_argument("--object-model", default="random-acceleration",
                   choices=("random-acceleration", "constant-velocity"),
                   help="PF object motion model: random-acceleration (paper V; the default) or constant-velocity "
                        "(paper VI: velocity from a line fitted to the last 10 object estimates)")
    e.add_argument("--accel-std", type=float, default=None, metavar="M/S2",
                   help="object acceleration std, m/s^2 (default: meta.json's target_accel_std)")
    e.add_argument("--resampling", default="low-variance", choices=("low-variance", "multinomial", "keep-best-half"),
                   help="low-variance (default), multinomial, or keep-best-half (authors' code: the best half "
                        "of the rows kept as is)")
    e.add_argument("--recovery", default="gaussian", choices=("gaussian", "box"),
                   help="how half of the object sub-particles are redrawn when the object is seen again after "
                        "more than 0.5 s: gaussian (the default; the observation's noise) or box (authors' code: "
                        "uniform in a +-1 m box around the observation)")
    e.add_argument("--robot-recovery", default="landmarks", choices=("landmarks", "none"),
                   help="landmarks (default): redraw part of a lost robot's sub-particles from its landmark "
                        "observations; none: Algorithm 1 only")
    e.add_argument("--object-likelihood", default="product", choices=("product", "sum"),
                   help="combine the robots' object likelihoods as Eq. 10's product (default) or sum them "
                        "(authors' code)")
    e.add_argument("--reuse-messages", action="store_true",
                   help="reuse a robot's latest observations until a newer message arrives (authors' code)")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.set_defaults(handler=_estimate)
    _register_bench(subparsers)
    from occtrack.pfuclt import experiments  # stdlib-only at import time, like this module

    experiments.register(subparsers)


def _register_bench(subparsers) -> None:
    """``occtrack bench pfuclt``, under the shared ``bench`` parent."""
    from occtrack.cli import command_group

    nested = command_group(subparsers, "bench", "benchmarks that print figures (not timed tests)")
    b = nested.add_parser("pfuclt", help="PF-UCLT time per iteration and peak memory against N",
                          description="Median time per full iteration and peak memory for each N, and a linear "
                                      "fit over N, on generated datasets (occlusions on, range 3.5 m).")
    b.add_argument("--robots", default="2,4,6,8,10", help="comma-separated N values (default 2,4,6,8,10)")
    b.add_argument("--particles", type=int, default=250, help="number of particles M (default 250)")
    b.add_argument("--method", default="pfuclt", choices=("pfuclt", "naive", "independent", "ekf"),
                   help="estimator to time (default pfuclt)")
    b.add_argument("--duration", type=float, default=20.0, metavar="S", help="dataset length per N, s (default 20)")
    b.add_argument("--seed", type=int, default=0, metavar="S",
                   help="the dataset for N robots uses seed S + N, the estimator seed S (default 0)")
    b.add_argument("--json", type=Path, default=None, metavar="FILE",
                   help="also write the results as JSON (default: print only)")
    b.set_defaults(handler=_bench)


def _generate(args) -> int:
    import numpy as np

    from occtrack.pfuclt.dataset import write_dataset
    from occtrack.pfuclt.generator import DEFAULT_ALPHAS, GeneratorSettings, generate

    if args.robots < 1:
        raise InputError("--robots: must be at least 1")
    if not args.duration > 0:
        raise InputError("--duration: must be positive")
    ratio = args.odom_rate / args.obs_rate if args.obs_rate > 0 else float("nan")
    if not (args.odom_rate > 0 and args.obs_rate > 0 and abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1):
        raise InputError(f"--obs-rate: odom-rate / obs-rate must be a positive integer, got {ratio:g}")
    lm_range = args.landmark_range or args.obs_range or 3.5
    tg_range = args.target_range or args.obs_range or 3.5
    try:
        settings = GeneratorSettings(
            robots=args.robots, duration=args.duration, field=tuple(args.field), landmarks=args.landmarks,
            landmark_range=lm_range, target_range=tg_range, occlusions=args.occlusions,
            odom_rate=args.odom_rate, obs_every=int(round(ratio)),
            odometry_alphas=tuple(args.odometry_alphas or DEFAULT_ALPHAS), noise_scale=args.noise_scale,
            target_accel_std=args.target_accel_std, filter_accel_std=args.filter_accel_std)
        dataset = generate(settings, np.random.default_rng(args.seed))
    except ValueError as exc:
        raise InputError(str(exc)) from None
    dataset.meta.extra["seed"] = args.seed
    write_dataset(dataset, args.out)
    print(f"wrote {args.out} ({args.robots} robots, {args.duration:g} s, {len(dataset.landmark_obs)} landmark "
          f"and {len(dataset.target_obs)} object observations)")
    return 0


def _estimate(args) -> int:
    from occtrack.pfuclt.dataset import read_dataset
    from occtrack.pfuclt.metrics import summarize
    from occtrack.pfuclt.baselines.independent import independent_summary, write_per_robot_objects
    from occtrack.pfuclt.runner import Drop, apply_drops, make_settings, run_method, write_estimates

    ds = read_dataset(args.dataset)
    robot = ds.meta.robots[0] if args.robot is None else args.robot
    if robot not in ds.meta.robots:
        raise InputError(f"--robot {robot}: not a robot of the dataset (robots: {list(ds.meta.robots)})")
    if args.particles < 1:
        raise InputError("--particles: must be at least 1")
    drops = [Drop.parse("comm", d) for d in args.drop_comm] + [Drop.parse("vision", d) for d in args.drop_vision]
    for d in drops:
        if d.robot not in ds.meta.robots:
            raise InputError(f"--drop-{d.kind} {d.robot}: not a robot of the dataset")
        if d.kind == "comm" and d.robot == robot:
            raise InputError(f"--drop-comm {d.robot}: robot {robot} runs the filter and always has its own data")
    if args.mmgo_stride < 1:
        raise InputError("--mmgo-stride: must be at least 1")
    if args.mmgo_iterations < 0:
        raise InputError("--mmgo-iterations: must be non-negative")
    filter_options = dict(odometry_model=args.odometry_model, odometry_alphas=args.odometry_alphas,
                          object_model=args.object_model, accel_std=args.accel_std, resampling=args.resampling,
                          recovery=args.recovery, robot_recovery=args.robot_recovery,
                          object_likelihood=args.object_likelihood, reuse_messages=args.reuse_messages)
    ekf_options = dict(odometry_model=args.odometry_model, odometry_alphas=args.odometry_alphas,
                       object_model=args.ekf_object_model, accel_std=args.accel_std)
    mmgo_options = dict(odometry_model=args.odometry_model, odometry_alphas=args.odometry_alphas,
                        accel_std=args.accel_std, stride=args.mmgo_stride, max_iterations=args.mmgo_iterations)
    try:
        settings = make_settings(args.method, args.particles, **filter_options)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    received = apply_drops(ds, drops)
    result = run_method(received, args.method, args.seed, particles=args.particles, progress=not args.no_progress,
                        filter_options=filter_options, fusion=args.fusion, ekf_options=ekf_options,
                        mmgo_options=mmgo_options)
    write_estimates(result, args.out)
    info = {"method": args.method, "robot": robot, "particles": args.particles, "seed": args.seed,
            "drops": [{"kind": d.kind, "robot": d.robot, "t0": d.t0, "t1": None if math.isinf(d.t1) else d.t1}
                      for d in drops]}
    if args.method in ("pfuclt", "naive", "independent"):
        info["settings"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(settings).items()}
    elif args.method == "ekf":
        info["settings"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in ekf_options.items()}
    else:
        info["settings"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in mmgo_options.items()}
        info["mmgo"] = dict(result.info)
    summary = summarize(ds, result, drops, info)
    if args.method == "independent":
        summary.update(independent_summary(ds, result, args.fusion))
        write_per_robot_objects(result, args.out)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out}: iteration_ms_median {summary['iteration_ms_median']:.3f}")
    return 0


def _bench(args) -> int:
    try:
        robots = [int(v) for v in args.robots.split(",")]
    except ValueError:
        raise InputError(f"--robots {args.robots!r}: expected comma-separated integers") from None
    if not robots or min(robots) < 1 or args.particles < 1 or not args.duration > 0:
        raise InputError("--robots, --particles and --duration must be positive")
    from occtrack.pfuclt.bench import bench, format_linear_fit

    report = bench(robots, args.particles, method=args.method, duration=args.duration, seed=args.seed)
    print(f"{'robots':>6} {'particles':>9} {'ms/iter (median)':>17} {'peak MB':>8}")
    for r in report["results"]:
        print(f"{r['robots']:>6} {r['particles']:>9} {r['iteration_ms_median']:>17.3f} {r['peak_mb']:>8.2f}")
    fit = report["fit"]
    if fit["slope"] is not None:
        print(f"linear fit: {format_linear_fit(fit)}")
    if args.json is not None:
        flat = {"method": report["method"], "results": report["results"], "slope": fit["slope"],
                "intercept": fit["intercept"], "r2": fit["r2"]}
        args.json.write_text(json.dumps(flat, indent=2) + "\n", encoding="utf-8")
    return 0
