"""The controllers' base class: a control law on batches of observations, with SB3's ``predict``.

``Controller`` checks the observations, calls the law on (n, observation) arrays and scales its joint speeds to
actions; ``is_stateless`` says whether a controller's action is its law of the observation alone (a residual's
base must be). The laws themselves live in ``clik``, ``estimator`` and ``predictive``.
"""

from __future__ import annotations

import numpy as np

from ur3_gym.env.observation import OBS_SIZE, preview_steps_of
from ur3_gym.realism import CONTROL_MODES
from ur3_gym.robots import UR3_SPEC, RobotSpec, resolve_robot

__all__ = ["CONTROL_MODES", "Controller", "is_stateless"]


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


def is_stateless(controller: Controller) -> bool:
    """Whether the controller's action is its law of the observation alone.

    Not so for a ``stateful`` class (the delay-compensated CLIK remembers the commands it sent) nor for a
    subclass that overrides ``predict`` or ``actions`` (a plugin's, which may keep a state of its own): using it
    as a residual's base would drop that state.
    """
    kind = type(controller)
    return not kind.stateful and kind.predict is Controller.predict and kind.actions is Controller.actions
