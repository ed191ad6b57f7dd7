"""One episode's random draws of the realism terms: the calibration error, the sensor biases, the jitter.

``draw_episode`` (and ``draw_episode_arrays`` for N envs) makes them at reset from the env's generator;
``perturbed_table`` is the true kinematic table of a calibration error, ``measure_joints`` the encoders' reading.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.realism.settings import Realism

__all__ = ["EpisodeArrays", "EpisodeDraws", "draw_episode", "draw_episode_arrays", "measure_joints", "perturbed_table"]

@dataclass
class EpisodeDraws:
    """The random draws of one env's episode, made at reset from the env's generator.

    Attributes:
        dh: The true DH table of the simulated arm this episode (the nominal one without calibration error).
        bias: Constant offsets of the measured joints (6,) [rad].
        joint_noise: (n_steps + 1, 6) white noise of the measured joints at each instant [rad], or None.
        delay_jitter: (n_steps,) extra delay of each command [s], or None.
        pose_noise: (n_steps + 1, 6) tracker noise at each instant: position [m], rotation vector [rad], or None.
    """

    dh: kin.DHTable
    bias: np.ndarray
    joint_noise: np.ndarray | None
    delay_jitter: np.ndarray | None
    pose_noise: np.ndarray | None


class EpisodeArrays(NamedTuple):
    """``EpisodeDraws`` with the calibration error as its deviation from the nominal table, not a table.

    Attributes:
        deviation: (6, 4) deviations [a, d, alpha, offset] of the true table (``perturbed_table``), or None
            (the nominal table: no calibration error).
        bias, joint_noise, delay_jitter, pose_noise: As ``EpisodeDraws``'s.
    """

    deviation: np.ndarray | None
    bias: np.ndarray
    joint_noise: np.ndarray | None
    delay_jitter: np.ndarray | None
    pose_noise: np.ndarray | None


def perturbed_table(dh: kin.DHTable, deviation: np.ndarray) -> kin.DHTable:
    """``dh`` with (6, 4) deviations [a, d, alpha, offset] added (a table the IK no longer solves; FK does)."""
    dev = np.asarray(deviation, dtype=float)
    return kin.DHTable(
        d=np.add(dh.d, dev[:, 1]),
        a=np.add(dh.a, dev[:, 0]),
        alpha=np.add(dh.alpha, dev[:, 2]),
        offset=np.add(dh.offset, dev[:, 3]),
        name=f"{dh.name} (true)",
    )


def draw_episode(realism: Realism, rng: np.random.Generator, n_steps: int, dh: kin.DHTable) -> EpisodeDraws:
    """The episode's draws from ``rng``, in the documented order; a term that is off draws nothing.

    Args:
        realism: The terms.
        rng: The env's generator.
        n_steps: Episode length [control steps].
        dh: The nominal table.

    Returns:
        The draws.
    """
    draws = draw_episode_arrays(realism, rng, n_steps)
    true_dh = dh if draws.deviation is None else perturbed_table(dh, draws.deviation)
    return EpisodeDraws(true_dh, *draws[1:])


def draw_episode_arrays(realism: Realism, rng: np.random.Generator, n_steps: int) -> EpisodeArrays:
    """``draw_episode``'s draws (the same numbers from ``rng``), the true table as its deviation.

    For a batch of envs that holds its true tables as arrays: a ``DHTable`` checks its columns when made.
    """
    deviation = None
    if realism.draws_calibration:
        deviation = np.zeros((6, 4)) if realism.dh_error is None else np.array(realism.dh_error)
        if any(s > 0 for s in realism.dh_error_std):
            deviation = deviation + rng.standard_normal((6, 4)) * np.asarray(realism.dh_error_std)
    bias = rng.standard_normal(6) * realism.joint_bias_std if realism.joint_bias_std > 0 else np.zeros(6)
    noise = rng.standard_normal((n_steps + 1, 6)) * realism.joint_noise_std if realism.joint_noise_std > 0 else None
    jitter = rng.uniform(0.0, realism.action_delay_jitter, n_steps) if realism.action_delay_jitter > 0 else None
    pose = None
    if realism.pose_sensor_noise is not None:
        position, rotation = realism.pose_sensor_noise
        pose = rng.standard_normal((n_steps + 1, 6)) * np.array([position] * 3 + [rotation] * 3)
    return EpisodeArrays(deviation, bias, noise, jitter, pose)


def measure_joints(q_true: np.ndarray, bias: np.ndarray, noise, resolution: float) -> np.ndarray:
    """Encoder reading: ``round((q + bias + noise) / resolution) * resolution`` (no rounding when 0)."""
    q = q_true + bias
    if noise is not None:
        q = q + noise
    if resolution > 0:
        q = np.round(q / resolution) * resolution
    return q
