"""The planner interface every controller of occtrack implements.

The interface belongs to the simulator that drives it (:mod:`occtrack.sim.planner`); it is
re-exported here for planner code. Planners are created by name through
:func:`solvers.make_planner` (or, from any package, :func:`occtrack.sim.planner_registry.make_planner`).
"""

from occtrack.sim.planner import Plan, Planner, PlanStats, PlanStatus

__all__ = ["Plan", "PlanStats", "PlanStatus", "Planner"]
