"""docs/your-robots.md: a dataset written by hand (ids 7 and 9, no truth, no object) and a ROS 2
bag written with rosbags, converted by ``occtrack convert-bag``; ``estimate`` runs on both."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from occtrack.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "your-robots.md"


def _page_dataset(folder: Path) -> Path:
    """Write the files that docs/your-robots.md gives after ``<!-- dataset-file: NAME -->``."""
    text = PAGE.read_text(encoding="utf-8")
    blocks = re.findall(r"<!-- dataset-file: (\S+) -->\n```\w*\n(.*?)```", text, flags=re.S)
    assert [name for name, _ in blocks] == ["meta.json", "landmarks.csv", "odometry.csv", "landmark_obs.csv"]
    folder.mkdir()
    for name, body in blocks:
        (folder / name).write_text(body, encoding="utf-8")
    return folder


def _last_poses(out: Path) -> dict[int, np.ndarray]:
    rows = np.loadtxt(out / "est_robots.csv", delimiter=",", skiprows=1)
    last = rows[rows[:, 0] == rows[:, 0].max()]
    return {int(r[1]): r[2:] for r in last}


def test_the_hand_written_dataset_of_the_page_estimates(tmp_path, capsys):
    mine = _page_dataset(tmp_path / "mine")
    out = tmp_path / "runs" / "mine"
    assert main(["estimate", str(mine), "--robot", "7", "--out", str(out), "--quiet", "--plot"]) == 0
    printed = capsys.readouterr().out
    assert "robot error: no truth_robots.csv, not measured" in printed
    assert "object error: object never seen (no target_obs.csv rows)" in printed
    poses = _last_poses(out)
    # the poses the page's observations were computed from (closed form, see the page)
    np.testing.assert_allclose(poses[7][:2], [0.3, 0.0], atol=0.05)
    np.testing.assert_allclose(poses[9][:2], [1.0, -1.0], atol=0.05)
    assert abs(poses[7][2]) < 0.05 and abs(poses[9][2] - math.pi / 2) < 0.05
    summary = json.loads((out / "summary.json").read_text())
    assert summary["target_seen"] is False and "robot_error_median_m" not in summary
    assert summary["figures"] == ["paths.png", "errors.png"]  # figures without any truth or object


# --- a ROS 2 bag ---------------------------------------------------------------------------------

LANDMARKS = {1: (2.0, 0.0), 2: (0.0, 2.0), 3: (-2.0, 0.5), 4: (1.0, -2.0), 5: (-1.0, -1.5)}
ODOM_HZ, OBS_EVERY, DURATION, T0 = 20.0, 2, 6.0, 1000.0
START = {7: (-1.0, -0.5, 0.0), 9: (1.0, 0.5, math.pi)}
TWIST = {7: (0.3, 0.2), 9: (0.2, -0.1)}  # forward speed m/s, turn rate rad/s
NOISE = 0.03  # observation noise std, m


def _truth_pose(robot: int, t: float) -> tuple[float, float, float]:
    """Closed form of a unicycle at constant speed v and turn rate w."""
    (x0, y0, th0), (v, w) = START[robot], TWIST[robot]
    th = th0 + w * t
    return x0 + v / w * (math.sin(th) - math.sin(th0)), y0 - v / w * (math.cos(th) - math.cos(th0)), th


def _object(t: float) -> tuple[float, float, float]:
    return 0.5 * math.sin(t), -1.0 + 0.3 * t, 0.0


def _in_frame(pose, point):
    x, y, th = pose
    dx, dy = point[0] - x, point[1] - y
    return math.cos(th) * dx + math.sin(th) * dy, -math.sin(th) * dx + math.cos(th) * dy


def _write_bag(path: Path, with_target: bool = True) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    rng = np.random.default_rng(15)

    def header(t):
        sec = int(math.floor(t))
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9)), frame_id=""
        )

    def pose(x, y, z, yaw):
        q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z), orientation=q)

    def observation(t, xyz):
        cov = np.zeros(36)
        cov[0] = cov[7] = cov[14] = NOISE**2
        pwc = T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(*xyz, 0.0), covariance=cov)
        return T["geometry_msgs/msg/PoseWithCovarianceStamped"](header=header(t), pose=pwc)

    def odometry(t, p):
        zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)
        )
        pwc = T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(p[0], p[1], 0.0, p[2]), covariance=np.zeros(36))
        return T["nav_msgs/msg/Odometry"](header=header(t), child_frame_id="base", pose=pwc, twist=twist)

    messages = []  # (t, topic, type, message)
    for k in range(int(DURATION * ODOM_HZ) + 1):
        t = k / ODOM_HZ
        for r in START:
            truth = _truth_pose(r, t)
            # the odometry frame is where the robot started: the same motion, another origin
            x0, y0, th0 = START[r]
            dx, dy = _in_frame(START[r], truth[:2])
            messages.append((t, f"/robot{r}/odom", "nav_msgs/msg/Odometry", odometry(T0 + t, (dx, dy, truth[2] - th0))))
            messages.append((t, f"/robot{r}/ground_truth", "nav_msgs/msg/Odometry", odometry(T0 + t, truth)))
            if k % OBS_EVERY or k == 0:
                continue
            for lid, xy in LANDMARKS.items():
                zx, zy = _in_frame(truth, xy)
                if math.hypot(zx, zy) < 3.5:
                    z = (zx + NOISE * rng.standard_normal(), zy + NOISE * rng.standard_normal(), 0.0)
                    topic = f"/robot{r}/landmark{lid}"
                    messages.append((t, topic, "geometry_msgs/msg/PoseWithCovarianceStamped", observation(T0 + t, z)))
            if with_target:
                ox, oy = _in_frame(truth, _object(t)[:2])
                z = (
                    ox + NOISE * rng.standard_normal(),
                    oy + NOISE * rng.standard_normal(),
                    NOISE * rng.standard_normal(),
                )
                messages.append(
                    (t, f"/robot{r}/target", "geometry_msgs/msg/PoseWithCovarianceStamped", observation(T0 + t, z))
                )
        if k % OBS_EVERY == 0:
            point = T["geometry_msgs/msg/PointStamped"](
                header=header(T0 + t), point=T["geometry_msgs/msg/Point"](*_object(t))
            )
            messages.append((t, "/target/ground_truth", "geometry_msgs/msg/PointStamped", point))
    with Writer(path, version=9) as writer:
        connections = {}
        for t, topic, msgtype, msg in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(connections[topic], int((T0 + t) * 1e9), ts.serialize_cdr(msg, msgtype))


def _user_files(folder: Path) -> tuple[Path, Path]:
    folder.mkdir(exist_ok=True)
    meta = {
        "robots": [7, 9],
        "field": [-4, 4, -3, 3],
        "odometry_noise": {str(r): [1e-4, 1e-3, 1e-3, 1e-6] for r in START},
        "initial_poses": {str(r): list(START[r]) for r in START},
        "initial_pose_std": [0.05, 0.05, 0.02],
        "initial_target": list(_object(0.0)),
        "initial_target_std": [0.1, 0.1, 0.05],
        "target_accel_std": 1.0,
    }
    (folder / "meta.json").write_text(json.dumps(meta, indent=2))
    (folder / "landmarks.csv").write_text("id,x,y\n" + "".join(f"{i},{x},{y}\n" for i, (x, y) in LANDMARKS.items()))
    return folder / "meta.json", folder / "landmarks.csv"


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    pytest.importorskip("rosbags")
    path = tmp_path_factory.mktemp("bag") / "run"
    _write_bag(path)
    return path


def _convert(bag, tmp_path, *extra):
    meta, landmarks = _user_files(tmp_path / "mine")
    out = tmp_path / "data"
    argv = ["convert-bag", str(bag), "--meta", str(meta), "--map", str(landmarks), "--out", str(out), *extra]
    return main(argv), out


def test_a_bag_converts_to_a_dataset_whose_odometry_retraces_the_truth(bag, tmp_path):
    code, out = _convert(bag, tmp_path, "--time-step", "0.05")
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "landmark_obs.csv", "landmarks.csv", "meta.json", "odometry.csv", "target_obs.csv",
        "truth_robots.csv", "truth_target.csv",
    ]  # fmt: skip
    from occtrack.pfuclt.dataset import read_dataset

    ds = read_dataset(out)
    assert ds.odometry["t"].min() == pytest.approx(1 / ODOM_HZ) and ds.odometry["t"].max() == pytest.approx(DURATION)
    # dead reckoning of the increments from the true start gives the closed-form path
    for r in START:
        rows = ds.odometry["robot"] == r
        x, y, th = START[r]
        for dx, dy, dth in zip(*(ds.odometry[c][rows] for c in ("dx", "dy", "dtheta")), strict=True):
            x, y = x + math.cos(th) * dx - math.sin(th) * dy, y + math.sin(th) * dx + math.cos(th) * dy
            th += dth
        tx, ty, tth = _truth_pose(r, DURATION)
        assert (x, y) == pytest.approx((tx, ty), abs=1e-6) and math.remainder(th - tth, 2 * math.pi) == pytest.approx(
            0, abs=1e-6
        )
    np.testing.assert_allclose(ds.landmark_obs["var_x"], NOISE**2)
    np.testing.assert_allclose(ds.object_obs["var_z"], NOISE**2)
    assert len(ds.object_obs) == 2 * (DURATION * ODOM_HZ / OBS_EVERY)


def test_estimate_on_the_converted_bag(bag, tmp_path, capsys):
    code, data = _convert(bag, tmp_path, "--time-step", "0.05")
    assert code == 0
    out = tmp_path / "est"
    assert main(["estimate", str(data), "--particles", "200", "--out", str(out), "--quiet", "--plot"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for r in ("7", "9"):
        assert summary["robot_error_median_m"][r] < 0.04, summary["robot_error_median_m"]
    assert summary["target_error_median_m"] < 0.10
    assert summary["figures"] == ["paths.png", "errors.png"]
    assert "object error (3-D, where seen)" in capsys.readouterr().out


def test_a_bag_without_object_topics_gives_a_localisation_only_dataset(tmp_path):
    pytest.importorskip("rosbags")
    bag = tmp_path / "blind"
    _write_bag(bag, with_target=False)
    code, data = _convert(bag, tmp_path)
    assert code == 0 and not (data / "target_obs.csv").exists()
    meta = json.loads((data / "meta.json").read_text())
    for key in ("initial_target", "initial_target_std", "target_accel_std"):
        del meta[key]  # localisation only: the object's keys may go too
    (data / "meta.json").write_text(json.dumps(meta))
    assert main(["estimate", str(data), "--particles", "100", "--out", str(tmp_path / "e"), "--quiet"]) == 0


def test_convert_bag_errors_are_one_line(bag, tmp_path, capsys):
    def fails(argv, fragment):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "Traceback" not in err and len(err.splitlines()) == 1 and fragment in err, err

    meta, landmarks = _user_files(tmp_path / "mine")
    base = ["--meta", str(meta), "--map", str(landmarks)]
    fails(["convert-bag", str(tmp_path / "nope"), *base, "--out", str(tmp_path / "a")], "no such bag")
    fails(["convert-bag", str(bag), *base, "--out", str(tmp_path / "b"), "--odom-topic", "/odom"], "--odom-topic")
    fails(
        [
            "convert-bag",
            str(bag),
            "--meta",
            str(tmp_path / "x.json"),
            "--map",
            str(landmarks),
            "--out",
            str(tmp_path / "c"),
        ],
        "--meta",
    )
    other = ["--odom-topic", "/x{robot}", "--landmark-topic", "/y{robot}/{landmark}", "--target-topic", "/z{robot}"]
    other += ["--truth-topic", "/w{robot}", "--target-truth-topic", "/v"]
    fails(["convert-bag", str(bag), *base, "--out", str(tmp_path / "d"), *other], "no topic matches")
    assert _convert(bag, tmp_path)[0] == 0
    fails(["convert-bag", str(bag), *base, "--out", str(tmp_path / "data")], "--overwrite")


def test_the_scenario_of_the_page_runs(tmp_path, monkeypatch):
    text = PAGE.read_text(encoding="utf-8")
    (toml,) = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    (tmp_path / "my_lab.toml").write_text(toml)
    (tmp_path / "my_path.csv").write_text("t,x,y\n0,0,0\n5,1,0\n10,1,1\n")
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "my_lab.toml", "--method", "hover", "--steps", "3", "--quiet"]) == 0
    summary = json.loads((tmp_path / "runs" / "my_lab_hover" / "summary.json").read_text())
    assert summary["scenario"] == "my_lab"


def test_the_estimator_service_takes_a_meta_json_without_object_keys(tmp_path):
    """`serve estimator --meta` on a localisation-only team: the object keys take the reader's
    defaults (the object anywhere in the field), a present key is still validated."""
    import pytest

    from occtrack.errors import InputError
    from occtrack.pfuclt.dataset import OBJECT_META_KEYS, read_meta
    from server.estimator_settings import load_team

    meta = {
        "robots": [7, 9],
        "field": [-1.0, 3.0, 0.0, 2.0],
        "odometry_noise": {"7": [0.0002, 0.01, 0.01, 1e-06], "9": [0.0002, 0.01, 0.01, 1e-06]},
        "initial_poses": {"7": [0, 0, 0], "9": [1, -1, 1.5708]},
        "initial_pose_std": [0.05, 0.05, 0.02],
    }
    assert not set(OBJECT_META_KEYS) & set(meta)
    meta_path, map_path = tmp_path / "meta.json", tmp_path / "landmarks.csv"
    map_path.write_text("id,x,y\n1,0.5,0.5\n2,2.0,1.5\n")
    meta_path.write_text(json.dumps(meta))
    loaded, landmarks = load_team(meta_path, map_path)
    assert loaded.robots == (7, 9) and landmarks == {1: (0.5, 0.5), 2: (2.0, 1.5)}
    assert loaded == read_meta(meta_path, with_object=False)
    meta_path.write_text(json.dumps({**meta, "target_accel_std": -1.0}))
    with pytest.raises(InputError, match="target_accel_std"):
        load_team(meta_path, map_path)
