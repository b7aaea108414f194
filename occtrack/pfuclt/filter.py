"""The PF-UCLT estimator (Algorithm 1), one instance per robot running it.

Particle storage (Fig. 1, Eq. 7) is O(N M): robot sub-particles ``robots`` (M, N, 3) as
(x, y, theta), object sub-particles ``object_particles`` (M, 3) as (x, y, z), and one weight per
particle. Row m of every array is particle m; column n of ``robots`` is robot index n (the
paper's r_n; ``meta.robots[n]`` is its robot id). Rearranging sub-particles permutes rows of one
column. It implements the :class:`~occtrack.pfuclt.estimator.Estimator` protocol.

One call of :meth:`PFUCLT.step` is one filter iteration at one time stamp, with whatever
arrived for that time (the estimator never assumes all robots' data arrived):

1. lines 5-8: robots whose odometry arrived are predicted (Eq. 9, Property 1); the others are not
   moved at all. A robot whose odometry resumes after a gap longer than
   ``robot_lost_after`` first has its sub-particles spread by the distance it may have
   travelled meanwhile (our choice; the paper does not say);
2. line 9: object sub-particles follow the object motion model over the elapsed time (Eq. 9);
3. if no observation arrived, the iteration ends here (predict only, weights unchanged);
4. lines 11-15: each robot's sub-particles are weighted by its own landmark observations
   (Eq. 13, Property 3); a robot that saw no landmark keeps neutral weights. A robot whose best
   sub-particle explains its landmarks badly is lost (after a communication or vision failure,
   paper VI-B): part of its sub-particles is first redrawn from those observations
   (:mod:`occtrack.pfuclt.relocalise`, our choice; ``robot_recovery="none"`` turns it off);
5. lines 16-18: each robot's sub-particles are sorted by descending weight;
6. lines 19-22: if some robot sees the object, object sub-particles are greedily swapped to
   maximise the product over the observing robots of the object likelihoods (Eq. 10,
   Property 4; ``object_likelihood="sum"`` sums them, as the authors' code does); if nobody
   sees it this step is skipped. When the object is seen again after
   ``object_lost_after`` s unseen, a fraction ``recovery_fraction`` of the object
   sub-particles is first redrawn around the observation (see :func:`_redraw_object`);
7. lines 23-25: particle weights combine (Eq. 10's last line, Eq. 12), then normalise;
8. line 26: resampling (low-variance by default), then the estimate: mean of the resampled
   particles (the weighted mean of X_t, whose weights are then uniform), circular for theta.

With ``reuse_messages=True`` (the authors' code) a robot from which nothing arrived for this
time stamp has its latest observations used again, until a newer message replaces them.

With ``rearrange=False`` steps 5 and 6 are skipped and the object likelihood is taken on the
rows as they are: the standard joint particle filter of Section III-B (the ``naive`` baseline).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from occtrack.pfuclt.choices import (
    ObjectModel,
    ObjectRecovery,
    RobotRecovery,
)
from occtrack.pfuclt.estimator import StepInput, StepResult
from occtrack.pfuclt.likelihood import landmark_loglik, object_loglik_matrix, object_loglik_pairs
from occtrack.pfuclt.motion import VelocityRegressor, random_acceleration, sample_odometry, team_alphas, wrap_angle
from occtrack.pfuclt.rearrange import greedy_swap, sort_descending
from occtrack.pfuclt.relocalise import lost_robots, reset_poses
from occtrack.pfuclt.resample import resample
from occtrack.pfuclt.settings import FilterSettings  # noqa: F401  (re-exported for importers)


class PFUCLT:
    """PF-UCLT on one robot, over the team ``meta.robots`` and a landmark map (an Estimator)."""

    def __init__(
        self,
        meta,
        landmarks: dict[int, tuple[float, float]],
        settings: FilterSettings,
        rng: np.random.Generator,
        t0: float = 0.0,
    ):
        self.settings = settings
        self.rng = rng
        self.meta = meta
        self.robot_ids = tuple(meta.robots)
        N, M = len(self.robot_ids), settings.particles
        self.field = np.asarray(meta.field, dtype=float)
        ids = np.asarray(sorted(landmarks), dtype=np.int64)
        self._lm_ids = ids
        self._lm_xy = np.asarray([landmarks[i] for i in ids], dtype=float).reshape(-1, 2)
        self.alphas = team_alphas(meta, self.robot_ids, settings.odometry_model, settings.odometry_alphas)
        self.accel_std = meta.object_accel_std if settings.accel_std is None else float(settings.accel_std)
        # Initial particle set drawn from the priors of meta.json.
        mean = np.asarray([meta.initial_poses[r] for r in self.robot_ids], dtype=float)
        self.robots = mean + np.asarray(meta.initial_pose_std) * rng.standard_normal((M, N, 3))
        """(M, N, 3) robot sub-particles (x m, y m, theta rad), world frame; column n is robot index n."""
        self.robots[..., 2] = wrap_angle(self.robots[..., 2])
        self.object_particles = np.asarray(meta.initial_object) + np.asarray(
            meta.initial_object_std
        ) * rng.standard_normal((M, 3))
        """(M, 3) object sub-particles (x, y, z), m, world frame."""
        self.t = float(t0)
        self.last_odometry = np.full(N, float(t0))
        self.last_seen = float(t0)
        self.velocity = VelocityRegressor(settings.velocity_window, max_age=settings.object_lost_after)
        self.log_weight_mean = 0.0
        """log of the mean unnormalised weight at the last full iteration (Section V-A's W / M)."""
        self.resets = np.zeros(N, dtype=np.int64)
        """How many times each robot was re-localised from its landmarks."""
        self._messages: dict[int, tuple] = {}
        """Latest observations per robot index, for ``reuse_messages``."""

    # ------------------------------------------------------------------ prediction

    def _spread_lost_robot(self, robot_index: int, gap: float) -> None:
        """Spread a robot's sub-particles by how far it may have moved during ``gap`` s unheard."""
        s = self.settings
        M = self.robots.shape[0]
        sub = self.robots[:, robot_index, :]
        sub[:, :2] += (s.robot_max_speed * gap) * self.rng.standard_normal((M, 2))
        sub[:, 0] = np.clip(sub[:, 0], self.field[0], self.field[1])
        sub[:, 1] = np.clip(sub[:, 1], self.field[2], self.field[3])
        turn = s.robot_max_turn_rate * gap
        if turn >= np.pi:
            sub[:, 2] = self.rng.uniform(-np.pi, np.pi, M)
        else:
            sub[:, 2] = wrap_angle(sub[:, 2] + turn * self.rng.standard_normal(M))

    def _predict_robots(self, t: float, odometry: list[tuple[int, np.ndarray]]) -> None:
        """Lines 5-8 (Eq. 9) for the robots whose odometry arrived; several rows per robot apply in order.

        ``odometry`` holds (robot index n, increment) pairs; round j applies every robot's j-th row.
        """
        if not odometry:
            return
        rounds: list[dict[int, np.ndarray]] = []
        for n, d in odometry:
            for r in rounds:
                if n not in r:
                    r[n] = d
                    break
            else:
                rounds.append({n: d})
        for n in rounds[0]:
            gap = t - self.last_odometry[n]
            if gap > self.settings.robot_lost_after:
                self._spread_lost_robot(n, gap)
            self.last_odometry[n] = t
        for r in rounds:
            idx = np.fromiter(r, dtype=np.int64, count=len(r))
            d = np.asarray([r[n] for n in r], dtype=float)
            self.robots[:, idx, :] = sample_odometry(
                self.robots[:, idx, :], d, self.alphas[idx], self.settings.odometry_model, self.rng
            )

    def _predict_object(self, dt: float) -> None:
        """Line 9 (Eq. 9's last line): the user-chosen object motion model over ``dt`` s."""
        if dt <= 0.0:
            return
        velocity = None
        if self.settings.object_model == ObjectModel.CONSTANT_VELOCITY:
            velocity = self.velocity.velocity(self.t)
        self.object_particles = random_acceleration(self.object_particles, dt, self.accel_std, self.rng, velocity)

    # ------------------------------------------------------------------ update

    def _landmark_xy(self, landmark_id: np.ndarray) -> np.ndarray:
        """Map positions (K, 2) of the landmarks with ids ``landmark_id`` (K,)."""
        pos = np.searchsorted(self._lm_ids, landmark_id)
        pos = np.minimum(pos, len(self._lm_ids) - 1)
        if len(landmark_id) and (len(self._lm_ids) == 0 or np.any(self._lm_ids[pos] != landmark_id)):
            raise ValueError("landmark observation of a landmark that is not in the map")
        return self._lm_xy[pos]

    def _redraw_object(self, inp: StepInput) -> None:
        """Recovery: redraw a fraction of object sub-particles around the new observation.

        Each redrawn row m takes one observing robot at random and places the object where that
        row's robot sub-particle says the observation is (so robot uncertainty carries over),
        plus the observation noise (``gaussian``) or a uniform box (``box``, authors' code).
        """
        s = self.settings
        M = self.object_particles.shape[0]
        k = int(round(s.recovery_fraction * M))
        if k == 0:
            return
        rows = self.rng.choice(M, size=k, replace=False)
        pick = self.rng.integers(len(inp.object_observer), size=k)
        n = inp.object_observer[pick]
        pose = self.robots[rows, n, :]
        z = inp.object_z[pick].copy()
        if s.recovery == ObjectRecovery.GAUSSIAN:
            z += np.sqrt(inp.object_var[pick]) * self.rng.standard_normal((k, 3))
        c, si = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        world = np.column_stack(
            [pose[:, 0] + c * z[:, 0] - si * z[:, 1], pose[:, 1] + si * z[:, 0] + c * z[:, 1], z[:, 2]]
        )
        if s.recovery == ObjectRecovery.BOX:
            world += self.rng.uniform(-s.recovery_box, s.recovery_box, (k, 3))
        self.object_particles[rows] = world

    def _estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Poses (N, 3) and object position (3,): mean of the (equally weighted) particles,
        circular mean for theta."""
        est = self.robots.mean(axis=0)
        est[:, 2] = np.arctan2(np.sin(self.robots[..., 2]).mean(axis=0), np.cos(self.robots[..., 2]).mean(axis=0))
        return est, self.object_particles.mean(axis=0)

    def _reuse_messages(self, inp: StepInput) -> StepInput:
        """Authors' code: robots heard from now replace their buffered observations; the
        buffered observations of the robots not heard from are used again."""
        heard = {n for n, _ in inp.odometry} | set(inp.landmark_observer.tolist()) | set(inp.object_observer.tolist())
        for n in heard:
            lm, ob = inp.landmark_observer == n, inp.object_observer == n
            self._messages[n] = (
                inp.landmark_id[lm],
                inp.landmark_z[lm],
                inp.landmark_cov[lm],
                inp.object_z[ob],
                inp.object_var[ob],
            )
        stale = [n for n in sorted(self._messages) if n not in heard]
        if not inp.has_observations or not stale:
            return inp
        parts = [(n, *self._messages[n]) for n in stale]
        cat = np.concatenate
        return replace(
            inp,
            landmark_observer=cat([inp.landmark_observer] + [np.full(len(p[1]), p[0], dtype=np.int64) for p in parts]),
            landmark_id=cat([inp.landmark_id] + [p[1] for p in parts]),
            landmark_z=cat([inp.landmark_z] + [p[2] for p in parts]),
            landmark_cov=cat([inp.landmark_cov] + [p[3] for p in parts]),
            object_observer=cat([inp.object_observer] + [np.full(len(p[4]), p[0], dtype=np.int64) for p in parts]),
            object_z=cat([inp.object_z] + [p[4] for p in parts]),
            object_var=cat([inp.object_var] + [p[5] for p in parts]),
        )

    def _relocalise(self, inp: StepInput, lm_xy: np.ndarray, logw: np.ndarray) -> np.ndarray:
        """Sensor resetting of lost robots (:mod:`occtrack.pfuclt.relocalise`); returns line 13's weights."""
        s = self.settings
        lost = lost_robots(logw, inp.landmark_observer, s.robot_lost_maha)
        k = int(round(s.robot_recovery_fraction * self.robots.shape[0]))
        if len(lost) == 0 or k == 0:
            return logw
        for n in lost:
            obs = inp.landmark_observer == n
            rows = self.rng.choice(self.robots.shape[0], size=k, replace=False)
            self.robots[rows, n, :] = reset_poses(
                self.robots[rows, n, :],
                lm_xy[obs],
                inp.landmark_z[obs],
                inp.landmark_cov[obs],
                s.robot_recovery_heading_std,
                self.rng,
            )
            self.resets[n] += 1
        return landmark_loglik(self.robots, inp.landmark_observer, lm_xy, inp.landmark_z, inp.landmark_cov)

    def step(self, inp: StepInput) -> StepResult:
        """One iteration of Algorithm 1 at time ``inp.t`` with what arrived for it."""
        t = float(inp.t)
        dt = t - self.t
        self._predict_object(dt)
        self.t = t
        self._predict_robots(t, inp.odometry)
        if self.settings.reuse_messages:
            inp = self._reuse_messages(inp)
        if not inp.has_observations:
            est, object_estimate = self._estimate()
            return StepResult(t, est, object_estimate, False)

        s = self.settings
        lm_xy = self._landmark_xy(inp.landmark_id)
        logw = landmark_loglik(
            self.robots, inp.landmark_observer, lm_xy, inp.landmark_z, inp.landmark_cov
        )  # lines 11-15
        if s.robot_recovery == RobotRecovery.LANDMARKS and len(inp.landmark_observer):
            logw = self._relocalise(inp, lm_xy, logw)
        seen = len(inp.object_observer) > 0
        if s.rearrange:
            self.robots, logw, _ = sort_descending(self.robots, logw)  # lines 16-18
            if seen:
                if t - self.last_seen > s.object_lost_after:
                    self._redraw_object(inp)
                ll = object_loglik_matrix(
                    self.robots,
                    self.object_particles,
                    inp.object_observer,
                    inp.object_z,
                    inp.object_var,
                    s.object_likelihood,
                )
                perm = greedy_swap(ll)  # lines 19-21
                self.object_particles = self.object_particles[perm]
                logw_object = ll[np.arange(len(perm)), perm]  # line 22
            else:
                logw_object = 0.0
        else:
            if seen and t - self.last_seen > s.object_lost_after:
                self._redraw_object(inp)
            logw_object = (
                object_loglik_pairs(
                    self.robots,
                    self.object_particles,
                    inp.object_observer,
                    inp.object_z,
                    inp.object_var,
                    s.object_likelihood,
                )
                if seen
                else 0.0
            )
        logwbar = logw_object + logw.sum(axis=1)  # line 23
        top = logwbar.max()
        w = np.exp(logwbar - top)
        # log of the mean unnormalised particle weight (the weights before it were uniform after
        # the previous resampling): the "sum of weights" W of paper Section V-A, fusion 2.
        self.log_weight_mean = float(top + np.log(w.mean()))
        w /= w.sum()  # line 25
        idx = resample(w, self.rng, self.settings.resampling)  # line 26
        self.robots = self.robots[idx]
        self.object_particles = self.object_particles[idx]
        est, object_estimate = self._estimate()
        if seen:
            self.last_seen = t
            self.velocity.add(t, object_estimate)
        return StepResult(t, est, object_estimate, True)
