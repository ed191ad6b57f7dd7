"""ur3_gym: a Gymnasium benchmark for UR3 Cartesian trajectory tracking.

``import ur3_gym`` registers the environments listed in ``ENV_IDS`` with Gymnasium. The kinematics
(``ur3_gym.kinematics``) is pure numpy and can be used on its own.
"""

import gymnasium as gym

from ur3_gym.sim import UR3_URDF

__version__ = "0.1.0"

# id -> entry point. Options such as sim="kinematic" are keyword arguments of gym.make.
_ENVS = {
    "UR3LineTracking-v0": "ur3_gym.envs:UR3LineTrackingEnv",
    "UR3CircleTracking-v0": "ur3_gym.envs:UR3CircleTrackingEnv",
}
for _env_id, _entry_point in _ENVS.items():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point=_entry_point)

ENV_IDS = tuple(_ENVS)

__all__ = ["ENV_IDS", "UR3_URDF", "__version__"]
