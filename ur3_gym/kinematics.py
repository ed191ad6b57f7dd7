"""Kinematics of the Universal Robots arms: FK, geometric Jacobian, analytic IK, rotations.

Pure numpy: nothing here knows PyBullet or Gymnasium, so the module can be used and tested on its own.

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

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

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
    "UR_TO_REPORT_BASE_Z",
    "UnreachablePoseError",
    "fk",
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
    "wrap_angle",
    "check_joints",
    "check_transform",
]

_PI = math.pi
_EYE3 = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_HALF_PI = 0.5 * math.pi


class UnreachablePoseError(ValueError):
    """Raised when a pose asked of the analytic IK has no solution within the joint limits."""


@dataclass(frozen=True)
class DHTable:
    """Immutable standard-DH table of a six-joint arm.

    ``A_i = Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.

    Attributes:
        d: Link offsets along z_{i-1} [m], length 6.
        a: Link lengths along x_i [m], length 6.
        alpha: Link twists about x_i [rad], length 6.
        offset: Joint offsets added to q [rad], length 6.
        name: Human-readable name of the robot model.
    """

    d: tuple[float, ...]
    a: tuple[float, ...]
    alpha: tuple[float, ...]
    offset: tuple[float, ...] = (0.0,) * 6
    name: str = ""

    def __post_init__(self) -> None:
        """Check the four columns and store them as tuples of floats."""
        for field in ("d", "a", "alpha", "offset"):
            value = np.asarray(getattr(self, field), dtype=float)
            if value.shape != (6,):
                raise ValueError(f"DHTable.{field}: expected 6 values, got shape {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"DHTable.{field}: expected finite values, got {value.tolist()}")
            object.__setattr__(self, field, tuple(float(v) for v in value))


def _official(name: str, d1: float, a2: float, a3: float, d4: float, d5: float, d6: float) -> DHTable:
    return DHTable(
        d=(d1, 0.0, 0.0, d4, d5, d6),
        a=(0.0, a2, a3, 0.0, 0.0, 0.0),
        alpha=(_HALF_PI, 0.0, 0.0, _HALF_PI, -_HALF_PI, 0.0),
        name=name,
    )


# Official DH tables (UR_FACTS.md): no offsets, zero pose = arm stretched horizontally.
UR3 = _official("UR3", 0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819)
UR3E = _official("UR3e", 0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921)
UR5 = _official("UR5", 0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823)
UR5E = _official("UR5e", 0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996)
UR10 = _official("UR10", 0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922)
UR10E = _official("UR10e", 0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655)
UR16E = _official("UR16e", 0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655)

_REPORT_ALPHA = (_HALF_PI, 0.0, 0.0, -_HALF_PI, _HALF_PI, 0.0)
_REPORT_OFFSET = (0.0, _HALF_PI, 0.0, -_HALF_PI, 0.0, 0.0)

# Table 1 of the report: base frame at the shoulder (d1 = 0), a2 and a3 positive (a3 restored from the
# report's appendix-C Jacobians), lengths from the official UR3 figures.
UR3_REPORT = DHTable(
    d=(0.0, 0.0, 0.0, UR3.d[3], UR3.d[4], UR3.d[5]),
    a=(0.0, -UR3.a[1], -UR3.a[2], 0.0, 0.0, 0.0),
    alpha=_REPORT_ALPHA,
    offset=_REPORT_OFFSET,
    name="UR3 (report Table 1)",
)

PRESETS: dict[str, DHTable] = {
    "ur3": UR3,
    "ur3e": UR3E,
    "ur5": UR5,
    "ur5e": UR5E,
    "ur10": UR10,
    "ur10e": UR10E,
    "ur16e": UR16E,
    "ur3_report": UR3_REPORT,
}

# q_report = q_ur + REPORT_JOINT_OFFSET (UR_FACTS.md).
REPORT_JOINT_OFFSET = np.array([0.0, _HALF_PI, 0.0, _HALF_PI, 0.0, 0.0])
# T_report(q_report) = Tz(UR_TO_REPORT_BASE_Z) @ T_ur(q_ur) @ Rz(pi) for the UR3 tables.
UR_TO_REPORT_BASE_Z = UR3_REPORT.d[0] - UR3.d[0]


# --------------------------------------------------------------------------------------------------
# Input checks (done once, at the public boundary)
# --------------------------------------------------------------------------------------------------


def check_joints(q, name: str = "q") -> np.ndarray:
    """Return ``q`` as a float array of shape (6,) or (N, 6), or raise ValueError.

    Args:
        q: Joint angles, (6,) or (N, 6).
        name: Name used in the error message.

    Returns:
        The joint angles as a float64 array.

    Raises:
        ValueError: Wrong shape, or a NaN or infinite value.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim not in (1, 2) or q.shape[-1] != 6:
        raise ValueError(f"{name}: expected joint angles of shape (6,) or (N, 6), got shape {q.shape}")
    if not np.isfinite(q).all():
        raise ValueError(f"{name}: expected finite joint angles, got NaN or inf in {q.tolist()}")
    return q


def check_transform(T, name: str = "T", tol: float = 1e-6) -> np.ndarray:
    """Return ``T`` as a float array of shape (4, 4) or (N, 4, 4) after checking it is a rigid transform.

    Args:
        T: Homogeneous transform(s).
        name: Name used in the error message.
        tol: Tolerance on orthonormality, determinant and the last row.

    Returns:
        The transform(s) as a float64 array.

    Raises:
        ValueError: Wrong shape, NaN or inf, or not a rigid transform (rotation part not orthonormal with
            determinant +1, or last row not ``[0, 0, 0, 1]``).
    """
    T = np.asarray(T, dtype=float)
    if T.ndim not in (2, 3) or T.shape[-2:] != (4, 4):
        raise ValueError(f"{name}: expected a transform of shape (4, 4) or (N, 4, 4), got shape {T.shape}")
    if T.ndim == 2:
        # A single pose is checked on Python floats: ~10x cheaper than numpy on a 4x4 (the IK's hot path).
        rows = T.tolist()
        if not all(math.isfinite(v) for row in rows for v in row):
            raise ValueError(f"{name}: expected finite values, got NaN or inf in {rows}")
        (r00, r01, r02, _), (r10, r11, r12, _), (r20, r21, r22, _), bottom_row = rows
        # Entries of R^T R - I, written out (this is the IK's hot path).
        ortho = max(
            abs(r00 * r00 + r10 * r10 + r20 * r20 - 1.0),
            abs(r01 * r01 + r11 * r11 + r21 * r21 - 1.0),
            abs(r02 * r02 + r12 * r12 + r22 * r22 - 1.0),
            abs(r00 * r01 + r10 * r11 + r20 * r21),
            abs(r00 * r02 + r10 * r12 + r20 * r22),
            abs(r01 * r02 + r11 * r12 + r21 * r22),
        )
        det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
        bottom = max(abs(bottom_row[0]), abs(bottom_row[1]), abs(bottom_row[2]), abs(bottom_row[3] - 1.0))
        det_lo = det_hi = det
    else:
        if not np.isfinite(T).all():
            raise ValueError(f"{name}: expected finite values, got NaN or inf")
        R = T[..., :3, :3]
        ortho = np.abs(np.swapaxes(R, -1, -2) @ R - _EYE3).max()
        det = np.sum(R[..., :, 0] * _cross(R[..., :, 1], R[..., :, 2]), axis=-1)
        det_lo, det_hi = det.min(), det.max()
        bottom = np.abs(T[..., 3, :] - _LAST_ROW).max()
    if ortho > tol or abs(det_lo - 1.0) > tol or abs(det_hi - 1.0) > tol or bottom > tol:
        raise ValueError(
            f"{name}: expected a rigid transform (orthonormal rotation with det +1, last row [0, 0, 0, 1]), "
            f"got max |R^T R - I| = {ortho:.3g}, det(R) in [{det_lo:.6g}, {det_hi:.6g}], "
            f"max last-row deviation = {bottom:.3g}"
        )
    return T


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross product over the last axis; np.cross costs ~15 us per call, this ~3 us."""
    return np.stack(
        [
            u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1],
            u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
            u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0],
        ],
        axis=-1,
    )


def _check_rotation(R, name: str = "R") -> np.ndarray:
    R = np.asarray(R, dtype=float)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise ValueError(f"{name}: expected a rotation of shape (3, 3) or (N, 3, 3), got shape {R.shape}")
    if not np.isfinite(R).all():
        raise ValueError(f"{name}: expected finite values, got NaN or inf")
    return R


def _check_quaternion(Q, name: str = "quaternion") -> np.ndarray:
    Q = np.asarray(Q, dtype=float)
    if Q.ndim < 1 or Q.shape[-1] != 4:
        raise ValueError(f"{name}: expected (w, x, y, z) of shape (4,) or (N, 4), got shape {Q.shape}")
    if Q.ndim == 1:
        w, x, y, z = Q.tolist()
        n2 = w * w + x * x + y * y + z * z  # NaN and inf fail the test below too
        if not abs(n2 - 1.0) <= 2e-6:
            raise ValueError(f"{name}: expected a finite unit quaternion, got {Q.tolist()} (norm^2 = {n2})")
        return Q
    if not np.isfinite(Q).all():
        raise ValueError(f"{name}: expected finite values, got NaN or inf")
    norm = np.linalg.norm(Q, axis=-1)
    if np.any(np.abs(norm - 1.0) > 1e-6):
        raise ValueError(f"{name}: expected a unit quaternion, got norm(s) {np.atleast_1d(norm).tolist()}")
    return Q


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


# --------------------------------------------------------------------------------------------------
# Forward kinematics and Jacobian
# --------------------------------------------------------------------------------------------------


def _chain(q: np.ndarray, dh: DHTable) -> list[tuple[list, list, list, list]]:
    """Frames 0..6 as columns ``(X, Y, Z, P)``, each a list of three components.

    The product ``T_i = T_{i-1} A_i`` is written column by column: with X, Y, Z, P the columns of T_{i-1},
    the columns of T_i are ``cX + sY``, ``ca(-sX + cY) + sa Z``, ``sa(sX - cY) + ca Z`` and
    ``P + a(cX + sY) + d Z``. The components are Python floats for a single ``q: (6,)`` (math on floats is
    ~20x cheaper than numpy on tiny arrays) and contiguous (N,) arrays for a batch ``q: (N, 6)``; the same
    algebra serves both.
    """
    if q.ndim == 1:
        theta = [v + o for v, o in zip(q.tolist(), dh.offset, strict=True)]
        cos_q, sin_q = [math.cos(t) for t in theta], [math.sin(t) for t in theta]
    else:
        theta = np.ascontiguousarray((q + dh.offset).T)
        cos_q, sin_q = np.cos(theta), np.sin(theta)
    X, Y, Z, P = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]
    chain = [(X, Y, Z, P)]
    for i in range(6):
        c, s = cos_q[i], sin_q[i]
        ca, sa, a, d = _TWIST_COS_SIN[dh.alpha[i]] + (dh.a[i], dh.d[i])
        (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = X, Y, Z
        # Written out component by component: this is the hot path of every environment step.
        u0, u1, u2 = c * x0 + s * y0, c * x1 + s * y1, c * x2 + s * y2
        w0, w1, w2 = s * x0 - c * y0, s * x1 - c * y1, s * x2 - c * y2
        P = [P[0] + a * u0 + d * z0, P[1] + a * u1 + d * z1, P[2] + a * u2 + d * z2]
        X = [u0, u1, u2]
        Y = [sa * z0 - ca * w0, sa * z1 - ca * w1, sa * z2 - ca * w2]
        Z = [sa * w0 + ca * z0, sa * w1 + ca * z1, sa * w2 + ca * z2]
        chain.append((X, Y, Z, P))
    return chain


class _TwistCosSin(dict):
    """alpha -> (cos alpha, sin alpha), with the exact values for multiples of pi/2 (cos(pi/2) is 6e-17)."""

    def __missing__(self, alpha: float) -> tuple[float, float]:
        ca, sa = math.cos(alpha), math.sin(alpha)
        value = (round(ca) if abs(ca - round(ca)) < 1e-15 else ca, round(sa) if abs(sa - round(sa)) < 1e-15 else sa)
        value = (float(value[0]), float(value[1]))
        self[alpha] = value
        return value


_TWIST_COS_SIN = _TwistCosSin()


def _matrix(frame: tuple[list, list, list, list], n: int | None) -> np.ndarray:
    """A frame's columns as a (4, 4) matrix (``n`` None) or an (n, 4, 4) stack."""
    if n is None:
        rows = [[col[r] for col in frame] for r in range(3)]
        return np.array([*rows, [0.0, 0.0, 0.0, 1.0]])
    out = np.zeros((n, 4, 4))
    out[:, 3, 3] = 1.0
    for j, col in enumerate(frame):
        for r in range(3):
            out[:, r, j] = col[r]
    return out


def _jacobian_from_chain(chain, n: int | None) -> np.ndarray:
    p = chain[6][3]
    cols = []
    for _, _, z, o in chain[:6]:
        r = [p[k] - o[k] for k in range(3)]
        cols.append([z[1] * r[2] - z[2] * r[1], z[2] * r[0] - z[0] * r[2], z[0] * r[1] - z[1] * r[0], *z])
    if n is None:
        return np.array(cols).T
    J = np.empty((n, 6, 6))
    for j, col in enumerate(cols):
        for r in range(6):
            J[:, r, j] = col[r]
    return J


def _batch_size(q: np.ndarray) -> int | None:
    return None if q.ndim == 1 else len(q)


def frames(q, dh: DHTable = UR3) -> np.ndarray:
    """Frames 0..6 of the DH chain in the DH base frame.

    Frame 0 is the base (identity), frame i is ``A_1 ... A_i``, frame 6 is the flange.

    Args:
        q: Joint angles [rad], (6,) or (N, 6).
        dh: DH table of the robot.

    Returns:
        Base-to-frame-i transforms, (7, 4, 4) or (N, 7, 4, 4).
    """
    q = check_joints(q)
    n = _batch_size(q)
    return np.stack([_matrix(frame, n) for frame in _chain(q, dh)], axis=-3)


def fk(q, dh: DHTable = UR3) -> np.ndarray:
    """Base-to-flange transform ``base2flange`` (forward kinematics).

    Args:
        q: Joint angles [rad], (6,) or (N, 6).
        dh: DH table of the robot.

    Returns:
        Flange pose in the DH base frame, (4, 4) or (N, 4, 4).
    """
    q = check_joints(q)
    return _matrix(_chain(q, dh)[6], _batch_size(q))


def jacobian(q, dh: DHTable = UR3) -> np.ndarray:
    """Geometric Jacobian of the flange in the base frame.

    Convention (as robotics-toolbox's ``jacob0``): ``[v; omega] = J @ q_dot`` with v the linear velocity of
    the flange origin and omega the angular velocity of the flange, both expressed in the DH base frame.
    Rows are (vx, vy, vz, wx, wy, wz); column i is ``[z_{i-1} x (p_6 - p_{i-1}); z_{i-1}]``.

    Args:
        q: Joint angles [rad], (6,) or (N, 6).
        dh: DH table of the robot.

    Returns:
        The Jacobian, (6, 6) or (N, 6, 6).
    """
    q = check_joints(q)
    return _jacobian_from_chain(_chain(q, dh), _batch_size(q))


def fk_and_jacobian(q, dh: DHTable = UR3) -> tuple[np.ndarray, np.ndarray]:
    """Flange pose and geometric Jacobian from one pass over the chain.

    Args:
        q: Joint angles [rad], (6,) or (N, 6).
        dh: DH table of the robot.

    Returns:
        ``(T, J)``: flange pose (4, 4) or (N, 4, 4) and Jacobian (6, 6) or (N, 6, 6), as ``fk`` and
        ``jacobian`` give them.
    """
    q = check_joints(q)
    n = _batch_size(q)
    chain = _chain(q, dh)
    return _matrix(chain[6], n), _jacobian_from_chain(chain, n)


def manipulability(q, dh: DHTable = UR3) -> np.ndarray | float:
    """Yoshikawa's manipulability ``sqrt(det(J J^T))``, which is ``|det J|`` for a 6x6 Jacobian.

    Args:
        q: Joint angles [rad], (6,) or (N, 6).
        dh: DH table of the robot.

    Returns:
        A float, or (N,) array.
    """
    w = np.abs(np.linalg.det(jacobian(q, dh)))
    return float(w) if w.ndim == 0 else w


# --------------------------------------------------------------------------------------------------
# Joint conventions: report Table 1 <-> official UR
# --------------------------------------------------------------------------------------------------


def report_to_ur(q) -> np.ndarray:
    """Map joint angles from the report's Table 1 convention to the official UR convention.

    ``q_ur = q_report - [0, pi/2, 0, pi/2, 0, 0]``; with it ``fk(q_report, UR3_REPORT)`` equals
    ``Tz(d1_report - d1_ur) @ fk(q_ur, UR3) @ Rz(pi)`` and the two Jacobians are identical.

    Args:
        q: Joint angles in the report convention [rad], (6,) or (N, 6).

    Returns:
        Joint angles in the official convention, same shape (not wrapped).
    """
    return check_joints(q) - REPORT_JOINT_OFFSET


def ur_to_report(q) -> np.ndarray:
    """Map joint angles from the official UR convention to the report's Table 1 convention.

    Args:
        q: Joint angles in the official convention [rad], (6,) or (N, 6).

    Returns:
        Joint angles in the report convention, same shape (not wrapped).
    """
    return check_joints(q) + REPORT_JOINT_OFFSET


# --------------------------------------------------------------------------------------------------
# Analytic inverse kinematics
# --------------------------------------------------------------------------------------------------


def _scalar_acos(x: float) -> float:
    # Round-off can push a reachable cosine just past +-1; beyond the tolerance the branch does not exist.
    if x > 1.0:
        return 0.0 if x < 1.0 + 1e-10 else math.nan
    if x < -1.0:
        return _PI if x > -1.0 - 1e-10 else math.nan
    return math.acos(x)


def _scalar_asin(x: float) -> float:
    if x > 1.0:
        return _HALF_PI if x < 1.0 + 1e-10 else math.nan
    if x < -1.0:
        return -_HALF_PI if x > -1.0 - 1e-10 else math.nan
    return math.asin(x)


def _array_acos(x):
    y = np.arccos(np.clip(x, -1.0, 1.0))
    return np.where(np.abs(x) > 1.0 + 1e-10, np.nan, y)


def _array_asin(x):
    y = np.arcsin(np.clip(x, -1.0, 1.0))
    return np.where(np.abs(x) > 1.0 + 1e-10, np.nan, y)


def _scalar_wrap(x: float) -> float:
    return _PI - math.fmod(math.fmod(_PI - x, 2.0 * _PI) + 2.0 * _PI, 2.0 * _PI)


# The IK algebra is written once and run either on Python floats (a single pose: math is ~20x faster than
# numpy on scalars) or on (N,) arrays (a batch: vectorised numpy).
_SCALAR_OPS = SimpleNamespace(
    sin=math.sin,
    cos=math.cos,
    atan2=math.atan2,
    sqrt=math.sqrt,
    hypot=math.hypot,
    acos=_scalar_acos,
    asin=_scalar_asin,
    wrap=_scalar_wrap,
    singular=lambda s5: abs(s5) < 1e-12,
    where=lambda cond, a, b: a if cond else b,
)
_ARRAY_OPS = SimpleNamespace(
    sin=np.sin,
    cos=np.cos,
    atan2=np.arctan2,
    sqrt=np.sqrt,
    hypot=np.hypot,
    acos=_array_acos,
    asin=_array_asin,
    wrap=wrap_angle,
    singular=lambda s5: np.abs(s5) < 1e-12,
    where=np.where,
)


def _official_ik_branches(ops, x6, y6, z6, p, dh: DHTable, q6_des):
    """The 8 IK branches of the official UR geometry; each branch a list of six angles (floats or arrays).

    Args:
        ops: ``_SCALAR_OPS`` or ``_ARRAY_OPS``.
        x6: First column of the flange rotation, three components.
        y6: Second column of the flange rotation.
        z6: Third column of the flange rotation (the approach axis).
        p: Flange position.
        dh: Official-convention DH table.
        q6_des: q6 used where sin(q5) = 0.
    """
    d1, a2, a3, d4, d5, d6 = dh.d[0], dh.a[1], dh.a[2], dh.d[3], dh.d[4], dh.d[5]
    # Wrist centre (origin of frame 5).
    p5x, p5y = p[0] - d6 * z6[0], p[1] - d6 * z6[1]
    # q1 from p5 . z1 = d4 with z1 = (sin q1, -cos q1, 0): r sin(q1 - phi) = d4.
    phi = ops.atan2(p5y, p5x)
    shoulder = ops.asin(d4 / ops.sqrt(p5x * p5x + p5y * p5y))
    branches = []
    for q1 in (phi + shoulder, phi + _PI - shoulder):
        s1, c1 = ops.sin(q1), ops.cos(q1)
        # q5 from z6 . z1 = cos q5, with |sin q5| the norm of z6's part across z1: atan2 of the two keeps
        # full precision near the wrist singularity, where acos would lose half the digits.
        c5 = z6[0] * s1 - z6[1] * c1
        abs_s5 = ops.hypot(z6[0] * c1 + z6[1] * s1, z6[2])
        wrist = ops.atan2(abs_s5, c5)
        singular = ops.singular(abs_s5)
        # q6 from z1 . x6 = s5 c6 and z1 . y6 = -s5 s6; free at the wrist singularity.
        x6_z1 = x6[0] * s1 - x6[1] * c1
        y6_z1 = y6[0] * s1 - y6[1] * c1
        for sign in (1.0, -1.0):
            q5, s5 = sign * wrist, sign * abs_s5
            q6 = ops.where(singular, q6_des, ops.atan2(-sign * y6_z1, sign * x6_z1))
            s6, c6 = ops.sin(q6), ops.cos(q6)
            # x4 = c5 c6 x6 - c5 s6 y6 - s5 z6 and z4 = -s6 x6 - c6 y6 in base coordinates.
            x4 = [c5 * c6 * x6[k] - c5 * s6 * y6[k] - s5 * z6[k] for k in range(3)]
            o4 = [p[k] - d6 * z6[k] + d5 * (s6 * x6[k] + c6 * y6[k]) for k in range(3)]
            # The planar 3R arm in frame 1: x1 = (c1, s1, 0), y1 = (0, 0, 1).
            q234 = ops.atan2(x4[2], x4[0] * c1 + x4[1] * s1)
            px = o4[0] * c1 + o4[1] * s1
            py = o4[2] - d1
            elbow = ops.acos((px * px + py * py - a2 * a2 - a3 * a3) / (2.0 * a2 * a3))
            # q2 = atan2(py, px) -+ atan2(a3 sin|q3|, a2 + a3 cos q3) for q3 = +-|q3|.
            to_wrist = ops.atan2(py, px)
            inner = ops.atan2(a3 * ops.sin(elbow), a2 + a3 * ops.cos(elbow))
            for q3, q2 in ((elbow, to_wrist - inner), (-elbow, to_wrist + inner)):
                branches.append([q1, q2, q3, q234 - q2 - q3, q5, q6])
    return branches


def _ik_frame(dh: DHTable) -> tuple[DHTable, np.ndarray | None, np.ndarray]:
    cached = _IK_FRAMES.get(id(dh))
    if cached is not None and cached[0] is dh:
        return cached[1]
    solver = _make_ik_frame(dh)
    _IK_FRAMES[id(dh)] = (dh, solver)  # holding dh keeps its id from being reused
    return solver


_IK_FRAMES: dict[int, tuple[DHTable, tuple]] = {}


def _make_ik_frame(dh: DHTable) -> tuple[DHTable, np.ndarray | None, np.ndarray]:
    """The official-convention table that solves the IK of ``dh``, the flange correction and joint offset.

    For an official table: itself, no correction, zero offset. For a table in the report's convention:
    the equivalent official table (same d1, a2 and a3 negated), ``Rz(-pi)`` to apply to the flange pose,
    and ``REPORT_JOINT_OFFSET`` to add to the solutions.
    """
    structure_ok = (
        dh.a[0] == 0.0 and dh.a[3] == 0.0 and dh.a[4] == 0.0 and dh.a[5] == 0.0 and dh.d[1] == 0.0 and dh.d[2] == 0.0
    )
    official = structure_ok and np.allclose(dh.alpha, UR3.alpha) and np.allclose(dh.offset, 0.0)
    report = structure_ok and np.allclose(dh.alpha, _REPORT_ALPHA) and np.allclose(dh.offset, _REPORT_OFFSET)
    if official:
        return dh, None, np.zeros(6)
    if report:
        equivalent = DHTable(d=dh.d, a=(0.0, -dh.a[1], -dh.a[2], 0.0, 0.0, 0.0), alpha=UR3.alpha, name=dh.name)
        flip = np.diag([-1.0, -1.0, 1.0, 1.0])  # Rz(-pi) = Rz(pi)
        return equivalent, flip, REPORT_JOINT_OFFSET
    raise ValueError(
        f"ik: expected a UR-family DH table (official alphas {UR3.alpha} with zero offsets, or the report's "
        f"alphas {_REPORT_ALPHA} with offsets {_REPORT_OFFSET}), got alpha={dh.alpha}, offset={dh.offset}"
    )


def ik(T, dh: DHTable = UR3, q6_des: float = 0.0) -> np.ndarray:
    """Analytic inverse kinematics of the UR geometry (decoupled, after Hawkins 2013).

    Contract:
        * Single pose ``T: (4, 4)`` -> every existing solution, ``(n, 6)`` with ``n <= 8``, in branch order;
          ``(0, 6)`` when the pose is unreachable. No exception for an unreachable pose, no dropped branch.
        * Batch ``T: (N, 4, 4)`` -> ``(N, 8, 6)`` in the same branch order, NaN rows where a branch does not
          exist.
        * Branch order: index ``4 * s + 2 * w + e`` with
          shoulder ``s`` (0: ``q1 = phi + asin(d4 / r)``, "left"; 1: ``q1 = phi + pi - asin(d4 / r)``, "right";
          phi and r the polar angle and radius of the wrist centre in the base xy-plane),
          wrist ``w`` (0: ``q5 >= 0``, "up"; 1: ``q5 <= 0``, "down"),
          elbow ``e`` (0: ``q3 >= 0``, "up"; 1: ``q3 <= 0``, "down"), for the official convention.
          Poses on a branch boundary (``sin q5 = 0``, ``sin q3 = 0``, ``d4 = r``) give coincident solutions,
          kept in their slots.
        * Angles in (-pi, pi].
        * Wrist singularity (``sin q5 = 0``, z6 parallel to the shoulder-elbow axes): q6 is free and set to
          ``q6_des``; q2..q4 absorb the rest. (If the arm is also fully stretched, the wrist position that
          this q6 implies may be out of reach and the pose then has no solution for that ``q6_des``.)
        * ``dh`` may be any official UR table, or a table in the report's convention (solved through the
          official equivalent and mapped back with ``ur_to_report``).

    Args:
        T: Base-to-flange pose(s), (4, 4) or (N, 4, 4).
        dh: DH table of the robot.
        q6_des: Value of q6 at the wrist singularity [rad].

    Returns:
        Joint solutions, (n, 6) or (N, 8, 6).

    Raises:
        ValueError: ``T`` is not a rigid transform of the right shape, or ``dh`` is not a UR-family table.
    """
    T = check_transform(T)
    if not math.isfinite(q6_des):
        raise ValueError(f"ik: expected a finite q6_des, got {q6_des}")
    return _ik_unchecked(T, dh, q6_des)


def _ik_unchecked(T: np.ndarray, dh: DHTable, q6_des) -> np.ndarray:
    """``ik`` without the input checks; ``q6_des`` may be an (N,) array for a batch."""
    table, flip, offset = _ik_frame(dh)
    if flip is not None:
        T = T @ flip
    if T.ndim == 2:
        x6, y6, z6, p = T[:3].T.tolist()
        # q3 is NaN exactly when its branch does not exist (every earlier NaN propagates into it).
        rows = [q for q in _official_ik_branches(_SCALAR_OPS, x6, y6, z6, p, table, q6_des) if q[2] == q[2]]
        if not rows:
            return np.zeros((0, 6))
        return wrap_angle(np.array(rows) + offset)
    cols = np.ascontiguousarray(T[:, :3, :].transpose(2, 1, 0))  # (4, 3, N): x6, y6, z6, p
    branches = _official_ik_branches(_ARRAY_OPS, cols[0], cols[1], cols[2], cols[3], table, q6_des)
    sol = np.empty((len(T), 8, 6))
    for b, branch in enumerate(branches):
        for j, value in enumerate(branch):
            sol[:, b, j] = value
    sol = wrap_angle(sol + offset if offset.any() else sol)
    sol[np.isnan(sol[..., 2])] = np.nan
    return sol


def ik_closest(T, q_ref, dh: DHTable = UR3, q_min=-2.0 * _PI, q_max=2.0 * _PI) -> np.ndarray:
    """The IK solution nearest ``q_ref``, choosing among the 2*pi wraps of each joint within the limits.

    Each joint of every branch is shifted by the multiple of 2*pi that brings it nearest ``q_ref`` while
    staying inside ``[q_min, q_max]``; the branch with the smallest Euclidean joint distance wins. At the
    wrist singularity q6 is taken as ``q_ref[5]`` (continuity).

    Args:
        T: Base-to-flange pose(s), (4, 4) or (N, 4, 4).
        q_ref: Reference joints [rad], (6,) or (N, 6).
        dh: DH table of the robot.
        q_min: Lower joint limits [rad], scalar or (6,). Default: the UR3's +-360 deg.
        q_max: Upper joint limits [rad], scalar or (6,).

    Returns:
        The chosen joints, (6,) or (N, 6).

    Raises:
        UnreachablePoseError: (a ValueError) no branch exists, or none fits the limits; the message names
            the pose (or the batch indices).
        ValueError: Bad shapes or values.
    """
    T = check_transform(T)
    q_ref = check_joints(q_ref, "q_ref")
    single = T.ndim == 2
    if single != (q_ref.ndim == 1) or (not single and len(T) != len(q_ref)):
        raise ValueError(
            f"ik_closest: expected T (4, 4) with q_ref (6,) or T (N, 4, 4) with q_ref (N, 6), "
            f"got T {T.shape} and q_ref {q_ref.shape}"
        )
    q_min = np.broadcast_to(np.asarray(q_min, dtype=float), (6,))
    q_max = np.broadcast_to(np.asarray(q_max, dtype=float), (6,))
    # q6 at the wrist singularity follows q_ref (continuity).
    if single:
        sol = _ik_unchecked(T, dh, float(wrap_angle(q_ref[5])))[None]  # (1, n, 6)
        ref = q_ref[None, None, :]
    else:
        sol = _ik_unchecked(T, dh, wrap_angle(q_ref[:, 5]))  # (N, 8, 6)
        ref = q_ref[:, None, :]
    # Each joint's 2*pi wrap nearest the reference, pulled back inside the limits when it leaves them.
    cand = sol + (2.0 * _PI) * np.round((ref - sol) * (0.5 / _PI))
    cand = np.where(cand > q_max, cand - 2.0 * _PI, cand)
    cand = np.where(cand < q_min, cand + 2.0 * _PI, cand)
    inside = ((cand >= q_min - 1e-12) & (cand <= q_max + 1e-12)).all(axis=-1)
    dist = np.where(inside, np.linalg.norm(cand - ref, axis=-1), np.inf)  # NaN branches: inside is False
    best = np.argmin(dist, axis=1) if dist.shape[1] else np.zeros(len(dist), dtype=int)
    rows = np.arange(len(dist))
    bad = ~np.isfinite(dist[rows, best]) if dist.shape[1] else np.ones(len(dist), dtype=bool)
    if bad.any():
        if single:
            raise UnreachablePoseError(
                f"ik_closest: pose with position {np.round(T[:3, 3], 6).tolist()} m has no IK solution within "
                f"the joint limits [{q_min.tolist()}, {q_max.tolist()}]"
            )
        raise UnreachablePoseError(
            f"ik_closest: {int(bad.sum())} of {len(bad)} poses have no IK solution within the joint limits "
            f"(first indices {np.flatnonzero(bad)[:10].tolist()})"
        )
    out = cand[rows, best]
    return out[0] if single else out


# --------------------------------------------------------------------------------------------------
# Rotations and orientation error
# --------------------------------------------------------------------------------------------------


def rpy_zyx_from_rotation(R) -> np.ndarray:
    """Roll-pitch-yaw angles of the ZYX sequence (the report's phi vector).

    ``R = Rz(phi) @ Ry(theta) @ Rx(psi)``, theta in [-pi/2, pi/2] (Siciliano et al., eq. 2.22).

    Args:
        R: Rotation matrix, (3, 3) or (N, 3, 3) (a (4, 4) transform's rotation part may be passed as
            ``T[..., :3, :3]``).

    Returns:
        ``[phi, theta, psi]`` [rad], (3,) or (N, 3).
    """
    R = _check_rotation(R)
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
    R = _check_rotation(R)
    if R.ndim == 2:
        return np.array(_quaternion_from_rows(R.tolist()))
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


def _quaternion_from_rows(rows: list[list[float]]) -> tuple[float, float, float, float]:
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
    Q = _check_quaternion(Q)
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
    Qd = _check_quaternion(Q_desired, "Q_desired")
    Qe = _check_quaternion(Q_actual, "Q_actual")
    if Qd.ndim == 1 and Qe.ndim == 1:
        return np.array(_quaternion_error_floats(Qd.tolist(), Qe.tolist()))
    eta_d, eps_d = Qd[..., :1], Qd[..., 1:]
    eta_e, eps_e = Qe[..., :1], Qe[..., 1:]
    err = eta_e * eps_d - eta_d * eps_e - _cross(eps_d, eps_e)
    eta = eta_d * eta_e + np.sum(eps_d * eps_e, axis=-1, keepdims=True)  # scalar part of Q_d * Q_e^-1
    return np.where(eta < 0.0, -err, err)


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


def fk_with_quaternion(q, dh: DHTable = UR3) -> tuple[np.ndarray, np.ndarray]:
    """Flange pose and its orientation quaternion for a single configuration, from one pass over the chain.

    Args:
        q: Joint angles [rad], (6,).
        dh: DH table of the robot.

    Returns:
        ``(T, Q)``: the flange pose (4, 4) as ``fk`` gives it and its unit quaternion (w, x, y, z), w >= 0, as
        ``quaternion_from_rotation`` gives it, at a fraction of their combined cost.
    """
    q = check_joints(q)
    if q.ndim != 1:
        raise ValueError(f"q: expected a single configuration of shape (6,), got shape {q.shape}")
    frame = _chain(q, dh)[6]
    X, Y, Z, _ = frame
    return _matrix(frame, None), np.array(_quaternion_from_rows([[X[r], Y[r], Z[r]] for r in range(3)]))


def orientation_error_angle(R_desired, R_actual) -> np.ndarray | float:
    """Angle of the rotation between two orientations, in [0, pi].

    Args:
        R_desired: Rotation matrix, (3, 3) or (N, 3, 3).
        R_actual: Rotation matrix, same shape.

    Returns:
        The angle [rad], a float or (N,).
    """
    Rd = _check_rotation(R_desired, "R_desired")
    Ra = _check_rotation(R_actual, "R_actual")
    R = Rd @ np.swapaxes(Ra, -1, -2)
    # atan2 of |axis * sin| and (trace - 1) / 2 is accurate near 0 and pi, unlike arccos.
    s = 0.5 * np.linalg.norm(
        np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1), axis=-1
    )
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    a = np.arctan2(s, c)
    return float(a) if a.ndim == 0 else a
