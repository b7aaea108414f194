"""The level-based 2-D method of Hausman et al.'s earlier work, the paper's baseline IV-A.5.

Reconstructed from the paper ("levels that sense the level below, planar controls, switching
one quadrotor a level up or down with a 3-step delay") and the authors' public code
(``KarolHausman/multi_drones``, folder ``target_tracking/``):

* **Topology** (``topology.cpp``): the quadrotors are grouped into levels ``0..L-1``. The
  global camera observes level 0 only; every quadrotor of level ``l`` observes every
  quadrotor of level ``l + 1`` (``getSensorModels``); the bottom level observes the target.
  Neighbouring topologies (``getNeighbors``) move one quadrotor one level up or down; a new
  level opens above the top or below the bottom only when the quadrotor shares its level;
  emptied levels are deleted; duplicates (the same level sizes) are dropped. The initial
  topology is ``string`` (one quadrotor per level) or ``flat`` (all on one level).
* **Control** (``targettrackingcontroller.cpp``, ``getControlTopo``): for the current
  topology and each neighbour, one planar velocity per quadrotor held over the horizon
  (``multi.ini``: 10 steps) is optimised by COBYLA within the control bounds, minimising
  ``sum_k 0.8^k tr(Sigma_k^targ)`` (discount 0.8) over the EKF prediction with *binary*
  availability at the predicted mean: a measurement counts if the topology has it and it is
  geometrically visible. The cheapest topology wins.

Choices the sources leave open, made here: the level altitudes are spread evenly from
``top_altitude`` (2.6 m, inside the global camera's view) down to ``bottom_altitude`` (1.4 m),
a level's altitude held by a proportional controller (the method is 2-D: altitude is not
optimised); visibility is this project's occlusion-aware field of view (the authors used a
1.5 m visibility radius in 2-D); a switch to another topology is followed by ``switch_delay``
= 3 steps in which the topology is kept (the quadrotors change altitude), then neighbours are
considered again; COBYLA (NLopt's ``LN_COBYLA``, as the authors') starts from the previous
control of the kept topology (zero for a new one) with at most ``max_evaluations`` cost
evaluations, initial step half the speed bound, and ends at a 1e-4 m/s step.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import casadi as ca
import nlopt
import numpy as np

from occtrack.belief import information_update, target_cov_trace
from occtrack.models import GLOBAL_CAMERA, TARGET, TeamModel
from occtrack.visibility import signed_distances
from solvers.base import Plan, PlanStats, PlanStatus

#: A topology: levels from the top (seen by the global camera) down, each a sorted tuple of
#: quadrotor indices.
Topology = tuple[tuple[int, ...], ...]


@dataclass(frozen=True)
class LevelSettings:
    """Settings of :class:`LevelBasedPlanner` (SI units; defaults from ``multi.ini`` where it has them)."""

    top_altitude: float = 2.6  # m, level 0
    bottom_altitude: float = 1.4  # m, the lowest level
    horizon: int = 10  # steps
    discount: float = 0.8
    switch_delay: int = 3  # steps
    altitude_gain: float = 2.0  # 1/s
    max_evaluations: int = 40  # COBYLA cost evaluations per topology and step
    initial: str = "string"  # or "flat"


def initial_topology(n: int, kind: str = "string") -> Topology:
    """``string``: quadrotor i alone on level i; ``flat``: everybody on level 0 (``Topology::init``)."""
    if kind == "flat":
        return (tuple(range(n)),)
    if kind == "string":
        return tuple((i,) for i in range(n))
    raise ValueError(f"initial: unknown topology {kind!r} (string, flat)")


def _normalised(levels: list[set[int]]) -> Topology:
    return tuple(tuple(sorted(level)) for level in levels if level)


def neighbours(topology: Topology) -> list[Topology]:
    """Topologies one move away: one quadrotor one level up or down (``Topology::getNeighbors``).

    A quadrotor on the top (bottom) level moves up (down) into a new level only if it shares
    its level; emptied levels vanish; topologies with the same level sizes count once."""
    found: list[Topology] = []
    sizes_seen: set[tuple[int, ...]] = set()
    levels = [set(level) for level in topology]
    level_of = {quad: index for index, level in enumerate(topology) for quad in level}
    for quad in sorted(level_of):  # by quadrotor id, as the authors' loop over nodes
        index, level = level_of[quad], levels[level_of[quad]]
        for step in (-1, 1):
            target = index + step
            moved = [set(lv) for lv in levels]
            moved[index].discard(quad)
            if 0 <= target < len(levels):
                moved[target].add(quad)
            elif len(level) > 1:
                moved.insert(0 if target < 0 else len(moved), {quad})
            else:
                continue
            candidate = _normalised(moved)
            sizes = tuple(len(lv) for lv in candidate)
            if sizes not in sizes_seen:
                sizes_seen.add(sizes)
                found.append(candidate)
    return found


def sensed_pairs(topology: Topology) -> set[tuple[int, int]]:
    """(camera, body) pairs the topology uses (``Topology::getSensorModels``)."""
    pairs = {(GLOBAL_CAMERA, j) for j in topology[0]}
    for upper, lower in zip(topology[:-1], topology[1:], strict=True):
        pairs |= {(i, j) for i in upper for j in lower}
    pairs |= {(i, TARGET) for i in topology[-1]}
    return pairs


def level_altitudes(topology: Topology, n: int, settings: LevelSettings) -> np.ndarray:
    """Altitude (m) of every quadrotor: levels spread evenly from the top to the bottom altitude."""
    count = len(topology)
    heights = (
        np.linspace(settings.top_altitude, settings.bottom_altitude, count)
        if count > 1
        else np.array([settings.bottom_altitude])
    )
    altitudes = np.empty(n)
    for height, level in zip(heights, topology, strict=True):
        altitudes[list(level)] = height
    return altitudes


def _sensing_function(model: TeamModel, horizon: int, altitude_gain: float) -> ca.Function:
    """SX function ``(u_planar, mean0, allowed, altitudes) -> weights (m x horizon)``: the
    information weight ``1 / r`` of every allowed, visible measurement at each predicted mean."""
    layout = model.layout
    n, dim, m = layout.n_quads, layout.dim, len(model.measurements)
    u, mean, allowed, altitudes = (
        ca.SX.sym("u", 2 * n),
        ca.SX.sym("mean", dim),
        ca.SX.sym("allowed", m),
        ca.SX.sym("alt", n),
    )
    inputs = [u, mean, allowed, altitudes]
    A, B = ca.DM(model.transition), ca.DM(model.control_matrix)
    columns = []
    for _ in range(horizon):
        z = ca.vertcat(*[mean[3 * i + 2] for i in range(n)])
        vz = ca.fmin(ca.fmax(altitude_gain * (altitudes - z), -model.max_speed), model.max_speed)
        control = ca.vertcat(*[ca.vertcat(u[2 * i], u[2 * i + 1], vz[i]) for i in range(n)])
        mean = ca.mtimes(A, mean) + ca.mtimes(B, control)
        sd = signed_distances(model, mean)
        columns.append(
            ca.vertcat(
                *[
                    allowed[k] * ca.if_else(sd[k] < 0, 1.0, 0.0) / model.measurement_variance(mean, meas)
                    for k, meas in enumerate(model.measurements)
                ]
            )
        )
    return ca.Function("level_sensing", inputs, [ca.horzcat(*columns)])


@functools.lru_cache(maxsize=8)
def horizon_cost(model: TeamModel, horizon: int, discount: float, altitude_gain: float) -> ca.Function:
    """CasADi function ``(u_planar (2n), p) -> sum_k discount^k tr(Sigma_{k+1}^targ)``.

    ``p = [mean; vec(cov); allowed (one 0/1 per measurement); altitudes (n)]``. The planar
    controls are held over the horizon; the vertical velocity steers to the level altitudes;
    a measurement counts (weight ``1 / r``) when allowed and its signed distance is negative
    at the predicted mean (binary availability). The scalar part (means, visibility, noise)
    is one SX function; the covariance recursion is dense MX, which evaluates several times
    faster than one flat SX expression."""
    layout = model.layout
    n, dim, m = layout.n_quads, layout.dim, len(model.measurements)
    sensing = _sensing_function(model, horizon, altitude_gain)
    u = ca.MX.sym("u", 2 * n)
    p = ca.MX.sym("p", dim + dim * dim + m + n)
    mean0 = p[:dim]
    cov = ca.reshape(p[dim : dim + dim * dim], dim, dim)
    weights = sensing(u, mean0, p[dim + dim * dim : dim + dim * dim + m], p[dim + dim * dim + m :])
    A, Q = ca.DM(model.transition), ca.DM(model.process_noise)
    cost, discount_k = 0.0, 1.0
    for k in range(horizon):
        cov = ca.mtimes(ca.mtimes(A, cov), A.T) + Q
        cov = information_update(model, cov, weights[:, k])
        cost = cost + discount_k * target_cov_trace(model, cov)
        discount_k *= discount
    return ca.Function("level_cost", [u, p], [cost])


class LevelBasedPlanner:
    """The level-based method (module docstring); ``topology_history`` keeps the topology of every plan."""

    name = "level-based"

    def __init__(self, model: TeamModel, settings: LevelSettings = LevelSettings()) -> None:
        self.model, self.settings = model, settings
        self.cost = horizon_cost(model, settings.horizon, settings.discount, settings.altitude_gain)
        self._pairs = [(meas.camera, meas.body) for meas in model.measurements]
        self.reset()

    def reset(self) -> None:
        n = self.model.layout.n_quads
        self.topology = initial_topology(n, self.settings.initial)
        self._hold = 0
        self._controls: dict[Topology, np.ndarray] = {}
        self.topology_history: list[Topology] = []

    def _parameters(self, mean, cov, topology: Topology) -> np.ndarray:
        sensed = sensed_pairs(topology)
        allowed = np.array([1.0 if pair in sensed else 0.0 for pair in self._pairs])
        altitudes = level_altitudes(topology, self.model.layout.n_quads, self.settings)
        return np.concatenate([np.asarray(mean, float), np.asarray(cov, float).ravel(order="F"), allowed, altitudes])

    def _optimise(self, mean, cov, topology: Topology) -> tuple[np.ndarray, float, int]:
        """NLopt's COBYLA (``LN_COBYLA``, the authors' optimiser) within the control bounds, from
        the topology's previous control; returns the best control evaluated, its cost and the
        number of evaluations."""
        p = self._parameters(mean, cov, topology)
        bound = self.model.max_speed
        start = np.clip(self._controls.get(topology, np.zeros(2 * self.model.layout.n_quads)), -bound, bound)
        best = [start, float(self.cost(start, p))]
        evaluations = [1]

        def value(u, _gradient):
            u = np.clip(u, -bound, bound)
            cost = float(self.cost(u, p))
            evaluations[0] += 1
            if cost < best[1]:
                best[:] = [u.copy(), cost]
            return cost

        optimiser = nlopt.opt(nlopt.LN_COBYLA, len(start))
        optimiser.set_lower_bounds(np.full(len(start), -bound))
        optimiser.set_upper_bounds(np.full(len(start), bound))
        optimiser.set_min_objective(value)
        optimiser.set_maxeval(max(1, self.settings.max_evaluations - 1))
        optimiser.set_initial_step(0.5 * bound)
        optimiser.set_xtol_abs(1e-4)  # m/s: scipy's COBYLA default final trust-region radius
        try:
            optimiser.optimize(start)
        except (nlopt.RoundoffLimited, RuntimeError):
            pass  # the best control evaluated so far stands
        return best[0], best[1], evaluations[0]

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        started = time.perf_counter()
        candidates = [self.topology] if self._hold > 0 else [self.topology, *neighbours(self.topology)]
        best = None
        evaluations = 0
        for topology in candidates:
            u, cost, nfev = self._optimise(mean, cov, topology)
            evaluations += nfev
            if best is None or cost < best[1]:
                best = (topology, cost, u)
        topology, cost, u = best
        if topology != self.topology:
            self.topology, self._hold = topology, self.settings.switch_delay
            self._controls = {}
        else:
            self._hold = max(0, self._hold - 1)
        self._controls[topology] = u
        self.topology_history.append(topology)
        n = self.model.layout.n_quads
        quads = np.asarray(mean, float)[self.model.layout.quads].reshape(n, 3)
        altitudes = level_altitudes(topology, n, self.settings)
        controls = np.empty((n, 3))
        controls[:, :2] = u.reshape(n, 2)
        controls[:, 2] = self.settings.altitude_gain * (altitudes - quads[:, 2])
        controls = self.model.clip_controls(controls)[None]
        # iterations: COBYLA cost evaluations over all topologies considered
        stats = PlanStats(PlanStatus.OK, evaluations, 0, (time.perf_counter() - started) * 1e3, cost)
        return Plan(controls, stats)
