"""Analytic inverse kinematics of the UR geometry: every branch (``ik``) or the one nearest a reference."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from ur3_gym.kinematics.checks import check_joints, check_transform
from ur3_gym.kinematics.dh import UR3, DHTable
from ur3_gym.kinematics.rotations import wrap_angle

__all__ = ["UnreachablePoseError", "ik", "ik_closest"]

_PI = math.pi
_HALF_PI = 0.5 * math.pi


class UnreachablePoseError(ValueError):
    """Raised when a pose asked of the analytic IK has no solution within the joint limits."""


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
    table, flip, offset = dh.ik_frame
    if flip is not None:
        T = T @ flip
    if T.ndim == 2:
        x6, y6, z6, p = T[:3].T.tolist()
        # q3 is NaN exactly when its branch does not exist (every earlier NaN propagates into it).
        rows = [q for q in _official_ik_branches(_SCALAR_OPS, x6, y6, z6, p, table, q6_des) if q[2] == q[2]]
        if not rows:
            return np.zeros((0, 6))
        sol = np.array(rows)
        # Adding a zero offset changes nothing that wrap_angle returns (-0.0 and 0.0 both wrap to 0.0); skip it.
        return wrap_angle(sol + offset if flip is not None else sol)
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
