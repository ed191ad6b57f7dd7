"""Forward kinematics: frames, flange pose, geometric Jacobian, manipulability.

The chain is evaluated on Python floats for one configuration ``q: (6,)`` (math on floats is ~20x cheaper than
numpy on tiny arrays) and on (N,) arrays for a batch ``q: (N, 6)``; the same algebra serves both.
"""

from __future__ import annotations

import math

import numpy as np

from ur3_gym.kinematics.checks import check_joints
from ur3_gym.kinematics.dh import UR3, DHTable
from ur3_gym.kinematics.rotations import quaternion_from_rows

__all__ = ["frames", "fk", "fk_tables", "jacobian", "fk_and_jacobian", "manipulability", "fk_with_quaternion"]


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
    """alpha -> (cos alpha, sin alpha), with the exact values for multiples of pi/2 (cos(pi/2) is 6e-17).

    It keeps at most ``LIMIT`` twists: the nominal tables' few. A calibration draw perturbs every twist, a new
    key at each reset, which an unbounded cache would keep for the life of the process.
    """

    LIMIT = 256

    def __missing__(self, alpha: float) -> tuple[float, float]:
        ca, sa = math.cos(alpha), math.sin(alpha)
        value = (round(ca) if abs(ca - round(ca)) < 1e-15 else ca, round(sa) if abs(sa - round(sa)) < 1e-15 else sa)
        value = (float(value[0]), float(value[1]))
        if len(self) < self.LIMIT:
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
    return _matrix(frame, None), np.array(quaternion_from_rows([[X[r], Y[r], Z[r]] for r in range(3)]))


def fk_tables(q, d, a, alpha, offset) -> np.ndarray:
    """Flange poses of a batch whose rows each have their own DH table (e.g. each a calibration draw).

    The same chain as ``fk``, with the parameters as (N, 6) arrays instead of one ``DHTable``.

    Args:
        q: Joint angles [rad], (N, 6).
        d: Link offsets [m], (N, 6).
        a: Link lengths [m], (N, 6).
        alpha: Link twists [rad], (N, 6).
        offset: Joint offsets [rad], (N, 6).

    Returns:
        Flange poses in the DH base frame, (N, 4, 4).
    """
    q = check_joints(q)
    if q.ndim != 2:
        raise ValueError(f"q: expected a batch of shape (N, 6), got shape {q.shape}")
    theta = (q + offset).T
    cos_q, sin_q = np.cos(theta), np.sin(theta)
    ca_all, sa_all = np.cos(np.asarray(alpha).T), np.sin(np.asarray(alpha).T)
    a_all, d_all = np.asarray(a).T, np.asarray(d).T
    X, Y, Z, P = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]
    for i in range(6):
        c, s, ca, sa, ai, di = cos_q[i], sin_q[i], ca_all[i], sa_all[i], a_all[i], d_all[i]
        u = [c * X[r] + s * Y[r] for r in range(3)]
        w = [s * X[r] - c * Y[r] for r in range(3)]
        P = [P[r] + ai * u[r] + di * Z[r] for r in range(3)]
        X, Y, Z = u, [sa * Z[r] - ca * w[r] for r in range(3)], [sa * w[r] + ca * Z[r] for r in range(3)]
    return _matrix((X, Y, Z, P), len(q))
