"""Topic names of recordings and live views (docs/visualisation.md), and the ``/metrics`` schemas.

Standard library only: the commands import it to name topics in their help.
"""

from __future__ import annotations

#: The 3-D scene, ``foxglove.SceneUpdate`` (every entity replaced at every step).
SCENE = "/scene"
#: Frame transforms, ``foxglove.FrameTransform``: ``world`` to every body.
TF = "/tf"
#: Per-step metrics and solver statistics, JSON.
METRICS = "/metrics"
#: Target estimate of the quadrotor team, ``geometry_msgs/msg/PoseWithCovarianceStamped``.
TARGET_ESTIMATE = "/target/estimate"
#: PF-UCLT object estimate, ``geometry_msgs/msg/PoseWithCovarianceStamped``.
OBJECT_ESTIMATE = "/object/estimate"
#: PF-UCLT sub-particles, ``foxglove.PointCloud`` (fields x, y, z, owner).
PARTICLES = "/particles"

#: The frame every entity and estimate is expressed in (x, y on the ground, z up; m).
WORLD = "world"


def quad_estimate(i: int) -> str:
    """Quadrotor ``i``'s estimate (0-based, as ``q<i>`` of ``run_<seed>.csv``)."""
    return f"/quad{i}/estimate"


def quad_cmd(i: int) -> str:
    """Quadrotor ``i``'s velocity command, ``geometry_msgs/msg/TwistStamped``."""
    return f"/quad{i}/cmd"


def robot_estimate(robot_id: int) -> str:
    """PF-UCLT robot ``robot_id``'s estimate (the dataset's id)."""
    return f"/robot{robot_id}/estimate"


def quad_frame(i: int) -> str:
    return f"quad{i}"


def robot_frame(robot_id: int) -> str:
    return f"robot{robot_id}"


def _number(doc: str) -> dict:
    return {"type": ["number", "null"], "description": doc}


#: JSON schema of a simulation's ``/metrics`` message.
TEAM_METRICS_SCHEMA = {
    "title": "occtrack.TeamMetrics",
    "type": "object",
    "properties": {
        "t": _number("time of the step, s"),
        "step": {"type": "integer", "description": "step index k (0: the initial state)"},
        "error_m": _number("planar distance between the estimated and the true target, m"),
        "target_cov_trace": _number("trace of the target's position covariance, m^2"),
        "target_visible": {"type": ["boolean", "null"], "description": "some camera truly saw the target"},
        "status": {"type": ["string", "null"], "description": "status of the plan made at t (null at the end)"},
        "iterations": {"type": ["integer", "null"], "description": "planner iterations of that plan"},
        "solve_ms": _number("planner wall time of that plan, ms"),
    },
}

#: JSON schema of a PF-UCLT run's ``/metrics`` message.
ESTIMATE_METRICS_SCHEMA = {
    "title": "occtrack.EstimateMetrics",
    "type": "object",
    "properties": {
        "t": _number("time stamp of the iteration, s"),
        "step": {"type": "integer", "description": "iteration index"},
        "updated": {"type": "boolean", "description": "observations were processed (else predict only)"},
        "iteration_ms": _number("wall time of the iteration, ms"),
        "object_error_m": _number("3-D object error against truth_target.csv, m (null without it)"),
        "object_cov_trace": _number("trace of the object particles' position covariance, m^2 (null without particles)"),
        "robot_error_m": {
            "type": "object",
            "description": "planar error of each robot (by id) against truth_robots.csv, m",
            "additionalProperties": {"type": "number"},
        },
    },
}
