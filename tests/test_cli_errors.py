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
