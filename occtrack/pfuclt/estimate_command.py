"""Sub-command ``estimate``: PF-UCLT (paper Algorithm 1) or a baseline on a dataset folder.

Only argparse and the standard library are imported here; numpy and the estimator are
imported inside the handler so that ``occtrack --help`` stays instant.
"""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path

from occtrack.commands.groups import quiet_option, seed
from occtrack.errors import InputError
from occtrack.pfuclt.arguments import bounded, float_list, nonnegative, positive
from occtrack.pfuclt.choices import (
    DropKind,
    Fusion,
    ObjectLikelihood,
    ObjectModel,
    ObjectRecovery,
    OdometryModel,
    Resampling,
    RobotRecovery,
    values,
)
from occtrack.pfuclt.methods import METHODS

# Both modules above import only the standard library: this module must stay import-light.
FUSIONS = values(Fusion)


def register(subparsers) -> None:
    e = subparsers.add_parser(
        "estimate",
        help="run PF-UCLT (or a baseline) on a dataset folder",
        description="Run an estimator on a dataset as robot K would (paper Algorithm 1) and write "
        "est_robots.csv, est_target.csv and summary.json.",
    )
    e.add_argument("dataset", type=Path, help="dataset folder")
    e.add_argument(
        "--method",
        default="pfuclt",
        choices=METHODS,
        help="pfuclt (Algorithm 1; the default), naive (joint PF without rearrangement), independent "
        "(one PF per robot, fused), ekf (joint EKF) or mmgo (offline least squares, MMG-O)",
    )
    e.add_argument(
        "--fusion",
        default=Fusion.AVERAGE.value,
        choices=FUSIONS,
        help="independent: how the robots' object estimates are fused (paper V-A; default average)",
    )
    e.add_argument(
        "--ekf-object-model",
        default=ObjectModel.CONSTANT_VELOCITY.value,
        choices=(ObjectModel.CONSTANT_VELOCITY.value, ObjectModel.RANDOM_ACCELERATION.value),
        help="ekf: object model, constant-velocity (the default, as the PFs') or random-acceleration",
    )
    e.add_argument(
        "--mmgo-stride",
        type=int,
        default=1,
        metavar="K",
        help="mmgo: every K-th observation time stamp is a trajectory node (default 1)",
    )
    e.add_argument(
        "--mmgo-iterations",
        type=int,
        default=50,
        metavar="N",
        help="mmgo: at most N Levenberg-Marquardt iterations (default 50)",
    )
    e.add_argument(
        "--robot",
        type=int,
        default=None,
        help="id of the robot running the filter (default: the first of meta.json's robots)",
    )
    e.add_argument("--particles", type=int, default=250, help="number of particles M (default 250)")
    e.add_argument("--seed", type=seed, default=0, help="seed of the numpy random Generator (default 0)")
    e.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default runs/<dataset folder name>_<method>); a folder that holds an earlier "
        "run is refused unless --overwrite",
    )
    e.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier run in --out (its summary.json, CSV files and figures; nothing else is touched)",
    )
    e.add_argument(
        "--plot",
        action="store_true",
        help="also write figures: estimated against true paths, particle clouds at a few instants, errors "
        "over time with the object's visibility (default off)",
    )
    e.add_argument(
        "--drop-comm",
        action="append",
        default=[],
        metavar="ROBOT:T0-T1",
        help="remove all of a teammate's data in [T0, T1] s (T1 may be 'end'); repeatable (default: none)",
    )
    e.add_argument(
        "--drop-vision",
        action="append",
        default=[],
        metavar="ROBOT:T0-T1",
        help="remove a robot's observations in [T0, T1] s (T1 may be 'end'); repeatable (default: none)",
    )
    e.add_argument(
        "--odometry-model",
        default=OdometryModel.VARIANCE.value,
        choices=values(OdometryModel),
        help="variance (Table 5.6, meta.json alphas; the default) or linear-std (authors' code)",
    )
    e.add_argument(
        "--odometry-alphas",
        type=float_list(4, "--odometry-alphas", nonnegative=True),
        default=None,
        metavar="A1,A2,A3,A4",
        help="alphas for all robots instead of meta.json's (default: meta.json's; with linear-std 0.015,0.1,0.5,0.001)",
    )
    e.add_argument(
        "--object-model",
        default=ObjectModel.CONSTANT_VELOCITY.value,
        choices=values(ObjectModel),
        help="PF object motion model: constant-velocity (the default: velocity in each object sub-particle, "
        "white acceleration), random-acceleration (paper V: no velocity; its std must cover the object's "
        "travel per iteration) or regressed-velocity (paper VI: one velocity from a line through the last "
        "10 estimates)",
    )
    e.add_argument(
        "--accel-std",
        type=nonnegative,
        default=None,
        metavar="M/S2",
        help="object acceleration std, m/s^2: horizontal for constant-velocity, every axis for "
        "random-acceleration (default: meta.json's target_accel_std)",
    )
    e.add_argument(
        "--vertical-accel-std",
        type=nonnegative,
        default=None,
        metavar="M/S2",
        help="object vertical acceleration std, m/s^2 (default: meta.json's target_vertical_accel_std, else 20)",
    )
    e.add_argument(
        "--object-shrinkage",
        type=bounded(0.0, 1.0, open_low=True),
        default=None,
        metavar="A",
        help="Liu-West shrinkage of the object sub-particles after each resampling, in (0, 1]; 1: none, the "
        "paper's Algorithm 1 (default: Silverman's bandwidth, 0.84 for 250 particles; docs/pfuclt.md)",
    )
    e.add_argument(
        "--outlier-probability",
        type=bounded(0.0, 1.0, open_high=True),
        default=0.05,
        metavar="P",
        help="prior probability that an observation is a gross outlier, uniform within --outlier-range of "
        "the observer; 0 gives Algorithm 1's Gaussian likelihoods (default 0.05)",
    )
    e.add_argument(
        "--outlier-range",
        type=positive,
        default=4.0,
        metavar="M",
        help="outliers are uniform within this distance of the observer, m (default 4)",
    )
    e.add_argument(
        "--noise-scale-rate",
        type=nonnegative,
        default=0.05,
        metavar="STEP",
        help="step, in log, of each robot's factor on its stated variances, learnt from its landmarks' NIS; "
        "0 uses the stated variances as they are (default 0.05)",
    )
    e.add_argument(
        "--noise-scale-max",
        type=bounded(1.0),
        default=100.0,
        metavar="K",
        help="largest factor on a robot's stated variances (default 100)",
    )
    e.add_argument(
        "--outlier-height",
        type=positive,
        default=2.0,
        metavar="M",
        help="an object outlier's height is uniform in [0, this], m (default 2)",
    )
    e.add_argument(
        "--resampling",
        default=Resampling.LOW_VARIANCE.value,
        choices=values(Resampling),
        help="low-variance (default), multinomial, or keep-best-half (authors' code: the best half "
        "of the rows kept as is)",
    )
    e.add_argument(
        "--recovery",
        default=ObjectRecovery.GAUSSIAN.value,
        choices=values(ObjectRecovery),
        help="how half of the object sub-particles are redrawn when the object is seen again after "
        "more than 0.5 s: gaussian (the default; the observation's noise) or box (authors' code: "
        "uniform in a +-1 m box around the observation)",
    )
    e.add_argument(
        "--robot-recovery",
        default=RobotRecovery.LANDMARKS.value,
        choices=values(RobotRecovery),
        help="landmarks (default): redraw part of a lost robot's sub-particles from its landmark "
        "observations; none: Algorithm 1 only",
    )
    e.add_argument(
        "--object-likelihood",
        default=ObjectLikelihood.PRODUCT.value,
        choices=values(ObjectLikelihood),
        help="combine the robots' object likelihoods as Eq. 10's product (default) or sum them (authors' code)",
    )
    e.add_argument(
        "--reuse-messages",
        action="store_true",
        help="reuse a robot's latest observations until a newer message arrives (authors' code)",
    )
    quiet_option(e)
    e.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="FILE.mcap",
        help="record the run for Foxglove (robots, landmarks, particles, estimates; docs/visualisation.md; needs "
        "pip install 'occtrack[viz]'); an existing file is refused unless --overwrite-record (default: none)",
    )
    e.add_argument("--overwrite-record", action="store_true", help="replace an existing --record file")
    e.set_defaults(handler=run_estimate)


#: Files an estimate run writes besides summary.json (removed by --overwrite with the listed figures).
ESTIMATE_FILES = ("est_robots.csv", "est_target.csv", "est_target_per_robot.csv", "paths.png", "errors.png")


def run_estimate(args) -> int:
    from occtrack.outputs import prepare_output_folder
    from occtrack.pfuclt.baselines.independent import independent_summary, write_per_robot_objects
    from occtrack.pfuclt.dataset import read_dataset
    from occtrack.pfuclt.drops import Drop, apply_drops
    from occtrack.pfuclt.estimate_report import Snapshots, chain, error_lines, plot_estimate
    from occtrack.pfuclt.methods import make_settings
    from occtrack.pfuclt.metrics import summarize
    from occtrack.pfuclt.runner import write_estimates
    from occtrack.pfuclt.stepping import step_times

    ds = read_dataset(args.dataset)
    robot = ds.meta.robots[0] if args.robot is None else args.robot
    if robot not in ds.meta.robots:
        raise InputError(f"--robot {robot}: not a robot of the dataset (robots: {list(ds.meta.robots)})")
    if args.particles < 1:
        raise InputError("--particles: must be at least 1")
    drops = [Drop.parse(DropKind.COMM, d) for d in args.drop_comm] + [
        Drop.parse(DropKind.VISION, d) for d in args.drop_vision
    ]
    for d in drops:
        if d.robot_id not in ds.meta.robots:
            raise InputError(f"--drop-{d.kind} {d.robot_id}: not a robot of the dataset")
        if d.kind == DropKind.COMM and d.robot_id == robot:
            raise InputError(f"--drop-comm {d.robot_id}: robot {robot} runs the filter and always has its own data")
    if args.mmgo_stride < 1:
        raise InputError("--mmgo-stride: must be at least 1")
    if args.mmgo_iterations < 0:
        raise InputError("--mmgo-iterations: must be non-negative")
    filter_options = dict(
        odometry_model=args.odometry_model,
        odometry_alphas=args.odometry_alphas,
        object_model=args.object_model,
        accel_std=args.accel_std,
        vertical_accel_std=args.vertical_accel_std,
        object_shrinkage=args.object_shrinkage,
        outlier_probability=args.outlier_probability,
        outlier_range=args.outlier_range,
        outlier_height=args.outlier_height,
        noise_scale_rate=args.noise_scale_rate,
        noise_scale_max=args.noise_scale_max,
        resampling=args.resampling,
        recovery=args.recovery,
        robot_recovery=args.robot_recovery,
        object_likelihood=args.object_likelihood,
        reuse_messages=args.reuse_messages,
    )
    ekf_options = dict(
        odometry_model=args.odometry_model,
        odometry_alphas=args.odometry_alphas,
        object_model=args.ekf_object_model,
        accel_std=args.accel_std,
        vertical_accel_std=args.vertical_accel_std,
    )
    mmgo_options = dict(
        odometry_model=args.odometry_model,
        odometry_alphas=args.odometry_alphas,
        accel_std=args.accel_std,
        stride=args.mmgo_stride,
        max_iterations=args.mmgo_iterations,
    )
    try:
        settings = make_settings(args.method, args.particles, **filter_options)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    out = args.out or Path("runs") / f"{args.dataset.resolve().name}_{args.method}"
    prepare_output_folder(out, "--out", args.overwrite, patterns=ESTIMATE_FILES)
    received = apply_drops(ds, drops)
    snapshots = Snapshots(len(step_times(received))) if args.plot else None
    with _recording(args, ds) as on_record:
        result = _run(args, received, filter_options, ekf_options, mmgo_options, chain(on_record, snapshots))
    write_estimates(result, out)
    info = {
        "method": args.method,
        "robot": robot,
        "particles": args.particles,
        "seed": args.seed,
        "drops": [
            {"kind": d.kind, "robot": d.robot_id, "t0": d.t0, "t1": None if math.isinf(d.t1) else d.t1} for d in drops
        ],
    }
    if args.method in ("pfuclt", "naive", "independent"):
        info["settings"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(settings).items()}
    elif args.method == "ekf":
        info["settings"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in ekf_options.items()}
    else:
        info["settings"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in mmgo_options.items()}
        info["mmgo"] = dict(result.info)
    if "diagnostics" in result.info:
        info["diagnostics"] = result.info["diagnostics"]
    summary = summarize(ds, result, drops, info)
    files = ["est_robots.csv", "est_target.csv"]
    if args.method == "independent":
        summary.update(independent_summary(ds, result, args.fusion))
        write_per_robot_objects(result, out)
        files.append("est_target_per_robot.csv")
    figures = plot_estimate(ds, result, snapshots, out, drops) if args.plot else []
    summary["target_seen"] = bool(len(ds.object_obs))
    summary["files"] = files
    summary["figures"] = [p.name for p in figures]
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    for line in error_lines(summary, ds):
        print(line)
    written = ", ".join(["summary.json", *files, *summary["figures"]])
    print(f"wrote {out}: {written}; iteration_ms_median {summary['iteration_ms_median']:.3f}")
    return 0


def _run(args, received, filter_options, ekf_options, mmgo_options, on_step):
    from occtrack.pfuclt.runner import run_method

    return run_method(
        received,
        args.method,
        args.seed,
        particles=args.particles,
        progress=not args.quiet,
        filter_options=filter_options,
        fusion=args.fusion,
        ekf_options=ekf_options,
        mmgo_options=mmgo_options,
        on_step=on_step,
    )


@contextlib.contextmanager
def _recording(args, ds):
    """The run's observer writing ``--record`` (``None`` without it); the file is finished on every path."""
    if args.record is None:
        if args.overwrite_record:
            raise InputError("--overwrite-record: only with --record")
        yield None
        return
    from occtrack.recording.available import require_viz

    require_viz("--record")
    from occtrack.recording import topics
    from occtrack.recording.particles import EstimateRecorder
    from occtrack.recording.sink import Sink, check_record_path

    check_record_path(args.record, args.overwrite_record)
    with Sink(metrics_schema=topics.ESTIMATE_METRICS_SCHEMA) as sink:
        sink.start_recording(args.record, args.overwrite_record)
        recorder = EstimateRecorder(ds, sink)

        def on_step(index, res, seconds, estimator) -> None:
            particles = None
            if estimator is not None and hasattr(estimator, "object_particles"):  # the particle filters
                particles = (estimator.robots, estimator.object_particles)
            recorder.step(index, res.t, res.robots, res.object_position, res.updated, seconds, particles)

        yield on_step
