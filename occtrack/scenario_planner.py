"""The ``[planner]`` table of a scenario file: the belief-space MPC's cost weights, horizon and
options, and those of the baselines and the decentralised planner (units in the field docs;
read and checked by :mod:`occtrack.scenario`, listed in ``docs/scenarios.md``)."""

from __future__ import annotations

from dataclasses import dataclass

from occtrack.config import setting


@dataclass(frozen=True)
class PlannerSettings:
    """Cost weights and horizon of the belief-space MPC (paper Eq. 6, Sec. IV)."""

    method: str = setting(
        "ours",
        doc="planner used when simulate gets no --method (ours, no-occlusion, decentralised, random, lattice, "
        "chain, hover)",
    )
    horizon: int = setting(2, unit="steps", doc="planning horizon h", min=1, max=100)
    alpha: float = setting(1e6, unit="1/m^2", doc="weight of tr(Sigma_target)", min=0.0)
    beta: float = setting(1e2, unit="1/m^2", doc="weight of the collision cost", min=0.0)
    gamma: float = setting(1.0, unit="s^2/m^2", doc="weight of |u|^2", min=0.0)
    collision_distance_sq: float = setting(
        0.5, unit="m^2", doc="d_max of c_collision = sum max(d_max - |x_j - x_i|^2, 0)", min=0.0
    )
    availability_slope: float = setting(
        5.0,
        unit="1/m",
        doc="slope a of delta = sigmoid(-a * signed distance) (paper Eq. 7)",
        min=0.0,
        exclusive_min=True,
    )
    altitude_weight: float = setting(
        1.0e6,
        unit="1/m^2",
        doc="weight of the altitude penalty added to Eq. 6: sum over the horizon of max(z_min - z, 0)^2 + "
        "max(z - z_max, 0)^2, z_min and z_max the quadrotors' min_altitude and max_altitude",
        min=0.0,
    )
    deadline_ms: float = setting(0.0, unit="ms", doc="time budget of one plan, 0 for none", min=0.0)
    visibility_margin_time: float = setting(
        0.25,
        unit="s",
        doc="the target counts as visible (Eq. 7) only as far inside a view as it moves in this time at its "
        "estimated speed; 0: the paper's availability",
        min=0.0,
    )
    guard_time: float = setting(
        0.5,
        unit="s",
        doc="a camera guards the target when the target is as far inside its view as it moves in this time at "
        "its estimated speed; the cost adds guard_weight times the probability that no camera guards it, so "
        "that one view stays wide enough for a sudden turn (docs/planner.md); 0: off, the paper's Eq. 6",
        min=0.0,
    )
    guard_weight: float = setting(
        0.0045,
        unit="m^2",
        doc="what a step without a guarding camera costs, as a target covariance trace (times alpha): the default "
        "is a tenth of the trace at which the target counts as lost, 2 * 0.15^2 m^2",
        min=0.0,
    )
    guard_occlusions: bool = setting(
        True, doc="the guard term's availabilities through the shadows and static occluders (true) or the frusta alone"
    )
    continuation: tuple[float, ...] = setting(
        (),
        unit="1/m",
        doc="availability slopes solved in turn, each warm-started from the last (Patil's continuation); "
        "empty: availability_slope alone",
        min=0.0,
        exclusive_min=True,
    )
    pruning: str = setting(
        "auto",
        doc="drop, before each plan, the measurements and occluders that cannot matter within the horizon's "
        "reach (paper Sec. V): on, off, or auto (on from 10 quadrotors; docs/planner.md)",
        choices=("auto", "on", "off"),
    )
    samples: int = setting(
        200,
        doc="candidates K of the random and lattice planners (about the SQP's time for 3 quadrotors)",
        min=1,
        max=1_000_000,
    )
    rounds: int = setting(
        2,
        doc="decentralised: best-response rounds K per MPC step, each quadrotor optimising its own controls "
        "against its teammates' announced plans (docs/planner.md)",
        min=1,
        max=100,
    )
    round_order: str = setting(
        "gauss-seidel",
        doc="decentralised: order of a round; gauss-seidel (quadrotor 0, 1, ... in turn, each seeing the plans "
        "announced before it) or jacobi (all at once, each seeing the last round's plans)",
        choices=("gauss-seidel", "jacobi"),
    )
    plan_loss: float = setting(
        0.0,
        doc="decentralised, simulated: probability that a plan announced to one teammate is lost",
        min=0.0,
        max=1.0,
    )
    plan_delay: int = setting(
        0,
        unit="steps",
        doc="decentralised, simulated: a plan announced at step k reaches its teammates at step k + plan_delay",
        min=0,
        max=1000,
    )
    best_response_iterations: int = setting(
        2,
        doc="decentralised: most SQP iterations of one quadrotor's best response in a round (an inexact best "
        "response, warm-started from the last; cheaper per quadrotor); 0: up to the SQP's own limit and "
        "tolerances (docs/planner.md)",
        min=0,
        max=1000,
    )
