"""DH tables: the ``DHTable`` type, the official tables of every UR model, the report's Table 1 convention."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ur3_gym.kinematics.checks import check_joints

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
    "report_to_ur",
    "ur_to_report",
]

_HALF_PI = 0.5 * math.pi
_OFFICIAL_ALPHA = (_HALF_PI, 0.0, 0.0, _HALF_PI, -_HALF_PI, 0.0)
_REPORT_ALPHA = (_HALF_PI, 0.0, 0.0, -_HALF_PI, _HALF_PI, 0.0)
_REPORT_OFFSET = (0.0, _HALF_PI, 0.0, -_HALF_PI, 0.0, 0.0)
# q_report = q_ur + REPORT_JOINT_OFFSET (UR_FACTS.md).
REPORT_JOINT_OFFSET = np.array([0.0, _HALF_PI, 0.0, _HALF_PI, 0.0, 0.0])


@dataclass(frozen=True)
class DHTable:
    """Immutable standard-DH table of a six-joint arm.

    ``A_i = Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``. Hashable, comparable by value and picklable; the
    IK's solving frame is computed on first use and kept on the instance (``ik_frame``).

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

    @functools.cached_property
    def ik_frame(self) -> tuple[DHTable, np.ndarray | None, np.ndarray]:
        """The official-convention table that solves this table's IK, the flange correction and joint offset.

        For an official table: itself, no correction (None), zero offset. For a table in the report's
        convention: the equivalent official table (same d, a2 and a3 negated), ``Rz(pi)`` to apply to the flange
        pose, and ``REPORT_JOINT_OFFSET`` to add to the solutions. Computed once per table: ``cached_property``
        stores it in the instance ``__dict__``, which the frozen dataclass's ``__setattr__`` does not guard and
        which ``__eq__``/``__hash__`` (fields only) ignore.

        Raises:
            ValueError: The table is not a UR-family table (neither convention).
        """
        structure_ok = (
            self.a[0] == 0.0
            and self.a[3] == 0.0
            and self.a[4] == 0.0
            and self.a[5] == 0.0
            and self.d[1] == 0.0
            and self.d[2] == 0.0
        )
        official = structure_ok and np.allclose(self.alpha, _OFFICIAL_ALPHA) and np.allclose(self.offset, 0.0)
        report = structure_ok and np.allclose(self.alpha, _REPORT_ALPHA) and np.allclose(self.offset, _REPORT_OFFSET)
        if official:
            return self, None, np.zeros(6)
        if report:
            a = (0.0, -self.a[1], -self.a[2], 0.0, 0.0, 0.0)
            equivalent = DHTable(d=self.d, a=a, alpha=_OFFICIAL_ALPHA, name=self.name)
            flip = np.diag([-1.0, -1.0, 1.0, 1.0])  # Rz(-pi) = Rz(pi)
            return equivalent, flip, REPORT_JOINT_OFFSET
        raise ValueError(
            f"ik: expected a UR-family DH table (official alphas {_OFFICIAL_ALPHA} with zero offsets, or the "
            f"report's alphas {_REPORT_ALPHA} with offsets {_REPORT_OFFSET}), got alpha={self.alpha}, "
            f"offset={self.offset}"
        )


def _official(name: str, d1: float, a2: float, a3: float, d4: float, d5: float, d6: float) -> DHTable:
    return DHTable(d=(d1, 0.0, 0.0, d4, d5, d6), a=(0.0, a2, a3, 0.0, 0.0, 0.0), alpha=_OFFICIAL_ALPHA, name=name)


# Official DH tables (UR_FACTS.md): no offsets, zero pose = arm stretched horizontally.
UR3 = _official("UR3", 0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819)
UR3E = _official("UR3e", 0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921)
UR5 = _official("UR5", 0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823)
UR5E = _official("UR5e", 0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996)
UR10 = _official("UR10", 0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922)
UR10E = _official("UR10e", 0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655)
UR16E = _official("UR16e", 0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655)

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
