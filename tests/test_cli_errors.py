"""Bad command lines of the simulation commands: a one-line error that names the option or file,
exit status 2, no traceback, and nothing written over an earlier run."""

import json

import pytest

from occtrack.cli import main


def _fails(argv, capsys, fragment):
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    last = err.splitlines()[-1]  # argparse prints its usage above the error line
    assert "Traceback" not in err and "error:" in last and fragment in last, err
    return last


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["simulate", "figure8", "--seed", "-1"], "--seed"),
        (["demo", "--steps", "-4"], "--steps"),
        (["demo", "--steps", "0"], "--steps"),
        (["simulate", "figure8", "--via-zenoh", "foo"], "--via-zenoh"),
        (["simulate", "figure8", "--runs", "0"], "--runs"),
        (["bench", "planner", "--seed", "-3"], "--seed"),
        (["experiment", "table1", "--seed", "-2"], "--seed"),
        (["experiment", "robustness", "--methods", "nope"], "--methods"),
    ],
)
def test_bad_options_are_one_line_errors(argv, fragment, capsys, tmp_path):
    _fails([*argv, *(["--out", str(tmp_path / "o")] if argv[0] in ("simulate", "demo") else [])], capsys, fragment)


def test_an_output_path_that_is_a_file_or_unwritable_is_refused(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    _fails(["simulate", "figure8", "--steps", "2", "--quiet", "--out", str(afile)], capsys, "--out")
    assert afile.read_text() == "keep me"
    # a folder that cannot be created (its parent is a file), whoever runs the test
    _fails(["simulate", "figure8", "--steps", "2", "--quiet", "--out", str(afile / "sub")], capsys, "--out")


def test_a_folder_with_an_earlier_run_is_kept_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "figure8", "--steps", "2", "--quiet", "--runs", "2", "--out", str(out)]) == 0
    first = json.loads((out / "summary.json").read_text())
    _fails(["simulate", "figure8", "--steps", "3", "--quiet", "--out", str(out)], capsys, "--overwrite")
    assert json.loads((out / "summary.json").read_text()) == first  # nothing lost
    (out / "notes.txt").write_text("mine")
    assert (
        main(["simulate", "figure8", "--steps", "3", "--quiet", "--seed", "5", "--out", str(out), "--overwrite"]) == 0
    )
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "run_5.csv", "summary.json"]  # old runs gone


def test_a_scenario_folder_and_a_quadrotor_underground_are_refused(tmp_path, capsys):
    _fails(["simulate", str(tmp_path), "--out", str(tmp_path / "o")], capsys, "is a folder")
    bad = tmp_path / "bad.toml"
    bad.write_text("steps = 3\n[quadrotors]\ncount = 1\ninitial_positions = [[0, 0, -0.5]]\n")
    _fails(["simulate", str(bad), "--out", str(tmp_path / "o")], capsys, "initial_positions[0]")
    high = tmp_path / "high.toml"
    high.write_text("steps = 3\n[quadrotors]\ncount = 1\ninitial_positions = [[0, 0, 4.5]]\n")
    _fails(["simulate", str(high), "--out", str(tmp_path / "o")], capsys, "global camera")


def test_a_scenario_without_a_name_is_named_after_its_file(tmp_path, monkeypatch):
    mine = tmp_path / "my_lab.toml"
    mine.write_text("steps = 2\n")
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", str(mine), "--quiet"]) == 0
    assert (tmp_path / "runs" / "my_lab_ours" / "summary.json").is_file()


# --- the PF-UCLT commands ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    """A 3-robot, 4 s dataset with the object seen from everywhere."""
    out = tmp_path_factory.mktemp("pf") / "ds"
    argv = ["generate-dataset", "--robots", "3", "--duration", "4", "--seed", "2", "--target-range", "inf"]
    assert main([*argv, "--out", str(out)]) == 0
    return out


def _estimate(dataset, out, *extra):
    return main(["estimate", str(dataset), "--particles", "40", "--quiet", "--out", str(out), *extra])


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["estimate", "{ds}", "--accel-std", "-1"], "argument --accel-std: must be >= 0"),
        (["estimate", "{ds}", "--vertical-accel-std", "-0.5"], "argument --vertical-accel-std"),
        (["estimate", "{ds}", "--outlier-probability", "1"], "argument --outlier-probability: must be < 1"),
        (["estimate", "{ds}", "--seed", "-1"], "argument --seed"),
        (
            ["generate-dataset", "--robots", "2", "--duration", "2", "--seed", "0", "--noise-scale", "-1"],
            "--noise-scale",
        ),
        (["generate-dataset", "--robots", "2", "--duration", "2", "--seed", "0", "--odom-rate", "0"], "--odom-rate"),
        (["generate-dataset", "--robots", "2", "--duration", "2", "--seed", "0", "--obs-rate", "7"], "--obs-rate"),
        (
            ["generate-dataset", "--robots", "2", "--duration", "2", "--seed", "0", "--outlier-fraction", "2"],
            "fraction",
        ),
        (["generate-dataset", "--robots", "500", "--duration", "2", "--seed", "0"], "--robots 500"),
        (["bench", "pfuclt", "--robots", "2,1000", "--duration", "1"], "--robots 1000"),
        (["experiment", "pfuclt-fig2", "--seed", "-1"], "argument --seed"),
        (["serve", "estimator", "--team", "t", "--robot", "1", "--map", "m.csv", "--seed", "-1"], "argument --seed"),
        (["serve", "planner", "--seed", "-1"], "argument --seed"),
        (["bench", "recording", "--seed", "-1"], "argument --seed"),
    ],
)
def test_bad_pfuclt_options_are_one_line_errors(argv, fragment, small_dataset, tmp_path, capsys):
    argv = [a.replace("{ds}", str(small_dataset)) for a in argv]
    if argv[0] in ("estimate", "generate-dataset"):
        argv += ["--out", str(tmp_path / "o")]
    _fails(argv, capsys, fragment)
    assert not (tmp_path / "o").exists()  # refused before anything is written


def test_the_odom_rate_is_blamed_for_a_zero_odometry_rate(tmp_path, capsys):
    argv = ["generate-dataset", "--robots", "2", "--duration", "2", "--seed", "0", "--out", str(tmp_path / "o")]
    last = _fails([*argv, "--odom-rate", "0"], capsys, "--odom-rate")
    assert "--obs-rate" not in last


@pytest.mark.parametrize("command", ["estimate", "generate-dataset"])
def test_an_out_that_is_a_file_or_cannot_be_made_is_refused(command, small_dataset, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    for out in (afile, afile / "sub"):
        if command == "estimate":
            argv = ["estimate", str(small_dataset), "--quiet", "--out", str(out)]
        else:
            argv = ["generate-dataset", "--robots", "2", "--duration", "2", "--seed", "0", "--out", str(out)]
        _fails(argv, capsys, "--out")
    assert afile.read_text() == "keep me"


def test_estimate_keeps_an_earlier_run_unless_overwrite(small_dataset, tmp_path, capsys):
    out = tmp_path / "run"
    assert _estimate(small_dataset, out, "--method", "independent") == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert "est_target_per_robot.csv" in before
    _fails(["estimate", str(small_dataset), "--quiet", "--out", str(out)], capsys, "--overwrite")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing lost
    (out / "notes.txt").write_text("mine")
    assert _estimate(small_dataset, out, "--overwrite") == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["est_robots.csv", "est_target.csv", "notes.txt", "summary.json"]  # the old run's extra file gone
    assert json.loads((out / "summary.json").read_text())["files"] == ["est_robots.csv", "est_target.csv"]


def test_generate_dataset_keeps_a_dataset_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "ds"
    argv = ["generate-dataset", "--robots", "2", "--duration", "2", "--out", str(out)]
    assert main([*argv, "--seed", "1"]) == 0
    meta = (out / "meta.json").read_text()
    _fails([*argv, "--seed", "2"], capsys, "--overwrite")
    assert (out / "meta.json").read_text() == meta
    (out / "notes.txt").write_text("mine")
    assert main([*argv, "--seed", "2", "--overwrite"]) == 0
    assert json.loads((out / "meta.json").read_text())["seed"] == 2 and (out / "notes.txt").read_text() == "mine"


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_a_robot_without_any_rows_is_refused(small_dataset, tmp_path, capsys):
    ds = _copy(small_dataset, tmp_path / "ds")
    meta = json.loads((ds / "meta.json").read_text())
    meta["robots"].append(4)
    for key in ("odometry_noise", "initial_poses"):
        meta[key]["4"] = meta[key]["1"]
    (ds / "meta.json").write_text(json.dumps(meta, indent=2))
    last = _fails(["estimate", str(ds), "--quiet", "--out", str(tmp_path / "o")], capsys, "robot 4 has no rows")
    assert "meta.json" in last and "'robots'" in last


@pytest.mark.parametrize("name", ["meta.json", "landmarks.csv", "odometry.csv", "landmark_obs.csv"])
def test_a_missing_dataset_file_is_reported_by_name(name, small_dataset, tmp_path, capsys):
    ds = _copy(small_dataset, tmp_path / "ds")
    (ds / name).unlink()
    last = _fails(["estimate", str(ds), "--quiet", "--out", str(tmp_path / "o")], capsys, name)
    assert "required file is missing" in last and "line 1" not in last


def _swap_rows_at_one_time(path):
    """Swap the first two data rows that share a time stamp; returns the swapped file's lines."""
    lines = path.read_text().splitlines()
    times = [line.split(",")[0] for line in lines]
    i = next(k for k in range(1, len(lines) - 1) if times[k] == times[k + 1] and lines[k] != lines[k + 1])
    lines[i], lines[i + 1] = lines[i + 1], lines[i]
    path.write_text("\n".join(lines) + "\n")


def test_rows_within_one_time_stamp_may_come_in_any_order(small_dataset, tmp_path):
    swapped = _copy(small_dataset, tmp_path / "swapped")
    for name in ("odometry.csv", "landmark_obs.csv", "target_obs.csv"):
        _swap_rows_at_one_time(swapped / name)
        assert (swapped / name).read_text() != (small_dataset / name).read_text()
    results = []
    for ds in (small_dataset, swapped):
        out = tmp_path / f"est_{ds.name}"
        assert _estimate(ds, out, "--seed", "3") == 0
        results.append({n: (out / n).read_text() for n in ("est_robots.csv", "est_target.csv")})
    assert results[0] == results[1]


def test_estimate_prints_its_errors_and_says_when_the_object_was_never_seen(small_dataset, tmp_path, capsys):
    assert _estimate(small_dataset, tmp_path / "a") == 0
    out = capsys.readouterr().out
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    for rid in ("1", "2", "3"):
        assert f"{rid}: {100 * summary['robot_error_median_m'][rid]:.1f} cm median" in out
    assert f"{100 * summary['target_error_median_m']:.1f} cm median" in out
    blind = _copy(small_dataset, tmp_path / "blind")
    (blind / "target_obs.csv").write_text("t,robot,x,y,z,var_x,var_y,var_z\n")
    assert _estimate(blind, tmp_path / "b") == 0
    out = capsys.readouterr().out
    assert "object never seen" in out and "null" not in out
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["target_seen"] is False and summary["target_error_median_m"] is None


def test_bench_pfuclt_keeps_an_existing_json_file(tmp_path, capsys):
    kept = tmp_path / "bench.json"
    kept.write_text("mine")
    _fails(["bench", "pfuclt", "--robots", "2", "--json", str(kept)], capsys, "--overwrite")
    _fails(["bench", "pfuclt", "--robots", "2", "--json", str(tmp_path / "no" / "b.json")], capsys, "--json")
    assert kept.read_text() == "mine"


def test_a_planner_experiment_keeps_an_earlier_run_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "f7"
    argv = ["experiment", "fig7", "--runs", "1", "--steps", "2", "--workers", "1", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert "fig7.json" in before and any(name.startswith("fig7_") and name.endswith(".png") for name in before)
    _fails(argv, capsys, "--overwrite")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    (out / "notes.txt").write_text("mine")
    assert main([*argv, "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([*before, "notes.txt"])
