"""Analytic inverse kinematics of the UR geometry: every branch, the nearest one, whether any exists.

``ik`` gives every branch, ``ik_closest`` the one nearest a reference (``ik_closest_each``: a batch with the
single-pose numbers), ``ik_exists`` whether there is any.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from ur3_gym.kinematics.checks import check_joints, check_transform
from ur3_gym.kinematics.dh import UR3, DHTable
from ur3_gym.kinematics.rotations import wrap_angle

__all__ = ["UnreachablePoseError", "ik", "ik_closest", "ik_closest_each", "ik_exists", "ik_path"]

_PI = math.pi
_HALF_PI = 0.5 * math.pi
_EYE3 = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])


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
    q_min, q_max = _limits(q_min, q_max)
    # q6 at the wrist singularity follows q_ref (continuity).
    if single:
        sol = _ik_unchecked(T, dh, float(wrap_angle(q_ref[5])))[None]  # (1, n, 6)
        ref = q_ref[None, None, :]
    else:
        sol = _ik_unchecked(T, dh, wrap_angle(q_ref[:, 5]))  # (N, 8, 6)
        ref = q_ref[:, None, :]
    out, bad = _closest(sol, ref, q_min, q_max)
    if bad.any():
        if single:
            raise UnreachablePoseError(
                f"ik_closest: pose with position {np.round(T[:3, 3], 6).tolist()} m has no IK solution within "
                f"the joint limits [{q_min.tolist()}, {q_max.tolist()}]"
            )
        _raise_unreachable(bad, q_min, q_max)
    return out[0] if single else out


def ik_path(T, q_start, dh: DHTable = UR3, q_min=-2.0 * _PI, q_max=2.0 * _PI) -> tuple[np.ndarray, np.ndarray]:
    """The joint paths of K pose sequences: at each instant the solution nearest the previous joints.

    Instant 0 takes the solution nearest ``q_start``; each later one ``ik_closest`` of the previous joints
    (their 2*pi wraps within the limits, q6 at a wrist singularity the previous q6). A path ends at its first
    instant without a solution within the limits: from there its joints repeat the last solved ones. Every
    instant's branches are solved in one batched call, so a path costs one IK of its poses and a selection
    per instant, where ``ik_closest`` per instant costs an IK call per instant.

    Args:
        T: Base-to-flange poses (K, N, 4, 4).
        q_start: Joints (K, 6) [rad] the first instant's solution is nearest to.
        dh: DH table of the robot.
        q_min: Lower joint limits [rad], scalar or (6,).
        q_max: Upper joint limits [rad], scalar or (6,).

    Returns:
        ``(q, valid)``: joints (K, N, 6) and (K, N) bools, False from the first instant without a solution on.
    """
    T, q_start = np.asarray(T, dtype=float), check_joints(q_start, "q_start")
    if T.ndim != 4 or T.shape[2:] != (4, 4) or q_start.shape != (T.shape[0], 6):
        raise ValueError(f"ik_path: expected T (K, N, 4, 4) with q_start (K, 6), got T {T.shape} and q_start "
                         f"{q_start.shape}")  # fmt: skip
    T = check_transform(T.reshape(-1, 4, 4)).reshape(T.shape)
    K, N = T.shape[:2]
    q_min, q_max = _limits(q_min, q_max)
    # q6_des only enters at a wrist singularity (sin q5 = 0), which the selection below re-solves with the
    # previous q6 as ik_closest does.
    sol = _ik_unchecked(T.reshape(-1, 4, 4), dh, 0.0).reshape(K, N, 8, 6)
    q5_offset = float(dh.ik_frame[2][4]) if dh.ik_frame[1] is not None else 0.0
    q = np.empty((K, N, 6))
    valid = np.ones((K, N), dtype=bool)
    prev = q_start.copy()
    alive = np.ones(K, dtype=bool)
    for k in range(N):
        idx = np.flatnonzero(alive)
        if idx.size:
            branches = sol[idx, k]
            # A superset of the solver's singular test (|sin q5| < 1e-12 before the table's offset), re-solved.
            singular = np.flatnonzero(np.any(np.abs(np.sin(branches[..., 4] - q5_offset)) < 1e-6, axis=1))
            if singular.size:
                branches = branches.copy()
                branches[singular] = _ik_unchecked(T[idx[singular], k], dh, wrap_angle(prev[idx[singular], 5]))
            out, bad = _closest(branches, prev[idx][:, None, :], q_min, q_max)
            prev[idx[~bad]] = out[~bad]
            alive[idx[bad]] = False
        valid[~alive, k] = False
        q[:, k] = prev
    return q, valid


def _limits(q_min, q_max) -> tuple[np.ndarray, np.ndarray]:
    return (np.broadcast_to(np.asarray(q_min, dtype=float), (6,)),
            np.broadcast_to(np.asarray(q_max, dtype=float), (6,)))


def _raise_unreachable(bad: np.ndarray, q_min: np.ndarray, q_max: np.ndarray):
    raise UnreachablePoseError(
        f"ik_closest: {int(bad.sum())} of {len(bad)} poses have no IK solution within the joint limits "
        f"(first indices {np.flatnonzero(bad)[:10].tolist()})"
    )


def _closest(sol: np.ndarray, ref: np.ndarray, q_min: np.ndarray, q_max: np.ndarray):
    """The branch nearest ``ref`` (N, 1, 6) among ``sol`` (N, n, 6) (NaN rows: missing), and the poses without one.

    Elementwise and per-row operations only: a pose's result does not depend on the rest of the batch, nor on
    whether its missing branches are NaN rows or left out.
    """
    # Each joint's 2*pi wrap nearest the reference, pulled back inside the limits when it leaves them.
    cand = sol + (2.0 * _PI) * np.round((ref - sol) * (0.5 / _PI))
    cand = np.where(cand > q_max, cand - 2.0 * _PI, cand)
    cand = np.where(cand < q_min, cand + 2.0 * _PI, cand)
    inside = ((cand >= q_min - 1e-12) & (cand <= q_max + 1e-12)).all(axis=-1)
    dist = np.where(inside, np.linalg.norm(cand - ref, axis=-1), np.inf)  # NaN branches: inside is False
    if not dist.shape[1]:  # a single pose without any branch
        return np.full((len(dist), 6), np.nan), np.ones(len(dist), dtype=bool)
    best = np.argmin(dist, axis=1)
    rows = np.arange(len(dist))
    return cand[rows, best], ~np.isfinite(dist[rows, best])


def ik_closest_each(T, q_ref, dh: DHTable = UR3, q_min=-2.0 * _PI, q_max=2.0 * _PI) -> np.ndarray:
    """``ik_closest`` of a batch with the numbers of each pose solved alone: row i is ``ik_closest(T[i], q_ref[i])``.

    The branch angles of each pose run on the Python-float path (``math``'s sin, atan2, ... as for a single
    pose), the wraps, limits and the choice of branch as one batch. The batched ``ik_closest`` uses numpy's
    vectorised functions instead, which round differently in the last bit on about a third of the poses: use
    this where a batch must give exactly what one pose at a time gives (the start of an episode, which the
    single env computes alone).

    Args:
        T: Base-to-flange poses, (N, 4, 4).
        q_ref: Reference joints [rad], (N, 6).
        dh: DH table of the robot.
        q_min: Lower joint limits [rad], scalar or (6,).
        q_max: Upper joint limits [rad], scalar or (6,).

    Returns:
        The chosen joints, (N, 6).

    Raises:
        UnreachablePoseError: Some pose has no branch within the limits (the message names the indices).
        ValueError: Bad shapes or values.
    """
    T = check_transform(T)
    q_ref = check_joints(q_ref, "q_ref")
    if T.ndim != 3 or q_ref.shape != (len(T), 6):
        raise ValueError(f"ik_closest_each: expected T (N, 4, 4) and q_ref (N, 6), got T {T.shape} and q_ref "
                         f"{q_ref.shape}")
    q_min, q_max = _limits(q_min, q_max)
    table, flip, offset = dh.ik_frame
    if flip is not None:
        T = np.stack([pose @ flip for pose in T])  # pose by pose, as the single-pose path multiplies
    q6_des = wrap_angle(q_ref[:, 5]).tolist()
    missing = [math.nan] * 6
    rows = []
    for pose, q6 in zip(T[:, :3].transpose(0, 2, 1).tolist(), q6_des, strict=True):
        x6, y6, z6, p = pose
        # q3 is NaN exactly when the branch does not exist; NaN rows are what _closest takes for missing.
        rows.extend(q if q[2] == q[2] else missing for q in _official_ik_branches(_SCALAR_OPS, x6, y6, z6, p,
                                                                                  table, q6))
    sol = np.array(rows).reshape(len(T), 8, 6)
    # The single-pose path wraps its existing branches the same way, elementwise (NaN rows stay NaN).
    sol = wrap_angle(sol + offset if flip is not None else sol)
    out, bad = _closest(sol, q_ref[:, None, :], q_min, q_max)
    if bad.any():
        _raise_unreachable(bad, q_min, q_max)
    return out


def _clearly_rigid(cols: np.ndarray, last_rows: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether ``check_transform(T, tol=tol)`` certainly accepts a batch, from its columns, at a fraction of its cost.

    ``cols`` (4, 3, N) are the batch's columns x6, y6, z6, p as ``_ik_unchecked`` lays them out, ``last_rows``
    (N, 4) the last rows. ``check_transform`` forms R^T R by a stacked matmul (a BLAS call per 3x3 matrix); here
    products of contiguous (N,) columns give the same Gram matrices and determinants to a few 1e-16. Every
    deviation within half the tolerance is then within the tolerance for ``check_transform`` too; anything
    else (NaN, inf, a deviation near the tolerance) returns False, and the caller runs the exact check.
    """
    x, y, z = cols[0], cols[1], cols[2]
    gram = (cols[:3, None] * cols[None, :3]).sum(axis=2)  # (R^T R)_ij = x_i . x_j, (3, 3, N)
    det = (x[0] * (y[1] * z[2] - y[2] * z[1]) + x[1] * (y[2] * z[0] - y[0] * z[2])
           + x[2] * (y[0] * z[1] - y[1] * z[0]))
    return bool(
        np.abs(gram - _EYE3[:, :, None]).max(initial=0.0) <= 0.5 * tol
        and np.abs(det - 1.0).max(initial=0.0) <= 0.5 * tol
        and np.abs(last_rows - _LAST_ROW).max(initial=0.0) <= 0.5 * tol
    )


def ik_exists(T, dh: DHTable = UR3, q6_des: float = 0.0) -> np.ndarray:
    """Whether ``ik(T, dh, q6_des)`` finds at least one branch, for each pose of a batch, without solving it.

    Exactly ``~np.isnan(ik(T, dh, q6_des)).all(axis=(-2, -1))`` (the same expressions up to the elbow cosine,
    which decides whether a branch exists: ``_any_branch``) at a fraction of the cost: the workspace check
    of a reference asks only this, at a couple of hundred instants per reference.

    Args:
        T: Base-to-flange poses, (N, 4, 4).
        dh: DH table of the robot.
        q6_des: Value of q6 at the wrist singularity [rad].

    Returns:
        (N,) bools.

    Raises:
        ValueError: ``T`` is not a batch of rigid transforms, or ``dh`` is not a UR-family table.
    """
    T = np.asarray(T, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"ik_exists: expected a batch of poses (N, 4, 4), got shape {T.shape}")
    table, flip, _ = dh.ik_frame
    cols = np.ascontiguousarray(T[:, :3, :].transpose(2, 1, 0))  # (4, 3, N): x6, y6, z6, p
    if flip is not None or not _clearly_rigid(cols, T[:, 3, :]):
        T = check_transform(T)  # the exact check, which raises as ik does (and passes what ik passes)
        if flip is not None:
            T = T @ flip
            cols = np.ascontiguousarray(T[:, :3, :].transpose(2, 1, 0))
    return _any_branch(cols[0], cols[1], cols[2], cols[3], table, q6_des)


def _any_branch(x6, y6, z6, p, dh: DHTable, q6_des: float) -> np.ndarray:
    """Whether each pose has an IK branch: ``_official_ik_branches``' expressions up to the elbow cosine.

    Operation for operation those of ``_official_ik_branches`` up to cos q3 (a pair of elbow branches exists
    exactly when it is within acos's domain, as ``_array_acos`` has it), branch by branch, each branch only
    for the poses that none of the earlier ones solved: inside the workspace nearly every pose is solved by
    the first, so the other three cost little. Every operation is elementwise: the same numbers as ``ik``'s.

    Args:
        x6: First column of the flange rotations, three (N,) arrays.
        y6: Second column.
        z6: Third column.
        p: Flange positions.
        dh: Official-convention DH table.
        q6_des: q6 used where sin(q5) = 0.

    Returns:
        (N,) bools.
    """
    d1, a2, a3, d4, d5, d6 = dh.d[0], dh.a[1], dh.a[2], dh.d[3], dh.d[4], dh.d[5]
    p5 = [p[k] - d6 * z6[k] for k in range(3)]  # the wrist centre: o4 adds to it below
    phi = np.arctan2(p5[1], p5[0])
    with np.errstate(divide="ignore"):  # a wrist centre on the base axis: d4 / 0 = inf, no shoulder solution
        shoulder = _array_asin(d4 / np.sqrt(p5[0] * p5[0] + p5[1] * p5[1]))
    exists = np.zeros(len(phi), dtype=bool)
    # Rows: x6 (0-2), y6 (3-5), z6 (6-8), p5 (9-11), phi, shoulder: one gather keeps the unsolved poses' data.
    data = np.stack([*x6, *y6, *z6, *p5, phi, shoulder])
    todo = np.arange(len(phi))
    for second_shoulder in (False, True):
        x6, y6, z6, p5, (phi, shoulder) = data[0:3], data[3:6], data[6:9], data[9:12], data[12:14]
        q1 = phi + _PI - shoulder if second_shoulder else phi + shoulder
        s1, c1 = np.sin(q1), np.cos(q1)
        abs_s5 = np.hypot(z6[0] * c1 + z6[1] * s1, z6[2])
        singular = np.abs(abs_s5) < 1e-12
        x6_z1 = x6[0] * s1 - x6[1] * c1
        y6_z1 = y6[0] * s1 - y6[1] * c1
        for sign in (1.0, -1.0):
            q6 = np.where(singular, q6_des, np.arctan2(-sign * y6_z1, sign * x6_z1))
            s6, c6 = np.sin(q6), np.cos(q6)
            o4 = [p5[k] + d5 * (s6 * x6[k] + c6 * y6[k]) for k in range(3)]
            px = o4[0] * c1 + o4[1] * s1
            py = o4[2] - d1
            c3 = (px * px + py * py - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
            solved = np.abs(c3) <= 1.0 + 1e-10  # False for NaN: a missing shoulder propagates into c3
            exists[todo[solved]] = True
            if solved.all():
                return exists
            if solved.any():
                left = ~solved
                todo, data = todo[left], data[:, left]
                x6, y6, p5 = x6[:, left], y6[:, left], p5[:, left]
                s1, c1, singular, x6_z1, y6_z1 = s1[left], c1[left], singular[left], x6_z1[left], y6_z1[left]
    return exists
