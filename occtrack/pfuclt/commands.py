"""Sub-commands ``generate-dataset``, ``estimate`` (:mod:`occtrack.pfuclt.estimate_command`),
``bench pfuclt`` and the PF-UCLT experiments.

Only argparse and the standard library are imported here; numpy and the estimator are
imported inside the handlers so that ``occtrack --help`` stays instant.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from occtrack.commands.groups import seed
from occtrack.errors import InputError
from occtrack.pfuclt import convert_command, estimate_command
from occtrack.pfuclt.arguments import float_list, fraction, nonnegative, positive, positive_range
from occtrack.pfuclt.choices import (
    Fusion,
    StatedNoise,
    values,
)

# Both modules above import only the standard library: this module must stay import-light.
FUSIONS = values(Fusion)


def register(subparsers) -> None:
    g = subparsers.add_parser(
        "generate-dataset",
        help="simulate a PF-UCLT team dataset (robots, landmarks, a 3-D object)",
        description="Simulate a PF-UCLT dataset folder (paper Section V). Defaults: 12 x 9 m field, "
        "10 landmarks, odometry 33 Hz, observations 16.5 Hz, range 3.5 m, occlusions on.",
    )
    g.add_argument("--robots", type=int, required=True, help="number of robots N (required)")
    g.add_argument("--duration", type=positive, required=True, metavar="S", help="length of the dataset, s (required)")
    g.add_argument("--seed", type=seed, required=True, help="seed of the numpy random Generator (required)")
    g.add_argument(
        "--out",
        type=Path,
        required=True,
        help="dataset folder to write (required); a folder that holds a dataset is refused unless --overwrite",
    )
    g.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the dataset in --out (its meta.json and CSV files; nothing else is touched)",
    )
    g.add_argument(
        "--field",
        type=float_list(4, "--field"),
        default=(-6.0, 6.0, -4.5, 4.5),
        metavar="XMIN,XMAX,YMIN,YMAX",
        help="field bounds, m (default -6,6,-4.5,4.5); negative values work as they are: "
        "--field -5,5,-3.5,3.5 or --field=-5,5,-3.5,3.5",
    )
    g.add_argument("--landmarks", type=int, default=10, help="number of landmarks (default 10)")
    g.add_argument(
        "--obs-range",
        type=positive_range,
        default=None,
        metavar="M",
        help="observation range of both landmarks and the object, m, or 'inf' for unlimited "
        "(default 3.5); --landmark-range and --target-range, when given, take precedence",
    )
    g.add_argument(
        "--landmark-range",
        type=positive_range,
        default=None,
        metavar="M",
        help="landmark range, m, or 'inf' (default: --obs-range, else 3.5)",
    )
    g.add_argument(
        "--target-range",
        type=positive_range,
        default=None,
        metavar="M",
        help="object range, m, or 'inf' (default: --obs-range, else 3.5)",
    )
    g.add_argument(
        "--occlusions",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="robots hide landmarks and the object from each other (default on)",
    )
    g.add_argument("--odom-rate", type=positive, default=33.0, metavar="HZ", help="odometry rate, Hz (default 33)")
    g.add_argument(
        "--obs-rate",
        type=positive,
        default=16.5,
        metavar="HZ",
        help="observation rate, Hz; odom-rate / obs-rate must be an integer (default 16.5)",
    )
    g.add_argument(
        "--odometry-alphas",
        type=float_list(4, "--odometry-alphas", nonnegative=True),
        default=None,
        metavar="A1,A2,A3,A4",
        help="Table 5.6 alphas, variance form (rad^2/rad^2, rad^2/m^2, m^2/m^2, m^2/rad^2; "
        "default 2.25e-4,0.01,0.25,1e-6)",
    )
    g.add_argument(
        "--noise-scale",
        type=positive,
        default=1.0,
        help="factor on every observation noise std, dimensionless (default 1)",
    )
    g.add_argument(
        "--target-accel-std",
        type=nonnegative,
        default=2.0,
        metavar="M/S2",
        help="true object horizontal acceleration std, m/s^2 (default 2)",
    )
    g.add_argument(
        "--filter-accel-std",
        type=nonnegative,
        default=None,
        metavar="M/S2",
        help="deprecated: target_accel_std written to meta.json instead of the true --target-accel-std, "
        "m/s^2 (default: the true value; set a filter's value with estimate --accel-std)",
    )
    g.add_argument(
        "--kick-rate",
        type=nonnegative,
        default=0.2,
        metavar="PER_S",
        help="kicks per second while the ball rolls, 1/s (default 0.2)",
    )
    g.add_argument(
        "--kick-speed",
        type=float_list(2, "--kick-speed", nonnegative=True),
        default=(2.0, 4.0),
        metavar="MIN,MAX",
        help="range of a kick's vertical speed, m/s (default 2,4)",
    )
    g.add_argument(
        "--kick-horizontal-speed",
        type=float_list(2, "--kick-horizontal-speed", nonnegative=True),
        default=(0.0, 0.0),
        metavar="MIN,MAX",
        help="fault: range of a kick's horizontal speed, m/s, in a random direction, undamped until "
        "the ball lands: a ball kicked into the air (default 0,0: kicks only lift it)",
    )
    g.add_argument(
        "--outlier-fraction",
        type=fraction,
        default=0.0,
        metavar="F",
        help="fault: fraction of landmark and object observations replaced by gross outliers, uniform "
        "within the observation range (5 m if unlimited) and 0-2 m high; dimensionless, 0-1 (default 0)",
    )
    g.add_argument(
        "--biased-robot",
        type=int,
        default=None,
        metavar="ID",
        help="fault: a teammate whose observations and odometry are worse than stated, like the paper's "
        "OMNI4 (default: none)",
    )
    g.add_argument(
        "--biased-noise",
        type=nonnegative,
        default=0.3,
        metavar="M",
        help="--biased-robot: extra noise std on its observations' x and y, m, unstated (default 0.3)",
    )
    g.add_argument(
        "--biased-offset",
        type=float_list(2, "--biased-offset"),
        default=(0.1, 0.0),
        metavar="DX,DY",
        help="--biased-robot: constant offset of its observations in its own frame, m, unstated (default 0.1,0)",
    )
    g.add_argument(
        "--biased-odometry-scale",
        type=nonnegative,
        default=2.0,
        metavar="K",
        help="--biased-robot: factor on its odometry noise std, unstated (default 2)",
    )
    g.add_argument(
        "--stated-noise",
        default=StatedNoise.TRUE.value,
        choices=values(StatedNoise),
        help="variances written with the observations: true (the default) or paper (the paper's "
        "sigma^2 = 0.64 m^2 on x and y, 0.25 m^2 on z, whatever the true noise)",
    )
    g.set_defaults(handler=_generate)

    estimate_command.register(subparsers)
    convert_command.register(subparsers)
    _register_bench(subparsers)
    from occtrack.pfuclt import experiments  # stdlib-only at import time, like this module

    experiments.register(subparsers)


def _register_bench(subparsers) -> None:
    """``occtrack bench pfuclt``, under the shared ``bench`` parent."""
    from occtrack.commands.groups import command_group

    nested = command_group(subparsers, "bench", "benchmarks that print figures (not timed tests)")
    b = nested.add_parser(
        "pfuclt",
        help="PF-UCLT time per iteration and peak memory against N",
        description="Median time per full iteration and peak memory for each N, and a linear "
        "fit over N, on generated datasets (occlusions on, range 3.5 m).",
    )
    b.add_argument("--robots", default="2,4,6,8,10", help="comma-separated N values (default 2,4,6,8,10)")
    b.add_argument("--particles", type=int, default=250, help="number of particles M (default 250)")
    b.add_argument(
        "--method",
        default="pfuclt",
        choices=("pfuclt", "naive", "independent", "ekf"),
        help="estimator to time (default pfuclt): pfuclt, naive, independent or ekf",
    )
    b.add_argument("--duration", type=positive, default=20.0, metavar="S", help="dataset length per N, s (default 20)")
    b.add_argument(
        "--seed",
        type=seed,
        default=0,
        metavar="S",
        help="the dataset for N robots uses seed S + N, the estimator seed S (default 0)",
    )
    b.add_argument(
        "--json",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the results as JSON (default: print only); an existing file is refused unless --overwrite",
    )
    b.add_argument("--overwrite", action="store_true", help="replace an existing --json file (default off)")
    b.set_defaults(handler=_bench)


def _generate(args) -> int:
    import numpy as np

    from occtrack.outputs import prepare_output_folder
    from occtrack.pfuclt.dataset import SCHEMAS, write_dataset
    from occtrack.pfuclt.generator import DEFAULT_ALPHAS, GeneratorSettings, generate

    if args.robots < 1:
        raise InputError("--robots: must be at least 1")
    if not args.duration > 0:
        raise InputError("--duration: must be positive")
    ratio = args.odom_rate / args.obs_rate  # both positive (argparse types)
    if not (abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1):
        raise InputError(f"--obs-rate: --odom-rate / --obs-rate must be a positive integer, got {ratio:g}")
    lm_range = args.landmark_range or args.obs_range or 3.5
    object_range = args.target_range or args.obs_range or 3.5
    try:
        settings = GeneratorSettings(
            robots=args.robots,
            duration=args.duration,
            field=tuple(args.field),
            landmarks=args.landmarks,
            landmark_range=lm_range,
            target_range=object_range,
            occlusions=args.occlusions,
            odom_rate=args.odom_rate,
            obs_every=int(round(ratio)),
            odometry_alphas=tuple(args.odometry_alphas or DEFAULT_ALPHAS),
            noise_scale=args.noise_scale,
            target_accel_std=args.target_accel_std,
            filter_accel_std=args.filter_accel_std,
            kick_rate=args.kick_rate,
            kick_speed=tuple(args.kick_speed),
            kick_horizontal_speed=tuple(args.kick_horizontal_speed),
            outlier_fraction=args.outlier_fraction,
            biased_robot=args.biased_robot,
            biased_noise=args.biased_noise,
            biased_offset=tuple(args.biased_offset),
            biased_odometry_scale=args.biased_odometry_scale,
            stated_noise=args.stated_noise,
        )
    except ValueError as exc:
        raise InputError(str(exc)) from None
    try:
        dataset = generate(settings, np.random.default_rng(args.seed))
    except ValueError as exc:  # the field cannot hold the robots and landmarks at their spacing
        raise InputError(f"--robots {args.robots}, --landmarks {args.landmarks}, --field: {exc}") from None
    dataset.meta.extra["seed"] = args.seed
    prepare_output_folder(args.out, "--out", args.overwrite, patterns=("meta.json", *SCHEMAS), what="a dataset")
    write_dataset(dataset, args.out)
    print(
        f"wrote {args.out} ({args.robots} robots, {args.duration:g} s, {len(dataset.landmark_obs)} landmark "
        f"and {len(dataset.object_obs)} object observations)"
    )
    return 0


def _check_json_path(path: Path, overwrite: bool) -> None:
    """Refuse, before any work, a ``--json`` file that exists (unless ``overwrite``) or cannot be written."""
    if path.is_dir():
        raise InputError(f"--json: {path} is a folder")
    if path.exists() and not overwrite:
        raise InputError(f"--json: {path} exists; choose another file or pass --overwrite to replace it")
    if not path.parent.is_dir():
        raise InputError(f"--json: folder {path.parent} does not exist")


def _bench(args) -> int:
    try:
        robots = [int(v) for v in args.robots.split(",")]
    except ValueError:
        raise InputError(f"--robots {args.robots!r}: expected comma-separated integers") from None
    if not robots or min(robots) < 1 or args.particles < 1 or not args.duration > 0:
        raise InputError("--robots, --particles and --duration must be positive")
    if args.json is not None:
        _check_json_path(args.json, args.overwrite)
    from occtrack.pfuclt.bench import bench, format_linear_fit

    report = bench(robots, args.particles, method=args.method, duration=args.duration, seed=args.seed)
    print(f"{'robots':>6} {'particles':>9} {'ms/iter (median)':>17} {'peak MB':>8}")
    for r in report["results"]:
        print(f"{r['robots']:>6} {r['particles']:>9} {r['iteration_ms_median']:>17.3f} {r['peak_mb']:>8.2f}")
    fit = report["fit"]
    if fit["slope"] is not None:
        print(f"linear fit: {format_linear_fit(fit)}")
    if args.json is not None:
        flat = {
            "method": report["method"],
            "results": report["results"],
            "slope": fit["slope"],
            "intercept": fit["intercept"],
            "r2": fit["r2"],
        }
        args.json.write_text(json.dumps(flat, indent=2) + "\n", encoding="utf-8")
    return 0
