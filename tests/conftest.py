"""What several test modules share: the published figures of the UR models, test joint states, the reference IK walk,
and a fixture that runs torch on one thread.

Written here once, independently of ``ur3_gym`` (the figures from UR_FACTS.md, the walk from the kinematics'
``ik_closest`` alone), so that a transcription slip in the package fails the tests that compare with them.
Imported as ``from conftest import ...`` (``tests/`` is on the path: pytest's rootdir-relative import).
"""

import math

import numpy as np
import pytest

from ur3_gym import kinematics as kin
from ur3_gym.threads import torch_threads_set

DEG = math.pi / 180
MODELS = ["ur3", "ur3e", "ur5", "ur5e", "ur10", "ur10e", "ur16e"]

# UR_FACTS.md section 1: the sum of all seven masses [kg]; sections 2-3: speed [deg/s] and effort [Nm] limits.
PUBLISHED_MASS_SUM = {
    "ur3": 10.63, "ur3e": 10.7985, "ur5": 21.0489, "ur5e": 21.7, "ur10": 32.435, "ur10e": 33.104, "ur16e": 31.26,
}  # fmt: skip
PUBLISHED_SPEED_DEG = {
    "ur3": [180, 180, 180, 360, 360, 360],
    "ur3e": [180, 180, 180, 360, 360, 360],
    "ur5": [180] * 6,
    "ur5e": [180] * 6,
    "ur10": [120, 120, 180, 180, 180, 180],
    "ur10e": [120, 120, 180, 180, 180, 180],
    "ur16e": [120, 120, 180, 180, 180, 180],
}
PUBLISHED_EFFORT = {
    "ur3": [56, 56, 28, 12, 12, 12],
    "ur3e": [54, 54, 28, 9, 9, 9],
    "ur5": [150, 150, 150, 28, 28, 28],
    "ur5e": [150, 150, 150, 28, 28, 28],
    "ur10": [330, 330, 150, 56, 56, 56],
    "ur10e": [330, 330, 150, 54, 54, 54],
    "ur16e": [330, 330, 150, 54, 54, 54],
}
Q0 = np.array([0.3, -1.2, 1.0, -1.4, -1.5, 0.2])
QD = np.array([0.5, -0.4, 0.6, -0.8, 0.9, 1.0])
FOLDED = np.array([0.0, -math.pi / 2, 175 * DEG, 0.0, 0.0, 0.0])  # upper arm up, forearm folded back down


def exact_path_of_poses(T, robot):
    """``exact_joint_path`` of tabulated poses (n, 4, 4): one IK call per instant, from the home pose."""
    q = kin.ik_closest(T[0], robot.home_q_array, robot.dh, robot.q_min_array, robot.q_max_array)
    path = [q]
    for pose in T[1:]:
        q = kin.ik_closest(pose, q, robot.dh, robot.q_min_array, robot.q_max_array)
        path.append(q)
    return np.array(path)


@pytest.fixture
def one_torch_thread():
    """Torch on one thread within the test, the caller's count after it (``pytest.mark.usefixtures``)."""
    with torch_threads_set(1):
        yield
