"""The PF-UCLT estimator (Algorithm 1), one instance per robot running it.

Particle storage (Fig. 1, Eq. 7) is O(N M): robot sub-particles ``robots`` (M, N, 3) as
(x, y, theta), object sub-particles ``object_particles`` (M, 3) as (x, y, z) (and their
velocities, :class:`~occtrack.pfuclt.object_track.ObjectTrack`), and one weight per particle.
Row m of every array is particle m; column n of ``robots`` is robot index n (the paper's r_n;
``meta.robots[n]`` is its robot id). Rearranging sub-particles permutes rows of one column. It
implements the :class:`~occtrack.pfuclt.estimator.Estimator` protocol.

One call of :meth:`PFUCLT.step` is one filter iteration at one time stamp, with whatever
arrived for that time (the estimator never assumes all robots' data arrived):

1. lines 5-8: robots whose odometry arrived are predicted (Eq. 9, Property 1); the others are not
   moved at all. A robot whose odometry resumes after a gap longer than
   ``robot_lost_after`` first has its sub-particles spread by the distance it may have
   travelled meanwhile (our choice; the paper does not say);
2. line 9: object sub-particles follow the object motion model over the elapsed time (Eq. 9;
   constant velocity by default, :mod:`occtrack.pfuclt.object_track`);
3. if no observation arrived, the iteration ends here (predict only, weights unchanged);
4. lines 11-15: each robot's sub-particles are weighted by its own landmark observations
   (Eq. 13, Property 3), each through the outlier mixture of :mod:`occtrack.pfuclt.robust`, with
   the robot's stated variances times a factor learnt from its landmarks
   (:mod:`occtrack.pfuclt.noise_scale`, for a sensor worse than stated); a robot that saw no
   landmark keeps neutral weights. A robot whose best sub-particle explains
   most of its landmarks badly is lost (after a communication or vision failure, paper VI-B):
   part of its sub-particles is first redrawn from those observations
   (:mod:`occtrack.pfuclt.relocalise`, our choice; ``robot_recovery="none"`` turns it off);
5. lines 16-18: each robot's sub-particles are sorted by descending weight;
6. lines 19-22: object observations are gated (outliers left out, :mod:`occtrack.pfuclt.robust`);
   if some pass, object sub-particles are greedily swapped to maximise the product over the
   observing robots of the object likelihoods (Eq. 10, Property 4; ``object_likelihood="sum"``
   sums them, as the authors' code does), else this step is skipped. When an observation
   arrives after ``object_lost_after`` s without one that passed the gate (unseen, or lost), a
   fraction ``recovery_fraction`` of the object sub-particles is first redrawn around it;
7. lines 23-25: particle weights combine (Eq. 10's last line, Eq. 12), then normalise;
8. line 26: resampling (low-variance by default), then the estimate: mean of the resampled
   particles (the weighted mean of X_t, whose weights are then uniform), circular for theta.

With ``reuse_messages=True`` (the authors' code) a robot from which nothing arrived for this
time stamp has its latest observations used again, until a newer message replaces them.

With ``rearrange=False`` steps 5 and 6's swap are skipped and the object likelihood is taken
on the rows as they are: the standard joint particle filter of Section III-B (``naive``).
:attr:`PFUCLT.diagnostics` collects what ``summary.json["diagnostics"]`` reports.
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.choices import ObjectModel, RobotRecovery
from occtrack.pfuclt.diagnostics import RunDiagnostics
from occtrack.pfuclt.estimator import StepInput, StepResult
from occtrack.pfuclt.kernels import compiled
from occtrack.pfuclt.likelihood import (
    heading_trig,
    landmark_mahalanobis,
    landmark_terms,
    object_loglik_pairs,
    object_mahalanobis_pairs,
)
from occtrack.pfuclt.messages import MessageBuffer
from occtrack.pfuclt.motion import predict_robots, team_alphas, wrap_angle
from occtrack.pfuclt.noise_scale import NoiseScale
from occtrack.pfuclt.object_track import ObjectTrack
from occtrack.pfuclt.observation_inputs import landmark_inputs, object_inputs
from occtrack.pfuclt.rearrange import object_swap, sort_descending
from occtrack.pfuclt.relocalise import better_poses, reset_poses
from occtrack.pfuclt.resample import combine_weights, resample
from occtrack.pfuclt.robust import (
    OutlierModel,
    landmark_checks,
    object_gate,
    outliers_by_marginal,
    robust_loglik,
)
from occtrack.pfuclt.settings import FilterSettings


def particle_estimate(
    robots: np.ndarray, object_particles: np.ndarray, trig: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Poses (N, 3) and object position (3,): mean of equally weighted particles (robot
    sub-particles (M, N, 3), object sub-particles (M, 3)), circular mean for theta. One compiled
    call with numba (:mod:`occtrack.pfuclt.kernels`; ``trig``: :func:`heading_trig` of
    ``robots`` if already known), else :func:`particle_estimate_numpy`."""
    kernels = compiled()
    if kernels is None:
        return particle_estimate_numpy(robots, object_particles)
    robots = np.ascontiguousarray(robots, dtype=np.float64)
    trig = kernels.heading_trig(robots) if trig is None else trig
    return kernels.estimate(robots, trig, np.ascontiguousarray(object_particles, dtype=np.float64))


def particle_estimate_numpy(robots: np.ndarray, object_particles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`particle_estimate` in numpy."""
    M = robots.shape[0]
    est = np.add.reduce(robots, axis=0) / M  # np.mean's overhead is most of its cost here
    heading = robots[..., 2]
    est[:, 2] = np.arctan2(np.add.reduce(np.sin(heading), axis=0), np.add.reduce(np.cos(heading), axis=0))
    return est, np.add.reduce(object_particles, axis=0) / M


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
        self.outliers = OutlierModel(settings.outlier_probability, settings.outlier_range, settings.outlier_height)
        enabled = self.outliers.enabled  # the log odds are constants: computed once, not per iteration
        self._landmark_log_odds = self.outliers.landmark_log_odds() if enabled else np.inf
        self._object_log_odds = self.outliers.object_log_odds() if enabled else np.inf
        # Initial particle set drawn from the priors of meta.json.
        mean = np.asarray([meta.initial_poses[r] for r in self.robot_ids], dtype=float)
        self.robots = mean + np.asarray(meta.initial_pose_std) * rng.standard_normal((M, N, 3))
        """(M, N, 3) robot sub-particles (x m, y m, theta rad), world frame; column n is robot index n."""
        self.robots[..., 2] = wrap_angle(self.robots[..., 2])
        self.object = ObjectTrack(meta, settings, rng, t0)
        self.accel_std = self.object.accel_std
        self.t = float(t0)
        self.last_odometry = np.full(N, float(t0))
        self.log_weight_mean = 0.0
        """log of the mean unnormalised weight at the last full iteration (Section V-A's W / M)."""
        self.diagnostics = RunDiagnostics(N)
        self._messages = MessageBuffer()
        self._vouched = np.zeros(N, dtype=bool)
        """Robots whose landmark observations of this iteration agree with their sub-particles."""
        self.noise = NoiseScale(N, settings.noise_scale_rate, settings.noise_scale_max)
        """Per-robot factors on the stated observation variances (:mod:`occtrack.pfuclt.noise_scale`)."""
        self._suspect_count = np.zeros(N, dtype=np.int64)
        """Consecutive iterations with landmarks at which each robot was suspect of being lost."""
        self._column_cache: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}
        self.trig: np.ndarray | None = None
        """(M, N, 2) cosine and sine of ``robots``' headings within a full iteration, shared by the
        compiled kernels (:func:`~occtrack.pfuclt.likelihood.heading_trig`); ``None`` outside one."""

    @property
    def object_particles(self) -> np.ndarray:
        """(M, 3) object sub-particles (x, y, z), m, world frame."""
        return self.object.position

    @object_particles.setter
    def object_particles(self, value: np.ndarray) -> None:
        self.object.position = np.asarray(value, dtype=float)

    @property
    def resets(self) -> np.ndarray:
        """How many times each robot was re-localised from its landmarks."""
        return self.diagnostics.robot_resets

    @property
    def last_seen(self) -> float:
        """Time of the last iteration with an object observation that passed the gate, s."""
        return self.object.last_explained

    def summary_diagnostics(self) -> dict:
        """``summary.json["diagnostics"]`` of the run so far."""
        out = self.diagnostics.summary(self.robot_ids, self.object.resets, self.object.reacquisitions)
        out["noise_scale"] = {str(r): float(v) for r, v in zip(self.robot_ids, self.noise.scale, strict=True)}
        return out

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
        robots = [n for n, _ in odometry]
        if len(set(robots)) == len(robots):  # the usual case: one row per robot, one round
            rounds = [(robots, [d for _, d in odometry])]
        else:
            by_round: list[dict[int, np.ndarray]] = []
            for n, d in odometry:
                for r in by_round:
                    if n not in r:
                        r[n] = d
                        break
                else:
                    by_round.append({n: d})
            rounds = [(list(r), list(r.values())) for r in by_round]
        first = self._columns(rounds[0][0])[0]
        gaps = t - self.last_odometry[first]
        late = gaps > self.settings.robot_lost_after
        if late.any():
            for i in np.flatnonzero(late):
                self._spread_lost_robot(int(first[i]), float(gaps[i]))
        self.last_odometry[first] = t
        for ns, ds in rounds:
            idx, alphas = self._columns(ns)
            predict_robots(
                self.robots, idx, np.asarray(ds, dtype=float), alphas, self.settings.odometry_model, self.rng
            )

    def _columns(self, robots: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Robot indices ``robots`` as an array and their odometry alphas, kept for the next iteration
        (a team usually sends its odometry in the same order every time)."""
        key = tuple(robots)
        found = self._column_cache.get(key)
        if found is None:
            idx = np.asarray(robots, dtype=np.int64)
            found = self._column_cache[key] = (idx, self.alphas[idx])
        return found

    # ------------------------------------------------------------------ update

    def _redraw_object(self, inp: StepInput) -> None:
        """Recovery: redraw a fraction of object sub-particles around the new observation."""
        self.object.redraw(self.robots, inp)

    def _estimate(self, trig: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Poses (N, 3) and object position (3,) of the (equally weighted) particles."""
        return particle_estimate(self.robots, self.object.position, trig)

    def _trig(self) -> np.ndarray | None:
        """:func:`heading_trig` of the robot sub-particles for the compiled kernels, else ``None``."""
        return heading_trig(self.robots) if compiled() is not None else None

    def _landmark_weights(self, inp: StepInput) -> np.ndarray:
        """Lines 11-15 with the outlier mixture, after re-localising lost robots; (M, N) log weights."""
        s, N = self.settings, self.robots.shape[1]
        self._vouched = np.zeros(N, dtype=bool)
        if len(inp.landmark_observer) == 0:
            return np.zeros((self.robots.shape[0], N))
        observer, z = inp.landmark_observer, inp.landmark_z
        # Map positions, the stated noise times the learnt factor, the mixture's cuts.
        lm_xy, cov, cut = landmark_inputs(
            self._lm_ids,
            self._lm_xy,
            inp.landmark_id,
            observer,
            inp.landmark_cov,
            self.noise.scale,
            self._landmark_log_odds if self.outliers.enabled else None,
        )

        def weigh():
            self.trig = self._trig()
            return landmark_terms(self.robots, observer, lm_xy, z, cov, cut, self.trig)

        def check(d2, logw, h_mean, h_cov):
            return landmark_checks(
                d2, logw, h_mean, h_cov, observer, z, cov, self._landmark_log_odds, s.robot_lost_maha
            )

        d2, logw, h_mean, h_cov = weigh()
        landmark_nis, far, suspect = check(d2, logw, h_mean, h_cov)
        k = int(round(s.robot_recovery_fraction * self.robots.shape[0]))
        if s.robot_recovery == RobotRecovery.LANDMARKS and k:
            reset = False
            # A robot must be suspect at consecutive iterations with landmarks: a gross outlier
            # (independent in time) rarely is, a lost robot stays so.
            seen = np.bincount(observer, minlength=N) > 0
            self._suspect_count = np.where(seen, np.where(suspect, self._suspect_count + 1, 0), self._suspect_count)
            for n in np.flatnonzero(suspect & (self._suspect_count >= s.robot_lost_iterations)):
                obs = observer == n
                rows = self.rng.choice(self.robots.shape[0], size=k, replace=False)
                poses = reset_poses(
                    self.robots[rows, n, :], lm_xy[obs], z[obs], cov[obs], s.robot_recovery_heading_std, self.rng
                )
                cand_d2 = landmark_mahalanobis(
                    poses[:, None, :], np.zeros(int(obs.sum()), dtype=np.int64), lm_xy[obs], z[obs], cov[obs]
                )
                cand = (-0.5 * cand_d2 if cut is None else robust_loglik(cand_d2.T, cut[obs]).T).sum(axis=1)
                if better_poses(cand, float(logw[:, n].max()), s.robot_reset_margin):
                    self.robots[rows, n, :] = poses
                    self.diagnostics.robot_resets[n] += 1
                    self._suspect_count[n] = 0
                    reset = True
            if reset:
                d2, logw, h_mean, h_cov = weigh()
                landmark_nis, far, _ = check(d2, logw, h_mean, h_cov)
        # Diagnostics: an observation is an outlier when its likelihood, averaged over the
        # sub-particles, is below the outlier density (the mixture's posterior favours it).
        outlier = np.zeros(len(observer), dtype=bool)
        if cut is not None and far.any():
            outlier = far & outliers_by_marginal(d2.T, cut)
        self.diagnostics.landmarks(landmark_nis, outlier)
        self.noise.update(observer, landmark_nis)
        # A robot's pose is vouched for when most of its landmark observations agree with it.
        inliers = np.bincount(observer, weights=~outlier, minlength=N)
        self._vouched = (inliers >= 1) & (inliers > np.bincount(observer, weights=outlier, minlength=N))
        return logw

    def _object_step(self, inp: StepInput, t: float) -> np.ndarray | float:
        """Lines 19-22 with the outlier gate; line 22's log weights (M,), or 0 if every observation is gated.

        An observation whose marginal likelihood is below the outlier density disagrees with the
        belief: it is a gross outlier, the object is lost, or its observer is. It is gated out
        (an outlier) when its observer's landmarks vouch for its pose. Otherwise it may correct
        that robot (cooperative localisation, paper V-A) and enters line 22 through the mixture;
        it enters the swap of lines 19-21 only if no observation agreed with the belief.
        """
        s, obj = self.settings, self.object
        if obj.needs_redraw(t):
            self._redraw_object(inp)
        observer, z = inp.object_observer, inp.object_z
        var, cut = object_inputs(
            observer, inp.object_var, self.noise.scale, self._object_log_odds if self.outliers.enabled else None
        )
        trig = self.trig
        far, d2 = object_gate(self.robots, obj.position, observer, z, var, self._object_log_odds, trig)
        disagree = far
        if far.any():
            disagree = far & outliers_by_marginal(
                object_mahalanobis_pairs(self.robots, obj.position, observer, z, var), cut
            )
        gated = disagree & self._vouched[observer]
        self.diagnostics.object(d2, gated)
        explained = not disagree.all()
        obj.observed(t, explained)
        used = ~gated
        if not used.any():
            return 0.0
        if s.rearrange:
            swap = ~disagree if explained else used
            obj.permute(
                object_swap(self.robots, obj.position, observer[swap], z[swap], var[swap], s.object_likelihood, trig)
            )  # lines 19-21
        cut = None if cut is None else cut[used]
        return object_loglik_pairs(
            self.robots, obj.position, observer[used], z[used], var[used], s.object_likelihood, cut, trig
        )  # line 22

    def step(self, inp: StepInput) -> StepResult:
        """One iteration of Algorithm 1 at time ``inp.t`` with what arrived for it."""
        t = float(inp.t)
        self.object.predict(self.t, t - self.t)
        self.t = t
        self._predict_robots(t, inp.odometry)
        if self.settings.reuse_messages:
            inp = self._messages.fill(inp)
        if not inp.has_observations:
            est, object_estimate = self._estimate()
            return StepResult(t, est, object_estimate, False)

        s = self.settings
        self.trig = None
        logw = self._landmark_weights(inp)  # lines 11-15
        if s.rearrange:
            self.robots, logw, order = sort_descending(self.robots, logw)  # lines 16-18
            if self.trig is not None:
                self.trig = self.trig[order, np.arange(order.shape[1])]
        if self.trig is None:
            self.trig = self._trig()
        seen = len(inp.object_observer) > 0
        logw_object = self._object_step(inp, t) if seen else 0.0  # lines 19-22
        # Lines 23-26. The log of the mean unnormalised particle weight (the weights before it were
        # uniform after the previous resampling) is the "sum of weights" W of paper Section V-A, fusion 2.
        w, self.log_weight_mean, ess = combine_weights(logw, logw_object)
        self.diagnostics.effective_sample_size(ess)
        idx = resample(w, self.rng, s.resampling)  # line 26
        self.robots = self.robots[idx]
        trig = None if self.trig is None else self.trig[idx]
        self.trig = None  # the next prediction moves the robots
        self.object.permute(idx)
        self.object.regularise(idx)
        est, object_estimate = self._estimate(trig)
        if seen and self.object.last_explained == t and self.object.model == ObjectModel.REGRESSED_VELOCITY:
            self.object.regressor.add(t, object_estimate)
        return StepResult(t, est, object_estimate, True)
