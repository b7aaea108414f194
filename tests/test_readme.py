"""The README's Quick start block and CI stay in step."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def quick_start_lines() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1]
    block = re.search(r"```[^\n]*\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def test_quick_start_has_exactly_two_commands():
    lines = quick_start_lines()
    assert len(lines) == 2
    assert "demo" in lines[0] and "pytest" in lines[1]


def test_ci_runs_the_readmes_test_command():
    script = ROOT / ".ci" / "run"
    awk = re.search(r"cmd=\$\((.*)\)\n", script.read_text()).group(1)
    extracted = subprocess.run(["bash", "-c", awk], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert extracted.strip() == quick_start_lines()[1]


def test_scenario_docs_are_current():
    from occtrack.commands.simulate import scenario_keys_markdown
    from occtrack.scenario import scenario_keys

    assert (ROOT / "docs" / "scenarios.md").read_text() == scenario_keys_markdown(scenario_keys())


def test_readme_lists_every_summary_key(tmp_path):
    """Every key of a real summary.json, top level and per run, is named in the README."""
    import json

    from occtrack.cli import main

    out = tmp_path / "sim"
    assert (
        main(["simulate", "figure8", "--method", "hover", "--steps", "3", "--quiet", "--plot", "--out", str(out)]) == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    section = (ROOT / "README.md").read_text().split("* `summary.json`:", 1)[1].split("* `run_<seed>.csv`", 1)[0]
    keys = set(summary) | {key for run in summary["runs"] for key in run}
    missing = sorted(key for key in keys if f"`{key}`" not in section)
    assert not missing, f"README's summary.json list lacks {missing}"
