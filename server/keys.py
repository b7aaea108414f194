"""Key expressions of the occtrack services, shared by the services and their clients.

Planning service (``docs/protocol.md``): ``<prefix>/<team>/<leaf>`` with a :class:`TeamLeaf`,
e.g. ``occtrack/team1/plan``. Estimation service: ``<prefix>/<team>/robot/<id>/<leaf>`` with a
:class:`RobotLeaf`, e.g. ``occtrack/team1/robot/2/odom``. A team name is one key chunk
(:data:`TEAM_PATTERN`: no ``/``, no wildcards); a prefix is one or more chunks.
"""

from __future__ import annotations

import re
from enum import StrEnum

from server.errors import SchemaError

DEFAULT_PREFIX = "occtrack"
TEAM_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
PREFIX_PATTERN = re.compile(r"^[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)*$")


class TeamLeaf(StrEnum):
    """What follows ``<prefix>/<team>/`` in a key of the planning service."""

    PLAN = "plan"  # queryable: PlanRequest in, PlanReply or error out
    BELIEF = "belief"  # client -> service, answered on CMD
    MEASUREMENTS = "measurements"  # client -> service (measurement mode), answered on ESTIMATE and CMD
    CMD = "cmd"
    ESTIMATE = "estimate"
    ERROR = "error"
    ALIVE = "alive/planner"  # liveliness token while the team is served
    RELEASE = "release"  # client -> service (put or query): forget the team now


class RobotLeaf(StrEnum):
    """What follows ``<prefix>/<team>/robot/<id>/`` in a key of the estimation service."""

    ODOM = "odom"
    LANDMARKS = "landmarks"
    TARGET = "target"
    SYNC = "sync"
    ESTIMATE = "estimate"
    ERROR = "error"
    ALIVE = "alive/estimator"


def is_team_name(name: str) -> bool:
    """Whether ``name`` can be a team: 1 to 64 letters, digits, ``_``, ``.``, ``-`` (not first)."""
    return bool(TEAM_PATTERN.match(name))


def is_prefix(prefix: str) -> bool:
    """Whether ``prefix`` is key chunks of letters, digits, ``_``, ``.``, ``-`` separated by ``/``."""
    return bool(PREFIX_PATTERN.match(prefix))


def team_key(prefix: str, team: str, leaf: TeamLeaf) -> str:
    """``<prefix>/<team>/<leaf>``."""
    return f"{prefix}/{team}/{leaf}"


def every_team_key(prefix: str, leaf: TeamLeaf) -> str:
    """``<prefix>/*/<leaf>``: what a service declares to serve any team."""
    return f"{prefix}/*/{leaf}"


def team_of(prefix: str, key: str, leaf: TeamLeaf) -> str:
    """The team named by ``key`` = ``<prefix>/<team>/<leaf>``; :class:`SchemaError` ``bad_key``
    when the key does not name exactly one valid team (wildcards, bad characters)."""
    head = prefix + "/"
    tail = "/" + leaf
    team = key[len(head) : -len(tail)] if key.startswith(head) and key.endswith(tail) else ""
    if not is_team_name(team):
        raise SchemaError(
            "bad_key",
            f"key expression: {key[:120]!r} must be {head}<team>/{leaf} "
            "with a team of letters, digits, '_', '.', '-' (no wildcards)",
        )
    return team


def robot_base(prefix: str, team: str) -> str:
    """``<prefix>/<team>/robot``: the root of a team's estimation keys."""
    return f"{prefix}/{team}/robot"


def robot_key(prefix: str, team: str, robot: int | str, leaf: RobotLeaf) -> str:
    """``<prefix>/<team>/robot/<robot>/<leaf>``; ``robot`` is an id or ``"*"`` (every robot)."""
    return f"{robot_base(prefix, team)}/{robot}/{leaf}"
