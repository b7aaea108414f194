"""``ekf``: a joint extended Kalman filter over all robot poses and the object (paper's online baseline).

The paper compares PF-UCLT with "an online joint extend Kalman filter (EKF)-based method"
(Section I, Fig. 5; the EKF of its reference [5]). Here the state is
``x = [x_1, y_1, theta_1, ..., x_N, y_N, theta_N, o_x, o_y, o_z (, v_x, v_y, v_z)]`` with one
joint covariance, so cross-correlations between robots through the shared object are kept:

- **Prediction.** Robot n with body-frame odometry increment d is moved by the odometry motion
  model of :mod:`occtrack.pfuclt.motion` (the same decomposition and noise as the particle
  filters): ``P_nn <- G P_nn G^T + V Sigma_u V^T`` with G the Jacobian of the new pose in the
  old, V in (rot1, trans, rot2) and ``Sigma_u`` the Table 5.6 (or linear-std) variances.
  The object follows ``constant-velocity`` (default, as the PFs' and the EKF of [5]: state with
  velocity and white acceleration of std ``target_accel_std`` on x, y and
  ``target_vertical_accel_std`` on z) or ``random-acceleration`` (position random walk with std
  ``1/2 sigma_a dt^2`` per axis, the PFs' paper-V model).
- **Update.** All landmark and object observations of a time stamp are stacked into one update
  with ``h = R(theta)^T (l - p)`` for landmarks and ``[R(theta)^T (o_xy - p), o_z]`` for the
  object, analytic Jacobians, and Joseph-form covariance update for numerical symmetry.

Missing data (our choices, mirroring the particle filter's): a robot without odometry is not
predicted; a robot heard from again after ``robot_lost_after`` s gets its position and heading
variances inflated by ``(speed x gap)^2`` and ``(turn rate x gap)^2``; when the object is seen
after ``object_lost_after`` s unseen, the object block is re-initialised at the first
observation (mapped through the observer's current pose) with ``reinit_std`` and its
cross-covariances zeroed, since an EKF would otherwise trust a stale object estimate.

Robots are robot indices (0-based positions in ``meta.robots``) throughout; it implements the
:class:`~occtrack.pfuclt.estimator.Estimator` protocol.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from occtrack.pfuclt.choices import ObjectModel, OdometryModel, parse_choice
from occtrack.pfuclt.estimator import StepInput, StepResult
from occtrack.pfuclt.motion import decompose, odometry_std, team_alphas, wrap_angle
from occtrack.pfuclt.object_motion import VERTICAL_ACCEL_STD

EKF_OBJECT_MODELS = (ObjectModel.CONSTANT_VELOCITY.value, ObjectModel.RANDOM_ACCELERATION.value)


@dataclass(frozen=True)
class EKFSettings:
    """Joint EKF settings (SI units); the choice fields accept their strings."""

    odometry_model: OdometryModel = OdometryModel.VARIANCE
    """``variance`` (Table 5.6 with the dataset's alphas) or ``linear-std`` (the authors' code)."""
    odometry_alphas: tuple[float, float, float, float] | None = None
    """Alphas for every robot instead of meta.json's."""
    object_model: ObjectModel = ObjectModel.CONSTANT_VELOCITY
    """``constant-velocity`` (with velocity, the default) or ``random-acceleration`` (position only)."""
    accel_std: float | None = None
    """Object acceleration std, m/s^2 (horizontal for constant-velocity, every axis for
    random-acceleration); ``None`` uses meta.json's ``target_accel_std``."""
    vertical_accel_std: float | None = None
    """Vertical acceleration std, m/s^2 (constant-velocity); ``None``: meta.json's
    ``target_vertical_accel_std``, else 20 (as the PFs)."""
    velocity_std: float = 1.0
    """Prior std of the object velocity, m/s (``constant-velocity`` only)."""
    robot_lost_after: float = 1.0
    """Odometry gap, s, after which a returning robot's covariance is inflated."""
    robot_max_speed: float = 0.5
    """Assumed top speed, m/s, for that inflation."""
    robot_max_turn_rate: float = 1.0
    """Assumed top turn rate, rad/s, for that inflation."""
    object_lost_after: float = 0.5
    """Unseen time, s, after which an object observation re-initialises the object block."""
    reinit_std: float = 0.5
    """Std, m, of the re-initialised object position."""

    def __post_init__(self):
        object.__setattr__(self, "odometry_model", parse_choice(OdometryModel, self.odometry_model, "odometry model"))
        object.__setattr__(self, "object_model", parse_choice(ObjectModel, self.object_model, "EKF object model"))
        if self.object_model not in EKF_OBJECT_MODELS:
            raise ValueError(f"unknown EKF object model {self.object_model.value!r}; choose one of {EKF_OBJECT_MODELS}")


def odometry_jacobians(pose: np.ndarray, d: np.ndarray):
    """New pose, G = d(new)/d(pose) and V = d(new)/d(rot1, trans, rot2) for increment ``d``."""
    rot1, trans, rot2 = decompose(d)
    heading = pose[2] + rot1
    c, s = np.cos(heading), np.sin(heading)
    new = np.array([pose[0] + trans * c, pose[1] + trans * s, wrap_angle(heading + rot2)])
    G = np.array([[1.0, 0.0, -trans * s], [0.0, 1.0, trans * c], [0.0, 0.0, 1.0]])
    V = np.array([[-trans * s, c, 0.0], [trans * c, s, 0.0], [1.0, 0.0, 1.0]])
    return new, G, V, (float(rot1), float(trans), float(rot2))


def observation_model(x: np.ndarray, N: int, landmarks: np.ndarray, landmark_observer, object_observer):
    """Stacked predicted observations h(x) and Jacobian H for landmark then object rows.

    ``landmarks`` (K, 2) are the map positions of the K landmark observations, ``landmark_observer``
    (K,) and ``object_observer`` (J,) the robot indices of the observers.
    """
    K, J = len(landmark_observer), len(object_observer)
    n_state = len(x)
    h = np.empty(2 * K + 3 * J)
    H = np.zeros((len(h), n_state))
    o = 3 * N
    for rows, idx, pts, is_object in (
        (np.arange(K), np.asarray(landmark_observer, dtype=int), landmarks, False),
        (np.arange(J), np.asarray(object_observer, dtype=int), None, True),
    ):
        if len(rows) == 0:
            continue
        px, py, th = x[3 * idx], x[3 * idx + 1], x[3 * idx + 2]
        tx, ty = (np.full(len(idx), x[o]), np.full(len(idx), x[o + 1])) if is_object else (pts[:, 0], pts[:, 1])
        dx, dy = tx - px, ty - py
        c, s = np.cos(th), np.sin(th)
        hx, hy = c * dx + s * dy, -s * dx + c * dy
        width, base = (3, 2 * K) if is_object else (2, 0)
        r = base + width * rows
        h[r], h[r + 1] = hx, hy
        H[r, 3 * idx], H[r, 3 * idx + 1], H[r, 3 * idx + 2] = -c, -s, hy
        H[r + 1, 3 * idx], H[r + 1, 3 * idx + 1], H[r + 1, 3 * idx + 2] = s, -c, -hx
        if is_object:
            H[r, o], H[r, o + 1] = c, s
            H[r + 1, o], H[r + 1, o + 1] = -s, c
            h[r + 2] = x[o + 2]
            H[r + 2, o + 2] = 1.0
    return h, H


def measurement_covariance(landmark_cov: np.ndarray, object_var: np.ndarray) -> np.ndarray:
    """Block-diagonal R for the stacked rows of :func:`observation_model`."""
    K, J = len(landmark_cov), len(object_var)
    R = np.zeros((2 * K + 3 * J, 2 * K + 3 * J))
    k = 2 * np.arange(K)
    R[k, k], R[k + 1, k + 1] = landmark_cov[:, 0], landmark_cov[:, 1]
    R[k, k + 1] = R[k + 1, k] = landmark_cov[:, 2]
    j = 2 * K + 3 * np.arange(J)
    for a in range(3):
        R[j + a, j + a] = object_var[:, a]
    return R


class JointEKF:
    """Joint EKF over the team and the object; same ``step(StepInput)`` interface as PF-UCLT."""

    def __init__(self, meta, landmarks: dict[int, tuple[float, float]], settings: EKFSettings, t0: float = 0.0):
        self.settings = settings
        self.robot_ids = tuple(meta.robots)
        N = self.N = len(self.robot_ids)
        self.field = np.asarray(meta.field, dtype=float)
        self._lm_ids = np.asarray(sorted(landmarks), dtype=np.int64)
        self._lm_xy = np.asarray([landmarks[i] for i in self._lm_ids], dtype=float).reshape(-1, 2)
        self.alphas = team_alphas(meta, self.robot_ids, settings.odometry_model, settings.odometry_alphas)
        self.accel_std = meta.object_accel_std if settings.accel_std is None else float(settings.accel_std)
        vertical = settings.vertical_accel_std
        if vertical is None:
            vertical = VERTICAL_ACCEL_STD if meta.object_vertical_accel_std is None else meta.object_vertical_accel_std
        self.vertical_accel_std = float(vertical)
        self.cv = settings.object_model == ObjectModel.CONSTANT_VELOCITY
        n_object = 6 if self.cv else 3
        self.x = np.concatenate(
            [
                np.asarray([meta.initial_poses[r] for r in self.robot_ids], dtype=float).ravel(),
                np.asarray(meta.initial_object, dtype=float),
                np.zeros(n_object - 3),
            ]
        )
        var = np.concatenate(
            [
                np.tile(np.square(meta.initial_pose_std), N),
                np.square(meta.initial_object_std),
                np.full(n_object - 3, settings.velocity_std**2),
            ]
        )
        self.P = np.diag(var)
        self.t = float(t0)
        self.last_odometry = np.full(N, float(t0))
        self.last_seen = float(t0)
        self.reinits = 0
        self._object_nis: list[float] = []
        self._landmark_nis: list[float] = []

    # ------------------------------------------------------------------ prediction

    def _predict_robot(self, robot_index: int, d: np.ndarray) -> None:
        """EKF prediction of one robot's pose block by its odometry increment ``d``."""
        n = robot_index
        b = slice(3 * n, 3 * n + 3)
        new, G, V, (rot1, trans, rot2) = odometry_jacobians(self.x[b], d)
        s1, st, s2 = odometry_std(rot1, trans, rot2, self.alphas[n], self.settings.odometry_model)
        Q = V @ np.diag([s1 * s1, st * st, s2 * s2]) @ V.T
        self.x[b] = new
        # Only robot n's rows and columns change: P <- F P F^T with F = I except block G.
        self.P[b, :] = G @ self.P[b, :]
        self.P[:, b] = self.P[:, b] @ G.T
        self.P[b, b] += Q

    def _inflate_lost_robot(self, robot_index: int, gap: float) -> None:
        s = self.settings
        b = 3 * robot_index
        self.P[b, b] += (s.robot_max_speed * gap) ** 2
        self.P[b + 1, b + 1] += (s.robot_max_speed * gap) ** 2
        self.P[b + 2, b + 2] += min(s.robot_max_turn_rate * gap, np.pi) ** 2

    def _predict_object(self, dt: float) -> None:
        if dt <= 0.0:
            return
        o = 3 * self.N
        q = self.accel_std**2
        if not self.cv:
            self.P[o : o + 3, o : o + 3] += np.eye(3) * (0.25 * q * dt**4)
            return
        F = np.eye(6)
        F[:3, 3:] = dt * np.eye(3)
        axes = np.diag([q, q, self.vertical_accel_std**2])
        Q = np.kron(np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]]), axes)
        b = slice(o, o + 6)
        self.x[b] = F @ self.x[b]
        self.P[b, :] = F @ self.P[b, :]
        self.P[:, b] = self.P[:, b] @ F.T
        self.P[b, b] += Q

    def _reinit_object(self, inp: StepInput) -> None:
        """Object block re-initialised at the first observation of this step, uncorrelated."""
        n = int(inp.object_observer[0])
        px, py, th = self.x[3 * n : 3 * n + 3]
        zx, zy, zz = inp.object_z[0]
        c, s = np.cos(th), np.sin(th)
        o = 3 * self.N
        self.x[o : o + 3] = [px + c * zx - s * zy, py + s * zx + c * zy, zz]
        if self.cv:
            self.x[o + 3 :] = 0.0
        self.P[o:, :] = 0.0
        self.P[:, o:] = 0.0
        self.P[o : o + 3, o : o + 3] = np.eye(3) * self.settings.reinit_std**2
        if self.cv:
            self.P[o + 3 :, o + 3 :] = np.eye(3) * self.settings.velocity_std**2

    def _landmark_xy(self, landmark_id: np.ndarray) -> np.ndarray:
        pos = np.minimum(np.searchsorted(self._lm_ids, landmark_id), max(len(self._lm_ids) - 1, 0))
        if len(landmark_id) and (len(self._lm_ids) == 0 or np.any(self._lm_ids[pos] != landmark_id)):
            raise ValueError("landmark observation of a landmark that is not in the map")
        return self._lm_xy[pos]

    # ------------------------------------------------------------------ update

    def update(self, inp: StepInput) -> None:
        """One stacked EKF update with every landmark and object observation of ``inp``."""
        z = np.concatenate(
            [np.asarray(inp.landmark_z, dtype=float).ravel(), np.asarray(inp.object_z, dtype=float).ravel()]
        )
        h, H = observation_model(
            self.x, self.N, self._landmark_xy(inp.landmark_id), inp.landmark_observer, inp.object_observer
        )
        R = measurement_covariance(
            np.asarray(inp.landmark_cov, dtype=float).reshape(-1, 3),
            np.asarray(inp.object_var, dtype=float).reshape(-1, 3),
        )
        PHt = self.P @ H.T
        S = H @ PHt + R
        K = np.linalg.solve(S, PHt.T).T  # K = P H^T S^-1 (S is symmetric)
        nu = z - h
        self._record_nis(nu, S, len(inp.landmark_observer), len(inp.object_observer))
        self.x += K @ nu
        self.x[2 : 3 * self.N : 3] = wrap_angle(self.x[2 : 3 * self.N : 3])
        A = np.eye(len(self.x)) - K @ H
        self.P = A @ self.P @ A.T + K @ R @ K.T  # Joseph form keeps P symmetric positive
        self.P = 0.5 * (self.P + self.P.T)

    def _record_nis(self, nu: np.ndarray, S: np.ndarray, K: int, J: int) -> None:
        """NIS of each observation's block of the stacked innovation (landmarks 2, object 3 rows)."""
        for count, width, base, out in ((K, 2, 0, self._landmark_nis), (J, 3, 2 * K, self._object_nis)):
            for k in range(count):
                b = slice(base + width * k, base + width * (k + 1))
                out.append(float(nu[b] @ np.linalg.solve(S[b, b], nu[b])))

    def summary_diagnostics(self) -> dict:
        """NIS of the observations and object re-initialisations (``summary.json["diagnostics"]``)."""

        def stat(values, fn):
            return float(fn(values)) if values else None

        return {
            "object_reacquisitions": self.reinits,
            "object_nis_mean": stat(self._object_nis, np.mean),
            "object_nis_median": stat(self._object_nis, np.median),
            "landmark_nis_mean": stat(self._landmark_nis, np.mean),
            "landmark_nis_median": stat(self._landmark_nis, np.median),
        }

    def step(self, inp: StepInput) -> StepResult:
        """Predict the robots whose odometry arrived and the object, then one update with every observation."""
        t = float(inp.t)
        self._predict_object(t - self.t)
        self.t = t
        seen_rounds: set[int] = set()
        for n, d in inp.odometry:
            if n not in seen_rounds:
                gap = t - self.last_odometry[n]
                if gap > self.settings.robot_lost_after:
                    self._inflate_lost_robot(n, gap)
                self.last_odometry[n] = t
                seen_rounds.add(n)
            self._predict_robot(n, np.asarray(d, dtype=float))
        updated = inp.has_observations
        if updated:
            seen = len(inp.object_observer) > 0
            if seen and t - self.last_seen > self.settings.object_lost_after:
                self._reinit_object(inp)
                self.reinits += 1
            self.update(inp)
            if seen:
                self.last_seen = t
        o = 3 * self.N
        return StepResult(t, self.x[:o].reshape(self.N, 3).copy(), self.x[o : o + 3].copy(), updated)
