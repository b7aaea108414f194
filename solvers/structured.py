"""Eq. 6 and its exact gradient over an active set of measurements (issue 12: pruning, structure).

The same objective as :class:`solvers.problem.PlanningProblem` (``belief_space_cost`` of
:mod:`occtrack.objective`), evaluated in three parts that each keep their structure:

1. the planned means, linear in the controls (``mean_k = A mean_{k-1} + B u_{k-1}``);
2. the information weight of every *active* measurement at every step and its gradient, by
   the mapped SX kernels of :mod:`solvers.sensing_kernels` (all steps in one call per
   occluder-slot group); the weights' adjoints times those gradients are scattered back onto
   the positions;
3. the covariance recursion and its low-rank adjoint in LAPACK (:mod:`solvers.covariance_adjoint`).

With :func:`solvers.pruning.full_active_set` the value equals the full problem's up to
rounding (``tests/test_pruning.py``); with a pruned set, measurements and occluders left out
cost nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from occtrack.objective import guard_margin_of
from solvers.covariance_adjoint import InformationPattern, Recursion, numba_module, structured_numba
from solvers.problem import ProblemSpec
from solvers.pruning import ActiveSet, measurement_rows
from solvers.sensing_kernels import (
    PAD_HEIGHT,
    MappedKernel,
    capacity,
    group_by_slots,
    mapped_kernel,
    measurement_specs,
)


@dataclass(frozen=True)
class _Group:
    """Active measurements sharing one occluder-slot count, over all ``h`` steps."""

    rows: np.ndarray  # positions in the active set
    slots: int
    cameras: np.ndarray  # (h g,) rows of the flattened position table
    bodies: np.ndarray  # (h g,)
    occluders: np.ndarray  # (h g, slots); padding slots point at the padding occluder
    margins: np.ndarray  # (h g,) the target margin for target measurements, 0 otherwise
    kernel: MappedKernel
    inputs: tuple  # the kernel's input views (camera, body, occluders, margin)


class StructuredProblem:
    """Cost and gradient of Eq. 6 for one belief and one :class:`ActiveSet` (see the module doc)."""

    def __init__(
        self, spec: ProblemSpec, mean, cov, slope: float, margin: float, active: ActiveSet, compiled: bool = True
    ) -> None:
        self.spec, self.active = spec, active
        model = spec.model
        layout = model.layout
        n, h = layout.n_quads, spec.horizon
        self.n, self.dim, self.h = n, layout.dim, h
        self.mean0, self.cov0 = np.asarray(mean, float).ravel(), np.asarray(cov, float)
        self.slope = float(slope)
        self.n_controls = 3 * n * h
        t = layout.target.start
        self.target_rows = np.array([t, t + 1])
        cameras, bodies = measurement_rows(model)
        kept = active.measurements
        self.pattern = InformationPattern.of(model, kept)
        self._recursion = Recursion(model, self.cov0, self.pattern, self.target_rows, spec.weights.alpha)
        # Position table per step: quadrotors 0..n-1, target n, global camera n+1, padding n+2.
        self.table_rows = n + 3
        self.table = np.zeros((h, self.table_rows, 3))
        self.table[:, n + 1] = model.global_camera
        self.table[:, n + 2, 2] = PAD_HEIGHT
        offsets = (np.arange(h) * self.table_rows)[:, None]
        self._offsets = offsets
        counts = np.array([len(o) for o in active.occluders], dtype=int)
        self.groups: list[_Group] = []
        self.guard_groups: list[_Group] = []
        target = bodies[kept] == n
        self._build_groups(np.arange(len(kept)), counts, np.where(target, float(margin), 0.0), compiled, False)
        # The guard term (occtrack.objective.guard_miss): the quadrotor cameras' target
        # measurements again, with the guard's margin, their availability only. A pruned one has
        # an availability below the pruning threshold (planner.prepare prunes with the smaller of
        # the two margins), so it counts as 1 - delta = 1; its kept occluders are exact for any margin.
        self.guard_margin = 0.0
        if spec.weights.guard:
            self.guard_margin = float(guard_margin_of(model, self.mean0, spec.weights.guard_time))
            guarded = np.flatnonzero(target & (cameras[kept] < n))
            through_shadows = spec.guard_occlusions
            guard_counts = counts if through_shadows else np.zeros_like(counts)  # frusta: no occluder slots
            self._build_groups(
                guarded, guard_counts, np.full(len(kept), self.guard_margin), compiled, True, through_shadows
            )
        # Where each kernel output's adjoint goes in the flattened position table (row, axis).
        rows_of = [np.concatenate([g.cameras, g.bodies, g.occluders.ravel()]) for g in self.groups]
        rows_all = np.concatenate(rows_of) if rows_of else np.zeros(0, int)
        self._scatter = (3 * rows_all[:, None] + np.arange(3)[None, :]).ravel()
        # The adjoint contributions are written into one buffer, in the order of _scatter.
        self._values = np.empty(len(self._scatter))
        self._value_views = []
        start = 0
        for g in self.groups:
            count = len(g.cameras)
            sizes = (3 * count, 3 * count, 3 * count * g.slots)
            views = []
            for size, shape in zip(sizes, ((count, 3), (count, 3), (count, g.slots, 3)), strict=True):
                views.append(self._values[start : start + size].reshape(shape))
                start += size
            self._value_views.append(views)
        first, second = np.triu_indices(n, 1)
        self._pairs = (first, second)
        # Incidence of the pairs: the collision gradient is one product with it.
        self._incidence = np.zeros((len(first), n))
        self._incidence[np.arange(len(first)), first] = 1.0
        self._incidence[np.arange(len(first)), second] = -1.0

    def _build_groups(
        self, members, counts, margins, compiled: bool, guard: bool, occlusions: bool | None = None
    ) -> None:
        """Kernel groups over the active measurements ``members`` (positions in the active set):
        one per camera model and occluder-slot count; ``guard``: availability kernels, into
        :attr:`guard_groups`; ``occlusions`` (default the spec's): with the static occluders."""
        model, active, n, h = self.spec.model, self.active, self.n, self.h
        cameras, bodies = measurement_rows(model)
        kept = active.measurements
        offsets = self._offsets
        specs, spec_of = measurement_specs(model, self.spec.occlusions if occlusions is None else occlusions)
        spec_of = spec_of[kept]
        members = np.asarray(members, dtype=int)
        grouping = [
            (specs[s], slot, chosen[rows])
            for s in dict.fromkeys(spec_of[members].tolist())
            for chosen in [members[spec_of[members] == s]]
            for slot, rows in group_by_slots(counts[chosen], h, compiled)
        ]
        groups = self.guard_groups if guard else self.groups
        for kernel_spec, slot, rows in grouping:
            occ = np.full((len(rows), slot), n + 2, dtype=int)
            lengths = counts[rows]
            if lengths.any():  # fill each row's first len(occluders) slots, all at once
                filled = np.arange(slot)[None, :] < lengths[:, None]
                occ[filled] = np.concatenate([active.occluders[r] for r in rows])
            size = capacity(h * len(rows))
            kernel = mapped_kernel(kernel_spec, slot, size, compiled, guard)
            if any(g.kernel is kernel for g in self.groups + self.guard_groups):  # outputs are views
                kernel = MappedKernel(kernel_spec, slot, size, compiled, guard)
            groups.append(
                _Group(
                    rows,
                    slot,
                    (offsets + cameras[kept[rows]][None]).ravel(),
                    (offsets + bodies[kept[rows]][None]).ravel(),
                    (offsets[:, :, None] + occ[None]).reshape(h * len(rows), slot),
                    np.tile(margins[rows], h),
                    kernel,
                    kernel.views(h * len(rows)),
                )
            )

    def means(self, w: np.ndarray) -> np.ndarray:
        """Planned means after each step, ``(h, dim)`` (Eq. 5d with ML observations)."""
        model = self.spec.model
        u = np.asarray(w, float).reshape(self.h, 3 * self.n)
        means = np.empty((self.h, self.dim))
        mean = self.mean0
        for k in range(self.h):
            mean = model.transition @ mean + model.control_matrix @ u[k]
            means[k] = mean
        return means

    def cost_and_gradient(self, w: np.ndarray) -> tuple[float, np.ndarray]:
        return self._evaluate(w, gradient=True)

    def cost(self, w: np.ndarray) -> float:
        return self._evaluate(w, gradient=False)[0]

    __call__ = cost

    def _evaluate(self, w: np.ndarray, gradient: bool):
        model, cfg, n, h = self.spec.model, self.spec.weights, self.n, self.h
        w = np.asarray(w, float).ravel()
        u = w.reshape(h, 3 * n)
        table = self.table
        glue = structured_numba()
        if glue is not None:
            glue.load_table(self.mean0, model.transition, model.control_matrix, u, table, n)
        else:
            means = self.means(w)
            table[:, :n] = means[:, : 3 * n].reshape(h, n, 3)
            table[:, n, :2] = means[:, 3 * n : 3 * n + 2]
        flat = table.reshape(-1, 3)
        weights = np.zeros((h, len(self.active.measurements)))
        partials = []
        for group in self.groups:
            count = len(group.cameras)
            _load_inputs(group, flat, glue)
            group.kernel.slope[0] = self.slope
            values, d_camera, d_body, d_occluders = group.kernel.evaluate(count)
            weights[:, group.rows] = values.reshape(h, len(group.rows))
            partials.append((group, d_camera, d_body, d_occluders))
        traces, seeds = self._recursion(weights, gradient)
        collision, collision_grad, altitude, altitude_grad = self._penalties(table[:, :n])
        effort = float(w @ w)
        total = float(cfg.alpha * traces.sum() + cfg.beta * collision + cfg.gamma * effort)
        if cfg.altitude:
            total += cfg.altitude * altitude
        guard_partials = []
        if self.guard_groups:
            missed, guard_partials = self._guard(flat, glue, gradient)
            total += cfg.guard * missed
        elif cfg.guard:  # every guarded measurement pruned: no camera near, 1 - delta = 1 each step
            total += cfg.guard * h
        if not gradient:
            return total, None
        if glue is not None:
            adjoint = np.zeros((h * self.table_rows, 3))
            for group, d_camera, d_body, d_occluders in partials:
                seed = np.ascontiguousarray(seeds[:, group.rows]).ravel()
                glue.scatter(adjoint, seed, group.cameras, group.bodies, group.occluders, d_camera, d_body, d_occluders)
            penalty = cfg.beta * collision_grad
            if cfg.altitude:
                penalty[:, :, 2] += cfg.altitude * altitude_grad
            for group, seed, d_camera, d_body, d_occluders in guard_partials:
                glue.scatter(adjoint, seed, group.cameras, group.bodies, group.occluders, d_camera, d_body, d_occluders)
            adjoint = adjoint.reshape(h, self.table_rows, 3)
            grad = glue.control_gradient(adjoint, n, penalty, model.transition, model.control_matrix, u, cfg.gamma)
            return total, grad
        for (group, d_camera, d_body, d_occluders), (v_camera, v_body, v_occluders) in zip(
            partials, self._value_views, strict=True
        ):
            seed = seeds[:, group.rows].ravel()
            np.multiply(d_camera, seed[:, None], out=v_camera)
            np.multiply(d_body, seed[:, None], out=v_body)
            np.multiply(d_occluders, seed[:, None, None], out=v_occluders)
        size = h * self.table_rows * 3
        adj = np.bincount(self._scatter, weights=self._values, minlength=size).reshape(h, self.table_rows, 3)
        adj[:, :n] += cfg.beta * collision_grad
        flat_adj = adj.reshape(-1, 3)
        for group, seed, d_camera, d_body, d_occluders in guard_partials:
            np.add.at(flat_adj, group.cameras, seed[:, None] * d_camera)
            np.add.at(flat_adj, group.bodies, seed[:, None] * d_body)
            np.add.at(flat_adj, group.occluders, seed[:, None, None] * d_occluders)
        if cfg.altitude:
            adj[:, :n, 2] += cfg.altitude * altitude_grad
        adj_means = np.zeros((h, self.dim))
        adj_means[:, : 3 * n] = adj[:, :n].reshape(h, -1)
        adj_means[:, 3 * n : 3 * n + 2] = adj[:, n, :2]
        grad = np.empty((h, 3 * n))
        carry = np.zeros(self.dim)
        for k in range(h - 1, -1, -1):
            carry = carry + adj_means[k]
            grad[k] = model.control_matrix.T @ carry + 2.0 * cfg.gamma * u[k]
            carry = model.transition.T @ carry
        return total, grad.ravel()

    def _guard(self, flat: np.ndarray, glue, gradient: bool) -> tuple[float, list]:
        """``sum_k prod_j (1 - delta_kj)`` over the guard groups' availabilities (``guard_miss``
        at every step) and, with ``gradient``, per group its seeds ``guard * d miss / d delta``
        with the kernels' gradients, for the scatter onto the positions."""
        h = self.h
        columns, outputs = [], []
        for group in self.guard_groups:
            count = len(group.cameras)
            _load_inputs(group, flat, glue)
            group.kernel.slope[0] = self.slope
            values, d_camera, d_body, d_occluders = group.kernel.evaluate(count)
            columns.append(values.reshape(h, len(group.rows)))
            outputs.append((d_camera, d_body, d_occluders))
        keep = 1.0 - np.concatenate(columns, axis=1)  # (h, guarded): 1 - delta
        missed = float(np.prod(keep, axis=1).sum())
        if not gradient:
            return missed, []
        # d/d delta_j of prod_i (1 - delta_i) = -prod_{i != j} (1 - delta_i), without dividing.
        before = np.cumprod(np.hstack([np.ones((h, 1)), keep[:, :-1]]), axis=1)
        after = np.cumprod(np.hstack([np.ones((h, 1)), keep[:, :0:-1]]), axis=1)[:, ::-1]
        seeds = -self.spec.weights.guard * before * after
        partials, start = [], 0
        for group, (d_camera, d_body, d_occluders) in zip(self.guard_groups, outputs, strict=True):
            width = len(group.rows)
            seed = np.ascontiguousarray(seeds[:, start : start + width]).ravel()
            partials.append((group, seed, d_camera, d_body, d_occluders))
            start += width
        return missed, partials

    def _penalties(self, quads: np.ndarray) -> tuple[float, np.ndarray, float, np.ndarray]:
        """Collision and altitude terms of Eq. 6 and their gradients at ``quads`` ``(h, n, 3)``."""
        model, cfg = self.spec.model, self.spec.weights
        compiled = numba_module()
        if compiled is not None:
            return compiled.collision_and_altitude(
                np.ascontiguousarray(quads), cfg.collision_distance_sq, model.min_altitude, model.max_altitude
            )
        collision, collision_grad = _collision(quads, self._pairs, self._incidence, cfg.collision_distance_sq)
        altitude, altitude_grad = _altitude(quads[..., 2], model.min_altitude, model.max_altitude)
        return collision, collision_grad, altitude, altitude_grad


def _collision(quads: np.ndarray, pairs, incidence: np.ndarray, d_max: float) -> tuple[float, np.ndarray]:
    """``sum_k sum_{i<j} max(d_max - |x_j - x_i|^2, 0)`` (Eq. 6) over ``quads`` ``(h, n, 3)``, and
    its gradient with respect to every position (``incidence``: +1 at ``i``, -1 at ``j`` per pair)."""
    first, second = pairs
    gaps = quads[:, second] - quads[:, first]  # x_j - x_i, (h, pairs, 3)
    d2 = np.einsum("kpa,kpa->kp", gaps, gaps)
    close = d2 < d_max
    total = float(np.sum(np.where(close, d_max - d2, 0.0)))
    # d/dx_i (d_max - |x_j - x_i|^2) = +2 (x_j - x_i), d/dx_j = -2 (x_j - x_i)
    contrib = np.where(close[..., None], 2.0 * gaps, 0.0)
    return total, np.einsum("pn,kpa->kna", incidence, contrib)


def _altitude(z: np.ndarray, floor: float, ceiling: float) -> tuple[float, np.ndarray]:
    """:func:`occtrack.objective.altitude_penalty` summed over the planned altitudes ``z``
    ``(h, n)`` (m), and its gradient with respect to them."""
    below = np.maximum(floor - z, 0.0)
    above = np.maximum(z - ceiling, 0.0) if np.isfinite(ceiling) else np.zeros_like(z)
    return float(np.sum(below * below) + np.sum(above * above)), 2.0 * (above - below)


def _load_inputs(group, flat: np.ndarray, glue) -> None:
    """Gather a group's camera, body and occluder positions from ``flat`` into its kernel's
    input buffers, and its margins: kernels are shared, so load everything before each call."""
    camera, body, occluders, margin = group.inputs
    if glue is not None:
        glue.gather(flat, group.cameras, group.bodies, group.occluders, camera, body, occluders)
    else:
        np.take(flat, group.cameras, axis=0, out=camera)
        np.take(flat, group.bodies, axis=0, out=body)
        np.take(flat, group.occluders, axis=0, out=occluders)
    margin[:] = group.margins
