"""The model-predictive controller: ``MPC``, which plans over the env's preview of the reference.

Its QP (``ur3_gym.mpc.TrackingQP``) is built and solved there; this module holds the controller around it: the
pipeline model, the pose feedback or the Kalman filter, and the commands in flight.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.controllers.base import Controller
from ur3_gym.controllers.estimator import TYPICAL_DELAY, TYPICAL_LAG, check_estimator
from ur3_gym.env.observation import OBS_SIZE, PREVIEW_POSE_SIZE, episode_starts, obs_slice, preview_steps_of
from ur3_gym.env.options import MAX_PREVIEW_STEPS
from ur3_gym.estimation import KalmanEstimator, PipelineModel, observed_pose, pose_error
from ur3_gym.mpc import ArmState, QPWeights, TrackingQP
from ur3_gym.robots import UR3_SPEC, RobotSpec

__all__ = ["MPC", "MPCSettings"]

_Q = obs_slice("q")
_QD = obs_slice("qd")
_P_NEXT = obs_slice("desired_position")
_Q_NEXT = obs_slice("desired_quaternion")


def _nonneg(name: str, value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name}: expected {what}, got {value}")
    return float(value)


@dataclasses.dataclass(frozen=True)
class MPCSettings:
    """The MPC's horizon, model figures, weights and bounds: the keys of its spec (``mpc:horizon=10,...``).

    Each value is checked when the settings are made (a ValueError naming the key); the delay is checked against
    the horizon by ``MPC``, which knows the control period.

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
        bounds: False drops every constraint (speeds, accelerations, positions), for checks of the law.
        osqp: OSQP settings over ``mpc.OSQP_SETTINGS``.

    """

    horizon: int = 10
    delay: float = TYPICAL_DELAY
    lag: float = TYPICAL_LAG
    rate: float = 0.01
    smoothing: float = 0.1
    orientation_weight: float = 0.1
    acceleration: float = 40.0
    feedback: float = 0.3
    estimator: str = "none"
    bounds: bool = True
    osqp: dict | None = None

    def __post_init__(self) -> None:
        horizon = self.horizon
        if isinstance(horizon, bool) or not isinstance(horizon, (int, float, np.integer, np.floating)) or not (
            np.isfinite(horizon) and horizon == int(horizon) and 1 <= horizon <= MAX_PREVIEW_STEPS
        ):
            raise ValueError(f"horizon: expected an integer number of periods in 1..{MAX_PREVIEW_STEPS} (the env "
                             f"previews at most {MAX_PREVIEW_STEPS} poses), got {horizon}")  # fmt: skip
        checked = {"horizon": int(horizon),
                   "delay": _nonneg("delay", self.delay, "a finite number of seconds >= 0"),
                   "lag": _nonneg("lag", self.lag, "a finite time constant [s] >= 0"),
                   "rate": _nonneg("rate", self.rate, "a finite weight >= 0"),
                   "smoothing": _nonneg("smoothing", self.smoothing, "a finite weight >= 0"),
                   "orientation_weight": _nonneg("orientation_weight", self.orientation_weight,
                                                 "a finite weight >= 0 [m/rad]")}  # fmt: skip
        acceleration = self.acceleration
        if isinstance(acceleration, bool) or not isinstance(acceleration, (int, float, np.integer, np.floating)) \
                or np.isnan(acceleration) or acceleration <= 0:
            raise ValueError(f"acceleration: expected a bound > 0 [rad/s^2] (inf for none), got {acceleration!r}")
        feedback = self.feedback
        if isinstance(feedback, bool) or not isinstance(feedback, (int, float, np.integer, np.floating)) \
                or not 0 < feedback <= 1:
            raise ValueError(f"feedback: expected a share in (0, 1], got {feedback!r}")
        checked.update(acceleration=float(acceleration), feedback=float(feedback),
                       estimator=check_estimator(self.estimator), bounds=bool(self.bounds))
        for name, value in checked.items():  # the checked values, as numbers of one type (a spec gives floats)
            object.__setattr__(self, name, value)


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
        settings: Its horizon, model figures, weights, bounds and estimator (``MPCSettings``; the spec's keys).
        robot: Robot model or its name.
        control_period: Seconds between two actions.
        control_mode: "velocity" or "position" (the model is the speed loop's in both: a position increment acts
            over the same period).

    Attributes:
        fallbacks: Steps (over every batch row) sent from the previous plan.
        plan: Each row's last plan, the actions of the next H periods (n, H, 6).
        estimator: The Kalman filter (``estimator="kalman"``), or None.
        qp: The QP (``mpc.TrackingQP``): its ``solves`` and ``rescued`` counts.
    """

    stateful = True

    def __init__(self, settings: MPCSettings | None = None, robot: str | RobotSpec = UR3_SPEC,
                 control_period: float = 0.04, control_mode: str = "velocity") -> None:  # fmt: skip
        super().__init__(robot, control_period, control_mode)
        settings = MPCSettings() if settings is None else settings
        if not isinstance(settings, MPCSettings):
            raise TypeError(f"settings: expected an MPCSettings, got {type(settings).__name__}")
        self.settings = settings
        self.horizon, self.delay, self.lag = settings.horizon, settings.delay, settings.lag
        self.rate, self.smoothing = settings.rate, settings.smoothing
        self.orientation_weight = settings.orientation_weight
        self.acceleration, self.feedback = settings.acceleration, settings.feedback
        if self.delay >= self.horizon * self.control_period:
            raise ValueError(f"delay: expected less than horizon x control_period = {self.horizon} x "
                             f"{self.control_period:g} s (a plan must act within its horizon), got {self.delay:g} s")
        self.estimator_name = settings.estimator
        self.model = PipelineModel(self.control_period, self.delay, self.lag)
        weights = QPWeights(self.horizon, self.rate, self.orientation_weight,
                            None if np.isinf(self.acceleration) else self.acceleration, self.smoothing,
                            settings.bounds, settings.osqp)  # fmt: skip
        self.qp = TrackingQP(self.robot, self.model, weights)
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
        state = ArmState(q0, v0, self._history[:, : max(self.model.pending, 2)], offset, calibration, starts)
        qp = self.qp.build(state, p_d, R_d, z_bar)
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
