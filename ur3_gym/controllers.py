"""Classical controllers of the UR3 kinematics report, as policies with stable-baselines3's ``predict``.

They read only the observation (``ur3_gym.observation``) and the robot model, and emit actions in the
environments' action space: joint velocities normalised by the speed limits and clipped to [-1, 1], so they
meet the same limits as a learned agent. Code that evaluates an SB3 model evaluates them unchanged.

* ``AnalyticIK``: at each control instant, the IK solution of the next desired pose nearest the current
  joints (``ik_closest``: branch continuity), commanded as the velocity that reaches it in one period.
* ``CLIK``: closed-loop inverse kinematics (Siciliano et al., sec. 3.7) with the error
  ``e = [p_d - p; e_o]`` (``e_o`` the quaternion error of Chiaverini & Siciliano):

  - ``"pinv"``: ``q_dot = J^+ (v_d + K e)``,
  - ``"transpose"``: ``q_dot = J^T K e``,
  - ``"dls"``: ``q_dot = J^T (J J^T + lambda^2 I)^-1 (v_d + K e)`` (damped least squares).

* ``AdaptiveDLS``: damped least squares whose damping grows only near a singularity, from the smallest
  singular value of J (Maciejewski & Klein 1988; Chiaverini 1997): ``lambda^2 = lambda_max^2 (1 -
  (sigma_min / eps)^2)`` when ``sigma_min < eps``, 0 above, so it is the pseudo-inverse away from the
  singularities and a DLS of damping up to ``lambda_max`` at one.
"""

from __future__ import annotations

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.observation import OBS_SIZE, obs_slice, obs_span
from ur3_gym.robots import UR3_SPEC, RobotSpec

__all__ = ["Controller", "AnalyticIK", "CLIK", "CLIK_METHODS", "AdaptiveDLS", "adaptive_dls_velocities"]

CLIK_METHODS = ("pinv", "transpose", "dls")

_Q = obs_slice("q")
_P_NEXT = obs_slice("desired_position")
_Q_NEXT = obs_slice("desired_quaternion")
_TWIST = obs_span("desired_linear_velocity", "desired_angular_velocity")  # raises if the table splits them
_ERROR = obs_span("position_error", "orientation_error")


class Controller:
    """Base class: SB3-style ``predict`` over a single observation or a batch of them.

    Args:
        robot: Robot model.
        control_period: Seconds between two actions (the environment's ``dt``).
    """

    def __init__(self, robot: RobotSpec = UR3_SPEC, control_period: float = 0.04) -> None:
        if not (np.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control_period: expected a positive number of seconds, got {control_period}")
        self.robot = robot
        self.control_period = float(control_period)
        self._qd_max = robot.qd_max_array

    def joint_velocities(self, obs: np.ndarray) -> np.ndarray:
        """Joint velocities [rad/s] (6,) for one observation (float64); subclasses implement the law."""
        raise NotImplementedError

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Action(s) for an observation (39,) or a batch (n, 39), as SB3's ``BasePolicy.predict``.

        Args:
            observation: Observation(s).
            state: Recurrent state; unused, returned as given.
            episode_start: Episode starts; unused (the controllers are memoryless).
            deterministic: Unused (the controllers are deterministic).

        Returns:
            ``(action, state)``: action (6,) or (n, 6) float32 in [-1, 1].
        """
        obs = np.asarray(observation, dtype=float)
        if obs.shape[-1:] != (OBS_SIZE,) or obs.ndim not in (1, 2):
            raise ValueError(f"observation: expected shape ({OBS_SIZE},) or (n, {OBS_SIZE}), got {obs.shape}")
        if not np.isfinite(obs).all():
            raise ValueError("observation: expected finite values, got NaN or inf")
        if obs.ndim == 2:
            return np.stack([self._action(o) for o in obs]), state
        return self._action(obs), state

    def _action(self, obs: np.ndarray) -> np.ndarray:
        qd = self.joint_velocities(obs)
        return np.clip(qd / self._qd_max, -1.0, 1.0).astype(np.float32)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class AnalyticIK(Controller):
    """Exact inverse kinematics of the next desired pose, reached in one control period.

    Where the next pose has no solution within the joint limits the arm holds still (zero velocity) and
    ``unreachable_steps`` counts it.

    Args:
        robot: Robot model.
        control_period: Seconds between two actions.
    """

    def __init__(self, robot: RobotSpec = UR3_SPEC, control_period: float = 0.04) -> None:
        super().__init__(robot, control_period)
        self.unreachable_steps = 0

    def joint_velocities(self, obs: np.ndarray) -> np.ndarray:  # noqa: D102
        q = obs[_Q]
        T = np.eye(4)
        Q = obs[_Q_NEXT]
        T[:3, :3] = kin.rotation_from_quaternion(Q / np.linalg.norm(Q))  # float32 observation: renormalise
        T[:3, 3] = obs[_P_NEXT]
        try:
            target = kin.ik_closest(T, q, self.robot.dh, self.robot.q_min_array, self.robot.q_max_array)
        except kin.UnreachablePoseError:
            self.unreachable_steps += 1
            return np.zeros(6)
        return (target - q) / self.control_period


class CLIK(Controller):
    """Closed-loop inverse kinematics with the Jacobian pseudo-inverse, transpose or damped least squares.

    Args:
        method: "pinv", "transpose" or "dls".
        gain: K, scalar or (6,) [1/s]; the report used 1 and 10.
        damping: lambda of "dls" [m]; ignored otherwise.
        robot: Robot model.
        control_period: Seconds between two actions.
    """

    def __init__(
        self,
        method: str = "pinv",
        gain: float | np.ndarray = 10.0,
        damping: float = 0.05,
        robot: RobotSpec = UR3_SPEC,
        control_period: float = 0.04,
    ) -> None:
        super().__init__(robot, control_period)
        if method not in CLIK_METHODS:
            raise ValueError(f"method: expected one of {CLIK_METHODS}, got {method!r}")
        gain_arr = np.broadcast_to(np.asarray(gain, dtype=float), (6,))
        if not (np.isfinite(gain_arr).all() and (gain_arr >= 0).all()):
            raise ValueError(f"gain: expected finite K >= 0 (scalar or 6 values), got {gain}")
        if not (np.isfinite(damping) and damping >= 0):
            raise ValueError(f"damping: expected a finite lambda >= 0, got {damping}")
        self.method = method
        self.gain = gain_arr
        self.damping = float(damping)

    def joint_velocities(self, obs: np.ndarray) -> np.ndarray:  # noqa: D102
        J = kin.jacobian(obs[_Q], self.robot.dh)
        e = obs[_ERROR]
        if self.method == "transpose":
            return J.T @ (self.gain * e)
        u = obs[_TWIST] + self.gain * e
        if self.method == "pinv":
            return np.linalg.pinv(J) @ u
        return J.T @ np.linalg.solve(J @ J.T + self.damping**2 * np.eye(6), u)

    def __repr__(self) -> str:
        gain = self.gain[0] if np.all(self.gain == self.gain[0]) else self.gain.tolist()
        extra = f", damping={self.damping}" if self.method == "dls" else ""
        return f"CLIK(method={self.method!r}, gain={gain}{extra})"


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

    ``q_dot = J^#(v_d + K e)`` with ``J^#`` the adaptively damped inverse of the geometric Jacobian.

    Args:
        gain: K, scalar or (6,) [1/s].
        damping: lambda_max, the damping at an exact singularity (>= 0).
        eps: sigma_min below which the damping is switched on (> 0).
        robot: Robot model.
        control_period: Seconds between two actions.
    """

    def __init__(
        self,
        gain: float | np.ndarray = 10.0,
        damping: float = 0.05,
        eps: float = 0.05,
        robot: RobotSpec = UR3_SPEC,
        control_period: float = 0.04,
    ) -> None:
        super().__init__(robot, control_period)
        gain_arr = np.broadcast_to(np.asarray(gain, dtype=float), (6,))
        if not (np.isfinite(gain_arr).all() and (gain_arr >= 0).all()):
            raise ValueError(f"gain: expected finite K >= 0 (scalar or 6 values), got {gain}")
        if not (np.isfinite(damping) and damping >= 0):
            raise ValueError(f"damping: expected a finite lambda_max >= 0, got {damping}")
        if not (np.isfinite(eps) and eps > 0):
            raise ValueError(f"eps: expected a finite singular-value threshold > 0, got {eps}")
        self.gain = gain_arr
        self.damping = float(damping)
        self.eps = float(eps)

    def joint_velocities(self, obs: np.ndarray) -> np.ndarray:  # noqa: D102
        J = kin.jacobian(obs[_Q], self.robot.dh)
        return adaptive_dls_velocities(J, obs[_TWIST] + self.gain * obs[_ERROR], self.damping, self.eps)

    def batch_joint_velocities(self, obs: np.ndarray) -> np.ndarray:
        """Joint velocities (n, 6) of a batch of observations (n, 39) in one set of array operations."""
        J = kin.jacobian(obs[:, _Q], self.robot.dh)
        return adaptive_dls_velocities(J, obs[:, _TWIST] + self.gain * obs[:, _ERROR], self.damping, self.eps)

    def __repr__(self) -> str:
        gain = self.gain[0] if np.all(self.gain == self.gain[0]) else self.gain.tolist()
        return f"AdaptiveDLS(gain={gain}, damping={self.damping}, eps={self.eps})"
