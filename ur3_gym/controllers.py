"""Classical controllers of the UR3 kinematics report, as policies with SB3's ``predict``, and their registry.

The design behind it: ``docs/design.md``, section ``ur3_gym.controllers``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.env.observation import (
    OBS_SIZE,
    PREVIEW_POSE_SIZE,
    episode_starts,
    obs_slice,
    obs_span,
    preview_steps_of,
)
from ur3_gym.env.options import MAX_PREVIEW_STEPS
from ur3_gym.estimation import KalmanEstimator, PipelineModel, observed_pose, pose_error
from ur3_gym.names import did_you_mean
from ur3_gym.realism import CONTROL_MODES, PRESETS
from ur3_gym.robots import UR3_SPEC, RobotSpec, resolve_robot

__all__ = [
    "BUILTIN_CONTROLLERS",
    "CLIK",
    "CLIK_METHODS",
    "CONTROL_MODES",
    "AdaptiveDLS",
    "AnalyticIK",
    "BuiltinController",
    "Choice",
    "DelayCompensatedCLIK",
    "Controller",
    "ControllerSpec",
    "ESTIMATORS",
    "MPC",
    "WithEstimator",
    "adaptive_dls_velocities",
    "jacobians",
    "check_robot",
    "controller_spec_forms",
    "is_stateless",
    "load_plugins",
    "register",
    "make",
    "parse_controller_spec",
    "required_env_options",
]

CLIK_METHODS = ("pinv", "transpose", "dls")

_Q = obs_slice("q")
_QD = obs_slice("qd")
_P_NEXT = obs_slice("desired_position")
_Q_NEXT = obs_slice("desired_quaternion")
_TWIST = obs_span("desired_linear_velocity", "desired_angular_velocity")  # raises if the table splits them
_ERROR = obs_span("position_error", "orientation_error")


def _checked_observation(observation) -> np.ndarray:
    """The observation(s) as float64, checked: (39 + 7 k,) or (n, 39 + 7 k), finite.

    The previewed poses of ``preview_steps`` (after the first 39 entries) are accepted and not read.
    """
    obs = np.asarray(observation, dtype=float)
    ok = obs.ndim in (1, 2) and obs.shape[-1] >= OBS_SIZE
    if ok:
        try:
            preview_steps_of(obs.shape[-1])
        except ValueError:
            ok = False
    if not ok:
        raise ValueError(f"observation: expected shape ({OBS_SIZE} + 7 k,) or (n, {OBS_SIZE} + 7 k) with k previewed "
                         f"poses, got {obs.shape}")
    if not np.isfinite(obs).all():
        raise ValueError("observation: expected finite values, got NaN or inf")
    return obs


def jacobians(q: np.ndarray, dh) -> np.ndarray:
    """Geometric Jacobians (n, 6, 6) of joints (n, 6); one row on the kinematics' Python-float path.

    One configuration costs 5-10x less through ``kinematics.jacobian``'s single path than as a batch of one,
    and gives the numbers the single env computes; the result is the same array either way.
    """
    return kin.jacobian(q[0], dh)[None] if len(q) == 1 else kin.jacobian(q, dh)


def _apply(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M[i] @ v[i]`` for every row: (n, a, b) and (n, b) -> (n, a)."""
    return np.einsum("nij,nj->ni", M, v)


class Controller:
    """Base class: a control law on batches of observations, with SB3-style ``predict``.

    A controller's law is written once, in ``velocities``, on (n, observation) arrays: one observation is a
    batch of one, a suite's N references one batch (the evaluation, the residual agents' bases and the
    imitation experts all call that law through ``actions``). A subclass that writes only the one-observation
    ``joint_velocities`` (a plugin's simple law) is called row by row.

    Args:
        robot: Robot model: a name of ``ur3_gym.robots.ROBOTS`` ("ur5e") or a ``RobotSpec``.
        control_period: Seconds between two actions (the environment's ``dt``).
        control_mode: How the env reads the action, "velocity" or "position" (``CONTROL_MODES``); the action
            is the same in both (``docs/design.md`` says why).

    Attributes:
        robot: The ``RobotSpec`` the controller was built for; ``check_robot`` refuses an env of another.
        control_period: Seconds between two actions.
        control_mode: "velocity" or "position".
        stateful: Whether its actions depend on what it did before (the class says so): such a controller is
            called once per control step on the whole batch, and cannot be a residual's base.
    """

    stateful = False

    def __init__(
        self, robot: str | RobotSpec = UR3_SPEC, control_period: float = 0.04, control_mode: str = "velocity"
    ) -> None:
        if not (np.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control_period: expected a positive number of seconds, got {control_period}")
        if control_mode not in CONTROL_MODES:
            raise ValueError(f"control_mode: expected one of {list(CONTROL_MODES)}, got {control_mode!r}")
        self.robot = resolve_robot(robot)
        self.control_period = float(control_period)
        self.control_mode = control_mode
        self._qd_max = self.robot.qd_max_array

    def velocities(self, obs: np.ndarray) -> np.ndarray:
        """Joint velocities [rad/s] (n, 6) of observations (n, 39 + 7 k) float64: the law, for any n.

        Raises:
            NotImplementedError: The subclass implements neither this nor ``joint_velocities``.
        """
        if type(self).joint_velocities is Controller.joint_velocities:
            raise NotImplementedError(f"{type(self).__name__}: a controller implements velocities (a batch of "
                                      "observations) or joint_velocities (one observation)")
        return np.stack([np.asarray(self.joint_velocities(o), dtype=float) for o in obs])

    def joint_velocities(self, obs: np.ndarray) -> np.ndarray:
        """Joint velocities [rad/s] (6,) of one observation (float64): ``velocities`` of a batch of one."""
        return self.velocities(obs[None])[0]

    def actions(self, obs: np.ndarray, episode_start=None) -> np.ndarray:
        """Actions (n, 6) float32 in [-1, 1] of observations (n, 39 + 7 k): the law's speeds over the limits.

        Args:
            obs: Observations, float64 (``predict`` checks them; callers inside the package pass checked ones).
            episode_start: (n,) bools, rows that begin an episode; read by stateful controllers only.
        """
        return np.clip(self.velocities(obs) / self._qd_max, -1.0, 1.0).astype(np.float32)

    def executed(self, actions: np.ndarray) -> None:
        """The actions (n, 6) the envs received after the last ``actions`` call (another policy's, maybe).

        A stateless controller has nothing to record; a stateful one (the delay-compensated CLIK) takes them as
        the commands now in flight.
        """

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Action(s) for an observation (39,) or a batch (n, 39), as SB3's ``BasePolicy.predict``.

        Args:
            observation: Observation(s).
            state: Recurrent state; unused, returned as given.
            episode_start: Episode starts; read by stateful controllers only.
            deterministic: Unused (the controllers are deterministic).

        Returns:
            ``(action, state)``: action (6,) or (n, 6) float32 in [-1, 1].
        """
        obs = _checked_observation(observation)
        action = self.actions(obs.reshape(-1, obs.shape[-1]), episode_start)
        return (action if obs.ndim == 2 else action[0]), state

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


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


# ------------------------------------------------------------------------------------------- estimation and MPC

ESTIMATORS = ("none", "kalman")  # the spec argument ``estimator``: the observation as measured, or filtered
# The command pipeline the controllers assume by default: the typical arm's (its mean delay, its speed loop).
_TYPICAL = PRESETS["typical"]
TYPICAL_DELAY = _TYPICAL.action_delay + 0.5 * _TYPICAL.action_delay_jitter
TYPICAL_LAG = _TYPICAL.velocity_time_constant


def _estimator_choice(estimator) -> str:
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator: expected one of {list(ESTIMATORS)}, got {estimator!r}")
    return str(estimator)


def _nonneg(name: str, value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name}: expected {what}, got {value}")
    return float(value)


class WithEstimator(Controller):
    """A controller fed a Kalman filter's estimates instead of the measurements (``estimator=kalman``).

    Each step the filter (``estimation.KalmanEstimator``) takes the observation and the commands sent, and the
    controller acts on ``KalmanEstimator.filtered_observation``: the estimated joints and speeds, the flange pose
    of the estimated joints on the nominal table corrected by the estimated calibration, and the errors to it.
    The filter's model is the command pipeline of a delay ``delay`` and the typical speed loop's lag; its noise
    figures are the typical arm's. Stateful: call ``actions`` (or ``predict``) once a step, ``executed`` when the
    arm received another command.

    Args:
        controller: The controller it feeds.
        delay: The command delay of the filter's model [s] (the controller's own where it has one).
        lag: The speed loop's time constant of the model [s].
    """

    stateful = True

    def __init__(self, controller: Controller, delay: float = TYPICAL_DELAY, lag: float = TYPICAL_LAG) -> None:
        super().__init__(controller.robot, controller.control_period, controller.control_mode)
        self.controller = controller
        self.estimator = KalmanEstimator(self.robot, PipelineModel(self.control_period, delay, lag))

    def velocities(self, obs: np.ndarray) -> np.ndarray:
        """The filtered law keeps the filter's state: use ``actions``."""
        raise TypeError(f"{self!r} keeps a filter's state: call actions() or predict() once a step")

    def actions(self, obs: np.ndarray, episode_start=None) -> np.ndarray:  # noqa: D102
        starts = episode_starts(obs, episode_start)
        self.estimator.observe(obs, starts)
        action = self.controller.actions(self.estimator.filtered_observation(obs), starts)
        self.estimator.sent(action.astype(float) * self._qd_max)
        return action

    def executed(self, actions: np.ndarray) -> None:  # noqa: D102
        self.controller.executed(actions)
        self.estimator.executed(actions)

    def __repr__(self) -> str:
        return f"WithEstimator({self.controller!r}, estimator='kalman')"


def _with_estimator(controller: Controller, estimator: str, delay: float = TYPICAL_DELAY) -> Controller:
    """``controller`` as it is (``estimator="none"``) or fed a Kalman filter (``"kalman"``)."""
    if _estimator_choice(estimator) == "none":
        return controller
    return WithEstimator(controller, delay=delay)


class MPC(Controller):
    """Linear time-varying model-predictive control of the flange pose over the previewed reference.

    Each control step it plans the commands of the next H periods (``mpc.TrackingQP``): the joints predicted
    through a model of the command pipeline (a delay ``delay``, a first-order speed loop of time constant ``lag``,
    the commands in flight), the nominal kinematics linearised along the previous plan's path, a cost on the pose
    error to the desired poses at ``t_{k+1} .. t_{k+H}`` (position and orientation, weighted as the reward) and on
    the commands' changes, hard bounds on the joint speeds, accelerations and positions, solved by OSQP; it sends
    the plan's first command. It needs the env's preview of the reference (``preview_steps >= horizon``: it reads
    the next desired pose and H - 1 previewed ones; ``make`` refuses an env with less, and
    ``required_env_options`` says what to build). ``docs/controllers.md`` says why its defaults are what they are.

    What it knows: the nominal model, its own commands, its model's figures (``delay``, ``lag``). What it reads:
    the measured joints and speeds, the observed flange pose, the next desired pose and the previewed ones. It
    closes the loop on the observed pose through the pose offset ``observed - nominal FK of the measured joints``,
    low-pass filtered with ``feedback`` (the share of a step's new measurement), which an external tracker makes
    the calibration error; with ``estimator="kalman"`` a Kalman filter (``estimation.KalmanEstimator``) gives the
    joints, speeds and calibration instead.

    Where no plan checks as the QP's optimum (OSQP finds it infeasible or runs out of iterations, and the exact
    solve of its active set fails too) it sends the previous plan's next command (``mpc.TrackingQP.solve``);
    ``fallbacks`` counts those steps over every batch row. Stateful: it keeps each row's plan, commands in flight
    and solver, and starts a row afresh at ``episode_start``.

    Args:
        horizon: H, the periods planned (an integer >= 1).
        delay: The command delay of the model [s] (>= 0, shorter than the horizon).
        lag: The speed loop's time constant of the model [s] (>= 0).
        rate: Weight of the commands' changes ``|u_j - u_{j-1}|^2`` (>= 0), relative to the flange's motion they
            make over a period at the arm's reach (the term is ``rate (reach dt)^2 |u_j - u_{j-1}|^2``).
        smoothing: Weight of their second differences ``|u_j - 2 u_{j-1} + u_{j-2}|^2``, relative as ``rate``
            (>= 0): what keeps the loop stable on an arm faster than the model.
        orientation_weight: Weight w of the orientation error, ``|e_p|^2 + w^2 |e_phi|^2`` [m/rad] (the reward's).
        acceleration: Bound on each joint's mean acceleration over a period [rad/s^2] (> 0; inf for none).
        feedback: Share of the newly measured pose offset taken each step (0 < feedback <= 1; the Kalman filter
            replaces it).
        estimator: "none" (the measurements) or "kalman" (``estimation.KalmanEstimator``).
        robot: Robot model or its name.
        control_period: Seconds between two actions.
        control_mode: "velocity" or "position" (the model is the speed loop's in both: a position increment acts
            over the same period).
        bounds: False drops every constraint (speeds, accelerations, positions), for checks of the law.
        settings: OSQP settings over ``mpc.OSQP_SETTINGS``.

    Attributes:
        fallbacks: Steps (over every batch row) sent from the previous plan.
        plan: Each row's last plan, the actions of the next H periods (n, H, 6).
        estimator: The Kalman filter (``estimator="kalman"``), or None.
        qp: The QP (``mpc.TrackingQP``): its ``solves`` and ``rescued`` counts.
    """

    stateful = True

    def __init__(
        self,
        horizon: int = 10,
        delay: float = TYPICAL_DELAY,
        lag: float = TYPICAL_LAG,
        rate: float = 0.01,
        smoothing: float = 0.1,
        orientation_weight: float = 0.1,
        acceleration: float = 40.0,
        feedback: float = 0.3,
        estimator: str = "none",
        robot: str | RobotSpec = UR3_SPEC,
        control_period: float = 0.04,
        control_mode: str = "velocity",
        bounds: bool = True,
        settings: dict | None = None,
    ) -> None:
        from ur3_gym.mpc import TrackingQP

        super().__init__(robot, control_period, control_mode)
        if isinstance(horizon, bool) or not isinstance(horizon, (int, float, np.integer, np.floating)) or not (
            np.isfinite(horizon) and horizon == int(horizon) and 1 <= horizon <= MAX_PREVIEW_STEPS
        ):
            raise ValueError(f"horizon: expected an integer number of periods in 1..{MAX_PREVIEW_STEPS} (the env "
                             f"previews at most {MAX_PREVIEW_STEPS} poses), got {horizon}")  # fmt: skip
        self.horizon = int(horizon)
        self.delay = _nonneg("delay", delay, "a finite number of seconds >= 0")
        if self.delay >= self.horizon * self.control_period:
            raise ValueError(f"delay: expected less than horizon x control_period = {self.horizon} x "
                             f"{self.control_period:g} s (a plan must act within its horizon), got {self.delay:g} s")
        self.lag = _nonneg("lag", lag, "a finite time constant [s] >= 0")
        self.rate = _nonneg("rate", rate, "a finite weight >= 0")
        self.smoothing = _nonneg("smoothing", smoothing, "a finite weight >= 0")
        self.orientation_weight = _nonneg("orientation_weight", orientation_weight, "a finite weight >= 0 [m/rad]")
        if isinstance(acceleration, bool) or not isinstance(acceleration, (int, float, np.integer, np.floating)) \
                or np.isnan(acceleration) or acceleration <= 0:
            raise ValueError(f"acceleration: expected a bound > 0 [rad/s^2] (inf for none), got {acceleration!r}")
        self.acceleration = float(acceleration)
        if isinstance(feedback, bool) or not isinstance(feedback, (int, float, np.integer, np.floating)) \
                or not 0 < feedback <= 1:
            raise ValueError(f"feedback: expected a share in (0, 1], got {feedback!r}")
        self.feedback = float(feedback)
        self.estimator_name = _estimator_choice(estimator)
        self.model = PipelineModel(self.control_period, self.delay, self.lag)
        self.qp = TrackingQP(self.robot, self.model, self.horizon, self.rate, self.orientation_weight,
                             None if np.isinf(self.acceleration) else self.acceleration, bounds, settings,
                             smoothing=self.smoothing)  # fmt: skip
        self.estimator = KalmanEstimator(self.robot, self.model) if self.estimator_name == "kalman" else None
        self._n = 0
        self._depth = max(self.model.pending, 2)  # the commands in flight, and the two the smoothing term reads
        self._history = np.zeros((0, self._depth, 6))  # commands sent [rad/s], newest first
        self._offset = np.zeros((0, 6))  # the filtered pose offset (base-frame twist) of each row

    @property
    def fallbacks(self) -> int:
        """Steps (over every batch row) without a plan that checks as the optimum: the previous plan's next command."""
        return self.qp.fallbacks

    @property
    def required_env_options(self) -> dict:
        """The env options it needs: the preview of its horizon (``{"preview_steps": horizon}``)."""
        return {"preview_steps": self.horizon}

    @property
    def plan(self) -> np.ndarray:
        """Each row's last plan (n, H, 6): the actions of the next H periods."""
        return self.qp.plan.copy()

    def velocities(self, obs: np.ndarray) -> np.ndarray:
        """The MPC keeps its plans: use ``actions``."""
        raise TypeError("MPC keeps its plans and the commands it sent: call actions() or predict() once a step")

    def _resize(self, n: int) -> None:
        if n != self._n:
            self._n = n
            self._history = np.zeros((n, self._depth, 6))
            self._offset = np.zeros((n, 6))
            self.qp.reset(n)

    def commands(self, obs: np.ndarray, episode_start=None) -> np.ndarray:
        """The plan's first joint speeds (n, 6) [rad/s], unclipped, for observations (n, 39 + 7 k); keeps the plans.

        ``actions`` is these over the speed limits, clipped (the bounds keep them inside already).
        """
        n, H = len(obs), self.horizon
        k = preview_steps_of(obs.shape[1])
        if k < H - 1:
            raise ValueError(f"observation: mpc with horizon={H} reads {H - 1} previewed poses, the observation has "
                             f"{k}; build the env with preview_steps={H}")  # fmt: skip
        self._resize(n)
        starts = episode_starts(obs, episode_start)
        self._history[starts] = 0.0
        calibration = offset = None
        if self.estimator is not None:
            self.estimator.observe(obs, starts)
            q0, v0, calibration = self.estimator.q, self.estimator.v, self.estimator.calibration
        else:
            q0, v0 = obs[:, _Q], obs[:, _QD]
            p_seen, R_seen = observed_pose(obs)
            T = kin.fk(q0[0], self.robot.dh)[None] if n == 1 else kin.fk(q0, self.robot.dh)
            measured = pose_error(p_seen, R_seen, T[:, :3, 3], T[:, :3, :3])  # observed minus nominal
            self._offset += self.feedback * (measured - self._offset)
            self._offset[starts] = measured[starts]
            offset = self._offset
        preview = obs[:, OBS_SIZE:OBS_SIZE + PREVIEW_POSE_SIZE * (H - 1)].reshape(n, H - 1, PREVIEW_POSE_SIZE)
        p_d = np.concatenate([obs[:, None, _P_NEXT], preview[:, :, :3]], axis=1)
        quat = np.concatenate([obs[:, None, _Q_NEXT], preview[:, :, 3:]], axis=1)
        quat = quat / np.linalg.norm(quat, axis=2, keepdims=True)
        R_d = kin.rotation_from_quaternion(quat.reshape(-1, 4)).reshape(n, H, 3, 3)
        z_bar, y_bar = self.qp.shifted(starts)
        qp = self.qp.build(q0, v0, self._history[:, : max(self.model.pending, 2)], p_d, R_d, z_bar, offset=offset,
                           calibration=calibration, starts=starts)
        plan = self.qp.solve(qp, z_bar, y_bar)
        return plan[:, 0] * self._qd_max

    def actions(self, obs: np.ndarray, episode_start=None) -> np.ndarray:
        """Actions (n, 6) of a batch: each row's plan's first command; rows of ``episode_start`` start afresh."""
        action = np.clip(self.commands(obs, episode_start) / self._qd_max, -1.0, 1.0).astype(np.float32)
        sent = action.astype(float) * self._qd_max  # what the arm gets: the float32 action's command
        self._history = np.roll(self._history, 1, axis=1)
        self._history[:, 0] = sent
        if self.estimator is not None:
            self.estimator.sent(sent)
        return action

    def executed(self, actions: np.ndarray) -> None:
        """The command in flight is the one the arm received: the newest entry of the history becomes ``actions``."""
        if self._n:
            self._history[:, 0] = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0) * self._qd_max
        if self.estimator is not None:
            self.estimator.executed(actions)

    def __repr__(self) -> str:
        return (f"MPC(horizon={self.horizon}, delay={self.delay:g}, lag={self.lag:g}, rate={self.rate:g}, "
                f"orientation_weight={self.orientation_weight:g}, acceleration={self.acceleration:g}, "
                f"feedback={self.feedback:g}, estimator={self.estimator_name!r})")


# ------------------------------------------------------------------------------------------- the registry


class Choice(str):
    """A spec argument that takes one word of a few (``estimator=kalman``): the word, knowing its choices.

    It formats as its word under any format spec, so the tables and help texts that write a number argument as
    ``f"{value:g}"`` write it too.

    Args:
        value: The word.
        choices: The words allowed.
    """

    choices: tuple[str, ...]

    def __new__(cls, value: str, choices) -> Choice:  # noqa: D102
        choices = tuple(choices)
        if value not in choices:
            raise ValueError(f"expected one of {list(choices)}, got {value!r}")
        made = super().__new__(cls, value)
        made.choices = choices
        return made

    def __getnewargs__(self) -> tuple:
        return str(self), self.choices

    def __format__(self, spec: str) -> str:
        return str(self)


class BuiltinController(NamedTuple):
    """One entry of ``BUILTIN_CONTROLLERS``.

    Attributes:
        factory: ``factory(robot, control_period, control_mode=..., **args)`` -> the controller.
        defaults: The spec's arguments (``name:key=value,...``) and their default values (numbers, or a
            ``Choice`` word); no others are taken.
        env_options: ``env_options(args) -> dict``: the env options the controller needs for its arguments
            (``{"preview_steps": H}`` for the MPC; ``required_env_options``), or None for none.
    """

    factory: Callable[..., Controller]
    defaults: dict[str, float | Choice]
    env_options: Callable[[dict], dict] | None = None


_NO_ESTIMATOR = Choice("none", ESTIMATORS)


def _clik(method: str):
    def factory(robot, dt, estimator="none", **kw):
        return _with_estimator(CLIK(method, robot=robot, control_period=dt, **kw), estimator)

    return factory


def _delay_compensated(robot, dt, estimator="none", **kw):
    controller = DelayCompensatedCLIK(robot=robot, control_period=dt, **kw)
    return _with_estimator(controller, estimator, controller.delay if controller.delay > 0 else TYPICAL_DELAY)


# name -> how to build it and which spec arguments it takes. The names are the policy names of evaluate.py and
# the bases of train.py --residual; never rename one (stored results and model zips name them).
BUILTIN_CONTROLLERS: dict[str, BuiltinController] = {
    "analytic-ik": BuiltinController(lambda robot, dt, **kw: AnalyticIK(robot, dt, **kw), {}),
    "clik-pinv": BuiltinController(_clik("pinv"), {"gain": 10.0, "estimator": _NO_ESTIMATOR}),
    "clik-transpose": BuiltinController(_clik("transpose"), {"gain": 10.0, "estimator": _NO_ESTIMATOR}),
    "clik-dls": BuiltinController(_clik("dls"), {"gain": 10.0, "damping": 0.05, "estimator": _NO_ESTIMATOR}),
    # DLS damped only near a singularity (sigma_min < eps): the pseudo-inverse elsewhere.
    "clik-adaptive-dls": BuiltinController(
        lambda robot, dt, estimator="none", **kw: _with_estimator(
            AdaptiveDLS(robot=robot, control_period=dt, **kw), estimator),
        {"gain": 10.0, "damping": 0.05, "eps": 0.05, "estimator": _NO_ESTIMATOR},
    ),
    # The adaptive DLS with a Smith predictor of a command delay of `delay` seconds.
    "clik-delay-compensated": BuiltinController(
        _delay_compensated, {"gain": 10.0, "damping": 0.05, "eps": 0.05, "delay": 0.0, "estimator": _NO_ESTIMATOR}
    ),
    # Model-predictive control over the previewed reference; the env must preview `horizon` poses.
    "mpc": BuiltinController(
        lambda robot, dt, **kw: MPC(robot=robot, control_period=dt, **kw),
        {"horizon": 10.0, "delay": TYPICAL_DELAY, "lag": TYPICAL_LAG, "rate": 0.01, "smoothing": 0.1,
         "orientation_weight": 0.1, "acceleration": 40.0, "feedback": 0.3, "estimator": _NO_ESTIMATOR},
        lambda args: {"preview_steps": _mpc_preview(args["horizon"])},
    ),
}


def _mpc_preview(horizon: float) -> int:
    """The preview an MPC of ``horizon`` steps needs, or a ValueError naming the argument before any env is made."""
    if not (float(horizon) == int(horizon) and 1 <= horizon <= MAX_PREVIEW_STEPS):
        raise ValueError(f"mpc: horizon: expected an integer 1..{MAX_PREVIEW_STEPS} (the env previews at most "
                         f"{MAX_PREVIEW_STEPS} poses), got {horizon:g}")
    return int(horizon)


PLUGIN_GROUP = "ur3_gym.controllers"  # the entry-point group of installed packages' controllers
_plugins_loaded = False


def register(name: str, factory: Callable, arguments: dict[str, float] | None = None) -> None:
    """Register a controller under ``name``: a policy spec like the built-in ones (``name:key=value,...``).

    Args:
        name: The spec's name (``evaluate.py --policy name:horizon=10``); not one already registered.
        factory: ``factory(robot, control_period, control_mode="velocity", **arguments)`` -> the controller (a
            ``Controller`` subclass, or any object with SB3's ``predict``; ``robot`` is a ``RobotSpec``).
        arguments: The spec arguments it takes and their defaults (numbers); no others are accepted.

    Raises:
        ValueError: The name is taken or not a spec name, or an argument default is not a number.
    """
    if not isinstance(name, str) or not name or any(c in name for c in ":,= "):
        raise ValueError(f"register: expected a name without ':', ',', '=' or spaces, got {name!r}")
    if name in BUILTIN_CONTROLLERS:
        raise ValueError(f"register: {name!r} is already a controller; pick another name")
    if not callable(factory):
        raise ValueError(f"register {name!r}: expected a callable factory, got {type(factory).__name__}")
    defaults = dict(arguments or {})
    for key, value in defaults.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"register {name!r}: argument {key!r} needs a number as its default, got {value!r}")
    BUILTIN_CONTROLLERS[name] = BuiltinController(factory, {k: float(v) for k, v in defaults.items()})


def load_plugins() -> list[str]:
    """Load the installed packages' controllers (entry-point group ``ur3_gym.controllers``), once; their names.

    Each entry point names a callable, called with no argument, that registers its controllers (``register``).
    """
    global _plugins_loaded
    if _plugins_loaded:
        return []
    _plugins_loaded = True
    from importlib.metadata import entry_points

    before = set(BUILTIN_CONTROLLERS)
    for entry in entry_points(group=PLUGIN_GROUP):
        entry.load()()
    return sorted(set(BUILTIN_CONTROLLERS) - before)


def controller_spec_forms() -> list[str]:
    """Every built-in controller as a spec with its arguments at their defaults (``clik-dls:gain=10,damping=0.05``).

    The help texts of the command lines list these, so a controller added to ``BUILTIN_CONTROLLERS`` is named there.
    """
    return [name + (":" + ",".join(f"{k}={v:g}" for k, v in entry.defaults.items()) if entry.defaults else "")
            for name, entry in BUILTIN_CONTROLLERS.items()]  # fmt: skip (a Choice formats as its word)


@dataclass(frozen=True)
class ControllerSpec:
    """A parsed built-in controller spec.

    Attributes:
        text: The spec as given, e.g. ``"clik-dls:gain=10,damping=0.05"``.
        name: A key of ``BUILTIN_CONTROLLERS``.
        args: Every number argument of that controller, the spec's values over the defaults, and the word
            arguments (``Choice``: ``estimator``) the spec gives.
    """

    text: str
    name: str
    args: dict


def parse_controller_spec(text: str, label: str = "controller") -> ControllerSpec:
    """Parse a built-in controller spec ``name[:key=value,...]`` (``"clik-dls:gain=10,damping=0.05"``).

    Args:
        text: The spec.
        label: What the spec is, for the error messages (e.g. "policy", "--residual").

    Returns:
        The parsed spec, every number argument filled in (the defaults of ``BUILTIN_CONTROLLERS``).

    Raises:
        ValueError: Unknown name (with the close matches), unknown argument, or a value that is not a number
            (or not one of a ``Choice`` argument's words).
    """
    name, _, rest = str(text).partition(":")
    if name not in BUILTIN_CONTROLLERS:
        load_plugins()
    if name not in BUILTIN_CONTROLLERS:
        raise ValueError(
            f"{label} {text!r}: unknown controller {name!r}; expected a built-in controller spec, one of "
            f"{list(BUILTIN_CONTROLLERS)}.{did_you_mean(name, BUILTIN_CONTROLLERS)}"
        )
    allowed = BUILTIN_CONTROLLERS[name].defaults
    # The numbers at their defaults; a word (a Choice) only where the spec gives it, so that the arguments of a
    # spec written before the word existed stay what they were (its default is the factory's).
    args = {k: v for k, v in allowed.items() if not isinstance(v, Choice)}
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq or key not in allowed:
            words = "".join(f"{k}={'|'.join(v.choices)} or " for k, v in sorted(allowed.items())
                            if isinstance(v, Choice))  # fmt: skip
            numbers = sorted(k for k, v in allowed.items() if not isinstance(v, Choice))
            raise ValueError(
                f"{label} {text!r}: expected arguments {words}key=value with key in {numbers or 'none'}, got {item!r}"
            )
        if isinstance(allowed[key], Choice):
            choices = allowed[key].choices
            if value not in choices:
                raise ValueError(f"{label} {text!r}: expected {key} one of {list(choices)}, got {value!r}."
                                 + did_you_mean(value, choices))  # fmt: skip
            args[key] = Choice(value, choices)
            continue
        try:
            args[key] = float(value)
        except ValueError:
            raise ValueError(f"{label} {text!r}: expected a number for {key}, got {value!r}") from None
    return ControllerSpec(text, name, args)


def _env_settings(env) -> tuple[RobotSpec, float, str]:
    """The robot, control period and control mode of an env (single, wrapped or the native vector env)."""
    base = getattr(env, "unwrapped", env)
    try:
        robot, dt = base.robot, base.dt
    except AttributeError:
        raise TypeError(
            f"env: expected a ur3_gym tracking env (a single env, a wrapped one or the native vector env, with "
            f".robot and .dt), got {type(env).__name__}"
        ) from None
    # Envs from before the control option have velocity control only.
    return resolve_robot(robot), float(dt), getattr(base, "control_mode", "velocity")


def make(
    spec: str | ControllerSpec,
    env=None,
    *,
    robot: str | RobotSpec | None = None,
    control_period: float | None = None,
    control_mode: str | None = None,
) -> Controller:
    """Build a built-in controller from its spec, for an env or for a robot and control period.

    ``make("clik-dls:gain=10,damping=0.05", env)`` configures it for the env's robot
    (``env.unwrapped.robot``), control period (``.dt``) and control mode (``.control_mode``; "velocity" for an
    env that has none). Without an env (a residual base before its env exists, a controller for a study) give
    ``robot`` and ``control_period`` instead: ``make(spec, robot="ur5e", control_period=0.04)``.

    Args:
        spec: A spec string (``parse_controller_spec``) or a parsed ``ControllerSpec``.
        env: The env the controller acts in: a single env, a wrapped one, or the native vector env.
        robot: Without ``env``: the robot model or its name.
        control_period: Without ``env``: seconds between two actions.
        control_mode: Without ``env``: "velocity" (the default) or "position".

    Returns:
        The controller.

    Raises:
        ValueError: A bad spec or value; both ``env`` and ``robot``/``control_period``/``control_mode``, or
            neither; an env without an option the controller needs (``required_env_options``: the MPC's preview).
        TypeError: ``env`` is not a tracking env.
    """
    parsed = spec if isinstance(spec, ControllerSpec) else parse_controller_spec(spec)
    if env is not None:
        _check_env_options(parsed, env)
        if robot is not None or control_period is not None or control_mode is not None:
            raise ValueError(
                "make: expected an env or robot, control_period (and control_mode), not both: the env gives its "
                f"own; got robot={robot!r}, control_period={control_period!r}, control_mode={control_mode!r}"
            )
        robot, control_period, control_mode = _env_settings(env)
    elif robot is None or control_period is None:
        raise ValueError(
            f"make: expected an env, or robot and control_period; got robot={robot!r}, "
            f"control_period={control_period!r}"
        )
    elif control_mode is None:
        control_mode = "velocity"
    factory = BUILTIN_CONTROLLERS[parsed.name].factory
    return factory(robot, control_period, control_mode=control_mode, **parsed.args)


def required_env_options(spec: str | ControllerSpec) -> dict:
    """The env options a controller spec needs (``{}`` for most; the MPC's ``{"preview_steps": horizon}``).

    The evaluation builds the env of a controller with these over its own options, as it does a model's recorded
    ones (``policies.specs.policy_env_kwargs``); ``make`` refuses an env without them.
    """
    parsed = spec if isinstance(spec, ControllerSpec) else parse_controller_spec(spec)
    need = BUILTIN_CONTROLLERS[parsed.name].env_options
    return {} if need is None else dict(need(parsed.args))


def _env_preview_steps(env) -> int:
    """The ``preview_steps`` of an env (single, wrapped or vector): its config's, else its observation's size."""
    base = getattr(env, "unwrapped", env)
    config = getattr(base, "config", None)
    if config is not None and hasattr(config, "preview_steps"):
        return int(config.preview_steps)
    space = getattr(base, "single_observation_space", None) or getattr(base, "observation_space", None)
    return preview_steps_of(space.shape[-1]) if space is not None else 0


def _check_env_options(parsed: ControllerSpec, env) -> None:
    """Refuse an env without an option the spec needs: one line naming it (the preview only, so far)."""
    need = required_env_options(parsed)
    if "preview_steps" in need:
        have = _env_preview_steps(env)
        if have < need["preview_steps"]:
            raise ValueError(f"env: {parsed.text!r} needs preview_steps >= {need['preview_steps']} (the desired "
                             f"poses it plans over), the env has preview_steps={have}; build it with "
                             f"preview_steps={need['preview_steps']}")  # fmt: skip


def check_robot(policy, env) -> None:
    """Refuse a policy built for another robot than the env simulates.

    A policy that carries a robot model (a ``Controller``, a residual policy through its base) acts on that
    model's kinematics; on an env of another robot its actions are wrong without any error. Policies without
    one (learned agents) are not checked. A policy built from the env (``make(spec, env)``, ``make_policy``)
    always passes.

    Args:
        policy: The policy (anything with ``predict``; its ``robot`` attribute is read if it has one).
        env: The env it is about to act in.

    Raises:
        ValueError: The policy's robot is not the env's; the message names both.
    """
    robot = getattr(policy, "robot", None)
    if not isinstance(robot, RobotSpec):
        return
    env_robot = _env_settings(env)[0]
    if robot == env_robot:
        return
    which = f"{robot.name}, another model than the env's of that name" if robot.name == env_robot.name else robot.name
    raise ValueError(
        f"policy {policy!r}: built for the robot {which}, but the env simulates the {env_robot.name}; "
        f"build it for the env, e.g. ur3_gym.controllers.make(spec, env)"
    )


def is_stateless(controller: Controller) -> bool:
    """Whether the controller's action is its law of the observation alone.

    Not so for a ``stateful`` class (the delay-compensated CLIK remembers the commands it sent) nor for a
    subclass that overrides ``predict`` or ``actions`` (a plugin's, which may keep a state of its own): using it
    as a residual's base would drop that state.
    """
    kind = type(controller)
    return not kind.stateful and kind.predict is Controller.predict and kind.actions is Controller.actions
