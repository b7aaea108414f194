"""The planning service's deadline policy: how long a planner may plan one request."""

from __future__ import annotations

import time

from server.errors import SchemaError


def planning_budget_ms(
    deadline_ms: float | None, default_ms: float, received: float, started: float, planner_name: str
) -> float:
    """The planner's time budget (ms) for a request that arrived at ``received`` and that the
    worker took up at ``started`` (both ``time.monotonic()``).

    Without ``deadline_ms`` the budget is ``default_ms`` (the scenario's planner deadline). A
    request's ``deadline_ms`` counts from arrival: the time queued and the time building the
    team's planner (a team's first request, or a new method, horizon or scenario: tens of ms)
    come out of it, and a request whose budget is gone by now is refused with
    ``deadline_exceeded`` rather than answered late.
    """
    if deadline_ms is None:
        return default_ms
    queued_ms = (started - received) * 1e3
    elapsed_ms = (time.monotonic() - received) * 1e3
    remaining = deadline_ms - elapsed_ms
    if remaining <= 0:
        raise SchemaError(
            "deadline_exceeded",
            f"deadline_ms: {deadline_ms:g} ms passed before planning started ({queued_ms:.1f} ms queued, "
            f"{elapsed_ms - queued_ms:.1f} ms building the {planner_name} planner)",
        )
    return remaining
