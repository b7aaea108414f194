"""Baselines behind ``occtrack estimate --method``: independent PFs with fusion, joint EKF, MMG-O."""

import csv
import json

import numpy as np
import pytest

from occtrack.cli import main
from occtrack.pfuclt.baselines.independent import FUSIONS, fuse


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("baselines") / "ds"
    assert (
        main(
            [
                "generate-dataset",
                "--robots",
                "3",
                "--duration",
                "6",
                "--seed",
                "8",
                "--out",
                str(out),
                "--landmark-range",
                "3",
                "--target-range",
                "inf",
            ]
        )
        == 0
    )
    return out


def _rows(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def _check_outputs(out, robots=("1", "2", "3")):
    header, rows = _rows(out / "est_robots.csv")
    assert header == ["t", "robot", "x", "y", "theta"]
    times = sorted({float(r[0]) for r in rows})
    assert len(rows) == len(robots) * len(times) and {r[1] for r in rows} == set(robots)
    header, trows = _rows(out / "est_target.csv")
    assert header == ["t", "x", "y", "z"] and len(trows) == len(times)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["iteration_ms_median"] > 0
    assert set(summary["robot_error_median_m"]) == set(robots)
    assert all(0 <= v < 0.5 for v in summary["robot_error_median_m"].values())
    assert 0 <= summary["target_error_median_m"] < 0.5
    return summary


@pytest.mark.parametrize("fusion", ["inverse-trace", "best"])
def test_independent_end_to_end(dataset, tmp_path, fusion, capsys):
    out = tmp_path / "ind"
    assert (
        main(
            [
                "estimate",
                str(dataset),
                "--method",
                "independent",
                "--fusion",
                fusion,
                "--particles",
                "100",
                "--seed",
                "1",
                "--out",
                str(out),
                "--drop-vision",
                "3:2-4",
            ]
        )
        == 0
    )
    assert "independent" in capsys.readouterr().err  # progress bar
    summary = _check_outputs(out)
    assert summary["method"] == "independent" and summary["fusion"] == fusion
    by = summary["target_error_by_fusion"]
    assert set(by) == set(FUSIONS)
    assert by[fusion]["median_m"] == pytest.approx(summary["target_error_median_m"])
    header, rows = _rows(out / "est_target_per_robot.csv")
    assert header == ["t", "robot", "x", "y", "z", "log_weight_sum", "inverse_trace"]
    assert len(rows) == 3 * len(_rows(out / "est_target.csv")[1])


def test_ekf_end_to_end(dataset, tmp_path):
    out = tmp_path / "ekf"
    assert (
        main(["estimate", str(dataset), "--method", "ekf", "--out", str(out), "--no-progress", "--drop-comm", "2:2-3"])
        == 0
    )
    summary = _check_outputs(out)
    assert summary["method"] == "ekf" and summary["settings"]["object_model"] == "constant-velocity"


def test_mmgo_end_to_end(dataset, tmp_path):
    out = tmp_path / "mmgo"
    assert (
        main(["estimate", str(dataset), "--method", "mmgo", "--mmgo-stride", "2", "--out", str(out), "--no-progress"])
        == 0
    )
    summary = _check_outputs(out)
    mm = summary["mmgo"]
    assert mm["stride"] == 2 and mm["lm_iterations"] >= 1 and mm["variables"] == 3 * (3 + 1) * mm["nodes"]
    assert mm["solve_seconds"] > 0


def test_bad_baseline_options(dataset, tmp_path, capsys):
    assert main(["estimate", str(dataset), "--method", "mmgo", "--mmgo-stride", "0", "--out", str(tmp_path)]) == 2
    assert "--mmgo-stride" in capsys.readouterr().err


def test_fusion_rules_by_hand():
    """Section V-A's formulas on two robots and three times, including 'nobody saw it yet'."""
    objects = np.array([[[0.0, 0, 0], [2.0, 0, 0]], [[0.0, 0, 0], [2.0, 0, 0]], [[1.0, 1, 0], [3.0, 1, 0]]])
    log_w = np.array([[-np.inf, -np.inf], [np.log(3.0), np.log(1.0)], [np.log(1.0), -np.inf]])
    inv = np.array([[0.0, 0.0], [1.0, 3.0], [2.0, 0.0]])
    np.testing.assert_allclose(fuse(objects, log_w, inv, "average")[:, 0], [1.0, 1.0, 2.0])
    np.testing.assert_allclose(fuse(objects, log_w, inv, "weight-sum")[:, 0], [1.0, 0.5, 1.0])
    np.testing.assert_allclose(fuse(objects, log_w, inv, "inverse-trace")[:, 0], [1.0, 1.5, 1.0])
    np.testing.assert_allclose(fuse(objects, log_w, inv, "best")[:, 0], [1.0, 0.0, 1.0])
    np.testing.assert_allclose(fuse(objects, log_w, inv, "best-inverse-trace")[:, 0], [1.0, 2.0, 1.0])
    # Weight sums far below float range still compare (logs).
    tiny = fuse(objects[1:2], np.array([[-2000.0, -2001.0]]), inv[1:2], "weight-sum")
    np.testing.assert_allclose(tiny[0, 0], 2.0 / (1 + np.e))
    with pytest.raises(ValueError, match="fusion"):
        fuse(objects, log_w, inv, "median")
