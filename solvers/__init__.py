"""Planners behind one interface (:class:`occtrack.sim.planner.Planner`), created by name.

:data:`PLANNERS` maps the name used on the command line and in the services to a factory
``factory(scenario, model, rng) -> Planner``; :func:`register_planner` fills it. The mapping
is contributed to occtrack through the entry-point group ``occtrack.planners``
(``pyproject.toml``), which is how the simulator finds these planners without importing them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from occtrack.errors import InputError
from solvers.base import Plan, Planner, PlanStats, PlanStatus

#: Planner factories by the name used on the command line and in the services.
PLANNERS: dict[str, Callable] = {}


def register_planner(name: str):
    """Decorator: register ``factory(scenario, model, rng) -> Planner`` as planner ``name``."""

    def add(factory: Callable) -> Callable:
        if name in PLANNERS:
            raise ValueError(f"planner {name!r} registered twice")
        PLANNERS[name] = factory
        return factory

    return add


def with_recovery(planner: Planner, scenario, model) -> Planner:
    """``planner`` wrapped in the search for a lost target (:mod:`solvers.recovery`) when the
    scenario's ``tracking.recovery`` is on; every optimising planner gets it."""
    if not scenario.tracking.recovery:
        return planner
    from solvers.recovery import RecoveringPlanner, SearchSettings

    return RecoveringPlanner(planner, model, SearchSettings.from_scenario(scenario))


def _planner_options(planner):
    """The :class:`solvers.mpc.PlannerOptions` of a scenario's ``[planner]`` table."""
    from solvers.mpc import PlannerOptions

    return PlannerOptions(
        continuation=tuple(planner.continuation),
        margin_time=planner.visibility_margin_time,
        pruning=planner.pruning,
    )


def _belief_space(name: str, occlusions: bool) -> None:
    @register_planner(name)
    def factory(scenario, model, rng):
        from solvers.mpc import BeliefSpacePlanner
        from solvers.problem import spec_from_scenario

        spec = spec_from_scenario(scenario, occlusions=occlusions)
        planner = scenario.planner
        inner = BeliefSpacePlanner(
            name,
            spec,
            scenario.quadrotors.max_speed,
            planner.availability_slope,
            planner.deadline_ms,
            _planner_options(planner),
        )
        return with_recovery(inner, scenario, model)


@register_planner("decentralised")
def _decentralised(scenario, model, rng):
    """Each quadrotor's best response to its teammates' plans (:mod:`solvers.decentralised`);
    ``rng`` draws the simulated plan losses."""
    from solvers.decentralised import DecentralisedOptions, DecentralisedPlanner
    from solvers.problem import spec_from_scenario

    planner = scenario.planner
    inner = DecentralisedPlanner(
        "decentralised",
        spec_from_scenario(scenario),
        scenario.quadrotors.max_speed,
        planner.availability_slope,
        planner.deadline_ms,
        _planner_options(planner),
        DecentralisedOptions.from_settings(planner),
        rng,
    )
    return with_recovery(inner, scenario, model)


def _sampling(kind: str) -> None:
    @register_planner(kind)
    def factory(scenario, model, rng):
        from solvers.problem import spec_from_scenario
        from solvers.sampling import SamplingPlanner

        planner = scenario.planner
        inner = SamplingPlanner(
            kind,
            kind,
            spec_from_scenario(scenario),
            scenario.quadrotors.max_speed,
            planner.availability_slope,
            planner.samples,
            rng,
            planner.visibility_margin_time,
        )
        return with_recovery(inner, scenario, model)


_belief_space("ours", occlusions=True)
_belief_space("no-occlusion", occlusions=False)
_sampling("random")
_sampling("lattice")


@register_planner("level-based")
def _level_based(scenario, model, rng):
    from solvers.level_based import LevelBasedPlanner

    return with_recovery(LevelBasedPlanner(model), scenario, model)


@register_planner("chain")
def _chain(scenario, model, rng):
    from solvers.heuristics import ChainFollower

    return ChainFollower(model)


@register_planner("hover")
def _hover(scenario, model, rng):
    from solvers.heuristics import Hover

    return Hover(model)


def make_planner(name: str, scenario, model, rng: np.random.Generator) -> Planner:
    """The planner called ``name`` for ``scenario``; ``rng`` feeds planners that sample."""
    try:
        factory = PLANNERS[name]
    except KeyError:
        raise InputError(f"method: unknown planner {name!r} (known: {', '.join(sorted(PLANNERS))})") from None
    return factory(scenario, model, rng)


__all__ = ["PLANNERS", "Plan", "PlanStats", "PlanStatus", "Planner", "make_planner", "register_planner"]
