"""The command line itself: option values that start with a minus sign, help texts, output of
``bench pfuclt``'s fit, and a closed standard output."""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from occtrack import cli
from occtrack.cli import join_negative_values, main
from occtrack.plugins import COMMANDS, contributions

ROOT = Path(__file__).resolve().parent.parent


# --- values that start with a minus sign --------------------------------------------------------


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--field", "-5,5,-3.5,3.5"], ["--field=-5,5,-3.5,3.5"]),
        (["--field", "-5"], ["--field=-5"]),
        (["--field", "-inf,5,-3,3"], ["--field=-inf,5,-3,3"]),
        (["--field=-5,5,-3.5,3.5"], ["--field=-5,5,-3.5,3.5"]),  # already joined
        (["--field", "5,6,7,8"], ["--field", "5,6,7,8"]),  # argparse copes
        (["--field", "--robots", "3"], ["--field", "--robots", "3"]),  # not a number list
        (["--field", "-x,1"], ["--field", "-x,1"]),
        (["--field"], ["--field"]),
        (["--robots", "-5,5"], ["--robots", "-5,5"]),  # not in the set
        (["--", "--field", "-5,5"], ["--", "--field", "-5,5"]),  # after --: untouched
    ],
)
def test_join_negative_values(argv, expected):
    assert join_negative_values(argv) == expected


def test_every_negative_value_option_exists():
    parser = cli.build_parser()
    flags = {flag for _, action in _actions(parser) for flag in action.option_strings}
    assert cli.NEGATIVE_VALUE_OPTIONS <= flags


@pytest.mark.parametrize("field", [["--field", "-5,5,-3.5,3.5"], ["--field=-5,5,-3.5,3.5"]])
def test_generate_dataset_takes_a_negative_field(tmp_path, field):
    out = tmp_path / "ds"
    code = main(
        [
            "generate-dataset",
            "--robots",
            "2",
            "--duration",
            "1",
            "--seed",
            "0",
            "--out",
            str(out),
            "--landmarks",
            "4",
            *field,
        ]
    )
    assert code == 0
    assert json.loads((out / "meta.json").read_text())["field"] == [-5.0, 5.0, -3.5, 3.5]


def test_a_negative_field_with_the_wrong_count_is_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "generate-dataset",
                "--robots",
                "2",
                "--duration",
                "1",
                "--seed",
                "0",
                "--out",
                str(tmp_path / "x"),
                "--field",
                "-5,5",
            ]
        )
    assert exc.value.code == 2
    assert "expected 4 numbers" in capsys.readouterr().err


# --- help texts ---------------------------------------------------------------------------------


def _non_server_parser() -> argparse.ArgumentParser:
    """The parser without the services' commands (whose help texts are maintained with the server)."""
    parser = argparse.ArgumentParser(prog="occtrack")
    subparsers = parser.add_subparsers(dest="command")
    for module in cli.COMMAND_MODULES:
        module.register(subparsers)
    for ep in contributions(COMMANDS):
        if ep.name != "server":
            ep.load()(subparsers)
    return parser


def _actions(parser, path=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _actions(child, (*path, name))
        elif not isinstance(action, argparse._HelpAction):
            yield path, action


def test_every_option_has_help_that_states_its_default():
    missing = []
    for path, action in _actions(_non_server_parser()):
        command = " ".join(path) + " " + ("/".join(action.option_strings) or action.dest)
        text = action.help or ""
        if not text.strip():
            missing.append(f"{command}: no help")
        elif (
            action.option_strings
            and not action.required
            and "default" not in text
            and action.default not in (None, False, argparse.SUPPRESS)
        ):
            missing.append(f"{command}: default {action.default!r} not stated")
    assert not missing, "\n".join(missing)


def _help(*command: str) -> str:
    parser = cli.build_parser()
    node = parser
    for name in command:
        node = next(a for a in node._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
    return " ".join(node.format_help().split())


@pytest.mark.parametrize(
    "command, fragments",
    [
        (
            ("estimate",),
            [
                "the default), naive",
                "Levenberg-Marquardt iterations (default 50)",
                "constant-velocity (the default: velocity in each object sub-particle",
                "gaussian (the default",
                "(default: meta.json's target_accel_std)",
                "0 gives Algorithm 1's Gaussian likelihoods (default 0.05)",
            ],
        ),
        (
            ("generate-dataset",),
            [
                "field bounds, m (default -6,6,-4.5,4.5)",
                "--field -5,5,-3.5,3.5",
                "--landmark-range and --target-range, when given, take precedence",
                "(default: --obs-range, else 3.5)",
            ],
        ),
        (("experiment", "table1"), ["(default ours,no-occlusion,random,lattice,level-based,hover)"]),
        (("bench", "planner"), ["target path, initial estimate and noise (default 0)"]),
        (("bench", "pfuclt"), ["estimator to time (default pfuclt)", "seed S + N, the estimator seed S (default 0)"]),
        (("simulate",), ["./scenarios", "share/occtrack/scenarios"]),
    ],
)
def test_help_texts(command, fragments):
    text = _help(*command)
    for fragment in fragments:
        assert fragment in text, (command, fragment)


# --- bench pfuclt prints its fit with the intercept's sign --------------------------------------


@pytest.mark.parametrize(
    "intercept, expected", [(-0.4854, "ms = 0.5207 N - 0.4854"), (0.4854, "ms = 0.5207 N + 0.4854")]
)
def test_linear_fit_text_is_sign_aware(intercept, expected):
    from occtrack.pfuclt.bench import format_linear_fit

    assert format_linear_fit({"slope": 0.5207, "intercept": intercept, "r2": 0.99}) == f"{expected}, R^2 = 0.990"


def test_bench_pfuclt_prints_a_negative_intercept_with_a_minus(monkeypatch, capsys):
    import occtrack.pfuclt.bench as bench_module

    def fake_bench(robots, particles, **kwargs):
        rows = [
            {"robots": n, "particles": particles, "iteration_ms_median": 0.5 * n - 0.4, "peak_mb": 0.1} for n in robots
        ]
        return {
            "method": kwargs["method"],
            "results": rows,
            "fit": bench_module.linear_fit(robots, [r["iteration_ms_median"] for r in rows]),
        }

    monkeypatch.setattr(bench_module, "bench", fake_bench)
    assert main(["bench", "pfuclt", "--robots", "2,4"]) == 0
    out = capsys.readouterr().out
    assert "ms = 0.5000 N - 0.4000" in out and "+ -" not in out


# --- a closed standard output -------------------------------------------------------------------


@pytest.mark.parametrize("args", [["scenario-keys"], ["scenario-keys", "--markdown"]])
def test_closed_stdout_ends_quietly(args):
    """``occtrack scenario-keys | head -3``: no BrokenPipeError traceback, exit status 1."""
    process = subprocess.Popen(
        [sys.executable, "-m", "occtrack", *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    process.stdout.close()  # the reader is gone before the first write
    try:
        _, err = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 1
    assert b"Traceback" not in err and b"BrokenPipeError" not in err


def test_head_of_scenario_keys_is_clean():
    result = subprocess.run(
        f"{sys.executable} -m occtrack scenario-keys | head -3",
        shell=True,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert len(result.stdout.splitlines()) == 3
    assert "Traceback" not in result.stderr


def _parsers(parser, path=()):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _parsers(child, (*path, name))


def test_every_command_renders_its_help():
    """A stray ``%`` in a help text breaks ``--help`` (argparse formats help strings with %)."""
    from occtrack.cli import build_parser

    names = []
    for path, parser in _parsers(build_parser()):
        assert parser.format_help(), path
        names.append(" ".join(path))
    assert "experiment robustness" in names and "serve planner" in names


def test_version(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"occtrack {version('occtrack')}"
