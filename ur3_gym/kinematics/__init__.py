"""Kinematics of the Universal Robots arms: FK, geometric Jacobian, analytic IK, rotations.

The design behind it: ``docs/design.md``, section ``ur3_gym.kinematics``.
"""

from ur3_gym.kinematics.checks import check_joints, check_transform
from ur3_gym.kinematics.dh import (
    PRESETS,
    REPORT_JOINT_OFFSET,
    UR3,
    UR3_REPORT,
    UR3E,
    UR5,
    UR5E,
    UR10,
    UR10E,
    UR16E,
    DHTable,
    report_to_ur,
    ur_to_report,
)
from ur3_gym.kinematics.forward import (
    fk,
    fk_and_jacobian,
    fk_tables,
    fk_with_quaternion,
    frames,
    jacobian,
    manipulability,
)
from ur3_gym.kinematics.inverse import UnreachablePoseError, ik, ik_closest, ik_path
from ur3_gym.kinematics.rotations import (
    axis_angle,
    orientation_error_angle,
    quaternion_error,
    quaternion_from_rotation,
    rotation_from_quaternion,
    rotation_from_rotation_vector,
    rotation_from_rpy_zyx,
    rotation_vector,
    rpy_zyx_from_rotation,
    wrap_angle,
)

__all__ = [
    "DHTable",
    "UR3",
    "UR3E",
    "UR5",
    "UR5E",
    "UR10",
    "UR10E",
    "UR16E",
    "UR3_REPORT",
    "PRESETS",
    "REPORT_JOINT_OFFSET",
    "UnreachablePoseError",
    "fk",
    "fk_tables",
    "rotation_from_rotation_vector",
    "fk_and_jacobian",
    "frames",
    "jacobian",
    "ik",
    "ik_closest",
    "ik_path",
    "report_to_ur",
    "ur_to_report",
    "manipulability",
    "rpy_zyx_from_rotation",
    "rotation_from_rpy_zyx",
    "quaternion_from_rotation",
    "rotation_from_quaternion",
    "quaternion_error",
    "fk_with_quaternion",
    "orientation_error_angle",
    "rotation_vector",
    "axis_angle",
    "wrap_angle",
    "check_joints",
    "check_transform",
]
