"""Robot descriptions: the DH table plus the physical figures that the simulator and the limits need.

Pure Python and numpy, like ``ur3_gym.kinematics``. A robot is a parameter everywhere: environments,
controllers and the URDF generator take a ``RobotSpec``; ``UR3_SPEC`` is the default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ur3_gym import kinematics as kin

__all__ = ["RobotSpec", "Workspace", "UR3_SPEC", "ROBOTS", "DH_BASE_IN_BASE_LINK", "get_robot"]

# ROS puts base_link at Rz(pi) of the DH base (UR_FACTS.md); we follow it, so a pose in the DH base frame maps
# to the URDF/world frame as T_world = DH_BASE_IN_BASE_LINK @ T_dh. Rz(pi) is its own inverse.
DH_BASE_IN_BASE_LINK = np.diag([-1.0, -1.0, 1.0, 1.0])


@dataclass(frozen=True)
class Workspace:
    """The region random references are drawn from: a thick cylinder shell about the base axis (DH base frame).

    Attributes:
        radius: (min, max) distance of a point from the base z axis [m].
        height: (min, max) height of a point above the base [m].
    """

    radius: tuple[float, float]
    height: tuple[float, float]


@dataclass(frozen=True)
class RobotSpec:
    """Kinematic and physical description of a six-joint UR arm.

    Attributes:
        name: Model name, e.g. "UR3".
        dh: Official-convention DH table.
        masses: Link masses shoulder..wrist 3 [kg], length 6.
        base_mass: Mass of the base [kg].
        coms: Centres of mass in the DH link frames 1..6 [m], 6 x 3.
        q_min: Lower joint position limits [rad], length 6.
        q_max: Upper joint position limits [rad], length 6.
        qd_max: Joint speed limits [rad/s], length 6.
        effort: Joint effort limits [Nm], length 6.
        link_radii: Radii of the joint housings shoulder..wrist 3 [m], length 6, for the shapes and the
            solid-cylinder inertia approximation.
        base_radius: Radius of the base housing [m].
        home_q: The nominal configuration [rad] (official convention) whose IK branch the environments
            start from: shoulder lifted, elbow up, wrist pointing down.
        workspace: Where the random references of the tasks are drawn.
        urdf_name: File name of the generated URDF in the ``ur3_gym.assets`` package.
    """

    name: str
    dh: kin.DHTable
    masses: tuple[float, ...]
    base_mass: float
    coms: tuple[tuple[float, float, float], ...]
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    qd_max: tuple[float, ...]
    effort: tuple[float, ...]
    link_radii: tuple[float, ...]
    base_radius: float
    home_q: tuple[float, ...] = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
    workspace: Workspace = Workspace(radius=(0.2, 0.4), height=(0.1, 0.4))
    urdf_name: str = "ur3.urdf"

    def __post_init__(self) -> None:
        """Check that every per-joint field has six entries."""
        for field in ("masses", "q_min", "q_max", "qd_max", "effort", "link_radii"):
            if len(getattr(self, field)) != 6:
                raise ValueError(f"RobotSpec.{field}: expected 6 values, got {len(getattr(self, field))}")
        if np.shape(self.coms) != (6, 3):
            raise ValueError(f"RobotSpec.coms: expected shape (6, 3), got {np.shape(self.coms)}")

    @property
    def reach(self) -> float:
        """Upper arm plus forearm length |a2| + |a3| [m]: the scale the tasks' references are sized by."""
        return abs(self.dh.a[1]) + abs(self.dh.a[2])

    @property
    def home_q_array(self) -> np.ndarray:
        """Home configuration as a (6,) array [rad]."""
        return np.asarray(self.home_q, dtype=float)

    @property
    def urdf_path(self) -> str:
        """Path of the packaged URDF of this model."""
        from importlib import resources

        return str(resources.files("ur3_gym.assets").joinpath(self.urdf_name))

    @property
    def q_min_array(self) -> np.ndarray:
        """Lower joint limits as a (6,) array [rad]."""
        return np.asarray(self.q_min, dtype=float)

    @property
    def q_max_array(self) -> np.ndarray:
        """Upper joint limits as a (6,) array [rad]."""
        return np.asarray(self.q_max, dtype=float)

    @property
    def qd_max_array(self) -> np.ndarray:
        """Joint speed limits as a (6,) array [rad/s]."""
        return np.asarray(self.qd_max, dtype=float)


_DEG = math.pi / 180.0

# UR3 (CB3) figures from UR_FACTS.md. Position limits +-360 deg, elbow +-180 deg (the ROS files' addition);
# wrist 3 is unlimited on the real arm and kept at +-360 deg here, as in the ROS description.
UR3_SPEC = RobotSpec(
    name="UR3",
    dh=kin.UR3,
    masses=(2.0, 3.42, 1.26, 0.8, 0.8, 0.35),
    base_mass=2.0,
    coms=(
        (0.0, -0.02, 0.0),
        (0.13, 0.0, 0.1157),
        (0.05, 0.0, 0.0238),
        (0.0, 0.0, 0.01),
        (0.0, 0.0, 0.01),
        (0.0, 0.0, -0.02),
    ),
    q_min=(-360 * _DEG, -360 * _DEG, -180 * _DEG, -360 * _DEG, -360 * _DEG, -360 * _DEG),
    q_max=(360 * _DEG, 360 * _DEG, 180 * _DEG, 360 * _DEG, 360 * _DEG, 360 * _DEG),
    qd_max=(180 * _DEG, 180 * _DEG, 180 * _DEG, 360 * _DEG, 360 * _DEG, 360 * _DEG),
    effort=(56.0, 56.0, 28.0, 12.0, 12.0, 12.0),
    # Housing radii read off the UR3 dimension drawing (joint diameters ~90, ~75 and ~63 mm).
    link_radii=(0.045, 0.045, 0.0375, 0.032, 0.032, 0.032),
    base_radius=0.064,
)

ROBOTS: dict[str, RobotSpec] = {"ur3": UR3_SPEC}


def get_robot(name: str) -> RobotSpec:
    """The robot description registered under ``name`` (a key of ``ROBOTS``, case-insensitive).

    Raises:
        ValueError: Unknown name; the message lists the models.
    """
    key = str(name).lower()
    if key not in ROBOTS:
        raise ValueError(f"robot: expected one of {sorted(ROBOTS)}, got {name!r}")
    return ROBOTS[key]
