"""Robot models: the ``RobotSpec`` of each UR arm (``specs``) and the URDF generated from it (``urdf``).

Owns the seven models' DH tables, masses, inertias and limits, and their URDF files (``ur3_gym/assets``). May
import ``ur3_gym.kinematics`` only. ``ur3_gym.robots`` hands on the names of ``specs``.
"""

from ur3_gym.robots.specs import (
    DH_BASE_IN_BASE_LINK,
    ROBOTS,
    UR3_SPEC,
    RobotSpec,
    Workspace,
    get_robot,
    resolve_robot,
    ros_link_to_dh,
)

__all__ = [
    "RobotSpec",
    "Workspace",
    "UR3_SPEC",
    "ROBOTS",
    "DH_BASE_IN_BASE_LINK",
    "get_robot",
    "resolve_robot",
    "ros_link_to_dh",
]
