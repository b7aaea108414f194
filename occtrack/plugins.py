"""What other installed packages contribute to occtrack, found through entry points.

occtrack is the science and imports nothing above it; planners, remote planning transports
and sub-commands come from packages that build on it, each declaring them in an entry-point
group of its ``pyproject.toml`` (``[project.entry-points."occtrack.planners"]`` and so on).
The groups:

* ``occtrack.commands``: a function ``register(subparsers)`` that adds sub-commands to the
  ``occtrack`` command line (:mod:`occtrack.cli`);
* ``occtrack.planners``: a mapping from planner name to factory
  ``factory(scenario, model, rng) -> Planner`` (:mod:`occtrack.sim.planner_registry`);
* ``occtrack.planner_transports``: a callable ``open(endpoint, method, scenario, seed=...)``
  giving a :class:`~occtrack.sim.planner.Planner` that plans elsewhere, used as a context
  manager (``occtrack simulate --via-zenoh``).

Entry points are read from the installed distributions' metadata, so a package contributes
only once it is installed (``pip install .`` or ``pip install -e .``).
"""

from __future__ import annotations

import functools
from importlib.metadata import EntryPoint, entry_points

from occtrack.errors import InputError

COMMANDS = "occtrack.commands"
PLANNERS = "occtrack.planners"
PLANNER_TRANSPORTS = "occtrack.planner_transports"


@functools.cache
def contributions(group: str) -> tuple[EntryPoint, ...]:
    """The entry points of ``group``, sorted by name (deterministic order for ``--help``)."""
    return tuple(sorted(entry_points(group=group), key=lambda ep: ep.name))


def load(group: str, name: str):
    """The object contributed to ``group`` as ``name``; an :class:`InputError` when none is."""
    for ep in contributions(group):
        if ep.name == name:
            return ep.load()
    known = ", ".join(ep.name for ep in contributions(group)) or "none installed"
    raise InputError(f"{group}: nothing installed provides {name!r} (known: {known})")
