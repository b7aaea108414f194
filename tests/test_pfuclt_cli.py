"""End to end through ``occtrack.cli.main``: generate-dataset, then estimate."""

import csv
import json

import numpy as np
import pytest

from occtrack.cli import main


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "ds"
    assert (
        main(
            [
                "generate-dataset",
                "--robots",
                "3",
                "--duration",
                "6",
                "--seed",
                "5",
                "--out",
                str(out),
                "--landmarks",
                "8",
                "--landmark-range",
                "4",
                "--target-range",
                "inf",
                "--no-occlusions",
            ]
        )
        == 0
    )
    return out


def _read(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_generate_dataset_writes_the_format(dataset):
    meta = json.loads((dataset / "meta.json").read_text())
    assert meta["robots"] == [1, 2, 3]
    assert meta["field"] == [-6.0, 6.0, -4.5, 4.5]
    assert meta["generator"]["landmarks"] == 8 and meta["generator"]["occlusions"] is False
    assert meta["seed"] == 5
    header, rows = _read(dataset / "landmarks.csv")
    assert header == ["id", "x", "y"] and len(rows) == 8
    header, rows = _read(dataset / "odometry.csv")
    assert header == ["t", "robot", "dx", "dy", "dtheta"] and len(rows) == 3 * 6 * 33
    t_obs = {r[0] for r in _read(dataset / "landmark_obs.csv")[1]}
    assert len(t_obs) == pytest.approx(6 * 16.5, abs=1)  # 16.5 Hz


def test_same_seed_same_dataset(dataset, tmp_path):
    again = tmp_path / "again"
    main(
        [
            "generate-dataset",
            "--robots",
            "3",
            "--duration",
            "6",
            "--seed",
            "5",
            "--out",
            str(again),
            "--landmarks",
            "8",
            "--landmark-range",
            "4",
            "--target-range",
            "inf",
            "--no-occlusions",
        ]
    )
    for name in ("odometry.csv", "landmark_obs.csv", "target_obs.csv", "truth_target.csv"):
        assert (again / name).read_text() == (dataset / name).read_text()


@pytest.mark.parametrize("method", ["pfuclt", "naive"])
def test_estimate_writes_outputs(dataset, tmp_path, method, capsys):
    out = tmp_path / "est"
    code = main(
        [
            "estimate",
            str(dataset),
            "--method",
            method,
            "--robot",
            "1",
            "--particles",
            "100",
            "--seed",
            "2",
            "--out",
            str(out),
            "--drop-comm",
            "2:1-2.5",
            "--drop-vision",
            "3:4-end",
        ]
    )
    assert code == 0
    assert "estimate" in capsys.readouterr().err  # the progress bar goes to stderr
    header, rows = _read(out / "est_robots.csv")
    assert header == ["t", "robot", "x", "y", "theta"]
    times = sorted({float(r[0]) for r in rows})
    assert len(rows) == 3 * len(times)
    assert {r[1] for r in rows} == {"1", "2", "3"}
    header, trows = _read(out / "est_target.csv")
    assert header == ["t", "x", "y", "z"] and len(trows) == len(times)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["iteration_ms_median"] > 0
    assert set(summary["robot_error_median_m"]) == {"1", "2", "3"}
    assert all(v is not None and 0 <= v < 1.0 for v in summary["robot_error_median_m"].values())
    assert summary["target_error_median_m"] is not None
    assert summary["method"] == method and summary["robot"] == 1
    assert [d["kind"] for d in summary["drops"]] == ["comm", "vision"]
    assert summary["drops"][1]["t1"] is None
    diagnostics = summary["diagnostics"]
    assert 1.0 <= diagnostics["effective_sample_size_min"] <= diagnostics["effective_sample_size_median"] <= 100
    assert set(diagnostics["robot_resets"]) == {"1", "2", "3"}
    assert set(diagnostics["outlier_fraction"]) == {"object", "landmark"}
    assert diagnostics["landmark_nis_mean"] > 0 and diagnostics["object_observations"] > 0


def test_summary_errors_are_recomputable(dataset, tmp_path):
    """robot_error_median_m is the median 2-D error against truth at the estimate times."""
    out = tmp_path / "est"
    main(["estimate", str(dataset), "--particles", "60", "--out", str(out), "--no-progress"])
    est = np.loadtxt(out / "est_robots.csv", delimiter=",", skiprows=1)
    truth = np.loadtxt(dataset / "truth_robots.csv", delimiter=",", skiprows=1)
    summary = json.loads((out / "summary.json").read_text())
    for rid in (1, 2, 3):
        e, tr = est[est[:, 1] == rid], truth[truth[:, 1] == rid]
        tx = dict(zip(tr[:, 0].round(6), tr[:, 2:4], strict=True))
        err = [np.linalg.norm(r[2:4] - tx[round(r[0], 6)]) for r in e]
        assert summary["robot_error_median_m"][str(rid)] == pytest.approx(np.median(err), rel=1e-6)
    # The object error only counts while some robot sees it.
    t_seen = set(np.loadtxt(dataset / "target_obs.csv", delimiter=",", skiprows=1, ndmin=2)[:, 0].round(6))
    et = np.loadtxt(out / "est_target.csv", delimiter=",", skiprows=1)
    tt = {round(r[0], 6): r[1:] for r in np.loadtxt(dataset / "truth_target.csv", delimiter=",", skiprows=1)}
    errs = [np.linalg.norm(r[1:] - tt[round(r[0], 6)]) for r in et if round(r[0], 6) in t_seen]
    assert summary["target_error_median_m"] == pytest.approx(np.median(errs), rel=1e-6)


def test_user_errors_exit_2_without_traceback(dataset, tmp_path, capsys):
    assert main(["estimate", str(dataset), "--robot", "9", "--out", str(tmp_path / "x")]) == 2
    assert "--robot 9" in capsys.readouterr().err
    assert main(["estimate", str(dataset), "--robot", "1", "--drop-comm", "1:0-1", "--out", str(tmp_path / "x")]) == 2
    assert "runs the filter" in capsys.readouterr().err
    assert main(["estimate", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert (
        main(
            [
                "generate-dataset",
                "--robots",
                "2",
                "--duration",
                "1",
                "--seed",
                "1",
                "--out",
                str(tmp_path / "g"),
                "--obs-rate",
                "10",
            ]
        )
        == 2
    )
    assert "obs-rate" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # argparse type errors exit 2 themselves
        main(["estimate", str(dataset), "--odometry-alphas", "0.1,-0.1,0,0", "--out", str(tmp_path / "x")])
    assert info.value.code == 2 and "must be >= 0" in capsys.readouterr().err


def test_estimate_without_truth(dataset, tmp_path):
    import shutil

    bare = tmp_path / "bare"
    shutil.copytree(dataset, bare)
    (bare / "truth_robots.csv").unlink()
    (bare / "truth_target.csv").unlink()
    out = tmp_path / "est"
    assert main(["estimate", str(bare), "--particles", "50", "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "iteration_ms_median" in summary
    assert "robot_error_median_m" not in summary and "target_error_median_m" not in summary


def test_estimate_plot_writes_its_figures_and_lists_them(dataset, tmp_path):
    out = tmp_path / "plotted"
    assert main(["estimate", str(dataset), "--particles", "40", "--out", str(out), "--quiet", "--plot"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["figures"] == ["paths.png", "errors.png"]
    for name in summary["figures"]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (out / name).stat().st_size > 20_000
    # a later run without --plot replaces the whole earlier run, figures included
    assert main(["estimate", str(dataset), "--particles", "40", "--out", str(out), "--quiet", "--overwrite"]) == 0
    assert not (out / "paths.png").exists() and json.loads((out / "summary.json").read_text())["figures"] == []


def test_snapshots_hold_the_clouds_the_estimates_are_the_means_of(dataset):
    from occtrack.pfuclt.dataset import read_dataset
    from occtrack.pfuclt.estimate_report import Snapshots
    from occtrack.pfuclt.runner import run_method, step_times

    ds = read_dataset(dataset)
    iterations = len(step_times(ds))
    snaps = Snapshots(iterations, count=4)
    res = run_method(ds, "pfuclt", 0, particles=30, on_step=snaps)
    wanted = np.linspace(0, iterations - 1, 4).round().astype(int)
    assert [t for t, _, _ in snaps.clouds] == [res.t[i] for i in wanted]
    for (_, robots, objects), i in zip(snaps.clouds, wanted, strict=True):
        assert robots.shape == (30, 3, 3) and objects.shape == (30, 3)
        np.testing.assert_allclose(robots[..., :2].mean(axis=0), res.robots[i, :, :2], atol=1e-9)


def test_mmgo_progress_bar_ends_full_when_it_converges_early(dataset, tmp_path, capsys):
    out = tmp_path / "mmgo"
    assert main(["estimate", str(dataset), "--method", "mmgo", "--mmgo-iterations", "50", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    info = json.loads((out / "summary.json").read_text())["mmgo"]
    n = info["lm_iterations"]
    assert n < 50 and info["lm_stop"] == "converged"
    final = err.replace("\r", "\n").strip().splitlines()[-1]
    assert f"{n}/{n}" in final and "100%" in final and "converged" in final, final


@pytest.mark.parametrize(
    "command, fragment",
    [
        (
            ("simulate",),
            "planner: chain, decentralised, hover, lattice, level-based, no-occlusion, ours, random (default",
        ),
        (("demo",), "planner: chain, decentralised, hover"),
        (("bench", "recording"), "planner: chain, decentralised, hover"),
        (("estimate",), "pfuclt (Algorithm 1; the default), naive"),
        (("bench", "pfuclt"), "pfuclt, naive, independent or ekf"),
        (("serve", "estimator"), "pfuclt (Algorithm 1) or naive"),
    ],
)
def test_every_method_option_lists_the_methods(command, fragment):
    import argparse

    from occtrack import cli

    node = cli.build_parser()
    for name in command:
        node = next(a for a in node._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
    text = (
        " ".join(node.format_help().split())
        .replace("no- occlusion", "no-occlusion")
        .replace("level- based", "level-based")
    )
    assert fragment in text, text
