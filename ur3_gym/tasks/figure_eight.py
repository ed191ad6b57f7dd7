"""The figure-eight task: a lemniscate of Gerono in a plane, the tool held or turning with the tangent.

The path is ``center + a (sin phi u + sin phi cos phi w)``, ``phi = 2 pi s(t)``: one figure-eight, crossing
itself at the centre, ``u`` along the long axis (half-length a) and ``w`` across (half-width a / 2). With
``orientation_mode="tangent"`` the tool turns about the plane normal with the tangent's heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.robots import UR3_SPEC, RobotSpec
from ur3_gym.tasks import references as traj
from ur3_gym.tasks.base import Task, random_point, random_tool_orientation, reach_scale, scale_point

__all__ = ["FigureEightReference", "FigureEightTask", "BENCHMARK_FIGURE_EIGHT"]


@dataclass(frozen=True, eq=False)
class FigureEightReference(traj.Reference):
    """Lemniscate of Gerono about ``center`` in the plane spanned by ``axis`` and ``normal x axis``.

    Attributes:
        center: Crossing point (3,) [m].
        half_length: a, half the length along ``axis`` [m]; the width is a.
        axis: Long axis (3,), normalised here.
        normal: Plane normal (3,), made orthogonal to ``axis`` and normalised here.
        orientation: Orientation at t = 0 (3, 3).
        orientation_mode: "hold" (constant) or "tangent" (turning about the normal with the heading).
    """

    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    half_length: float = 0.1
    axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    orientation: np.ndarray = field(default_factory=lambda: traj.TOOL_DOWN.copy())
    orientation_mode: str = "hold"

    def __post_init__(self) -> None:
        """Validate the arguments and check the workspace."""
        self._validate_common()
        object.__setattr__(self, "center", traj.check_vector(self.center, "center"))
        u = traj.check_vector(self.axis, "axis")
        n = traj.check_vector(self.normal, "normal")
        n = n - u * (u @ n) / max(u @ u, 1e-300)
        if np.linalg.norm(u) < 1e-9 or np.linalg.norm(n) < 1e-9:
            raise ValueError(f"axis, normal: expected non-parallel non-zero vectors, got {u.tolist()}, {n.tolist()}")
        u, n = u / np.linalg.norm(u), n / np.linalg.norm(n)
        if not (np.isfinite(self.half_length) and self.half_length > 0):
            raise ValueError(f"half_length: expected a positive length in metres, got {self.half_length}")
        if self.orientation_mode not in ("hold", "tangent"):
            raise ValueError(f"orientation_mode: expected 'hold' or 'tangent', got {self.orientation_mode!r}")
        object.__setattr__(self, "axis", u)
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "_w", np.cross(n, u))
        object.__setattr__(self, "orientation", traj.check_rotation_matrix(self.orientation, "orientation"))
        self.check_workspace()

    def _heading(self, phi: np.ndarray) -> np.ndarray:
        # Angle of the tangent (cos phi, cos 2 phi) in the (u, w) plane, unwrapped continuously from phi = 0.
        return np.arctan2(np.cos(2 * phi), np.cos(phi)) - math.atan2(1.0, 1.0)

    @property
    def holds_orientation(self) -> bool:  # noqa: D102
        return self.orientation_mode == "hold"

    @classmethod
    def _held_positions(cls, references, s):  # noqa: D102
        phi = 2.0 * math.pi * s
        sn, c = np.sin(phi)[:, None], np.cos(phi)[:, None]
        a = np.array([ref.half_length for ref in references])[:, None, None]
        axis, w = np.stack([ref.axis for ref in references])[:, None], np.stack([ref._w for ref in references])[:, None]
        center = np.stack([ref.center for ref in references])[:, None]
        return center + a * (sn * axis + sn * c * w)  # sample's expressions

    def sample(self, t):  # noqa: D102
        s, ds = self._s(t)
        phi = 2.0 * math.pi * s
        dphi = 2.0 * math.pi * ds
        a = self.half_length
        sn, c = np.sin(phi)[..., None], np.cos(phi)[..., None]
        p = self.center + a * (sn * self.axis + sn * c * self._w)
        v = (a * dphi)[..., None] * (c * self.axis + (c * c - sn * sn) * self._w)
        if self.orientation_mode == "hold":
            R = np.broadcast_to(self.orientation, (*np.shape(s), 3, 3)).copy()
            w = np.zeros_like(v)
        else:
            # d/dphi of atan2(cos 2phi, cos phi) = (sin phi cos 2phi - 2 sin 2phi cos phi) / (cos^2 phi + cos^2 2phi)
            c1, c2, s1, s2 = np.cos(phi), np.cos(2 * phi), np.sin(phi), np.sin(2 * phi)
            dheading = (s1 * c2 - 2 * s2 * c1) / (c1 * c1 + c2 * c2)
            R = traj.rotation_about(self.normal, self._heading(phi)) @ self.orientation
            w = (dheading * dphi)[..., None] * self.normal
        return p, R, v, w


# The fixed figure-eight, for the UR3: horizontal at z = 0.20 m, 0.20 m long (a = 0.10 m) along the radial
# direction (-3, -1, 0) / sqrt(10), crossing at (-0.41, -0.137), one figure in 10 s, tool pointing down. Its
# far lobe reaches out to 0.53 m from the base axis and stretches the arm to 13 degrees of the elbow singularity
# (sin q3 = 0, the boundary of the workspace), where the Jacobian loses rank: the pseudo-inverse needs large
# shoulder and elbow speeds there and the transpose loses the feedforward. The exact joint path stays within a
# third of the speed limits, so a perfect tracker exists. Other robots: positions x reach ratio about the
# shoulder, duration x speed ratio, and then the figure slid along its axis until the far tip bends the elbow
# exactly as on the UR3 (the wrist offsets do not scale with the reach, so plain scaling would leave it
# beyond reach on the UR5 and larger arms).
BENCHMARK_FIGURE_EIGHT = {
    "center": (-0.41, -0.137, 0.20),
    "half_length": 0.10,
    "axis": (-3.0 / math.sqrt(10.0), -1.0 / math.sqrt(10.0), 0.0),
    "normal": (0.0, 0.0, 1.0),
    "duration": 10.0,
}


def _tip_elbow_angle(center: np.ndarray, half_length: float, axis: np.ndarray, robot: RobotSpec) -> float:
    """|q3| [rad] at the far tip (tool down) on the IK branch of the home pose; 0 where it is out of reach."""
    T = np.eye(4)
    T[:3, :3] = traj.TOOL_DOWN
    T[:3, 3] = center + half_length * axis
    try:
        q = kin.ik_closest(T, robot.home_q_array, robot.dh, robot.q_min_array, robot.q_max_array)
    except kin.UnreachablePoseError:
        return 0.0
    return abs(float(q[2]))


def _match_tip_elbow(center, half_length, axis, robot: RobotSpec, target: float) -> np.ndarray:
    """Slide ``center`` along ``axis`` (bisection) until the far tip's elbow angle is ``target``."""
    lo, hi = -half_length, half_length  # the elbow straightens as the figure slides out along the axis
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if _tip_elbow_angle(center + mid * axis, half_length, axis, robot) > target:
            lo = mid
        else:
            hi = mid
    return center + lo * axis


class FigureEightTask(Task):
    """Track a figure-eight (lemniscate of Gerono) in a plane."""

    name = "figure_eight"
    env_name = "FigureEight"
    default_duration = BENCHMARK_FIGURE_EIGHT["duration"]
    summary = "a figure-eight (lemniscate of Gerono) in a plane"
    near_singularity = "elbow"  # its far lobe stretches the arm
    benchmark_text = (
        "the fixed benchmark figure-eight (``ur3_gym.tasks.figure_eight.BENCHMARK_FIGURE_EIGHT``): on the UR3 "
        "0.20 m long, horizontal, tool down, in 10 s, its far lobe stretching the arm to 13 degrees of the "
        "elbow singularity"
    )

    def fixed_reference(self, robot: RobotSpec, duration: float, timing: str) -> FigureEightReference:  # noqa: D102
        cfg = BENCHMARK_FIGURE_EIGHT
        axis = np.array(cfg["axis"])
        half_length = cfg["half_length"] * reach_scale(robot)
        center = scale_point(cfg["center"], robot)
        if robot.dh != UR3_SPEC.dh:
            target = _tip_elbow_angle(np.array(cfg["center"]), cfg["half_length"], axis, UR3_SPEC)
            center = _match_tip_elbow(center, half_length, axis, robot, target)
        return FigureEightReference(
            duration=duration,
            timing=timing,
            dh=robot.dh,
            center=center,
            half_length=half_length,
            axis=axis,
            normal=np.array(cfg["normal"]),
        )

    def random_candidate(self, rng, robot: RobotSpec, duration: float, timing: str) -> FigureEightReference:
        """A random figure-eight, 0.1 to 0.3 m long on the UR3 (x reach ratio), held or tangent (unchecked)."""
        scale = reach_scale(robot)
        axis, normal = rng.normal(size=3), rng.normal(size=3)
        return FigureEightReference(
            duration=duration,
            timing=timing,
            dh=robot.dh,
            center=random_point(rng, robot),
            half_length=scale * rng.uniform(0.05, 0.15),
            axis=axis,
            normal=normal,
            orientation=random_tool_orientation(rng),
            orientation_mode=("hold", "tangent")[int(rng.integers(2))],
        )
