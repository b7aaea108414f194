"""Planners behind one interface (:class:`solvers.base.Planner`), created by name."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from occtrack.errors import InputError
from solvers.base import Plan, Planner, PlanStats


def _chain(scenario, model, rng):
    from solvers.heuristics import ChainFollower

    return ChainFollower(model)


def _hover(scenario, model, rng):
    from solvers.heuristics import Hover

    return Hover(model)


def _belief_space(name: str, occlusions: bool):
    def factory(scenario, model, rng):
        from solvers.mpc import BeliefSpacePlanner
        from solvers.problem import spec_from_scenario

        from solvers.mpc import PlannerOptions

        spec = spec_from_scenario(scenario, occlusions=occlusions)
        planner = scenario.planner
        options = PlannerOptions(continuation=tuple(planner.continuation))
        return BeliefSpacePlanner(name, spec, scenario.quadrotors.max_speed, planner.availability_slope, planner.deadline_ms, options)

    return factory


def _sampling(kind: str):
    def factory(scenario, model, rng):
        from solvers.problem import spec_from_scenario
        from solvers.sampling import SamplingPlanner

        planner = scenario.planner
        return SamplingPlanner(kind, kind, spec_from_scenario(scenario), scenario.quadrotors.max_speed, planner.availability_slope, planner.samples, rng)

    return factory


#: Planner factories by the name used on the command line and in the services.
PLANNERS: dict[str, Callable] = {
    "ours": _belief_space("ours", occlusions=True),
    "no-occlusion": _belief_space("no-occlusion", occlusions=False),
    "random": _sampling("random"),
    "lattice": _sampling("lattice"),
    "chain": _chain,
    "hover": _hover,
}


def make_planner(name: str, scenario, model, rng: np.random.Generator) -> Planner:
    """The planner called ``name`` for ``scenario``; ``rng`` feeds planners that sample."""
    try:
        factory = PLANNERS[name]
    except KeyError:
        raise InputError(f"method: unknown planner {name!r} (known: {', '.join(sorted(PLANNERS))})") from None
    return factory(scenario, model, rng)


__all__ = ["PLANNERS", "Plan", "PlanStats", "Planner", "make_planner"]
