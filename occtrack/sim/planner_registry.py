"""Planners by name, as the installed packages contribute them (entry-point group
``occtrack.planners``, see :mod:`occtrack.plugins`).

The simulator, the experiments and the command line ask for a planner by the name users
type (``ours``, ``random``, ...); this module merges every contributed mapping of names to
factories ``factory(scenario, model, rng) -> Planner`` and builds one.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping

import numpy as np

from occtrack.errors import InputError
from occtrack.plugins import PLANNERS, contributions
from occtrack.sim.planner import Planner

PlannerFactory = Callable[..., Planner]


@functools.cache
def planner_factories() -> Mapping[str, PlannerFactory]:
    """Every contributed planner factory by name; a name contributed twice is an error."""
    factories: dict[str, PlannerFactory] = {}
    for ep in contributions(PLANNERS):
        for name, factory in dict(ep.load()).items():
            if name in factories:
                raise RuntimeError(f"planner {name!r} is contributed twice (entry point {ep.name!r} again)")
            factories[name] = factory
    return factories


def planner_names() -> list[str]:
    """The known planner names, sorted."""
    return sorted(planner_factories())


def check_planner_name(name: str, what: str = "method") -> str:
    """``name`` if a planner has it; an :class:`InputError` naming ``what`` and the known names."""
    if name not in planner_factories():
        raise InputError(f"{what}: unknown planner {name!r} (known: {', '.join(planner_names())})")
    return name


def make_planner(name: str, scenario, model, rng: np.random.Generator) -> Planner:
    """The planner called ``name`` for ``scenario``; ``rng`` feeds planners that sample."""
    return planner_factories()[check_planner_name(name)](scenario, model, rng)
