"""Sub-command ``convert-bag``: a ROS 2 bag to a PF-UCLT dataset folder (:mod:`occtrack.pfuclt.bag`).

Only argparse and the standard library are imported here; rosbags and numpy in the handler.
"""

from __future__ import annotations

from pathlib import Path

from occtrack.pfuclt.arguments import nonnegative, positive


def register(subparsers) -> None:
    c = subparsers.add_parser(
        "convert-bag",
        help="convert a ROS 2 bag (odometry, landmark and object observations) to a dataset folder",
        description="Read a ROS 2 bag with rosbags (no ROS needed; pip install 'occtrack[ros]') and write a "
        "dataset folder for estimate. Topic templates name the robot ({robot}) and landmark ({landmark}) ids; "
        "meta.json and landmarks.csv are written by you (docs/your-robots.md).",
    )
    c.add_argument("bag", type=Path, help="the bag (a rosbag2 folder or an .mcap / .db3 file)")
    c.add_argument("--meta", type=Path, required=True, help="your meta.json: team, field, noise, priors (required)")
    c.add_argument("--map", type=Path, required=True, help="your landmarks.csv: id,x,y in the world frame (required)")
    c.add_argument(
        "--out",
        type=Path,
        required=True,
        help="dataset folder to write (required); a folder that holds a dataset is refused unless --overwrite",
    )
    c.add_argument("--overwrite", action="store_true", help="replace the dataset in --out (default off)")
    c.add_argument(
        "--odom-topic",
        default="/robot{robot}/odom",
        help="odometry topic, nav_msgs/msg/Odometry in the robot's odometry frame (default /robot{robot}/odom)",
    )
    c.add_argument(
        "--landmark-topic",
        default="/robot{robot}/landmark{landmark}",
        help="landmark observations, geometry_msgs/msg/PoseWithCovarianceStamped in the observer's frame "
        "(default /robot{robot}/landmark{landmark})",
    )
    c.add_argument(
        "--target-topic",
        default="/robot{robot}/target",
        help="object observations, as the landmarks' (default /robot{robot}/target); a bag without them gives "
        "a localisation-only dataset",
    )
    c.add_argument(
        "--truth-topic",
        default="/robot{robot}/ground_truth",
        help="optional true robot poses, world frame (default /robot{robot}/ground_truth)",
    )
    c.add_argument(
        "--target-truth-topic",
        default="/target/ground_truth",
        help="optional true object position, world frame (default /target/ground_truth)",
    )
    c.add_argument(
        "--time-step",
        type=nonnegative,
        default=0.0,
        metavar="S",
        help="round every time to a multiple of S, s, so that one step's observations share a t (default 0: as "
        "stamped)",
    )
    c.add_argument(
        "--obs-variance",
        type=positive,
        default=0.0064,
        metavar="M2",
        help="variance per axis of observations without a covariance, m^2 (default 0.0064, 8 cm std)",
    )
    c.set_defaults(handler=run_convert)


def run_convert(args) -> int:
    from occtrack.errors import InputError
    from occtrack.outputs import prepare_output_folder
    from occtrack.pfuclt.bag import BagTopics, ConvertSettings, read_bag_rows, write_converted
    from occtrack.pfuclt.dataset import SCHEMAS

    if not args.bag.exists():
        raise InputError(f"{args.bag}: no such bag")
    topics = BagTopics(
        odometry=args.odom_topic,
        landmark=args.landmark_topic,
        target=args.target_topic,
        truth=args.truth_topic,
        target_truth=args.target_truth_topic,
    )
    for option, template, needs in (
        ("--odom-topic", topics.odometry, ("{robot}",)),
        ("--landmark-topic", topics.landmark, ("{robot}", "{landmark}")),
        ("--target-topic", topics.target, ("{robot}",)),
        ("--truth-topic", topics.truth, ("{robot}",)),
    ):
        missing = [n for n in needs if n not in template]
        if missing:
            raise InputError(f"{option} {template!r}: must contain {' and '.join(missing)}")
    for path, option in ((args.meta, "--meta"), (args.map, "--map")):
        if not path.is_file():
            raise InputError(f"{option}: {path} is not a file")
    settings = ConvertSettings(topics=topics, time_step=args.time_step, obs_variance=args.obs_variance)
    rows = read_bag_rows(args.bag, settings)  # a bad bag fails before anything is written
    prepare_output_folder(args.out, "--out", args.overwrite, patterns=("meta.json", *SCHEMAS), what="a dataset")
    counts = write_converted(rows, args.meta, args.map, args.out, settings)
    print(f"wrote {args.out}: " + ", ".join(f"{n} {name}" for name, n in counts.items()))
    return 0
