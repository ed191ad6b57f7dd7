"""Controllers fed a Kalman filter's estimates (the spec argument ``estimator=kalman``), and their pipeline model.

``WithEstimator`` wraps any controller; ``with_estimator`` is how the registry applies a spec's ``estimator``
word. ``TYPICAL_DELAY`` and ``TYPICAL_LAG`` are the command pipeline the controllers assume by default.
"""

from __future__ import annotations

import numpy as np

from ur3_gym.controllers.base import Controller
from ur3_gym.env.observation import episode_starts
from ur3_gym.estimation import KalmanEstimator, PipelineModel
from ur3_gym.realism import PRESETS

__all__ = ["ESTIMATORS", "TYPICAL_DELAY", "TYPICAL_LAG", "WithEstimator", "check_estimator", "with_estimator"]

ESTIMATORS = ("none", "kalman")  # the spec argument ``estimator``: the observation as measured, or filtered
# The command pipeline the controllers assume by default: the typical arm's (its mean delay, its speed loop).
_TYPICAL = PRESETS["typical"]
TYPICAL_DELAY = _TYPICAL.action_delay + 0.5 * _TYPICAL.action_delay_jitter
TYPICAL_LAG = _TYPICAL.velocity_time_constant


def check_estimator(estimator) -> str:
    """The spec argument ``estimator`` as a plain word, or a ValueError naming ``ESTIMATORS``."""
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator: expected one of {list(ESTIMATORS)}, got {estimator!r}")
    return str(estimator)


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


def with_estimator(controller: Controller, estimator: str, delay: float = TYPICAL_DELAY) -> Controller:
    """``controller`` as it is (``estimator="none"``) or fed a Kalman filter (``"kalman"``)."""
    if check_estimator(estimator) == "none":
        return controller
    return WithEstimator(controller, delay=delay)
