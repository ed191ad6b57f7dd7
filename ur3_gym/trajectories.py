"""Cartesian references: a line and a circle, each with a timing law, checked against the workspace.

Pure numpy. A reference gives, at any time t, the desired flange position p (3,), orientation R (3, 3),
linear velocity v (3,) and angular velocity w (3,), all in the DH base frame of ``ur3_gym.kinematics``.
``sample`` is vectorised over an array of times.

Timing laws (Siciliano et al., *Robotics: Modelling, Planning and Control*, sec. 4.2): the path parameter
s(t) in [0, 1] follows a quintic polynomial (zero velocity and acceleration at both ends) or a trapezoidal
velocity profile.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field

import numpy as np

from ur3_gym import kinematics as kin

__all__ = [
    "TIMING_LAWS",
    "Reference",
    "LineReference",
    "CircleReference",
    "TOOL_DOWN",
    "MIN_HEIGHT",
    "check_poses",
    "check_vector",
    "check_rotation_matrix",
    "rotation_about",
]

# Tool pointing down (z6 = -z0), x6 along the base x axis.
TOOL_DOWN = np.diag([1.0, -1.0, -1.0])
# Lowest height the flange may reach [m]: tracking below it would drive the tool into the floor.
MIN_HEIGHT = 0.02


def _quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    return s, ds


def _trapezoidal(tau: np.ndarray, accel_fraction: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    # Constant acceleration for a fraction ta of the time, cruise, symmetric deceleration.
    ta = accel_fraction
    vmax = 1.0 / (1.0 - ta)
    acc = vmax / ta
    s = np.where(
        tau < ta,
        0.5 * acc * tau**2,
        np.where(tau <= 1 - ta, vmax * (tau - ta / 2), 1.0 - 0.5 * acc * (1 - tau) ** 2),
    )
    ds = np.where(tau < ta, acc * tau, np.where(tau <= 1 - ta, vmax, acc * (1 - tau)))
    return s, ds


def _linear(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return tau.copy(), np.ones_like(tau)


# name -> f(tau) = (s, ds/dtau) with tau = t / duration in [0, 1].
TIMING_LAWS = {"quintic": _quintic, "trapezoidal": _trapezoidal, "linear": _linear}


def rotation_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations by ``angle`` (N,) about the unit ``axis`` (3,), (N, 3, 3), by Rodrigues' formula."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.asarray(angle, dtype=float)[..., None, None]
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


def check_vector(x, name: str, size: int = 3) -> np.ndarray:
    """``x`` as a float array of ``size`` finite numbers, or a ValueError naming ``name``."""
    x = np.asarray(x, dtype=float)
    if x.shape != (size,) or not np.isfinite(x).all():
        raise ValueError(f"{name}: expected {size} finite numbers, got {x.tolist() if x.size < 20 else x.shape}")
    return x


def check_rotation_matrix(R, name: str) -> np.ndarray:
    """``R`` as a (3, 3) float rotation matrix, or a ValueError naming ``name``."""
    T = np.eye(4)
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"{name}: expected a (3, 3) rotation matrix, got shape {R.shape}")
    T[:3, :3] = R
    kin.check_transform(T, name)
    return R


@dataclass(frozen=True, eq=False)
class Reference(abc.ABC):
    """A timed Cartesian reference of the flange, checked against the robot's workspace on construction.

    Attributes:
        duration: Length of the reference [s].
        timing: Timing law of the path parameter, one of ``TIMING_LAWS``.
        dh: Robot whose workspace the reference must stay in.
    """

    duration: float = 4.0
    timing: str = "quintic"
    dh: kin.DHTable = kin.UR3

    def _validate_common(self) -> None:
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration: expected a positive number of seconds, got {self.duration}")
        if self.timing not in TIMING_LAWS:
            raise ValueError(f"timing: expected one of {sorted(TIMING_LAWS)}, got {self.timing!r}")

    def _s(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Path parameter s(t) and its time derivative, t clipped to [0, duration]."""
        tau = np.clip(np.asarray(t, dtype=float) / self.duration, 0.0, 1.0)
        s, ds = TIMING_LAWS[self.timing](tau)
        return s, ds / self.duration

    @abc.abstractmethod
    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Desired pose and twist at times ``t``.

        Args:
            t: Time(s) [s], scalar or (N,); clipped to [0, duration].

        Returns:
            ``(p, R, v, w)``: position (..., 3) [m], rotation (..., 3, 3), linear velocity (..., 3) [m/s],
            angular velocity (..., 3) [rad/s], in the DH base frame.
        """

    def poses(self, t) -> np.ndarray:
        """Desired flange poses as homogeneous transforms, (..., 4, 4)."""
        p, R, _, _ = self.sample(t)
        T = np.zeros((*np.shape(p)[:-1], 4, 4))
        T[..., :3, :3] = R
        T[..., :3, 3] = p
        T[..., 3, 3] = 1.0
        return T

    def check_workspace(self, n: int = 201) -> None:
        """Raise ValueError, saying where and why, if the reference leaves the reachable workspace.

        Reachable means: the flange stays at least ``MIN_HEIGHT`` above the floor and the analytic IK has a
        solution at each of ``n`` evenly spaced instants.
        """
        t = np.linspace(0.0, self.duration, n)
        check_poses(self.poses(t), t, self.dh, what=type(self).__name__)


def check_poses(T: np.ndarray, t: np.ndarray, dh: kin.DHTable, what: str = "reference") -> None:
    """Raise ValueError naming the first instant where desired flange poses leave the reachable workspace.

    Args:
        T: Desired flange poses, (n, 4, 4), DH base frame.
        t: Their instants [s], (n,).
        dh: Robot.
        what: Name of the reference, for the message.

    Raises:
        ValueError: A pose below the floor margin ``MIN_HEIGHT`` or without an IK solution; the message gives
            the index, the time, the position and the reason.
    """
    low = T[:, 2, 3] < MIN_HEIGHT
    sol = kin.ik(T, dh)
    unreachable = np.isnan(sol).any(axis=-1).all(axis=-1)
    bad = low | unreachable
    if bad.any():
        i = int(np.argmax(bad))
        reason = f"below the floor margin z >= {MIN_HEIGHT} m" if low[i] else _why_unreachable(T[i], dh)
        raise ValueError(
            f"{what}: leaves the workspace at instant {i} (t = {t[i]:.3f} s), position "
            f"{np.round(T[i, :3, 3], 4).tolist()} m: {reason} ({int(bad.sum())} of {len(bad)} instants out)"
        )


def _why_unreachable(T: np.ndarray, dh: kin.DHTable) -> str:
    """A short reason why the analytic IK has no solution for pose T."""
    p5 = T[:3, 3] - dh.d[5] * T[:3, 2]
    r = math.hypot(p5[0], p5[1])
    if r < abs(dh.d[3]):
        return f"the wrist centre is {r:.4f} m from the base axis, inside the shoulder offset d4 = {abs(dh.d[3]):.4f} m"
    reach = abs(dh.a[1]) + abs(dh.a[2])
    # Distance from the shoulder joint to the wrist, in the arm's plane, bounds what the elbow can span.
    shoulder = np.array([0.0, 0.0, dh.d[0]])
    dist = math.sqrt(max(np.sum((p5 - shoulder) ** 2) - dh.d[3] ** 2, 0.0))
    if dist > reach:
        return f"the wrist is {dist:.4f} m from the shoulder, beyond the arm's reach |a2| + |a3| = {reach:.4f} m"
    return "the orientation asks for a wrist position the arm cannot reach"


@dataclass(frozen=True, eq=False)
class LineReference(Reference):
    """Straight line from ``start`` to ``end`` with the orientation held or interpolated on SO(3).

    Attributes:
        start: Start position (3,) [m].
        end: End position (3,) [m].
        orientation: Start orientation (3, 3).
        end_orientation: End orientation (3, 3), or None to hold ``orientation``. Interpolated along the
            geodesic of SO(3) (slerp) with the same timing law as the position.
    """

    start: np.ndarray = field(default_factory=lambda: np.zeros(3))
    end: np.ndarray = field(default_factory=lambda: np.zeros(3))
    orientation: np.ndarray = field(default_factory=lambda: TOOL_DOWN.copy())
    end_orientation: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Validate the arguments and check the workspace."""
        self._validate_common()
        object.__setattr__(self, "start", check_vector(self.start, "start"))
        object.__setattr__(self, "end", check_vector(self.end, "end"))
        object.__setattr__(self, "orientation", check_rotation_matrix(self.orientation, "orientation"))
        if self.end_orientation is not None:
            R1 = check_rotation_matrix(self.end_orientation, "end_orientation")
            object.__setattr__(self, "end_orientation", R1)
            axis, angle = kin.axis_angle(self.orientation.T @ R1)
        else:
            axis, angle = np.array([1.0, 0.0, 0.0]), 0.0
        object.__setattr__(self, "_axis", axis)  # in the start frame
        object.__setattr__(self, "_angle", angle)
        self.check_workspace()

    def sample(self, t):  # noqa: D102
        s, ds = self._s(t)
        d = self.end - self.start
        p = self.start + s[..., None] * d
        v = ds[..., None] * d
        if self._angle == 0.0:
            R = np.broadcast_to(self.orientation, (*np.shape(s), 3, 3)).copy()
            w = np.zeros_like(v)
        else:
            R = self.orientation @ rotation_about(self._axis, s * self._angle)
            w = (ds * self._angle)[..., None] * (self.orientation @ self._axis)
        return p, R, v, w


@dataclass(frozen=True, eq=False)
class CircleReference(Reference):
    """Circle about ``center`` in the plane normal to ``normal``, the orientation held or turning with the tangent.

    The position is ``center + radius (cos phi u + sin phi w)`` with ``(u, w, normal)`` right-handed,
    u the unit projection of the base x axis on the plane (base y if x is normal to it) and
    ``phi = start_angle + 2 pi turns s(t)``.

    Attributes:
        center: Centre (3,) [m].
        radius: Radius [m].
        normal: Plane normal (3,), normalised here.
        start_angle: phi at t = 0 [rad].
        turns: Number of turns (negative: clockwise about the normal).
        orientation: Orientation at t = 0 (3, 3).
        orientation_mode: "hold" (constant) or "tangent" (turning about the normal with phi).
    """

    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: float = 0.05
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    start_angle: float = 0.0
    turns: float = 1.0
    orientation: np.ndarray = field(default_factory=lambda: TOOL_DOWN.copy())
    orientation_mode: str = "hold"

    def __post_init__(self) -> None:
        """Validate the arguments and check the workspace."""
        self._validate_common()
        object.__setattr__(self, "center", check_vector(self.center, "center"))
        n = check_vector(self.normal, "normal")
        if np.linalg.norm(n) < 1e-9:
            raise ValueError(f"normal: expected a non-zero vector, got {n.tolist()}")
        n = n / np.linalg.norm(n)
        object.__setattr__(self, "normal", n)
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"radius: expected a positive length in metres, got {self.radius}")
        if not (np.isfinite(self.turns) and self.turns != 0):
            raise ValueError(f"turns: expected a non-zero finite number, got {self.turns}")
        if self.orientation_mode not in ("hold", "tangent"):
            raise ValueError(f"orientation_mode: expected 'hold' or 'tangent', got {self.orientation_mode!r}")
        object.__setattr__(self, "orientation", check_rotation_matrix(self.orientation, "orientation"))
        ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = ref - n * (ref @ n)
        u = u / np.linalg.norm(u)
        object.__setattr__(self, "_u", u)
        object.__setattr__(self, "_w", np.cross(n, u))
        self.check_workspace()

    def sample(self, t):  # noqa: D102
        s, ds = self._s(t)
        sweep = 2.0 * math.pi * self.turns
        phi = self.start_angle + sweep * s
        dphi = sweep * ds
        c, sn = np.cos(phi)[..., None], np.sin(phi)[..., None]
        p = self.center + self.radius * (c * self._u + sn * self._w)
        v = (self.radius * dphi)[..., None] * (-sn * self._u + c * self._w)
        if self.orientation_mode == "hold":
            R = np.broadcast_to(self.orientation, (*np.shape(s), 3, 3)).copy()
            w = np.zeros_like(v)
        else:
            R = rotation_about(self.normal, phi - self.start_angle) @ self.orientation
            w = dphi[..., None] * self.normal
        return p, R, v, w
