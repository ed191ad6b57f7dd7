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
import contextlib
import contextvars
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.kinematics.inverse import ik_exists

__all__ = [
    "TIMING_LAWS",
    "Reference",
    "LineReference",
    "CircleReference",
    "TOOL_DOWN",
    "MIN_HEIGHT",
    "check_poses",
    "deferred_workspace_checks",
    "batchable",
    "poses_of",
    "workspace_mask",
    "check_vector",
    "check_rotation_matrix",
    "rotation_about",
]

# Tool pointing down (z6 = -z0), x6 along the base x axis.
TOOL_DOWN = np.diag([1.0, -1.0, -1.0])
_EYE3 = np.eye(3)
# Lowest height the flange may reach [m]: tracking below it would drive the tool into the floor.
MIN_HEIGHT = 0.02
# Instants at which ``Reference.check_workspace`` (and ``workspace_mask``) checks a reference.
CHECK_INSTANTS = 201

# True while references are built for a batched check (``deferred_workspace_checks``): their constructors then
# skip the check, which ``workspace_mask`` does for all of them in one IK call.
_DEFERRED = contextvars.ContextVar("deferred_workspace_checks", default=False)


@contextlib.contextmanager
def deferred_workspace_checks():
    """Build references without their workspace check, for ``workspace_mask`` to check them as one batch.

    Inside the block ``Reference.check_workspace`` returns at once, so a constructor validates its arguments
    (and raises ValueError for bad ones) but does not solve the IK. The caller must then pass the references
    to ``workspace_mask`` and keep only those it accepts: a reference built here is not known to be reachable.
    """
    token = _DEFERRED.set(True)
    try:
        yield
    finally:
        _DEFERRED.reset(token)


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
    x, y, z = axis.tolist()  # floats: building K from them costs a third of indexing numpy scalars
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    a = np.asarray(angle, dtype=float)[..., None, None]
    return _EYE3 + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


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

    @property
    def holds_orientation(self) -> bool:
        """Whether the orientation is ``self.orientation`` all along (then ``_held_positions`` may batch it)."""
        return False

    @classmethod
    def _held_positions(cls, references: list, s: np.ndarray) -> np.ndarray | None:
        """Positions (B, n, 3) of references of this class that hold their orientation, at path parameters s (n,).

        The same numbers as each one's ``sample`` (the same elementwise expressions, broadcast over the
        batch); None where the class has no batched form (``poses_of`` then samples one by one).
        """
        return None

    def poses(self, t) -> np.ndarray:
        """Desired flange poses as homogeneous transforms, (..., 4, 4)."""
        p, R, _, _ = self.sample(t)
        T = np.zeros((*np.shape(p)[:-1], 4, 4))
        T[..., :3, :3] = R
        T[..., :3, 3] = p
        T[..., 3, 3] = 1.0
        return T

    def check_workspace(self, n: int = CHECK_INSTANTS) -> None:
        """Raise ValueError, saying where and why, if the reference leaves the reachable workspace.

        Reachable means: the flange stays at least ``MIN_HEIGHT`` above the floor and the analytic IK has a
        solution at each of ``n`` evenly spaced instants. Does nothing inside ``deferred_workspace_checks``.
        """
        if _DEFERRED.get():
            return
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
    bad = low | ~ik_exists(T, dh)  # exactly where kin.ik finds no branch, at a third of its cost
    if bad.any():
        i = int(np.argmax(bad))
        reason = f"below the floor margin z >= {MIN_HEIGHT} m" if low[i] else _why_unreachable(T[i], dh)
        raise ValueError(
            f"{what}: leaves the workspace at instant {i} (t = {t[i]:.3f} s), position "
            f"{np.round(T[i, :3, 3], 4).tolist()} m: {reason} ({int(bad.sum())} of {len(bad)} instants out)"
        )


@functools.cache
def _batched_form(cls: type) -> bool:
    """Whether ``cls`` samples by its own ``_held_positions``: it defines that, ``holds_orientation`` and ``sample``."""
    owner = lambda name: next((k for k in cls.__mro__ if name in vars(k)), None)  # noqa: E731
    return owner("poses") is Reference and owner("_held_positions") is owner("sample") is owner("holds_orientation")


def batchable(reference: Reference) -> bool:
    """Whether ``reference`` holds its orientation and its poses are those of its class's batched form.

    That is, ``holds_orientation`` and ``_held_positions`` come from the class that defines its ``sample``, and
    ``poses`` is the base class's: a subclass that samples otherwise is sampled (and tabulated) on its own.
    """
    return _batched_form(type(reference)) and reference.holds_orientation


def poses_of(references: list[Reference], t: np.ndarray) -> np.ndarray:
    """``np.stack([ref.poses(t) for ref in references])``, (B, n, 4, 4), bit for bit, in fewer numpy calls.

    References of one class, duration and timing that hold their orientation (``batchable``) share their
    path parameter and are sampled together (``Reference._held_positions``); the others one by one.

    Args:
        references: References.
        t: Times (n,) [s].
    """
    t = np.asarray(t, dtype=float)
    T = np.zeros((len(references), len(t), 4, 4))
    T[..., 3, 3] = 1.0
    groups: dict = {}
    for b, ref in enumerate(references):
        key = (type(ref), ref.duration, ref.timing) if batchable(ref) else b
        groups.setdefault(key, []).append(b)
    for key, members in groups.items():
        refs = [references[b] for b in members]
        p = None if isinstance(key, int) else key[0]._held_positions(refs, refs[0]._s(t)[0])
        if p is None:
            for b, ref in zip(members, refs, strict=True):
                T[b] = ref.poses(t)
            continue
        rows = slice(None) if len(members) == len(references) else members  # one group: a view, not a gather
        T[rows, :, :3, 3] = p
        T[rows, :, :3, :3] = np.stack([ref.orientation for ref in refs])[:, None]
    return T


def workspace_mask(references: list[Reference], n: int = CHECK_INSTANTS) -> np.ndarray:
    """Which references pass ``check_workspace(n)``, all checked in one IK call: (B,) bools.

    The same verdict as ``check_workspace`` reference by reference (the same instants, poses and IK
    expressions; ``ik_exists`` is elementwise, so a pose's verdict does not depend on its batch). A batch
    that ``ik_exists`` refuses as a whole (a pose that is not a rigid transform) is checked one reference
    at a time, so that only the references with such a pose are rejected, as ``check_workspace`` rejects them.

    Args:
        references: References, typically built inside ``deferred_workspace_checks``, all on one robot.
        n: Instants per reference.

    Returns:
        True where the reference stays in the workspace.
    """
    if not references:
        return np.zeros(0, dtype=bool)
    dh = references[0].dh
    if any(ref.dh != dh for ref in references):
        raise ValueError("workspace_mask: expected references of one robot (one DH table)")
    if len({ref.duration for ref in references}) == 1:
        T = poses_of(references, np.linspace(0.0, references[0].duration, n)).reshape(-1, 4, 4)
    else:
        T = np.concatenate([ref.poses(np.linspace(0.0, ref.duration, n)) for ref in references])
    try:
        ok = (T[:, 2, 3] >= MIN_HEIGHT) & ik_exists(T, dh)
    except ValueError:
        mask = np.zeros(len(references), dtype=bool)
        for i, (ref, poses) in enumerate(zip(references, np.split(T, len(references)), strict=True)):
            try:
                check_poses(poses, np.linspace(0.0, ref.duration, n), dh)
                mask[i] = True
            except ValueError:
                pass  # out of the workspace, or not a rigid transform: rejected as check_workspace would
        return mask
    return ok.reshape(len(references), n).all(axis=1)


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

    @property
    def holds_orientation(self) -> bool:  # noqa: D102
        return self._angle == 0.0

    @classmethod
    def _held_positions(cls, references, s):  # noqa: D102
        start = np.stack([ref.start for ref in references])[:, None, :]
        d = np.stack([ref.end - ref.start for ref in references])[:, None, :]
        return start + s[:, None] * d  # sample's start + s d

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

    @property
    def holds_orientation(self) -> bool:  # noqa: D102
        return self.orientation_mode == "hold"

    @classmethod
    def _held_positions(cls, references, s):  # noqa: D102
        column = lambda name: np.array([getattr(ref, name) for ref in references])[:, None]  # noqa: E731
        sweep = np.array([2.0 * math.pi * ref.turns for ref in references])[:, None]
        phi = column("start_angle") + sweep * s
        c, sn = np.cos(phi)[..., None], np.sin(phi)[..., None]
        u, w = np.stack([ref._u for ref in references])[:, None], np.stack([ref._w for ref in references])[:, None]
        center = np.stack([ref.center for ref in references])[:, None]
        return center + column("radius")[..., None] * (c * u + sn * w)  # sample's expressions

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
