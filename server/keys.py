"""Key expressions of the occtrack services, shared by the services and their clients.

Decentralised agents (``occtrack serve agent``): ``<prefix>/<team>/agent/<i>/<leaf>`` with an
:class:`AgentLeaf` and the liveliness token ``<prefix>/<team>/alive/agent/<i>``.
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


class AgentLeaf(StrEnum):
    """What follows ``<prefix>/<team>/agent/<i>/`` in a key of a decentralised team's agents."""

    PLAN = "plan"  # agent i -> its teammates: each best response (server/agent_schema.py)
    CMD = "cmd"  # agent i -> its quadrotor (or the simulator): the control to execute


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


def agent_key(prefix: str, team: str, agent: int | str, leaf: AgentLeaf) -> str:
    """``<prefix>/<team>/agent/<agent>/<leaf>``; ``agent`` is an index or ``"*"`` (every agent)."""
    return f"{prefix}/{team}/agent/{agent}/{leaf}"


def agent_alive_key(prefix: str, team: str, agent: int | str) -> str:
    """``<prefix>/<team>/alive/agent/<agent>``: agent ``agent``'s liveliness token (``"*"``: all)."""
    return f"{prefix}/{team}/alive/agent/{agent}"


def agent_of(key: str) -> int:
    """The index ``i`` of a key ``.../agent/<i>/<leaf>`` or ``.../alive/agent/<i>``; :class:`SchemaError`
    ``bad_key`` if that chunk is not a decimal index below 64."""
    chunks = str(key).split("/")
    try:
        where = len(chunks) - 1 - chunks[::-1].index("agent")
        text = chunks[where + 1]
    except (ValueError, IndexError):
        text = ""
    if not (text.isdigit() and text.isascii() and len(text) <= 2 and int(text) < 64):
        raise SchemaError("bad_key", f"key expression: {str(key)[:120]!r} does not name an agent index 0 to 63")
    return int(text)
