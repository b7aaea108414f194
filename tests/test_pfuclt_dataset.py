"""Dataset folder: round trip, optional files, and errors naming file, line and column."""

import json
import re

import numpy as np
import pytest

from occtrack.errors import InputError
from occtrack.pfuclt.dataset import SCHEMAS, read_dataset, write_dataset
from occtrack.pfuclt.generator import GeneratorSettings, generate


@pytest.fixture(scope="module")
def small():
    return generate(GeneratorSettings(robots=2, duration=3.0), np.random.default_rng(11))


@pytest.fixture
def folder(tmp_path, small):
    return write_dataset(small, tmp_path / "ds")


def test_round_trip(folder, small):
    ds = read_dataset(folder)
    assert ds.meta.robots == small.meta.robots
    assert ds.meta.odometry_noise == small.meta.odometry_noise
    assert ds.meta.extra["generator"]["robots"] == 2
    for name in ("landmarks", "odometry", "landmark_obs", "object_obs", "truth_robots", "truth_object"):
        a, b = getattr(ds, name), getattr(small, name)
        assert a.columns == b.columns == tuple(c for c, _ in SCHEMAS[a.name])
        for c in a.columns:
            np.testing.assert_allclose(a[c], b[c], rtol=1e-9, atol=1e-9)
    # Observations of one step share their t exactly after the round trip.
    assert set(np.unique(ds.object_obs["t"])) <= set(np.unique(ds.odometry["t"]))


def test_headers_are_exactly_the_issue_names(folder):
    expected = {
        "landmarks.csv": "id,x,y",
        "odometry.csv": "t,robot,dx,dy,dtheta",
        "landmark_obs.csv": "t,robot,landmark,x,y,var_x,var_y,cov_xy",
        "target_obs.csv": "t,robot,x,y,z,var_x,var_y,var_z",
        "truth_robots.csv": "t,robot,x,y,theta",
        "truth_target.csv": "t,x,y,z",
    }
    for name, header in expected.items():
        assert (folder / name).read_text().splitlines()[0] == header
    meta = json.loads((folder / "meta.json").read_text())
    for key in (
        "robots",
        "field",
        "odometry_noise",
        "initial_poses",
        "initial_pose_std",
        "initial_target",
        "initial_target_std",
        "target_accel_std",
    ):
        assert key in meta


def test_missing_truth_is_fine(folder):
    (folder / "truth_robots.csv").unlink()
    (folder / "truth_target.csv").unlink()
    ds = read_dataset(folder)
    assert ds.truth_robots is None and ds.truth_object is None


def _replace_line(path, line_no, text):
    lines = path.read_text().splitlines()
    lines[line_no - 1] = text
    path.write_text("\n".join(lines) + "\n")


def _expect(folder, file, line, col, problem):
    with pytest.raises(InputError) as info:
        read_dataset(folder)
    msg = str(info.value)
    assert file in msg, msg
    assert re.search(rf"line {line}\b", msg), msg
    if col is not None:
        assert re.search(rf"column {col}\b", msg), msg
    assert problem in msg, msg


def test_not_a_number_names_line_and_column(folder):
    _replace_line(folder / "odometry.csv", 4, "0.09090909091,1,abc,0.0,0.0")
    _expect(folder, "odometry.csv", 4, 3, "'abc' is not a number")


def test_wrong_number_of_values(folder):
    _replace_line(folder / "landmark_obs.csv", 3, "0.06060606061,1,0,0.5,0.5,0.0064,0.0064")
    _expect(folder, "landmark_obs.csv", 3, 8, "expected 8 values, found 7")


def test_bad_header(folder):
    _replace_line(folder / "target_obs.csv", 1, "t,robot,x,y,height,var_x,var_y,var_z")
    _expect(folder, "target_obs.csv", 1, 5, "header should be 'z'")


def test_extra_header_column(folder):
    _replace_line(folder / "landmarks.csv", 1, "id,x,y,kind")
    _expect(folder, "landmarks.csv", 1, 4, "unexpected extra column")


def test_unknown_robot(folder):
    lines = (folder / "odometry.csv").read_text().splitlines()
    cells = lines[5].split(",")
    cells[1] = "9"
    _replace_line(folder / "odometry.csv", 6, ",".join(cells))
    _expect(folder, "odometry.csv", 6, 2, "unknown robot id 9")


def test_unknown_landmark(folder):
    lines = (folder / "landmark_obs.csv").read_text().splitlines()
    cells = lines[1].split(",")
    cells[2] = "77"
    _replace_line(folder / "landmark_obs.csv", 2, ",".join(cells))
    _expect(folder, "landmark_obs.csv", 2, 3, "unknown landmark id 77")


def test_non_integer_robot(folder):
    lines = (folder / "target_obs.csv").read_text().splitlines()
    cells = lines[1].split(",")
    cells[1] = "1.5"
    _replace_line(folder / "target_obs.csv", 2, ",".join(cells))
    _expect(folder, "target_obs.csv", 2, 2, "expected an integer")


def test_non_positive_variance(folder):
    lines = (folder / "target_obs.csv").read_text().splitlines()
    cells = lines[2].split(",")
    cells[7] = "-0.1"
    _replace_line(folder / "target_obs.csv", 3, ",".join(cells))
    _expect(folder, "target_obs.csv", 3, 8, "variance must be positive")


def test_covariance_not_positive_definite(folder):
    lines = (folder / "landmark_obs.csv").read_text().splitlines()
    cells = lines[4].split(",")
    cells[7] = "0.5"
    _replace_line(folder / "landmark_obs.csv", 5, ",".join(cells))
    _expect(folder, "landmark_obs.csv", 5, 8, "not positive definite")


def test_time_must_not_decrease(folder):
    lines = (folder / "odometry.csv").read_text().splitlines()
    cells = lines[10].split(",")
    cells[0] = "0.0001"
    _replace_line(folder / "odometry.csv", 11, ",".join(cells))
    _expect(folder, "odometry.csv", 11, 1, "time decreases")


def test_not_finite(folder):
    lines = (folder / "truth_target.csv").read_text().splitlines()
    cells = lines[3].split(",")
    cells[2] = "nan"
    _replace_line(folder / "truth_target.csv", 4, ",".join(cells))
    _expect(folder, "truth_target.csv", 4, 3, "not finite")


def test_empty_line_inside(folder):
    _replace_line(folder / "landmarks.csv", 3, "")
    _expect(folder, "landmarks.csv", 3, 1, "empty line")


@pytest.mark.parametrize("name", ["meta.json", "landmarks.csv", "odometry.csv", "landmark_obs.csv"])
def test_a_missing_required_file_is_named_without_a_line(folder, name):
    (folder / name).unlink()
    with pytest.raises(InputError) as info:
        read_dataset(folder)
    msg = str(info.value)
    assert msg.endswith(f"{name}: required file is missing") and "line" not in msg, msg


def test_invalid_json_names_line_and_column(folder):
    text = (folder / "meta.json").read_text().replace('"field": [', '"field": [,', 1)
    (folder / "meta.json").write_text(text)
    line = next(i for i, row in enumerate(text.splitlines(), 1) if '"field": [,' in row)
    _expect(folder, "meta.json", line, None, "invalid JSON")


def test_meta_bad_value_names_the_key_and_its_line(folder):
    meta = json.loads((folder / "meta.json").read_text())
    meta["initial_pose_std"] = [0.1, -0.1, 0.1]
    text = json.dumps(meta, indent=2)
    (folder / "meta.json").write_text(text)
    line = next(i for i, row in enumerate(text.splitlines(), 1) if '"initial_pose_std"' in row)
    _expect(folder, "meta.json", line, 3, "key 'initial_pose_std'")


def test_meta_missing_robot_entry(folder):
    meta = json.loads((folder / "meta.json").read_text())
    del meta["odometry_noise"]["2"]
    (folder / "meta.json").write_text(json.dumps(meta, indent=2))
    _expect(folder, "meta.json", r"\d+", None, "no entry for robot 2")


def test_meta_missing_key(folder):
    meta = json.loads((folder / "meta.json").read_text())
    del meta["target_accel_std"]
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match=r"meta.json \(key 'target_accel_std'\): required key is missing"):
        read_dataset(folder)


def test_optional_vertical_acceleration(folder):
    """``target_vertical_accel_std`` is optional: absent it is None (the filters use 20 m/s^2),
    present it is read, round-trips, and a bad value names its key."""
    assert read_dataset(folder).meta.object_vertical_accel_std is None
    meta = json.loads((folder / "meta.json").read_text())
    meta["target_vertical_accel_std"] = 9.81
    (folder / "meta.json").write_text(json.dumps(meta, indent=2))
    ds = read_dataset(folder)
    assert ds.meta.object_vertical_accel_std == 9.81 and "target_vertical_accel_std" not in ds.meta.extra
    again = write_dataset(ds, folder.parent / "again")
    assert json.loads((again / "meta.json").read_text())["target_vertical_accel_std"] == 9.81
    meta["target_vertical_accel_std"] = -1
    text = json.dumps(meta, indent=2)
    (folder / "meta.json").write_text(text)
    line = next(i for i, row in enumerate(text.splitlines(), 1) if '"target_vertical_accel_std"' in row)
    _expect(folder, "meta.json", line, 3, "key 'target_vertical_accel_std'")


def test_generator_writes_the_true_acceleration(small):
    """meta.json states what was simulated (2 m/s^2), not a value tuned for a filter."""
    assert small.meta.object_accel_std == 2.0 == small.meta.extra["generator"]["target_accel_std"]
    tuned = generate(GeneratorSettings(robots=1, duration=1.0, filter_accel_std=60.0), np.random.default_rng(1))
    assert tuned.meta.object_accel_std == 60.0  # the deprecated override, only when asked for
