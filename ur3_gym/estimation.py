"""State estimation for the controllers: a linear model of the command pipeline, and a Kalman filter on it.

The controllers know the nominal arm. Between two observations the real one runs ``ur3_gym.realism``'s command
pipeline: a command acts a delay after it is sent, and each joint's speed follows it with a first-order lag.
``PipelineModel`` writes that pipeline as a linear system of each joint's position and speed, driven by the
commands; it is the MPC's prediction model (``ur3_gym.mpc``) and the process model of ``KalmanEstimator``, which
fuses the encoder readings, the joint speeds, the external pose tracker (where the arm has one) and the commands
sent into an estimate of the joints, their speeds and the arm's calibration error. ``calibration_jacobian`` maps a
small deviation of the DH table to the flange's pose, the link between the tracker and the calibration.

The filter's default figures (noise, calibration spread, delay jitter) are those of ``realism.PRESETS["typical"]``,
what a data sheet would give; it never reads an env's draws.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.env.observation import obs_slice
from ur3_gym.kinematics.rotations import quaternion_from_rotation_unchecked
from ur3_gym.realism import PRESETS

__all__ = [
    "CALIBRATION_SIZE",
    "FilterNoise",
    "KalmanEstimator",
    "PipelineModel",
    "calibration_jacobian",
    "pose_error",
]

# The calibration state: per joint the deviations (a, d, alpha, offset) of ``realism.Realism.dh_error``'s layout.
CALIBRATION_SIZE = 24

_TYPICAL = PRESETS["typical"]
_Q = obs_slice("q")
_QD = obs_slice("qd")
_P = obs_slice("position")
_QUAT = obs_slice("quaternion")
_E_P = obs_slice("position_error")
_E_O = obs_slice("orientation_error")


def _finite(name: str, value, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ValueError(f"{name}: expected a finite number {'> 0' if positive else '>= 0'}, got {value}")
    return value


class PipelineModel:
    """The command pipeline of ``ur3_gym.realism`` as a linear system of each joint's position and speed.

    A command sent at ``t_k`` acts from ``t_k + delay``; each joint's speed follows the command in force with
    ``dv/dt = (c - v) / lag`` (it jumps to it with ``lag = 0``). Over a stretch ``h`` of constant ``c`` both are
    exact: ``v' = c + (v - c) e`` and ``q' = q + c h + (v - c) lag (1 - e)`` with ``e = exp(-h / lag)``. With
    ``delay = m dt + s`` (``0 <= s < dt``; a delay of whole periods is ``s = dt``: a command arriving at a period's
    end acts from there, as the pipeline applies it) period j of a plan is a stretch ``s`` under command
    ``u_{j-m-1}`` and one ``dt - s`` under ``u_{j-m}``, so one period is
    ``x' = Phi x + G_old u_{j-m-1} + G_new u_{j-m}`` for ``x = (q, v)`` of any joint (every joint alike). It is
    the pipeline exactly in velocity control without an acceleration bound and without jitter; a jittered arrival
    moves the switch ``s``, which ``switch_sensitivity`` says in first order.

    Args:
        dt: The control period [s].
        delay: The command delay [s] (>= 0).
        lag: The speed loop's time constant [s] (>= 0).

    Attributes:
        periods: m, the whole periods of the delay.
        split: s, the rest [s].
        pending: m + 1, the commands sent before now that still act in the plan's first period.
        Phi: (2, 2); G_old, G_new: (2,): one period's map.
    """

    def __init__(self, dt: float, delay: float, lag: float) -> None:
        self.dt = _finite("control_period", dt, positive=True)
        self.delay = _finite("delay", delay)
        self.lag = _finite("lag", lag)
        self.periods = int(math.floor(self.delay / self.dt + 1e-9))
        self.split = max(0.0, self.delay - self.periods * self.dt)
        if self.split < 1e-12:
            self.split = 0.0
        if self.split == 0.0 and self.periods > 0:
            # A delay of whole periods: a command arrives at the end of a period, where the pipeline applies it
            # (a speed loop without lag jumps to it then), so it is the period's second command, after a full one.
            self.periods, self.split = self.periods - 1, self.dt
        self.pending = self.periods + 1
        self.Phi, self.G_old, self.G_new = self._period(self.split)

    def _piece(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(A (2, 2), B (2,)) of a stretch h under a constant command: x' = A x + B c."""
        if self.lag == 0:  # the speed is the command from its arrival on, even at a stretch's end
            return np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([max(h, 0.0), 1.0])
        if h <= 0:
            return np.eye(2), np.zeros(2)
        e = math.exp(-h / self.lag)
        tail = self.lag * (1.0 - e)
        return np.array([[1.0, tail], [0.0, e]]), np.array([h - tail, 1.0 - e])

    def _period(self, split: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        A1, B1 = self._piece(split)
        A2, B2 = self._piece(self.dt - split)
        return A2 @ A1, A2 @ B1, B2

    def switch_sensitivity(self) -> np.ndarray:
        """The state's change (2,) per second of a later switch and per unit of ``u_old - u_new``: ``dx'/ds``.

        A jittered arrival moves the switch s. ``Phi`` does not depend on it (two stretches of one lag make one),
        and a switch moved by ``ds`` acts the old command instead of the new one for ``ds``: ``G_old`` gains what
        ``G_new`` loses, and the central difference of ``G_old`` is the sensitivity.
        """
        ds = 1e-7 * self.dt
        lo, hi = max(0.0, self.split - ds), min(self.dt, self.split + ds)
        return (self._period(hi)[1] - self._period(lo)[1]) / (hi - lo)

    def condensed(self, horizon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The states after each of H periods as linear functions of the start, the past and the plan.

        ``x_j = F[j-1] x_0 + E[j-1] @ past + S[j-1] @ u`` for j = 1..H, each joint alike, with ``past`` the
        ``pending`` commands sent before now (newest first: ``u_{-1}, u_{-2}, ...``) and ``u`` the plan
        ``u_0 .. u_{H-1}``.

        Returns:
            ``(F (H, 2, 2), E (H, 2, pending), S (H, 2, H))``.
        """
        m, n_past = self.periods, self.pending
        F, E, S = np.zeros((horizon, 2, 2)), np.zeros((horizon, 2, n_past)), np.zeros((horizon, 2, horizon))
        f, e, s = np.eye(2), np.zeros((2, n_past)), np.zeros((2, horizon))

        def add(coef: np.ndarray, index: int, e: np.ndarray, s: np.ndarray) -> None:
            if index < 0:
                e[:, -index - 1] += coef
            elif index < horizon:
                s[:, index] += coef

        for j in range(horizon):
            f, e, s = self.Phi @ f, self.Phi @ e, self.Phi @ s
            add(self.G_old, j - m - 1, e, s)
            add(self.G_new, j - m, e, s)
            F[j], E[j], S[j] = f, e, s
        return F, E, S


def calibration_jacobian(q: np.ndarray, dh: kin.DHTable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nominal flange poses, geometric Jacobians and calibration Jacobians of joints (n, 6), from one chain.

    The calibration Jacobian G (n, 6, 24) maps small deviations of the table, per joint ``(a, d, alpha, offset)``
    (the layout of ``realism.Realism.dh_error``), to the flange's pose as the geometric Jacobian does a joint
    step: a twist ``[dp; dphi]`` in the base frame, ``p_true = p + dp`` and ``R_true = exp(dphi) R``. Joint i's
    ``offset`` turns about ``z_{i-1}`` through ``o_{i-1}`` (the joint's own column), ``d`` moves along ``z_{i-1}``,
    ``a`` along ``x_i`` and ``alpha`` turns about ``x_i`` through ``o_i``.

    Returns:
        ``(T (n, 4, 4), J (n, 6, 6), G (n, 6, 24))``.
    """
    frames = kin.frames(q, dh)  # (n, 7, 4, 4): base, frames 1..6
    origin, x_axis, z_axis = frames[..., :3, 3], frames[..., :3, 0], frames[..., :3, 2]
    p = origin[:, 6:7]
    n = len(q)
    # Joint i (0-based) turns about z of frame i through its origin; its a and alpha act along and about x of frame
    # i + 1 (after its own rotation), alpha through that frame's origin.
    z, x = z_axis[:, :6], x_axis[:, 1:]
    turn_z, turn_x = _cross(z, p - origin[:, :6]), _cross(x, p - origin[:, 1:])
    J = np.empty((n, 6, 6))
    J[:, :3], J[:, 3:] = np.swapaxes(turn_z, 1, 2), np.swapaxes(z, 1, 2)
    G = np.zeros((n, 6, 6, 4))  # (pose, joint, parameter)
    G[:, :3, :, 0] = np.swapaxes(x, 1, 2)  # a_i
    G[:, :3, :, 1] = np.swapaxes(z, 1, 2)  # d_i
    G[:, :3, :, 2], G[:, 3:, :, 2] = np.swapaxes(turn_x, 1, 2), np.swapaxes(x, 1, 2)  # alpha_i
    G[:, :, :, 3] = J  # offset_i: the joint's own column
    return frames[:, 6], J, G.reshape(n, 6, CALIBRATION_SIZE)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (..., 3) arrays, without ``np.cross``'s per-call axis handling (a hot path here)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0], out[..., 1], out[..., 2] = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
    return out


def pose_error(p_desired: np.ndarray, R_desired: np.ndarray, p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The pose errors (..., 6) of poses against desired ones: ``[p_d - p; log(R_d R^T)]`` (rotation vector)."""
    rel = R_desired @ np.swapaxes(R, -1, -2)
    return np.concatenate([p_desired - p, kin.rotation_vector(rel)], axis=-1)


def corrected_pose(T: np.ndarray, twist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses (..., 4, 4) moved by small base-frame twists (..., 6): ``(p + dp, exp(dphi) R)``."""
    return T[..., :3, 3] + twist[..., :3], kin.rotation_from_rotation_vector(twist[..., 3:]) @ T[..., :3, :3]


def observed_pose(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The flange pose an observation (n, 39 + 7 k) shows: positions (n, 3), rotations (n, 3, 3)."""
    quat = obs[:, _QUAT]
    quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)  # a float32 quaternion, renormalised
    return obs[:, _P], kin.rotation_from_quaternion(quat)


@dataclasses.dataclass(frozen=True)
class FilterNoise:
    """What ``KalmanEstimator`` assumes of the sensors, the prior and the model's misses (the ``typical`` preset's).

    Args:
        joint_noise: Std of the measured joints [rad] (the encoder's resolution is added as ``res^2 / 12``).
        resolution: The encoder's resolution [rad].
        speed_noise: Std of the observed joint speeds [rad/s].
        pose_noise: Stds (position [m], orientation [rad]) of the pose tracker.
        calibration_std: Stds (a [m], d [m], alpha [rad], offset [rad]) of the table's deviations (the prior).
        jitter: Std of the command's arrival time around the model's delay [s].
        acceleration_noise: Std of a white joint acceleration the model misses [rad/s^2 / sqrt(Hz)].
    """

    joint_noise: float = _TYPICAL.joint_noise_std
    resolution: float = _TYPICAL.encoder_resolution
    speed_noise: float = 1e-5
    pose_noise: tuple[float, float] = _TYPICAL.pose_sensor_noise
    calibration_std: tuple[float, ...] = _TYPICAL.dh_error_std
    jitter: float = _TYPICAL.action_delay_jitter / math.sqrt(12.0)
    acceleration_noise: float = 0.05


class KalmanEstimator:
    """A Kalman filter of N arms' joints, joint speeds and calibration error, on the command pipeline's model.

    State per arm (36): the true joints q (6) and speeds v (6), and the deviation of the true DH table from the
    nominal one (24, ``calibration_jacobian``'s layout), constant over an episode. Each control step:

    * predict: every joint through ``PipelineModel``'s period with the commands in flight (the ones sent, newest
      corrected by ``executed``), the covariance with a white acceleration noise and, for a jittered arrival, the
      switch's spread times the change of command (``switch_sensitivity``);
    * update with the measured joints (noise ``joint_noise`` with the encoder's quantisation), the observed
      speeds (``speed_noise``) and the observed flange pose, a measurement of the true pose
      ``fk_nominal(q) + G(q) dh`` (``pose_noise``; without a tracker the observation's pose is the nominal FK of
      the measured joints: it tells the calibration nothing, and the filter, which reads it as a tracker's, moves
      its estimate by the joints' noise only).

    An episode's first observation starts its row afresh: joints and speeds as measured, the calibration at its
    prior (zero, ``calibration_std``). Rows are independent; every method works on all N at once.

    Args:
        robot: The robot model (nominal table).
        model: The pipeline's model (delay, lag, period).
        noise: The filter's figures of the sensors, the prior and the model's misses (``FilterNoise``; the
            ``typical`` realism preset's by default).
    """

    def __init__(self, robot, model: PipelineModel, noise: FilterNoise | None = None) -> None:
        self.robot = robot
        self.model = model
        noise = FilterNoise() if noise is None else noise
        joint_noise, resolution, speed_noise = noise.joint_noise, noise.resolution, noise.speed_noise
        pose_noise, calibration_std = noise.pose_noise, noise.calibration_std
        jitter, acceleration_noise = noise.jitter, noise.acceleration_noise
        joint_var = _finite("joint_noise", joint_noise) ** 2 + _finite("resolution", resolution) ** 2 / 12.0
        speed_var = _finite("speed_noise", speed_noise) ** 2
        pose_std = np.broadcast_to(np.asarray(pose_noise, dtype=float), (2,))
        if not (np.isfinite(pose_std).all() and (pose_std > 0).all()):
            raise ValueError(f"pose_noise: expected two stds > 0 (position [m], orientation [rad]), got {pose_noise}")
        calibration = np.broadcast_to(np.asarray(calibration_std, dtype=float), (4,))
        if not (np.isfinite(calibration).all() and (calibration >= 0).all()):
            raise ValueError(f"calibration_std: expected four stds >= 0 (a, d, alpha, offset), got {calibration_std}")
        self.jitter = _finite("jitter", jitter)
        accel = _finite("acceleration_noise", acceleration_noise)
        # Tiny floors keep the covariances positive definite where a figure is zero (an exact sensor).
        self._R = np.concatenate([np.full(6, max(joint_var, 1e-16)), np.full(6, max(speed_var, 1e-16)),
                                  np.repeat(np.maximum(pose_std, 1e-9) ** 2, 3)])  # fmt: skip
        self._prior = np.concatenate([np.full(6, max(joint_var, 1e-16)), np.full(6, max(speed_var, 1e-16)),
                                      np.tile(np.maximum(calibration, 1e-9) ** 2, 6)])  # fmt: skip
        dt = model.dt
        # White acceleration over one period: the position-speed covariance of its integral.
        self._Q_white = accel**2 * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
        self._switch = model.switch_sensitivity()
        self._qd_max = robot.qd_max_array
        self.n = 0
        self.x = np.zeros((0, 36))
        self.P = np.zeros((0, 36, 36))
        # Commands sent, newest first: enough for the period that ends now (pending + 1).
        self.history = np.zeros((0, model.pending + 1, 6))
        self._fresh = np.zeros(0, dtype=bool)

    # ---------------------------------------------------------------------------------------------- state

    @property
    def q(self) -> np.ndarray:
        """The estimated joints (N, 6) [rad]."""
        return self.x[:, :6]

    @property
    def v(self) -> np.ndarray:
        """The estimated joint speeds (N, 6) [rad/s]."""
        return self.x[:, 6:12]

    @property
    def calibration(self) -> np.ndarray:
        """The estimated deviations of the table (N, 24): per joint (a, d, alpha, offset)."""
        return self.x[:, 12:]

    def _resize(self, n: int) -> None:
        if n != self.n:
            self.n = n
            self.x = np.zeros((n, 36))
            self.P = np.zeros((n, 36, 36))
            self.history = np.zeros((n, self.model.pending + 1, 6))
            self._fresh = np.ones(n, dtype=bool)

    def sent(self, commands: np.ndarray) -> None:
        """The joint speeds (N, 6) [rad/s] commanded this step (after ``observe``): the newest command in flight."""
        self.history = np.roll(self.history, 1, axis=1)
        self.history[:, 0] = commands

    def executed(self, actions: np.ndarray) -> None:
        """The actions (N, 6) in [-1, 1] the arms received: the newest command in flight becomes theirs."""
        if self.n:
            self.history[:, 0] = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0) * self._qd_max

    # ---------------------------------------------------------------------------------------------- filter

    def _predict(self, rows: np.ndarray) -> None:
        """Move rows' estimates over the period that ended now, under the commands in flight."""
        m = self.model
        old, new = self.history[rows, m.pending], self.history[rows, m.pending - 1]
        x = self.x[rows]
        q, v = x[:, :6], x[:, 6:12]
        (p00, p01), (_, p11) = m.Phi
        x[:, :6] = p00 * q + p01 * v + m.G_old[0] * old + m.G_new[0] * new
        x[:, 6:12] = p11 * v + m.G_old[1] * old + m.G_new[1] * new
        self.x[rows] = x
        P = self.P[rows]
        # F P F^T with F = [[I, p01 I, 0], [0, p11 I, 0], [0, 0, I]], as row then column operations.
        P[:, :6] = p00 * P[:, :6] + p01 * P[:, 6:12]
        P[:, 6:12] *= p11
        P[:, :, :6] = p00 * P[:, :, :6] + p01 * P[:, :, 6:12]
        P[:, :, 6:12] *= p11
        spread = (self.jitter * (old - new)) ** 2  # (r, 6)
        g = self._switch
        joints = np.arange(6)
        for a, b in ((0, 0), (0, 1), (1, 0), (1, 1)):
            P[:, 6 * a + joints, 6 * b + joints] += self._Q_white[a, b] + spread * g[a] * g[b]
        self.P[rows] = P

    def observe(self, obs: np.ndarray, starts: np.ndarray) -> None:
        """One step of the filter on N observations (N, 39 + 7 k); rows of ``starts`` begin afresh."""
        n = len(obs)
        self._resize(n)
        starts = np.asarray(starts, dtype=bool) | self._fresh
        self._fresh[:] = False
        q_meas, qd = obs[:, _Q], obs[:, _QD]
        if starts.any():
            self.x[starts] = 0.0
            self.x[starts, :6], self.x[starts, 6:12] = q_meas[starts], qd[starts]
            self.P[starts] = np.diag(self._prior)
            self.history[starts] = 0.0
        going = ~starts
        if going.any():
            self._predict(np.flatnonzero(going))
        p_seen, R_seen = observed_pose(obs)
        T, J, G = calibration_jacobian(self.q, self.robot.dh)
        p_hat, R_hat = corrected_pose(T, np.einsum("nij,nj->ni", G, self.calibration))
        innovation = np.concatenate([q_meas - self.q, qd - self.v, pose_error(p_seen, R_seen, p_hat, R_hat)], axis=1)
        H = np.zeros((n, 18, 36))
        H[:, np.arange(12), np.arange(12)] = 1.0
        H[:, 12:, :6] = J
        H[:, 12:, 12:] = G
        PHt = self.P @ np.swapaxes(H, 1, 2)  # (n, 36, 18)
        S = H @ PHt
        S[:, np.arange(18), np.arange(18)] += self._R
        K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, 1, 2)), 1, 2)  # P H^T S^-1 (S symmetric)
        self.x = self.x + np.einsum("nij,nj->ni", K, innovation)
        P = self.P - K @ np.swapaxes(PHt, 1, 2)
        self.P = 0.5 * (P + np.swapaxes(P, 1, 2))

    # ---------------------------------------------------------------------------------------------- outputs

    def pose_twist(self, q: np.ndarray) -> np.ndarray:
        """The estimated calibration's pose correction (N, 6) (base-frame twist) at joints q (N, 6)."""
        _, _, G = calibration_jacobian(q, self.robot.dh)
        return np.einsum("nij,nj->ni", G, self.calibration)

    def filtered_observation(self, obs: np.ndarray) -> np.ndarray:
        """The observations (N, 39 + 7 k) with the estimates in place of the measurements (after ``observe``).

        The joints and speeds are the estimated ones, the flange pose the nominal FK of the estimated joints
        corrected by the estimated calibration, and the errors the desired pose of now (recovered from the
        observed error and pose) against it, in the observation's own forms; the reference is unchanged.
        """
        out = np.array(obs, dtype=float)
        p_seen, R_seen = observed_pose(obs)
        T, _, G = calibration_jacobian(self.q, self.robot.dh)
        p_hat, R_hat = corrected_pose(T, np.einsum("nij,nj->ni", G, self.calibration))
        e_o = obs[:, _E_O]
        w = np.sqrt(np.clip(1.0 - np.einsum("ni,ni->n", e_o, e_o), 0.0, 1.0))
        R_err = kin.rotation_from_quaternion(np.concatenate([w[:, None], e_o], axis=1) /
                                             np.sqrt(w * w + np.einsum("ni,ni->n", e_o, e_o))[:, None])
        Q_rel = quaternion_from_rotation_unchecked(R_err @ R_seen @ np.swapaxes(R_hat, 1, 2))  # w >= 0
        out[:, _Q], out[:, _QD] = self.q, self.v
        out[:, _P], out[:, _QUAT] = p_hat, quaternion_from_rotation_unchecked(R_hat)
        out[:, _E_P] = obs[:, _E_P] + p_seen - p_hat
        out[:, _E_O] = Q_rel[:, 1:] * np.where(Q_rel[:, :1] < 0, -1.0, 1.0)
        return out
