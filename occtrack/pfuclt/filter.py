"""The PF-UCLT estimator (Algorithm 1), one instance per robot running it.

Particle storage (Fig. 1) is O(N M): robot sub-particles ``robots`` (M, N, 3) as
(x, y, theta), object sub-particles ``obj`` (M, 3) as (x, y, z), and one weight per particle.
Row m of every array is particle m; rearranging sub-particles permutes rows of one column.

One call of :meth:`PFUCLT.step` is one filter iteration at one time stamp, with whatever
arrived for that time (the estimator never assumes all robots' data arrived):

1. lines 5-8: robots whose odometry arrived are predicted (Property 1); the others are not
   moved at all. A robot whose odometry resumes after a gap longer than
   ``robot_lost_after`` first has its sub-particles spread by the distance it may have
   travelled meanwhile (our choice; the paper does not say);
2. line 9: object sub-particles follow the object motion model over the elapsed time;
3. if no observation arrived, the iteration ends here (predict only, weights unchanged);
4. lines 11-15: each robot's sub-particles are weighted by its own landmark observations
   (Property 3); a robot that saw no landmark keeps neutral weights. A robot whose best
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
7. line 23-25: particle weights combine, then normalise;
8. line 26: resampling (low-variance by default), then the estimate: mean of the resampled
   particles (the weighted mean of X_t, whose weights are then uniform), circular for theta.

With ``reuse_messages=True`` (the authors' code) a robot from which nothing arrived for this
time stamp has its latest observations used again, until a newer message replaces them.

With ``rearrange=False`` steps 5 and 6 are skipped and the object likelihood is taken on the
rows as they are: the standard joint particle filter of Section III-B (the ``naive`` baseline).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from occtrack.pfuclt.likelihood import (OBJECT_LIKELIHOODS, landmark_loglik, object_loglik_matrix,
                                        object_loglik_pairs)
from occtrack.pfuclt.motion import (OBJECT_MODELS, ODOMETRY_MODELS, VelocityRegressor, random_acceleration,
                                    sample_odometry, wrap_angle)
from occtrack.pfuclt.rearrange import greedy_swap, sort_descending
from occtrack.pfuclt.relocalise import lost_robots, reset_poses
from occtrack.pfuclt.resample import RESAMPLERS, resample

RECOVERY_MODES = ("gaussian", "box")
ROBOT_RECOVERY_MODES = ("landmarks", "none")


@dataclass(frozen=True)
class FilterSettings:
    """Settings of one PF-UCLT instance (SI units)."""

    particles: int = 250
    """M, number of particles (the paper: 250 in simulation, 200 on real data)."""
    odometry_model: str = "variance"
    """``variance`` (Table 5.6, the dataset's alphas) or ``linear-std`` (the authors' code)."""
    odometry_alphas: tuple[float, float, float, float] | None = None
    """Alphas for every robot instead of meta.json's; required meaning depends on the model.
    ``None`` with ``linear-std`` uses the authors' (0.015, 0.1, 0.5, 0.001)."""
    object_model: str = "random-acceleration"
    """``random-acceleration`` (paper V) or ``constant-velocity`` (paper VI, regression)."""
    accel_std: float | None = None
    """Object random acceleration std per axis, m/s^2; ``None`` uses meta.json's."""
    velocity_window: int = 10
    """Number of recent object estimates in the velocity regression (constant-velocity)."""
    resampling: str = "low-variance"
    """``low-variance`` (paper's suggestion), ``multinomial``, or ``keep-best-half`` (authors'
    code: the best half of the rows is kept as is, the other half drawn multinomially)."""
    object_likelihood: str = "product"
    """``product`` over the observing robots (Eq. 10, the paper) or ``sum`` (authors' code)."""
    reuse_messages: bool = False
    """Reuse a robot's latest observations while nothing newer arrived (authors' code)."""
    rearrange: bool = True
    """Sort and swap sub-particles (PF-UCLT); ``False`` gives the naive joint PF."""
    object_lost_after: float = 0.5
    """Unseen time, s, after which a new object observation triggers the recovery redraw."""
    recovery_fraction: float = 0.5
    """Fraction of object sub-particles redrawn on recovery (the authors' code: half)."""
    recovery: str = "gaussian"
    """Redraw ``gaussian`` with the observation's covariance, or in a ``box`` (authors' code)."""
    recovery_box: float = 1.0
    """Half-width, m, of the ``box`` recovery around the observation."""
    robot_lost_after: float = 1.0
    """Odometry gap, s, after which a returning robot's sub-particles are spread."""
    robot_max_speed: float = 0.5
    """Assumed top speed, m/s, for that spread (std = speed x gap)."""
    robot_max_turn_rate: float = 1.0
    """Assumed top turn rate, rad/s, for that spread."""
    robot_recovery: str = "landmarks"
    """``landmarks``: redraw part of a lost robot's sub-particles from its landmark
    observations (sensor resetting, our choice for paper VI-B's recovery); ``none``: off."""
    robot_lost_maha: float = 13.8
    """A robot is lost when its best sub-particle's Mahalanobis distance squared per landmark
    observation exceeds this (13.8: the chi-square 99.9 % point with 2 degrees of freedom)."""
    robot_recovery_fraction: float = 0.5
    """Fraction of a lost robot's sub-particles redrawn (as for the object: half)."""
    robot_recovery_heading_std: float = 0.05
    """Heading noise, rad, of a reset from a single landmark (which keeps each row's heading)."""

    def __post_init__(self):
        if self.particles < 1:
            raise ValueError("particles must be >= 1")
        for value, allowed, what in ((self.odometry_model, ODOMETRY_MODELS, "odometry model"),
                                     (self.object_model, OBJECT_MODELS, "object model"),
                                     (self.resampling, RESAMPLERS, "resampling"),
                                     (self.recovery, RECOVERY_MODES, "recovery"),
                                     (self.robot_recovery, ROBOT_RECOVERY_MODES, "robot recovery"),
                                     (self.object_likelihood, OBJECT_LIKELIHOODS, "object likelihood")):
            if value not in allowed:
                raise ValueError(f"unknown {what} {value!r}; choose one of {allowed}")
        for name in ("recovery_fraction", "robot_recovery_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not self.robot_lost_maha > 0.0:
            raise ValueError(f"robot_lost_maha must be positive, got {self.robot_lost_maha}")


AUTHORS_LINEAR_STD_ALPHAS = (0.015, 0.1, 0.5, 0.001)


@dataclass
class StepInput:
    """Everything that arrived for one time stamp, as robot *indices* into ``meta.robots``."""

    t: float
    odometry: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(robot index, body-frame increment (dx, dy, dtheta)) in arrival order."""
    lm_robot: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    lm_id: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    lm_z: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    lm_cov: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """Landmark observations: observer index, landmark id, (x, y) in robot frame, (var_x, var_y, cov_xy)."""
    tg_robot: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    tg_z: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    tg_var: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """Object observations: observer index, (x, y, z) in robot frame, (var_x, var_y, var_z)."""

    @property
    def has_observations(self) -> bool:
        return len(self.lm_robot) > 0 or len(self.tg_robot) > 0


@dataclass(frozen=True)
class StepResult:
    t: float
    robots: np.ndarray
    """(N, 3) estimated poses."""
    target: np.ndarray
    """(3,) estimated object position."""
    updated: bool
    """True when observations were processed (a full Algorithm 1 iteration)."""


class PFUCLT:
    """PF-UCLT on one robot, over the team ``meta.robots`` and a landmark map."""

    def __init__(self, meta, landmarks: dict[int, tuple[float, float]], settings: FilterSettings,
                 rng: np.random.Generator, t0: float = 0.0):
        self.settings = settings
        self.rng = rng
        self.meta = meta
        self.robot_ids = tuple(meta.robots)
        N, M = len(self.robot_ids), settings.particles
        self.field = np.asarray(meta.field, dtype=float)
        ids = np.asarray(sorted(landmarks), dtype=np.int64)
        self._lm_ids = ids
        self._lm_xy = np.asarray([landmarks[i] for i in ids], dtype=float).reshape(-1, 2)
        if settings.odometry_alphas is not None:
            alphas = np.tile(np.asarray(settings.odometry_alphas, dtype=float), (N, 1))
        elif settings.odometry_model == "linear-std":
            alphas = np.tile(np.asarray(AUTHORS_LINEAR_STD_ALPHAS), (N, 1))
        else:
            alphas = np.asarray([meta.odometry_noise[r] for r in self.robot_ids], dtype=float)
        self.alphas = alphas
        self.accel_std = meta.target_accel_std if settings.accel_std is None else float(settings.accel_std)
        # Initial particle set drawn from the priors of meta.json.
        mean = np.asarray([meta.initial_poses[r] for r in self.robot_ids], dtype=float)
        self.robots = mean + np.asarray(meta.initial_pose_std) * rng.standard_normal((M, N, 3))
        self.robots[..., 2] = wrap_angle(self.robots[..., 2])
        self.obj = np.asarray(meta.initial_target) + np.asarray(meta.initial_target_std) * rng.standard_normal((M, 3))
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

    def _spread_lost_robot(self, n: int, gap: float) -> None:
        """Spread robot n's sub-particles by how far it may have moved during ``gap`` s unheard."""
        s = self.settings
        M = self.robots.shape[0]
        sub = self.robots[:, n, :]
        sub[:, :2] += (s.robot_max_speed * gap) * self.rng.standard_normal((M, 2))
        sub[:, 0] = np.clip(sub[:, 0], self.field[0], self.field[1])
        sub[:, 1] = np.clip(sub[:, 1], self.field[2], self.field[3])
        turn = s.robot_max_turn_rate * gap
        if turn >= np.pi:
            sub[:, 2] = self.rng.uniform(-np.pi, np.pi, M)
        else:
            sub[:, 2] = wrap_angle(sub[:, 2] + turn * self.rng.standard_normal(M))

    def _predict_robots(self, t: float, odometry: list[tuple[int, np.ndarray]]) -> None:
        """Lines 5-8 for the robots whose odometry arrived; several rows per robot apply in order."""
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
            self.robots[:, idx, :] = sample_odometry(self.robots[:, idx, :], d, self.alphas[idx],
                                                     self.settings.odometry_model, self.rng)

    def _predict_object(self, dt: float) -> None:
        """Line 9: the user-chosen object motion model over ``dt`` s."""
        if dt <= 0.0:
            return
        velocity = None
        if self.settings.object_model == "constant-velocity":
            velocity = self.velocity.velocity(self.t)
        self.obj = random_acceleration(self.obj, dt, self.accel_std, self.rng, velocity)

    # ------------------------------------------------------------------ update

    def _landmark_xy(self, lm_id: np.ndarray) -> np.ndarray:
        pos = np.searchsorted(self._lm_ids, lm_id)
        pos = np.minimum(pos, len(self._lm_ids) - 1)
        if len(lm_id) and (len(self._lm_ids) == 0 or np.any(self._lm_ids[pos] != lm_id)):
            raise ValueError("landmark observation of a landmark that is not in the map")
        return self._lm_xy[pos]

    def _redraw_object(self, inp: StepInput) -> None:
        """Recovery: redraw a fraction of object sub-particles around the new observation.

        Each redrawn row m takes one observing robot at random and places the object where that
        row's robot sub-particle says the observation is (so robot uncertainty carries over),
        plus the observation noise (``gaussian``) or a uniform box (``box``, authors' code).
        """
        s = self.settings
        M = self.obj.shape[0]
        k = int(round(s.recovery_fraction * M))
        if k == 0:
            return
        rows = self.rng.choice(M, size=k, replace=False)
        pick = self.rng.integers(len(inp.tg_robot), size=k)
        n = inp.tg_robot[pick]
        pose = self.robots[rows, n, :]
        z = inp.tg_z[pick].copy()
        if s.recovery == "gaussian":
            z += np.sqrt(inp.tg_var[pick]) * self.rng.standard_normal((k, 3))
        c, si = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        world = np.column_stack([pose[:, 0] + c * z[:, 0] - si * z[:, 1],
                                 pose[:, 1] + si * z[:, 0] + c * z[:, 1], z[:, 2]])
        if s.recovery == "box":
            world += self.rng.uniform(-s.recovery_box, s.recovery_box, (k, 3))
        self.obj[rows] = world

    def _estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean of the (equally weighted) particles; circular mean for theta."""
        est = self.robots.mean(axis=0)
        est[:, 2] = np.arctan2(np.sin(self.robots[..., 2]).mean(axis=0), np.cos(self.robots[..., 2]).mean(axis=0))
        return est, self.obj.mean(axis=0)

    def _reuse_messages(self, inp: StepInput) -> StepInput:
        """Authors' code: robots heard from now replace their buffered observations; the
        buffered observations of the robots not heard from are used again."""
        heard = {n for n, _ in inp.odometry} | set(inp.lm_robot.tolist()) | set(inp.tg_robot.tolist())
        for n in heard:
            lm, tg = inp.lm_robot == n, inp.tg_robot == n
            self._messages[n] = (inp.lm_id[lm], inp.lm_z[lm], inp.lm_cov[lm], inp.tg_z[tg], inp.tg_var[tg])
        stale = [n for n in sorted(self._messages) if n not in heard]
        if not inp.has_observations or not stale:
            return inp
        parts = [(n, *self._messages[n]) for n in stale]
        cat = np.concatenate
        return replace(
            inp,
            lm_robot=cat([inp.lm_robot] + [np.full(len(p[1]), p[0], dtype=np.int64) for p in parts]),
            lm_id=cat([inp.lm_id] + [p[1] for p in parts]), lm_z=cat([inp.lm_z] + [p[2] for p in parts]),
            lm_cov=cat([inp.lm_cov] + [p[3] for p in parts]),
            tg_robot=cat([inp.tg_robot] + [np.full(len(p[4]), p[0], dtype=np.int64) for p in parts]),
            tg_z=cat([inp.tg_z] + [p[4] for p in parts]), tg_var=cat([inp.tg_var] + [p[5] for p in parts]))

    def _relocalise(self, inp: StepInput, lm_xy: np.ndarray, logw: np.ndarray) -> np.ndarray:
        """Sensor resetting of lost robots (:mod:`occtrack.pfuclt.relocalise`); returns line 13's weights."""
        s = self.settings
        lost = lost_robots(logw, inp.lm_robot, s.robot_lost_maha)
        k = int(round(s.robot_recovery_fraction * self.robots.shape[0]))
        if len(lost) == 0 or k == 0:
            return logw
        for n in lost:
            obs = inp.lm_robot == n
            rows = self.rng.choice(self.robots.shape[0], size=k, replace=False)
            self.robots[rows, n, :] = reset_poses(self.robots[rows, n, :], lm_xy[obs], inp.lm_z[obs],
                                                  inp.lm_cov[obs], s.robot_recovery_heading_std, self.rng)
            self.resets[n] += 1
        return landmark_loglik(self.robots, inp.lm_robot, lm_xy, inp.lm_z, inp.lm_cov)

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
            est, tgt = self._estimate()
            return StepResult(t, est, tgt, False)

        s = self.settings
        lm_xy = self._landmark_xy(inp.lm_id)
        logw = landmark_loglik(self.robots, inp.lm_robot, lm_xy, inp.lm_z, inp.lm_cov)   # lines 11-15
        if s.robot_recovery == "landmarks" and len(inp.lm_robot):
            logw = self._relocalise(inp, lm_xy, logw)
        seen = len(inp.tg_robot) > 0
        if s.rearrange:
            self.robots, logw, _ = sort_descending(self.robots, logw)                    # lines 16-18
            if seen:
                if t - self.last_seen > s.object_lost_after:
                    self._redraw_object(inp)
                ll = object_loglik_matrix(self.robots, self.obj, inp.tg_robot, inp.tg_z, inp.tg_var,
                                          s.object_likelihood)
                perm = greedy_swap(ll)                                                    # lines 19-21
                self.obj = self.obj[perm]
                logw_obj = ll[np.arange(len(perm)), perm]                                 # line 22
            else:
                logw_obj = 0.0
        else:
            if seen and t - self.last_seen > s.object_lost_after:
                self._redraw_object(inp)
            logw_obj = (object_loglik_pairs(self.robots, self.obj, inp.tg_robot, inp.tg_z, inp.tg_var,
                                            s.object_likelihood) if seen else 0.0)
        logwbar = logw_obj + logw.sum(axis=1)                                             # line 23
        top = logwbar.max()
        w = np.exp(logwbar - top)
        # log of the mean unnormalised particle weight (the weights before it were uniform after
        # the previous resampling): the "sum of weights" W of paper Section V-A, fusion 2.
        self.log_weight_mean = float(top + np.log(w.mean()))
        w /= w.sum()                                                                      # line 25
        idx = resample(w, self.rng, self.settings.resampling)                             # line 26
        self.robots = self.robots[idx]
        self.obj = self.obj[idx]
        est, tgt = self._estimate()
        if seen:
            self.last_seen = t
            self.velocity.add(t, tgt)
        return StepResult(t, est, tgt, True)
