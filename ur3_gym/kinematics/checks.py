"""Input checks, done once at the public boundary; a bad batch is reported by count and first offenders."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["check_joints", "check_transform"]

_EYE3 = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_SHOWN = 3  # offending batch entries named in a message; the rest are only counted


def cross_rows(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross product over the last axis; np.cross costs ~15 us per call, this ~3 us."""
    return np.stack(
        [
            u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1],
            u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
            u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0],
        ],
        axis=-1,
    )


def _bad_entries(bad: np.ndarray, describe) -> str:
    """``"k of n entries are bad; first: [i] ..., [j] ..."`` for a boolean mask over the batch dimensions.

    A message that printed every value of a (1024, 4) batch would bury the offending entries; this names how
    many there are and the first few, each described by ``describe(index)``.

    Args:
        bad: Boolean mask, the shape of the batch (leading) dimensions.
        describe: Callable from an index tuple to a short text about that entry.
    """
    where = np.argwhere(bad)
    shown = []
    for idx in where[:_SHOWN]:
        index = tuple(int(i) for i in idx)
        label = str(index[0]) if len(index) == 1 else str(list(index))
        shown.append(f"[{label}] {describe(index)}")
    more = ", ..." if len(where) > _SHOWN else ""
    return f"{len(where)} of {bad.size} entries are bad; first: {', '.join(shown)}{more}"


def _fmt_values(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in np.ravel(values)) + "]"


def _check_finite_batch(x: np.ndarray, name: str, what: str, item_ndim: int) -> None:
    """Raise naming the entries of the batch ``x`` (items of ``item_ndim`` trailing dims) with NaN or inf."""
    finite = np.isfinite(x)
    if finite.all():
        return
    bad = ~finite.reshape(*x.shape[: x.ndim - item_ndim], -1).all(axis=-1)
    detail = _bad_entries(bad, lambda i: _fmt_values(x[i]))
    raise ValueError(f"{name}: expected finite {what}, got NaN or inf: {detail}")


def check_joints(q, name: str = "q") -> np.ndarray:
    """Return ``q`` as a float array of shape (6,) or (N, 6), or raise ValueError.

    Args:
        q: Joint angles, (6,) or (N, 6).
        name: Name used in the error message.

    Returns:
        The joint angles as a float64 array.

    Raises:
        ValueError: Wrong shape, or a NaN or infinite value (a batch names how many rows and the first few).
    """
    q = np.asarray(q, dtype=float)
    if q.ndim not in (1, 2) or q.shape[-1] != 6:
        raise ValueError(f"{name}: expected joint angles of shape (6,) or (N, 6), got shape {q.shape}")
    if q.ndim == 1:
        if not np.isfinite(q).all():
            raise ValueError(f"{name}: expected finite joint angles, got NaN or inf in {q.tolist()}")
    else:
        _check_finite_batch(q, name, "joint angles", 1)
    return q


def _rigid_single(T: np.ndarray, name: str) -> tuple[float, float, float]:
    """Orthonormality, determinant and last-row deviations of one (4, 4) pose, on Python floats.

    ~10x cheaper than numpy on a 4x4: this is the single-pose IK's hot path.
    """
    rows = T.tolist()
    if not all(math.isfinite(v) for row in rows for v in row):
        raise ValueError(f"{name}: expected finite values, got NaN or inf in {rows}")
    (r00, r01, r02, _), (r10, r11, r12, _), (r20, r21, r22, _), bottom_row = rows
    # Entries of R^T R - I, written out.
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
    return ortho, det, bottom


def _rigid_batch(T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-entry orthonormality, determinant and last-row deviations of a batch of poses."""
    R = T[..., :3, :3]
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - _EYE3).max(axis=(-1, -2))
    det = np.sum(R[..., :, 0] * cross_rows(R[..., :, 1], R[..., :, 2]), axis=-1)
    bottom = np.abs(T[..., 3, :] - _LAST_ROW).max(axis=-1)
    return ortho, det, bottom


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
            determinant +1, or last row not ``[0, 0, 0, 1]``); for a batch the message names how many poses
            are bad and the figures of the first few.
    """
    T = np.asarray(T, dtype=float)
    if T.ndim not in (2, 3) or T.shape[-2:] != (4, 4):
        raise ValueError(f"{name}: expected a transform of shape (4, 4) or (N, 4, 4), got shape {T.shape}")
    expected = f"{name}: expected a rigid transform (orthonormal rotation with det +1, last row [0, 0, 0, 1]), got "
    if T.ndim == 2:
        ortho, det, bottom = _rigid_single(T, name)
        if ortho > tol or abs(det - 1.0) > tol or bottom > tol:
            raise ValueError(
                f"{expected}max |R^T R - I| = {ortho:.3g}, det(R) = {det:.6g}, max last-row deviation = {bottom:.3g}"
            )
        return T
    _check_finite_batch(T, name, "values", 2)
    ortho, det, bottom = _rigid_batch(T)
    bad = (ortho > tol) | (np.abs(det - 1.0) > tol) | (bottom > tol)
    if bad.any():
        detail = _bad_entries(
            bad,
            lambda i: f"(max |R^T R - I| = {ortho[i]:.3g}, det(R) = {det[i]:.6g}, last-row deviation {bottom[i]:.3g})",
        )
        raise ValueError(expected + detail)
    return T


def check_rotation(R, name: str = "R") -> np.ndarray:
    R = np.asarray(R, dtype=float)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise ValueError(f"{name}: expected a rotation of shape (3, 3) or (N, 3, 3), got shape {R.shape}")
    if R.ndim == 2:
        if not np.isfinite(R).all():
            raise ValueError(f"{name}: expected finite values, got NaN or inf in {R.tolist()}")
    else:
        _check_finite_batch(R, name, "values", 2)
    return R


def check_quaternion(Q, name: str = "quaternion") -> np.ndarray:
    Q = np.asarray(Q, dtype=float)
    if Q.ndim < 1 or Q.shape[-1] != 4:
        raise ValueError(f"{name}: expected (w, x, y, z) of shape (4,) or (N, 4), got shape {Q.shape}")
    if Q.ndim == 1:
        w, x, y, z = Q.tolist()
        n2 = w * w + x * x + y * y + z * z  # NaN and inf fail the test below too
        if not abs(n2 - 1.0) <= 2e-6:
            raise ValueError(f"{name}: expected a finite unit quaternion, got {Q.tolist()} (norm^2 = {n2})")
        return Q
    _check_finite_batch(Q, name, "values", 1)
    norm = np.linalg.norm(Q, axis=-1)
    bad = np.abs(norm - 1.0) > 1e-6
    if bad.any():
        detail = _bad_entries(bad, lambda i: f"{_fmt_values(Q[i])} (norm {norm[i]:.6g})")
        raise ValueError(f"{name}: expected unit quaternions (norm 1 within 1e-6), got {detail}")
    return Q
