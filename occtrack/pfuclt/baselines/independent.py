"""``independent``: one particle filter per robot for its own pose and the object, fused ad hoc.

Paper Section V-A (proof of concept): each robot r_n runs "a PF-based single-robot localization
and object tracking method", which "is also equivalent to a naive version of the PF-UCLT
Algorithm 1, i.e., with N = 1, O = 1 and without any sub-particle rearrangements". Here that
is literally a :class:`~occtrack.pfuclt.filter.PFUCLT` over the one-robot team ``(r_n,)`` with
``rearrange=False``, fed only r_n's own odometry and observations (so a robot that sees no
landmark drifts on odometry, and nothing of its teammates helps it).

The object position estimates ``rnO_t`` of the N filters are then fused (Section V-A):

- ``average``: ``1/N sum_n rnO_t``;
- ``weight-sum``: weighted by ``rnW_t = sum_m rnw_t^[m]``, the sum of robot r_n's particle
  weights (line 23, before normalisation);
- ``inverse-trace``: weighted by ``rnW_t = Tr(Sigma_t^{rn,o}^-1)`` of r_n's most recent object
  observation;
- ``best``: the estimate of the robot with the largest weight-sum ``rnW_t``, and
  ``best-inverse-trace``: the same with the inverse-trace weight (the paper's method 4 is "two
  separate methods, each using one of the above methods to calculate rnW_t").

Our choices where the paper is silent: a robot's ``rnW_t`` is the value at its latest iteration
in which it saw the object (a robot that sees nothing this step would otherwise get the maximal
unnormalised weight 1); robots that never saw the object get weight 0 in the weighted and
best methods (the average keeps every robot, as the paper's formula does). If no robot has seen
the object yet, every fusion falls back to the average. The weight-sum weights are compared in
logs (they underflow otherwise): ``w_n = exp(log W_n - max_k log W_k)``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from occtrack.pfuclt.choices import Fusion, parse_choice, values
from occtrack.pfuclt.dataset import Dataset
from occtrack.pfuclt.diagnostics import RunDiagnostics
from occtrack.pfuclt.estimator import StepInput, StepResult
from occtrack.pfuclt.filter import PFUCLT, FilterSettings
from occtrack.pfuclt.metrics import object_errors
from occtrack.pfuclt.stepping import run_stepper, start_time

FUSIONS = values(Fusion)
#: Fusions weighted by the robots' particle weight sums; the others use the inverse trace.
_WEIGHT_SUM_FUSIONS = (Fusion.WEIGHT_SUM, Fusion.BEST)
#: Fusions that take one robot's estimate instead of a weighted mean.
_BEST_FUSIONS = (Fusion.BEST, Fusion.BEST_INVERSE_TRACE)


def _single(meta, robot_id: int):
    """The dataset's meta restricted to the one-robot team (robot_id,)."""
    return dataclasses.replace(
        meta,
        robots=(robot_id,),
        odometry_noise={robot_id: meta.odometry_noise[robot_id]},
        initial_poses={robot_id: meta.initial_poses[robot_id]},
    )


def _own(inp: StepInput, robot_index: int) -> StepInput:
    """The rows of a step observed by one robot, that robot renumbered to robot index 0."""
    lm = inp.landmark_observer == robot_index
    ob = inp.object_observer == robot_index
    return StepInput(
        t=inp.t,
        odometry=[(0, d) for k, d in inp.odometry if k == robot_index],
        landmark_observer=np.zeros(int(lm.sum()), dtype=np.int64),
        landmark_id=inp.landmark_id[lm],
        landmark_z=inp.landmark_z[lm],
        landmark_cov=inp.landmark_cov[lm],
        object_observer=np.zeros(int(ob.sum()), dtype=np.int64),
        object_z=inp.object_z[ob],
        object_var=inp.object_var[ob],
    )


class IndependentPFs:
    """N single-robot filters stepped side by side; records what every fusion method needs (an Estimator)."""

    def __init__(
        self,
        meta,
        landmarks,
        settings: FilterSettings,
        rng: np.random.Generator,
        t0: float = 0.0,
        fusion: Fusion | str = Fusion.AVERAGE,
    ):
        fusion = parse_choice(Fusion, fusion, "fusion")
        if settings.rearrange:
            settings = dataclasses.replace(settings, rearrange=False)
        self.fusion = fusion
        # One child generator per robot: the filters are independent, as on separate robots.
        self.filters = [
            PFUCLT(_single(meta, robot_id), landmarks, settings, child, t0)
            for robot_id, child in zip(meta.robots, rng.spawn(len(meta.robots)), strict=True)
        ]
        N = len(self.filters)
        self.log_w = np.full(N, -np.inf)
        """Per robot: log of its mean unnormalised weight at its latest object sighting."""
        self.inv_trace = np.zeros(N)
        """Per robot: Tr(Sigma^-1) of its latest object observation (0: never seen)."""
        self.objects: list[np.ndarray] = []
        self.log_ws: list[np.ndarray] = []
        self.inv_traces: list[np.ndarray] = []

    def summary_diagnostics(self) -> dict:
        """The filters' diagnostics pooled (``summary.json["diagnostics"]``)."""
        merged = RunDiagnostics.merged([pf.diagnostics for pf in self.filters])
        ids = [pf.robot_ids[0] for pf in self.filters]
        return merged.summary(
            ids, sum(pf.object.resets for pf in self.filters), sum(pf.object.reacquisitions for pf in self.filters)
        )

    def step(self, inp: StepInput) -> StepResult:
        """Step every robot's filter with its own rows, then fuse their object estimates."""
        N = len(self.filters)
        robots, objects = np.empty((N, 3)), np.empty((N, 3))
        updated = False
        for n, pf in enumerate(self.filters):
            own = _own(inp, n)
            res = pf.step(own)
            robots[n], objects[n] = res.robots[0], res.object_position
            updated |= res.updated
            if len(own.object_observer):
                self.log_w[n] = pf.log_weight_mean
                # Information of the observation; several rows in one step: the last one.
                self.inv_trace[n] = float(np.sum(1.0 / own.object_var[-1]))
        self.objects.append(objects)
        self.log_ws.append(self.log_w.copy())
        self.inv_traces.append(self.inv_trace.copy())
        fused = fuse(objects[None], self.log_w[None], self.inv_trace[None], self.fusion)[0]
        return StepResult(inp.t, robots, fused, updated)


def fuse(objects: np.ndarray, log_w: np.ndarray, inv_trace: np.ndarray, method: Fusion | str) -> np.ndarray:
    """Fused object estimates (T, 3) from per-robot estimates ``objects`` (T, N, 3) (Section V-A).

    ``log_w`` (T, N) is log of each robot's weight sum (``-inf``: never saw the object) and
    ``inv_trace`` (T, N) its latest observation's Tr(Sigma^-1) (0: never saw it).
    """
    method = parse_choice(Fusion, method, "fusion")
    T, N, _ = objects.shape
    if method == Fusion.AVERAGE:
        return objects.mean(axis=1)
    if method in _WEIGHT_SUM_FUSIONS:
        finite = np.isfinite(log_w)
        top = np.where(finite, log_w, -np.inf).max(axis=1, keepdims=True)
        top = np.where(np.isfinite(top), top, 0.0)
        w = np.where(finite, np.exp(log_w - top), 0.0)
    else:
        w = np.asarray(inv_trace, dtype=float).copy()
    total = w.sum(axis=1)
    none = total <= 0.0
    w[none] = 1.0  # nobody saw it yet: fall back to the average
    if method in _BEST_FUSIONS:
        pick = np.argmax(w, axis=1)
        out = objects[np.arange(T), pick]
        out[none] = objects[none].mean(axis=1)
        return out
    return np.einsum("tn,tnk->tk", w, objects) / w.sum(axis=1, keepdims=True)


def run_independent(
    ds: Dataset, settings: FilterSettings, seed: int, fusion: Fusion | str = Fusion.AVERAGE, *, progress: bool = False
):
    """Run the N independent filters over ``ds``; the result's object position is fused with ``fusion``.

    ``result.info`` holds ``objects`` (T, N, 3), ``log_w`` and ``inv_trace`` (T, N), so every
    fusion can be recomputed with :func:`fuse` from one run (the experiments do so).
    """
    est = IndependentPFs(ds.meta, ds.landmark_xy(), settings, np.random.default_rng(seed), start_time(ds), fusion)
    result = run_stepper(ds, est, progress=progress, desc="independent")
    result.info.update(
        fusion=fusion,
        objects=np.asarray(est.objects).reshape(-1, len(ds.meta.robots), 3),
        log_w=np.asarray(est.log_ws),
        inv_trace=np.asarray(est.inv_traces),
    )
    return result


def independent_summary(ds_full: Dataset, result, fusion: Fusion | str) -> dict:
    """Summary keys of the ``independent`` method: the fusion used and every fusion's object error."""
    by = {}
    if ds_full.truth_object is not None:
        for f in FUSIONS:
            e = object_errors(
                ds_full, result.t, fuse(result.info["objects"], result.info["log_w"], result.info["inv_trace"], f)
            )
            by[f] = {
                "median_m": float(np.median(e)) if len(e) else None,
                "mean_m": float(np.mean(e)) if len(e) else None,
            }
    return {"fusion": fusion, "target_error_by_fusion": by}


def write_per_robot_objects(result, out) -> None:
    """``est_target_per_robot.csv``: t,robot,x,y,z,log_weight_sum,inverse_trace (re-fusable)."""
    objects, log_w, inv = result.info["objects"], result.info["log_w"], result.info["inv_trace"]
    T, N = objects.shape[:2]
    rows = np.column_stack(
        [
            np.repeat(result.t, N),
            np.tile(result.robot_ids, T),
            objects.reshape(T * N, 3),
            log_w.reshape(-1),
            inv.reshape(-1),
        ]
    )
    with open(out / "est_target_per_robot.csv", "w", encoding="utf-8", newline="\n") as fh:
        fh.write("t,robot,x,y,z,log_weight_sum,inverse_trace\n")
        np.savetxt(fh, rows, fmt=["%.10g", "%d"] + ["%.10g"] * 5, delimiter=",")
