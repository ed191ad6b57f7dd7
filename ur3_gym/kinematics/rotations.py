"""Rotations: angle wrapping, ZYX roll-pitch-yaw, quaternions, the quaternion orientation error, rotation vectors.

Quaternions are scalar first, ``(w, x, y, z)``, with ``w >= 0``. Every function takes one rotation ``(3, 3)``
or a batch ``(N, 3, 3)`` (``(..., 3, 3)`` where stated).
"""

from __future__ import annotations

import math

import numpy as np

from ur3_gym.kinematics.checks import check_quaternion, check_rotation, cross_rows

__all__ = [
    "wrap_angle",
    "rpy_zyx_from_rotation",
    "rotation_from_rpy_zyx",
    "quaternion_from_rotation",
    "rotation_from_quaternion",
    "quaternion_error",
    "orientation_error_angle",
    "rotation_vector",
    "axis_angle",
]

_PI = math.pi
# Below this norm of the quaternion's vector part (an angle of ~2e-15 rad) the axis is numerically undefined.
_SMALL_ANGLE = 1e-15


def wrap_angle(x):
    """Wrap angles into (-pi, pi].

    Args:
        x: Angles [rad], any shape.

    Returns:
        The wrapped angles, same shape.
    """
    x = np.asarray(x, dtype=float)
    # ceil is several times cheaper than np.mod; the wheres catch round-off one ulp past either end.
    y = x - (2.0 * _PI) * np.ceil((x - _PI) * (0.5 / _PI))
    y = np.where(y <= -_PI, y + 2.0 * _PI, y)
    return np.where(y > _PI, y - 2.0 * _PI, y)


def rpy_zyx_from_rotation(R) -> np.ndarray:
    """Roll-pitch-yaw angles of the ZYX sequence (the report's phi vector).

    ``R = Rz(phi) @ Ry(theta) @ Rx(psi)``, theta in [-pi/2, pi/2] (Siciliano et al., eq. 2.22).

    Args:
        R: Rotation matrix, (3, 3) or (N, 3, 3) (a (4, 4) transform's rotation part may be passed as
            ``T[..., :3, :3]``).

    Returns:
        ``[phi, theta, psi]`` [rad], (3,) or (N, 3).
    """
    R = check_rotation(R)
    phi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    theta = np.arctan2(-R[..., 2, 0], np.hypot(R[..., 2, 1], R[..., 2, 2]))
    psi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    return np.stack([phi, theta, psi], axis=-1)


def rotation_from_rpy_zyx(angles) -> np.ndarray:
    """Rotation ``Rz(phi) @ Ry(theta) @ Rx(psi)`` from ZYX roll-pitch-yaw angles.

    Args:
        angles: ``[phi, theta, psi]`` [rad], (3,) or (N, 3).

    Returns:
        Rotation matrix, (3, 3) or (N, 3, 3).
    """
    angles = np.asarray(angles, dtype=float)
    if angles.shape[-1:] != (3,) or not np.isfinite(angles).all():
        raise ValueError(f"angles: expected finite [phi, theta, psi] of shape (3,) or (N, 3), got {angles.shape}")
    cz, sz = np.cos(angles[..., 0]), np.sin(angles[..., 0])
    cy, sy = np.cos(angles[..., 1]), np.sin(angles[..., 1])
    cx, sx = np.cos(angles[..., 2]), np.sin(angles[..., 2])
    R = np.empty((*angles.shape[:-1], 3, 3))
    R[..., 0, 0] = cz * cy
    R[..., 0, 1] = cz * sy * sx - sz * cx
    R[..., 0, 2] = cz * sy * cx + sz * sx
    R[..., 1, 0] = sz * cy
    R[..., 1, 1] = sz * sy * sx + cz * cx
    R[..., 1, 2] = sz * sy * cx - cz * sx
    R[..., 2, 0] = -sy
    R[..., 2, 1] = cy * sx
    R[..., 2, 2] = cy * cx
    return R


def quaternion_from_rotation(R) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix, with ``w >= 0``.

    Shepperd's method: the largest of the four squared components is taken from the trace, so the result is
    accurate for every rotation.

    Args:
        R: Rotation matrix, (3, 3) or (N, 3, 3).

    Returns:
        Quaternion, (4,) or (N, 4).
    """
    R = check_rotation(R)
    if R.ndim == 2:
        return np.array(quaternion_from_rows(R.tolist()))
    return _shepperd_batch(R)


def _shepperd_batch(R: np.ndarray) -> np.ndarray:
    """Shepperd's method on a batch (..., 3, 3): every candidate, then each rotation's own."""
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    t = np.stack([m00 + m11 + m22, m00 - m11 - m22, -m00 + m11 - m22, -m00 - m11 + m22], axis=-1)
    k = np.argmax(t, axis=-1)
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s10, s02, s21 = R[..., 1, 0] + R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 2, 1] + R[..., 1, 2]
    # The four candidate quaternions, each scaled by 4 * (its largest component).
    cand = np.stack(
        [
            np.stack([1 + t[..., 0], d21, d02, d10], -1),
            np.stack([d21, 1 + t[..., 1], s10, s02], -1),
            np.stack([d02, s10, 1 + t[..., 2], s21], -1),
            np.stack([d10, s02, s21, 1 + t[..., 3]], -1),
        ],
        axis=-2,
    )
    Q = np.take_along_axis(cand, k[..., None, None], axis=-2)[..., 0, :]
    Q = Q / np.linalg.norm(Q, axis=-1, keepdims=True)
    return np.where(Q[..., :1] < 0.0, -Q, Q)


def quaternion_from_rotation_unchecked(R: np.ndarray) -> np.ndarray:
    """``quaternion_from_rotation`` of a float array of finite rotations (..., 3, 3) (unchecked): the caller's own.

    A batch's numbers, for any shape, component by component: the same candidates, the one ``argmax`` picks
    (the first of equal maxima) chosen by comparisons, the norm's squares summed first to last (as
    ``np.linalg.norm`` sums four) and the sign turned by dividing by -norm (which negates the quotient), without
    the stacks and numpy's reductions over short axes, which cost most of the batch's time.
    """
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    t = (m00 + m11 + m22, m00 - m11 - m22, -m00 + m11 - m22, -m00 - m11 + m22)
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s10, s02, s21 = R[..., 1, 0] + R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 2, 1] + R[..., 1, 2]
    # The four candidate quaternions, each scaled by 4 * (its largest component).
    candidates = ((d21, 1 + t[1], s10, s02), (d02, s10, 1 + t[2], s21), (d10, s02, s21, 1 + t[3]))
    best, q = t[0], (1 + t[0], d21, d02, d10)
    for j, candidate in enumerate(candidates, start=1):
        better = t[j] > best
        if better.any():
            q = tuple(np.where(better, a, b) for a, b in zip(candidate, q, strict=True))
            best = np.where(better, t[j], best)
    w, x, y, z = q
    norm = np.sqrt(((w * w + x * x) + y * y) + z * z)
    norm = np.where(w / norm < 0.0, -norm, norm)  # w >= 0
    return np.stack([w / norm, x / norm, y / norm, z / norm], axis=-1)


def quaternion_from_rows(rows: list[list[float]]) -> tuple[float, float, float, float]:
    """Shepperd's method on Python floats: the single-rotation path, ~10x cheaper than numpy."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = (r[:3] for r in rows[:3])
    t = (m00 + m11 + m22, m00 - m11 - m22, -m00 + m11 - m22, -m00 - m11 + m22)
    k = max(range(4), key=t.__getitem__)
    if k == 0:
        q = (1 + t[0], m21 - m12, m02 - m20, m10 - m01)
    elif k == 1:
        q = (m21 - m12, 1 + t[1], m10 + m01, m02 + m20)
    elif k == 2:
        q = (m02 - m20, m10 + m01, 1 + t[2], m21 + m12)
    else:
        q = (m10 - m01, m02 + m20, m21 + m12, 1 + t[3])
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotation_from_quaternion(Q) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``(w, x, y, z)``.

    Args:
        Q: Quaternion, (4,) or (N, 4); must have unit norm (within 1e-6).

    Returns:
        Rotation matrix, (3, 3) or (N, 3, 3).
    """
    Q = check_quaternion(Q)
    Q = Q / np.linalg.norm(Q, axis=-1, keepdims=True)
    w, x, y, z = Q[..., 0], Q[..., 1], Q[..., 2], Q[..., 3]
    R = np.empty((*Q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def quaternion_error(Q_desired, Q_actual) -> np.ndarray:
    """Unit-quaternion orientation error of Chiaverini & Siciliano (1999), in the base frame.

    ``e_o = eta_e * eps_d - eta_d * eps_e - eps_d x eps_e``: the vector part of ``Q_d * Q_e^-1``. It is
    zero when the orientations coincide, and ``omega = omega_d + K e_o`` drives the actual orientation to the
    desired one (Siciliano et al., eq. 3.91). Its norm is ``sin(theta / 2)`` with theta the angle between
    the two orientations, up to the sign of the quaternions (which is why the sign is chosen so that
    ``eta >= 0`` for the error quaternion: the shorter way round).

    Args:
        Q_desired: Desired quaternion ``(w, x, y, z)``, (4,) or (N, 4).
        Q_actual: Actual quaternion, same shape.

    Returns:
        The error vector, (3,) or (N, 3).
    """
    Qd = check_quaternion(Q_desired, "Q_desired")
    Qe = check_quaternion(Q_actual, "Q_actual")
    if Qd.ndim == 1 and Qe.ndim == 1:
        return np.array(_quaternion_error_floats(Qd.tolist(), Qe.tolist()))
    eta_d, eps_d = Qd[..., :1], Qd[..., 1:]
    eta_e, eps_e = Qe[..., :1], Qe[..., 1:]
    err = eta_e * eps_d - eta_d * eps_e - cross_rows(eps_d, eps_e)
    eta = eta_d * eta_e + np.sum(eps_d * eps_e, axis=-1, keepdims=True)  # scalar part of Q_d * Q_e^-1
    return np.where(eta < 0.0, -err, err)


def quaternion_error_unchecked(Q_desired: np.ndarray, Q_actual: np.ndarray) -> np.ndarray:
    """``quaternion_error`` of float arrays (..., 4) (unchecked): for quaternions the caller computed itself.

    A batch's numbers for any shape (for one pair too, which the single-pair path matches to rounding only),
    component by component: the same products and differences, the scalar part's products summed as
    ``np.sum`` sums three, and the sign turned by multiplying by -1 (negating), without numpy's reductions
    over short axes.
    """
    wd, xd, yd, zd = (Q_desired[..., i] for i in range(4))
    we, xe, ye, ze = (Q_actual[..., i] for i in range(4))
    eta = wd * we + ((xd * xe + yd * ye) + zd * ze)  # scalar part of Q_d * Q_e^-1
    sign = np.where(eta < 0.0, -1.0, 1.0)
    return np.stack([(we * xd - wd * xe - (yd * ze - zd * ye)) * sign,
                     (we * yd - wd * ye - (zd * xe - xd * ze)) * sign,
                     (we * zd - wd * ze - (xd * ye - yd * xe)) * sign], axis=-1)


def _quaternion_error_floats(qd: list[float], qe: list[float]) -> tuple[float, float, float]:
    """``quaternion_error`` of two single quaternions on Python floats (the environments' hot path)."""
    wd, xd, yd, zd = qd
    we, xe, ye, ze = qe
    ex = we * xd - wd * xe - (yd * ze - zd * ye)
    ey = we * yd - wd * ye - (zd * xe - xd * ze)
    ez = we * zd - wd * ze - (xd * ye - yd * xe)
    if wd * we + xd * xe + yd * ye + zd * ze < 0.0:
        return (-ex, -ey, -ez)
    return (ex, ey, ez)


def orientation_error_angle(R_desired, R_actual) -> np.ndarray | float:
    """Angle of the rotation between two orientations, in [0, pi].

    Args:
        R_desired: Rotation matrix, (3, 3) or (N, 3, 3).
        R_actual: Rotation matrix, same shape.

    Returns:
        The angle [rad], a float or (N,).
    """
    Rd = check_rotation(R_desired, "R_desired")
    Ra = check_rotation(R_actual, "R_actual")
    R = Rd @ np.swapaxes(Ra, -1, -2)
    # atan2 of |axis * sin| and (trace - 1) / 2 is accurate near 0 and pi, unlike arccos.
    s = 0.5 * np.linalg.norm(
        np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1), axis=-1
    )
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    a = np.arctan2(s, c)
    return float(a) if a.ndim == 0 else a


def rotation_vector(R) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of rotation matrices: the log map of SO(3).

    Computed from the quaternion, ``angle = 2 atan2(|v|, w)`` and ``axis = v / |v|``, which is accurate near 0
    and near pi (unlike ``arccos((trace - 1) / 2)``). Below ``|v| = 1e-15`` the small-angle limit
    ``2 v`` is used. At exactly pi the sign of the axis is the one ``quaternion_from_rotation`` picks.

    Args:
        R: Rotation matrix, (3, 3) or (..., 3, 3).

    Returns:
        The rotation vector [rad], (3,) or (..., 3).
    """
    return rotation_vector_of_quaternion(quaternion_from_rotation(R))


def rotation_vector_of_quaternion(Q: np.ndarray) -> np.ndarray:
    """``rotation_vector`` of the rotations whose ``quaternion_from_rotation`` is Q (..., 4) (unchecked).

    For a caller that needs the quaternions of some rotations and the rotation vectors of others: one
    ``quaternion_from_rotation`` call gives both, with the same numbers.
    """
    n = np.linalg.norm(Q[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(n, Q[..., 0])
    # Same expression as the environments' original rotation log, so stored episodes replay bit-identically.
    scale = np.where(n > _SMALL_ANGLE, angle / np.where(n > _SMALL_ANGLE, n, 1.0), 2.0)
    return Q[..., 1:] * scale[..., None]


def axis_angle(R) -> tuple[np.ndarray, np.ndarray | float]:
    """Unit rotation axis and angle in [0, pi] of rotation matrices.

    The same quaternion formulas as ``rotation_vector`` (``rotation_vector(R) == axis * angle`` up to
    round-off). For the identity (``|v| < 1e-15``) the axis is x and the angle 0.

    Args:
        R: Rotation matrix, (3, 3) or (..., 3, 3).

    Returns:
        ``(axis, angle)``: (3,) and a float for one rotation, (..., 3) and (...,) for a batch.
    """
    Q = quaternion_from_rotation(R)
    if Q.ndim == 1:
        # One rotation, on the exact operations of the references' original axis-angle helper.
        n = np.linalg.norm(Q[1:])
        if n < _SMALL_ANGLE:
            return np.array([1.0, 0.0, 0.0]), 0.0
        return Q[1:] / n, 2.0 * math.atan2(n, Q[0])
    n = np.linalg.norm(Q[..., 1:], axis=-1)
    small = n < _SMALL_ANGLE
    axis = np.where(small[..., None], np.array([1.0, 0.0, 0.0]), Q[..., 1:] / np.where(small, 1.0, n)[..., None])
    angle = np.where(small, 0.0, 2.0 * np.arctan2(n, Q[..., 0]))
    return axis, angle


def rotation_from_rotation_vector(v) -> np.ndarray:
    """Rotation matrices of rotation vectors (axis * angle): the exp map of SO(3) (Rodrigues' formula).

    Args:
        v: Rotation vectors [rad], (3,) or (..., 3).

    Returns:
        Rotation matrices, (3, 3) or (..., 3, 3).
    """
    v = np.asarray(v, dtype=float)
    # np.linalg.norm's sum of three squares (first to last), without its reduction over a short axis.
    angle = np.sqrt((v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]) + v[..., 2] * v[..., 2])
    small = angle < _SMALL_ANGLE
    k = v / np.where(small, 1.0, angle)[..., None]
    K = np.zeros((*v.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = k[..., 2], -k[..., 1], k[..., 0]
    s, c = np.sin(angle)[..., None, None], (1.0 - np.cos(angle))[..., None, None]
    return np.eye(3) + s * K + c * (K @ K)
