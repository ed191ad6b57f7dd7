"""The tracking core's kinematics in its own layouts: N envs of N tables, and one env as a batch computes it.

``fk_each`` is the forward kinematics of N envs whose calibration errors give each its own DH table;
``quaternion_error_rows`` the orientation error of one env on Python floats, summed in a batch's order so that a
core of one env gives a batch of one's numbers, bit for bit.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fk_each", "fk_rows", "quaternion_error_rows"]


def fk_each(q: np.ndarray, offset: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``kin.fk_tables`` of joints (N, 6) whose envs each have their own table (joint offsets (N, 6), ``rows``).

    The same chain, with the same operations on each component, as ``kin.fk_tables``, but on the three
    components of each frame column at once, as (3, N) blocks (a third of numpy's calls); ``rows`` holds each
    table's a, d and the cosines and sines of its twists, (4, 6, 3, N): each joint's (N,) values repeated for
    the three components (numpy broadcasts an (N,) operand over a block at twice the cost), made once a draw
    (``TrackingCore._draw``).
    """
    a_rows, d_rows, cos_alpha, sin_alpha = rows
    theta = (q + offset).T
    n = len(q)
    cos_q, sin_q = np.empty((6, 3, n)), np.empty((6, 3, n))
    cos_q[:], sin_q[:] = np.cos(theta)[:, None], np.sin(theta)[:, None]
    X, Y, Z, P = (np.zeros((3, n)) for _ in range(4))
    X[0], Y[1], Z[2] = 1.0, 1.0, 1.0
    for i in range(6):
        c, s, ca, sa, ai, di = cos_q[i], sin_q[i], cos_alpha[i], sin_alpha[i], a_rows[i], d_rows[i]
        u = c * X + s * Y
        w = s * X - c * Y
        P = P + ai * u + di * Z
        X, Y, Z = u, sa * Z - ca * w, sa * w + ca * Z
    T = np.zeros((n, 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = X.T, Y.T, Z.T, P.T
    T[:, 3, 3] = 1.0
    return T


def fk_rows(dh_arrays: np.ndarray) -> np.ndarray:
    """The rows (4, 6, 3, N) of ``fk_each`` of the columns d, a, alpha, offset (4, N, 6)."""
    d, a, alpha, _ = dh_arrays
    return np.repeat(np.array([a.T, d.T, np.cos(alpha.T), np.sin(alpha.T)])[:, :, None], 3, axis=2)


def quaternion_error_rows(qd: list, qe: list) -> list:
    """``quaternion_error`` of one pair of quaternions on Python floats, as a batch computes it.

    The scalar part that picks the sign is summed as the batch sums it, ``wd we + ((xd xe + yd ye) + zd ze)``
    (``np.sum`` over the vector part), not left to right as the library's single-pair path does.
    """
    wd, xd, yd, zd = qd
    we, xe, ye, ze = qe
    ex = we * xd - wd * xe - (yd * ze - zd * ye)
    ey = we * yd - wd * ye - (zd * xe - xd * ze)
    ez = we * zd - wd * ze - (xd * ye - yd * xe)
    if wd * we + ((xd * xe + yd * ye) + zd * ze) < 0.0:
        return [-ex, -ey, -ez]
    return [ex, ey, ez]
