"""A user's own classical controller, registered as a plugin: a policy spec like the built-in ones.

``register()`` below makes ``pd-clik`` a spec (``pd-clik:gain=8,feedforward=1``) in this process. To make an
installed package's controller a spec in every process (``evaluate.py --policy pd-clik:gain=8``, the
leaderboard, PyBullet's worker processes), declare the function in the package's entry points::

    [project.entry-points."ur3_gym.controllers"]
    pd-clik = "examples.plugin_controller:register"

ur3_gym calls each ``ur3_gym.controllers`` entry point once, when it first meets a name it does not know.
"""

from __future__ import annotations

import numpy as np

from ur3_gym import controllers
from ur3_gym import kinematics as kin
from ur3_gym.env.observation import obs_slice

_Q, _E = obs_slice("q"), slice(obs_slice("position_error").start, obs_slice("orientation_error").stop)
_V, _W = obs_slice("desired_linear_velocity"), obs_slice("desired_angular_velocity")


class PDClik(controllers.Controller):
    """CLIK with the pseudo-inverse and a scaled feed-forward: ``q_dot = J^+ (f v_d + K e)``.

    Args:
        robot: The robot (a ``RobotSpec``).
        control_period: Seconds between actions.
        control_mode: "velocity" or "position".
        gain: K.
        feedforward: f, the share of the reference's twist fed forward.
    """

    def __init__(self, robot, control_period, control_mode="velocity", gain=8.0, feedforward=1.0) -> None:
        super().__init__(robot, control_period, control_mode)
        self.gain, self.feedforward = float(gain), float(feedforward)

    def joint_velocities(self, obs: np.ndarray) -> np.ndarray:  # noqa: D102
        J = kin.jacobian(obs[_Q], self.robot.dh)
        twist = np.concatenate([obs[_V], obs[_W]])
        return np.linalg.pinv(J) @ (self.feedforward * twist + self.gain * obs[_E])


def register() -> None:
    """Register ``pd-clik`` (the entry point's function: ur3_gym calls it)."""
    if "pd-clik" not in controllers.BUILTIN_CONTROLLERS:
        controllers.register("pd-clik", PDClik, {"gain": 8.0, "feedforward": 1.0})


register()
