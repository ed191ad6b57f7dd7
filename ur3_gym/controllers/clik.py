"""The closed-loop inverse kinematics family: the analytic IK, CLIK, the adaptive DLS and its Smith predictor.

Each is a ``Controller`` whose law (``velocities``) maps a batch of observations to joint speeds through the
flange's geometric Jacobians (``jacobians``) or the exact inverse kinematics.
"""

from __future__ import annotations

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.controllers.base import Controller
from ur3_gym.env.observation import episode_starts, obs_slice, obs_span
from ur3_gym.robots import UR3_SPEC, RobotSpec

__all__ = [
    "CLIK",
    "CLIK_METHODS",
    "AdaptiveDLS",
    "AnalyticIK",
    "DelayCompensatedCLIK",
    "adaptive_dls_velocities",
    "jacobians",
]

CLIK_METHODS = ("pinv", "transpose", "dls")

_Q = obs_slice("q")
_P_NEXT = obs_slice("desired_position")
_Q_NEXT = obs_slice("desired_quaternion")
_TWIST = obs_span("desired_linear_velocity", "desired_angular_velocity")  # raises if the table splits them
_ERROR = obs_span("position_error", "orientation_error")


def jacobians(q: np.ndarray, dh) -> np.ndarray:
    """Geometric Jacobians (n, 6, 6) of joints (n, 6); one row on the kinematics' Python-float path.

    One configuration costs 5-10x less through ``kinematics.jacobian``'s single path than as a batch of one,
    and gives the numbers the single env computes; the result is the same array either way.
    """
    return kin.jacobian(q[0], dh)[None] if len(q) == 1 else kin.jacobian(q, dh)


def _apply(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M[i] @ v[i]`` for every row: (n, a, b) and (n, b) -> (n, a)."""
    return np.einsum("nij,nj->ni", M, v)


def _gain(gain) -> np.ndarray:
    gain_arr = np.broadcast_to(np.asarray(gain, dtype=float), (6,))
    if not (np.isfinite(gain_arr).all() and (gain_arr >= 0).all()):
        raise ValueError(f"gain: expected finite K >= 0 (scalar or 6 values), got {gain}")
    return gain_arr


def _damping(damping, name: str = "lambda") -> float:
    if not (np.isfinite(damping) and damping >= 0):
        raise ValueError(f"damping: expected a finite {name} >= 0, got {damping}")
    return float(damping)


def _gain_repr(gain: np.ndarray):
    return gain[0] if np.all(gain == gain[0]) else gain.tolist()


class AnalyticIK(Controller):
    """Exact inverse kinematics of the next desired pose, reached in one control period.

    Where the next pose has no solution within the joint limits the arm holds still (zero velocity) and
    ``unreachable_steps`` counts it: one failure policy for any batch (``kinematics.ik_closest`` refuses a
    whole batch when one pose has none, so a refused batch is halved until the unreachable rows stand alone).

    It knows the nominal DH table and reads the measured joints and the next desired pose; it never reads the
    observed flange pose or error (open loop), so a calibration error or a pose tracker does not reach it.

    Args:
        robot: Robot model or its name.
        control_period: Seconds between two actions.
        control_mode: "velocity" or "position" (``CONTROL_MODES``).
    """

    def __init__(
        self, robot: str | RobotSpec = UR3_SPEC, control_period: float = 0.04, control_mode: str = "velocity"
    ) -> None:
        super().__init__(robot, control_period, control_mode)
        self.unreachable_steps = 0

    def velocities(self, obs: np.ndarray) -> np.ndarray:  # noqa: D102
        n = len(obs)
        q = obs[:, _Q]
        quat = obs[:, _Q_NEXT]
        T = np.zeros((n, 4, 4))
        T[:, 3, 3] = 1.0
        # A float32 observation's quaternion: renormalised (one row on the kinematics' single-pose path).
        unit = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        T[:, :3, :3] = kin.rotation_from_quaternion(unit[0])[None] if n == 1 else kin.rotation_from_quaternion(unit)
        T[:, :3, 3] = obs[:, _P_NEXT]
        qd = np.zeros((n, 6))
        robot = self.robot

        def solve(rows: np.ndarray) -> None:
            try:
                if len(rows) == 1:  # the kinematics' one-pose path (the single env's numbers, 4x cheaper)
                    target = kin.ik_closest(T[rows[0]], q[rows[0]], robot.dh, robot.q_min_array, robot.q_max_array)
                else:
                    target = kin.ik_closest(T[rows], q[rows], robot.dh, robot.q_min_array, robot.q_max_array)
            except kin.UnreachablePoseError:
                if len(rows) == 1:
                    self.unreachable_steps += 1
                    return
                solve(rows[: len(rows) // 2])
                solve(rows[len(rows) // 2 :])
                return
            qd[rows] = (target - q[rows]) / self.control_period

        solve(np.arange(n))
        return qd


class CLIK(Controller):
    """Closed-loop inverse kinematics with the Jacobian pseudo-inverse, transpose or damped least squares.

    It knows the nominal DH table (its Jacobian) and reads the measured joints, the desired twist and the
    observed pose error: with an external pose tracker (``realism`` ``pose_sensor_noise``) that error is the
    measured true one, so the loop closes on the true pose; otherwise on the nominal FK of the measured joints.

    Args:
        method: "pinv", "transpose" or "dls".
        gain: K, scalar or (6,) [1/s]; the report used 1 and 10.
        damping: lambda of "dls" [m]; ignored otherwise.
        estimator: A spec argument, not the constructor's: ``"kalman"`` (``clik-dls:estimator=kalman``) makes ``make``
            feed the controller a Kalman filter's estimates instead of the measurements (``WithEstimator``).
        robot: Robot model or its name.
        control_period: Seconds between two actions.
        control_mode: "velocity" or "position" (``CONTROL_MODES``).
    """

    def __init__(
        self,
        method: str = "pinv",
        gain: float | np.ndarray = 10.0,
        damping: float = 0.05,
        robot: str | RobotSpec = UR3_SPEC,
        control_period: float = 0.04,
        control_mode: str = "velocity",
    ) -> None:
        super().__init__(robot, control_period, control_mode)
        if method not in CLIK_METHODS:
            raise ValueError(f"method: expected one of {CLIK_METHODS}, got {method!r}")
        self.method = method
        self.gain = _gain(gain)
        self.damping = _damping(damping)

    def velocities(self, obs: np.ndarray) -> np.ndarray:  # noqa: D102
        J = jacobians(obs[:, _Q], self.robot.dh)
        e = obs[:, _ERROR]
        Jt = np.swapaxes(J, -1, -2)
        if self.method == "transpose":
            return _apply(Jt, self.gain * e)
        u = obs[:, _TWIST] + self.gain * e
        if self.method == "pinv":
            return _apply(np.linalg.pinv(J), u)
        A = J @ Jt + self.damping**2 * np.eye(6)
        return _apply(Jt, np.linalg.solve(A, u[..., None])[..., 0])

    def __repr__(self) -> str:
        extra = f", damping={self.damping}" if self.method == "dls" else ""
        return f"CLIK(method={self.method!r}, gain={_gain_repr(self.gain)}{extra})"


def adaptive_dls_velocities(J: np.ndarray, u: np.ndarray, damping: float, eps: float) -> np.ndarray:
    """Adaptive damped least squares ``q_dot = V diag(s / (s^2 + lambda^2)) U^T u``, from the SVD of J.

    ``lambda^2 = damping^2 (1 - (s_min / eps)^2)`` when the smallest singular value ``s_min < eps``, else 0
    (then this is ``pinv(J) @ u``). At an exact singularity (``s_min = 0``) the damping is ``damping`` and the
    result stays finite.

    Args:
        J: Jacobian(s), (6, 6) or (n, 6, 6).
        u: Desired task velocities, (6,) or (n, 6).
        damping: lambda_max (>= 0), in the units of the singular values.
        eps: Size of the singular region (> 0).

    Returns:
        Joint velocities, (6,) or (n, 6).
    """
    U, sv, Vt = np.linalg.svd(J)
    s_min = sv[..., -1:]
    lam2 = np.where(s_min < eps, damping**2 * (1.0 - (s_min / eps) ** 2), 0.0)
    # A zero singular value with zero damping (damping=0 at an exact singularity) is dropped, as pinv does.
    denom = sv**2 + lam2
    gain = np.divide(sv, denom, out=np.zeros_like(sv), where=denom > 0)
    proj = np.einsum("...ji,...j->...i", U, u)  # U^T u
    return np.einsum("...ji,...j->...i", Vt, gain * proj)  # V (gain * U^T u)


class AdaptiveDLS(Controller):
    """CLIK with a damping that grows only near singularities (``adaptive_dls_velocities``).

    ``q_dot = J^#(v_d + K e)`` with ``J^#`` the adaptively damped inverse of the geometric Jacobian. It knows
    and reads what ``CLIK`` does.

    Args:
        gain: K, scalar or (6,) [1/s].
        damping: lambda_max, the damping at an exact singularity (>= 0).
        eps: sigma_min below which the damping is switched on (> 0).
        estimator: A spec argument, not the constructor's: ``"kalman"`` (``clik-dls:estimator=kalman``) makes ``make``
            feed the controller a Kalman filter's estimates instead of the measurements (``WithEstimator``).
        robot: Robot model or its name.
        control_period: Seconds between two actions.
        control_mode: "velocity" or "position" (``CONTROL_MODES``).
    """

    def __init__(
        self,
        gain: float | np.ndarray = 10.0,
        damping: float = 0.05,
        eps: float = 0.05,
        robot: str | RobotSpec = UR3_SPEC,
        control_period: float = 0.04,
        control_mode: str = "velocity",
    ) -> None:
        super().__init__(robot, control_period, control_mode)
        self.gain = _gain(gain)
        self.damping = _damping(damping, "lambda_max")
        if not (np.isfinite(eps) and eps > 0):
            raise ValueError(f"eps: expected a finite singular-value threshold > 0, got {eps}")
        self.eps = float(eps)

    def velocities(self, obs: np.ndarray) -> np.ndarray:  # noqa: D102
        J = jacobians(obs[:, _Q], self.robot.dh)
        return adaptive_dls_velocities(J, obs[:, _TWIST] + self.gain * obs[:, _ERROR], self.damping, self.eps)

    def __repr__(self) -> str:
        return f"AdaptiveDLS(gain={_gain_repr(self.gain)}, damping={self.damping}, eps={self.eps})"


def _delay_weights(delay: float, dt: float) -> np.ndarray:
    """Seconds of [t_k, t_k + delay] during which the command of period k - m (m = 1, 2, ...) acts.

    Command k - m acts over [t_{k-m} + delay, t_{k-m+1} + delay]; its overlap with the window is
    ``min(delay, delay - (m - 1) dt) - max(0, delay - m dt)`` (0 when negative).
    """
    m = np.arange(1, int(np.ceil(delay / dt - 1e-12)) + 2)
    return np.maximum(0.0, np.minimum(delay, delay - (m - 1) * dt) - np.maximum(0.0, delay - m * dt))


class DelayCompensatedCLIK(AdaptiveDLS):
    """The adaptive DLS CLIK with a Smith predictor of the command delay.

    A command issued at ``t_k`` acts from ``t_k + delay``; a law fed the measured state acts on the past. This
    controller predicts, from its own commands still in flight (the ones it sent in the last ``delay``
    seconds), the joints at ``t_k + delay``: ``q_hat = q + sum_m w_m qd_{k-m}`` with ``w_m`` the time each
    pending command acts before then (``_delay_weights``). It advances the observed error to that instant to
    first order: the desired pose moves by the desired twist times ``delay``, the flange by ``J dq``
    (``e_o`` is a half-angle, so its rotation terms are halved), and applies the adaptive DLS law at
    ``q_hat`` with the desired twist extrapolated to the period the command will act in (from the last two
    steps' twists). With ``delay = 0`` it is ``AdaptiveDLS``.

    It knows the nominal model, its own commands and its ``delay`` parameter (a figure of the system, e.g. the
    controller cycle), never the env's true delay or the truth of any other realism term. It keeps the history
    of each batch row (``pending_commands``) and clears a row at ``episode_start``; call ``actions`` (or
    ``predict``) once per control step, and ``executed`` when the arm received another command than its own.

    Args:
        gain: K [1/s].
        damping: lambda_max of the adaptive DLS.
        eps: Its singular-value threshold.
        delay: The command delay it compensates [s] (>= 0).
        estimator: A spec argument, not the constructor's: ``"kalman"`` (``...:delay=0.012,estimator=kalman``)
            makes ``make`` feed the controller a Kalman filter's estimates instead of the measurements
            (``WithEstimator``, whose model has this ``delay``).
        robot: Robot model or its name.
        control_period: Seconds between two actions.
        control_mode: "velocity" or "position" (the prediction is the same: a position increment acts over
            the same period as a speed).
    """

    stateful = True

    def __init__(
        self,
        gain: float | np.ndarray = 10.0,
        damping: float = 0.05,
        eps: float = 0.05,
        delay: float = 0.0,
        robot: str | RobotSpec = UR3_SPEC,
        control_period: float = 0.04,
        control_mode: str = "velocity",
    ) -> None:
        super().__init__(gain, damping, eps, robot, control_period, control_mode)
        if not (np.isfinite(delay) and delay >= 0):
            raise ValueError(f"delay: expected a finite number of seconds >= 0, got {delay}")
        self.delay = float(delay)
        self._weights = _delay_weights(self.delay, self.control_period) if self.delay > 0 else np.zeros(0)
        self._history: np.ndarray | None = None  # (n, len(weights), 6) joint speeds of the last commands
        self._last_twist: np.ndarray | None = None  # (n, 6) the desired twist of the previous step

    @property
    def pending_commands(self) -> np.ndarray | None:
        """The joint speeds (n, m, 6) [rad/s] of the last m commands of each row, newest first (None before any)."""
        return None if self._history is None else self._history.copy()

    def velocities(self, obs: np.ndarray) -> np.ndarray:
        """The law at the predicted state, without the history: use ``actions``, which keeps it."""
        raise TypeError("DelayCompensatedCLIK keeps the commands it sent: call actions() or predict() once a step")

    def actions(self, obs: np.ndarray, episode_start=None) -> np.ndarray:
        """Actions (n, 6) of a batch; rows with ``episode_start`` (or a reset's observation) forget their past."""
        n, h = len(obs), len(self._weights)
        u = obs[:, _TWIST]
        if self._history is None or len(self._history) != n:
            self._history = np.zeros((n, h, 6))
            self._last_twist = u.copy()
        start = episode_starts(obs, episode_start)  # told, or a reset's phase-0 observation
        self._history[start] = 0.0
        self._last_twist[start] = u[start]
        q = obs[:, _Q]
        e = obs[:, _ERROR].copy()
        if h:
            # The twist of the period the command will act in, extrapolated from the last two steps' twists.
            u_now, u = u, u + (u - self._last_twist) * (self.delay / self.control_period)
            self._last_twist = u_now
            dq = np.einsum("m,nmj->nj", self._weights, self._history)
            moved = _apply(jacobians(q, self.robot.dh), dq)
            e[:, :3] += u_now[:, :3] * self.delay - moved[:, :3]
            e[:, 3:] += 0.5 * (u_now[:, 3:] * self.delay - moved[:, 3:])
            q = q + dq
        qd = adaptive_dls_velocities(jacobians(q, self.robot.dh), u + self.gain * e, self.damping, self.eps)
        action = np.clip(qd / self._qd_max, -1.0, 1.0).astype(np.float32)
        if h:  # what the arm will do: the clipped command
            self._history = np.roll(self._history, 1, axis=1)
            self._history[:, 0] = action * self._qd_max
        return action

    def executed(self, actions: np.ndarray) -> None:
        """The command in flight is the one the arm received: the newest history entry becomes ``actions``."""
        if self._history is not None and self._history.shape[1]:
            self._history[:, 0] = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0) * self._qd_max

    def __repr__(self) -> str:
        return (f"DelayCompensatedCLIK(gain={_gain_repr(self.gain)}, damping={self.damping}, eps={self.eps}, "
                f"delay={self.delay})")
