"""The code's shape: one-way dependencies (import-linter), no import cycles, ruff, module sizes.

Dependencies point one way, ``server`` -> ``solvers`` -> ``occtrack``; the contracts live in
``pyproject.toml`` (``[tool.importlinter]``) and ``lint-imports`` checks them. Function-level
imports count: grimp reads every import statement of a module, wherever it stands.
"""

import copy
import re
import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest
from importlinter import api
from importlinter.contracts.forbidden import ForbiddenContract
from importlinter.contracts.layers import LayersContract

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("occtrack", "solvers", "server")
CONTRACT_TYPES = {"layers": LayersContract, "forbidden": ForbiddenContract}
#: Modules over this many lines must say at their top why (``Over 400 lines:``).
MAX_LINES = 400


@pytest.fixture(scope="module")
def graph():
    return grimp.build_graph(*PACKAGES)


def contracts():
    config = api.read_configuration(str(ROOT / "pyproject.toml"))
    return [
        CONTRACT_TYPES[options["type"]](
            name=options["name"], session_options=config["session_options"], contract_options=options
        )
        for options in config["contracts_options"]
    ]


def test_lint_imports_passes():
    command = shutil.which("lint-imports") or pytest.fail("lint-imports (import-linter) is not installed")
    done = subprocess.run(
        [command, "--config", str(ROOT / "pyproject.toml")], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]


def test_every_contract_holds_and_breaks_on_a_reverse_import(graph):
    """Each contract is kept on the real graph and broken once one forbidden import is added."""
    reverse = {
        "layers": ("occtrack.models", "server.client"),
        "forbidden": None,
    }
    checked = contracts()
    assert {type(c) for c in checked} == {LayersContract, ForbiddenContract}
    for contract in checked:
        assert contract.check(graph, verbose=False).kept, contract.name
        importer, imported = (
            reverse["layers"]
            if isinstance(contract, LayersContract)
            else (
                sorted(str(m) for m in contract.source_modules)[0],
                sorted(str(m) for m in contract.forbidden_modules)[0],
            )
        )
        broken = copy.deepcopy(graph)
        broken.add_import(importer=importer, imported=imported, line_number=1, line_contents=f"import {imported}")
        assert not contract.check(broken, verbose=False).kept, f"{contract.name}: {importer} -> {imported} not caught"


def test_solvers_importing_server_breaks_the_layers(graph):
    broken = copy.deepcopy(graph)
    broken.add_import(
        importer="solvers.mpc", imported="server.schema", line_number=1, line_contents="import server.schema"
    )
    (layers,) = [c for c in contracts() if isinstance(c, LayersContract)]
    assert not layers.check(broken, verbose=False).kept


def _cycles(graph) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    modules = sorted(graph.modules)
    edges = {m: sorted(graph.find_modules_directly_imported_by(m)) for m in modules}
    index, low, on_stack, stack, found, counter = {}, {}, set(), [], [], [0]
    for root in modules:
        if root in index:
            continue
        work = [(root, iter(edges[root]))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            advanced = False
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter[0]
                    counter[0] += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(edges[child])))
                    advanced = True
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_no_import_cycles_counting_function_level_imports(graph):
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle(graph):
    broken = copy.deepcopy(graph)
    broken.add_import(
        importer="occtrack.models", imported="occtrack.belief", line_number=1, line_contents="import occtrack.belief"
    )
    assert ["occtrack.belief", "occtrack.models"] in _cycles(broken)


def test_no_module_of_the_science_package_names_solvers_or_server():
    """Not in an import, not in a string handed to importlib, not in a docstring."""
    pattern = re.compile(r"\b(solvers|server)\b")
    named = [
        f"{path.relative_to(ROOT)}:{number}"
        for path in sorted((ROOT / "occtrack").rglob("*.py"))
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if pattern.search(line)
    ]
    assert named == []


def test_modules_stay_small_or_say_why():
    long = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            if text.count("\n") > MAX_LINES and "Over 400 lines:" not in text[:3000]:
                long.append(f"{path.relative_to(ROOT)} ({text.count(chr(10))} lines)")
    assert long == []


@pytest.mark.parametrize("command", [["check"], ["format", "--check"]], ids=["lint", "format"])
def test_ruff(command):
    done = subprocess.run(
        [sys.executable, "-m", "ruff", *command, "."], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
