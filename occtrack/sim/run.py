"""Closed-loop simulation: truth, true sensors with occlusions, the joint EKF and a planner (paper Sec. IV).

One step ``k -> k + 1``: the planner sees the belief at ``t_k`` and returns controls; the
first control is clipped to the bounds and to the altitude hold (:meth:`TeamModel.hold_altitude`,
on the estimated altitudes) and applied to the true quadrotors with motion noise, the true
altitudes then clipped to the ground clearance and ceiling;
the target moves along its scenario trajectory; the EKF predicts with the same control;
every camera-body pair that is truly visible (inside the frustum and in no shadow, at the
true positions) yields a measurement with noise ``R(d_true)``; the EKF fuses them one by one
with binary availability (Eq. 5, Sec. III-D: "the state estimation EKF step remains as
defined previously"); the target's estimate is then kept inside the scenario's workspace
(:func:`occtrack.tracking.bound_to_workspace`; a random-walk target is reflected at its walls).

Random streams. A run's seed feeds one :class:`numpy.random.SeedSequence` spawned into
independent generators for the trajectory, the initial estimate, the motion noise, the
measurement noise and the planner, so that two planners run with the same seed face the
same target path and the same noise draws wherever their decisions allow.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from occtrack.belief import initial_covariance
from occtrack.maneuver import ManeuverAdaptation, ManeuverSettings, predict_adapted, update_adapted
from occtrack.models import TeamModel
from occtrack.scenario import Scenario
from occtrack.sim.planner import Plan
from occtrack.sim.trajectories import target_states
from occtrack.tracking import Workspace, bound_to_workspace
from occtrack.visibility import in_frustum, true_visibility


@dataclass
class RunLog:
    """Everything recorded in one run; arrays indexed by time step ``k = 0..steps``."""

    seed: int
    method: str
    dt: float
    target_true: np.ndarray  # (K+1, 4)
    target_est: np.ndarray  # (K+1, 4)
    target_pos_cov: np.ndarray  # (K+1, 2, 2)
    quads_true: np.ndarray  # (K+1, n, 3)
    quads_est: np.ndarray  # (K+1, n, 3)
    controls: np.ndarray  # (K, n, 3), applied between k and k+1
    solve_ms: np.ndarray  # (K,)
    visible: np.ndarray  # (K, n_measurements) bool, at k+1
    statuses: list[str] = field(default_factory=list)
    iterations: np.ndarray | None = None
    measurement_labels: tuple[str, ...] = ()  # columns of ``visible``, e.g. "q1->target"
    lost_std: float = 0.15  # m, the scenario's loss criterion (occtrack.tracking)
    found_std: float = 0.1  # m
    quads_cov: np.ndarray | None = None  # (K+1, n, 3, 3), each quadrotor's position covariance block, m^2
    accel_scale: np.ndarray | None = None  # (K+1,), factor on the target's acceleration variance (occtrack.maneuver)
    in_view: np.ndarray | None = None  # (K, n_measurements) bool, at k+1: in the camera's frustum, occluded or not
    #: (K, n) ms, each quadrotor's own planning time, for a planner whose quadrotors plan each for
    #: itself (``reports_agent_times``); NaN at steps it gave none (a search); None otherwise.
    agent_solve_ms: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return len(self.controls)

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.steps + 1) * self.dt

    @property
    def errors(self) -> np.ndarray:
        """Planar tracking error of every step after the first (m), paper Table I."""
        return np.linalg.norm(self.target_est[1:, :2] - self.target_true[1:, :2], axis=1)

    @property
    def cov_traces(self) -> np.ndarray:
        return np.trace(self.target_pos_cov, axis1=1, axis2=2)


def _streams(seed: int) -> dict[str, np.random.Generator]:
    names = ("trajectory", "initial", "motion", "measurement", "planner")
    children = np.random.SeedSequence(seed).spawn(len(names))
    return {name: np.random.default_rng(child) for name, child in zip(names, children, strict=True)}


def planner_rng(seed: int) -> np.random.Generator:
    """The generator a planner of run ``seed`` draws from (independent of the truth's)."""
    return _streams(seed)["planner"]


def simulate(
    scenario: Scenario,
    planner,
    seed: int,
    steps: int | None = None,
    on_step: Callable[[int], None] | None = None,
    observer: Callable[[RunLog, int, Plan | None], None] | None = None,
) -> RunLog:
    """Run ``steps`` (default ``scenario.steps``) closed-loop steps with ``planner``.

    ``on_step(k)`` is called after step ``k``. ``observer(log, k, plan)`` sees the log filled up
    to state ``k`` (and the control applied from ``k``) with the plan made at ``k``, then once
    more with ``k = steps`` and ``plan = None``; it must only read (recordings, live views), so
    results are the same with or without it."""
    steps = scenario.steps if steps is None else steps
    model = TeamModel.from_scenario(scenario)
    layout = model.layout
    n = layout.n_quads
    rng = _streams(seed)

    workspace = Workspace.from_bounds(scenario.tracking.workspace)
    target = target_states(scenario.trajectory, steps, scenario.dt, rng["trajectory"], workspace)
    truth = np.zeros(layout.dim)
    truth[layout.quads] = np.asarray(scenario.quadrotors.start_positions(), dtype=float).reshape(-1)
    truth[layout.target] = target[0]
    cov = initial_covariance(model, scenario)
    mean = truth + rng["initial"].multivariate_normal(np.zeros(layout.dim), cov)

    log = RunLog(
        seed=seed,
        method=getattr(planner, "name", type(planner).__name__),
        dt=scenario.dt,
        target_true=target.copy(),
        target_est=np.zeros((steps + 1, 4)),
        target_pos_cov=np.zeros((steps + 1, 2, 2)),
        quads_true=np.zeros((steps + 1, n, 3)),
        quads_est=np.zeros((steps + 1, n, 3)),
        quads_cov=np.zeros((steps + 1, n, 3, 3)),
        controls=np.zeros((steps, n, 3)),
        solve_ms=np.zeros(steps),
        visible=np.zeros((steps, len(model.measurements)), dtype=bool),
        in_view=np.zeros((steps, len(model.measurements)), dtype=bool),
        iterations=np.zeros(steps, dtype=int),
        measurement_labels=tuple(m.label for m in model.measurements),
        lost_std=scenario.tracking.lost_std,
        found_std=scenario.tracking.found_std,
        accel_scale=np.ones(steps + 1),
        agent_solve_ms=np.full((steps, n), np.nan) if getattr(planner, "reports_agent_times", False) else None,
    )
    adaptation = ManeuverAdaptation(ManeuverSettings.from_scenario(scenario))
    _record(log, 0, model, truth, mean, cov)
    planner.reset()
    motion_std = model.quad_motion_std * model.dt
    for k in range(steps):
        t = k * scenario.dt
        started = time.perf_counter()
        plan = planner.plan(mean, cov, t)
        log.solve_ms[k] = (time.perf_counter() - started) * 1e3
        # The altitude hold acts on the estimate, as a quadrotor's own controller would.
        u = model.hold_altitude(mean[layout.quads][2::3], model.clip_controls(plan.first)).reshape(-1)
        log.controls[k] = u.reshape(n, 3)
        log.statuses.append(plan.stats.status)
        log.iterations[k] = plan.stats.iterations
        if log.agent_solve_ms is not None and len(plan.stats.agent_solve_ms) == n:
            log.agent_solve_ms[k] = plan.stats.agent_solve_ms
        if observer is not None:
            observer(log, k, plan)

        truth[layout.quads] += u * model.dt + rng["motion"].normal(0.0, motion_std, 3 * n)
        # Safety clip: motion noise or an estimate off by more than the hold's reach never takes
        # a quadrotor below the ground clearance or above the ceiling.
        altitudes = truth[layout.quads][2::3]
        truth[layout.quads.start + 2 : layout.quads.stop : 3] = np.clip(
            altitudes, model.min_altitude, model.max_altitude
        )
        truth[layout.target] = target[k + 1]
        mean, cov = predict_adapted(model, mean, cov, u, adaptation)
        visible = true_visibility(model, truth)
        log.visible[k] = visible
        log.in_view[k] = in_frustum(model, truth)
        for index in np.flatnonzero(visible):
            measurement = model.measurements[index]
            variance = model.measurement_variance(truth, measurement)
            z = measurement.H @ truth + rng["measurement"].normal(0.0, np.sqrt(variance), 3)
            mean, cov = update_adapted(model, mean, cov, measurement, z, adaptation)
        mean, cov = bound_to_workspace(mean, cov, layout.target, workspace)
        _record(log, k + 1, model, truth, mean, cov)
        log.accel_scale[k + 1] = adaptation.scale
        if on_step is not None:
            on_step(k)
    if observer is not None:
        observer(log, steps, None)
    return log


def _record(log: RunLog, k: int, model: TeamModel, truth: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> None:
    layout = model.layout
    log.quads_true[k] = truth[layout.quads].reshape(-1, 3)
    log.quads_est[k] = mean[layout.quads].reshape(-1, 3)
    log.target_est[k] = mean[layout.target]
    p = layout.target_position
    log.target_pos_cov[k] = cov[p, p]
    if log.quads_cov is not None:
        for i in range(layout.n_quads):
            block = layout.quad(i)
            log.quads_cov[k, i] = cov[block, block]


__all__ = ["RunLog", "planner_rng", "simulate"]
