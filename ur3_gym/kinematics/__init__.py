"""Kinematics of the Universal Robots arms: FK, geometric Jacobian, analytic IK, rotations.

Pure numpy: nothing here knows PyBullet or Gymnasium, so the package can be used and tested on its own.

Modules by concern; every public name is re-exported here, so ``from ur3_gym import kinematics as kin; kin.fk``
is the way to use them:

* ``dh``: ``DHTable``, the official tables of every UR model (``UR3`` ... ``UR16E``, ``PRESETS``), the
  report's Table 1 (``UR3_REPORT``) and the joint maps ``report_to_ur`` / ``ur_to_report``.
* ``forward``: ``frames``, ``fk``, ``jacobian``, ``fk_and_jacobian``, ``manipulability``, ``fk_with_quaternion``.
* ``inverse``: ``ik`` (every branch), ``ik_closest`` (the branch and 2 pi wrap nearest a reference),
  ``UnreachablePoseError``.
* ``rotations``: ``wrap_angle``, ZYX roll-pitch-yaw, quaternions, ``quaternion_error``,
  ``orientation_error_angle``, ``rotation_vector``, ``axis_angle``.
* ``checks``: ``check_joints``, ``check_transform`` (the boundary checks every function runs).

Conventions:
    * Standard Denavit-Hartenberg, ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` with
      ``theta_i = q_i + offset_i``.
    * Lengths in metres, angles in radians.
    * Every function takes a single input (``q: (6,)``, ``T: (4, 4)``) or a batch (``q: (N, 6)``,
      ``T: (N, 4, 4)``) and is vectorised over the batch.
    * Quaternions are scalar first, ``(w, x, y, z)``, with ``w >= 0``.
    * ``UR3`` (the official UR convention, the joint convention of the controller and of ur_rtde) is the
      default everywhere. ``UR3_REPORT`` is Table 1 of the UR3 kinematics report; ``report_to_ur`` and
      ``ur_to_report`` map joints between the two.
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
from ur3_gym.kinematics.inverse import UnreachablePoseError, ik, ik_closest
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
