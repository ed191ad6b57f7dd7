"""ur3_gym: a Gymnasium benchmark for UR3 Cartesian trajectory tracking.

The kinematics (``ur3_gym.kinematics``) is pure numpy and can be used on its own.
"""

from ur3_gym.sim import UR3_URDF

__version__ = "0.1.0"
__all__ = ["UR3_URDF", "__version__"]
