"""The task abstraction: what a tracking task is, independent of the robot, the simulator and the env.

A task names a family of Cartesian references. It gives the fixed benchmark instance (the report's kind of
case, the same for every run), draws random instances (the training distribution) from a generator, and says
how both scale to a robot: positions are sized by the robot's reach and durations by its speed limits, so that
the same task is equally hard on a UR3 and a UR10. The environments are generated from the registry in
``ur3_gym.tasks``; nothing else knows a task's name.
"""

from __future__ import annotations

import abc
import math
from typing import ClassVar

import numpy as np

from ur3_gym import trajectories as traj
from ur3_gym.robots import UR3_SPEC, RobotSpec

__all__ = ["Task", "reach_scale", "speed_scale", "scale_point", "random_point", "random_tool_orientation"]


def reach_scale(robot: RobotSpec) -> float:
    """Length factor from the UR3 to ``robot``: the ratio of their reaches |a2| + |a3| (1.0 for the UR3)."""
    return robot.reach / UR3_SPEC.reach


def speed_scale(robot: RobotSpec) -> float:
    """Time factor from the UR3 to ``robot``: how much slower its slowest joint is, relative to the UR3's (>= 1).

    The joint angles along a reference scaled by ``reach_scale`` are those of the UR3 (up to the shoulder and
    wrist offsets, which do not scale exactly), so stretching its duration by this factor keeps every joint
    speed the same fraction of that robot's limit as on the UR3.
    """
    return max(1.0, float(np.max(UR3_SPEC.qd_max_array / robot.qd_max_array)))


def scale_point(point, robot: RobotSpec) -> np.ndarray:
    """A UR3 benchmark point (DH base frame) scaled to ``robot`` about the shoulder by the reach ratio.

    The point's offset from the UR3's shoulder joint (0, 0, d1) is scaled by ``reach_scale`` and put at the
    robot's shoulder: the arm then stretches to the same fraction of its reach (the wrist offsets d4..d6 do
    not scale exactly, so the closest approach to a singularity changes a little; ``tests/test_tasks.py``
    reports it for every model). The UR3's points are returned unchanged.
    """
    p = np.asarray(point, dtype=float)
    if robot.dh == UR3_SPEC.dh:
        return p.copy()
    shoulder_ur3 = np.array([0.0, 0.0, UR3_SPEC.dh.d[0]])
    return np.array([0.0, 0.0, robot.dh.d[0]]) + reach_scale(robot) * (p - shoulder_ur3)


def random_point(rng: np.random.Generator, robot: RobotSpec) -> np.ndarray:
    """A point of ``robot.workspace`` (a cylinder shell about the base axis), drawn from ``rng``."""
    ws = robot.workspace
    r, phi, z = rng.uniform(*ws.radius), rng.uniform(-math.pi, math.pi), rng.uniform(*ws.height)
    return np.array([r * math.cos(phi), r * math.sin(phi), z])


def random_tool_orientation(rng: np.random.Generator) -> np.ndarray:
    """Tool pointing down, turned about the vertical by a random yaw and tilted by up to 30 degrees."""
    yaw, tilt_axis, tilt = rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi), rng.uniform(0, math.pi / 6)
    axis = np.array([math.cos(tilt_axis), math.sin(tilt_axis), 0.0])
    return (
        traj.rotation_about(axis, np.array(tilt))
        @ traj.rotation_about(np.array([0, 0, 1.0]), np.array(yaw))
        @ traj.TOOL_DOWN
    )


class Task(abc.ABC):
    """A family of timed Cartesian references of the flange.

    Subclasses set the class attributes and implement ``fixed_reference`` and ``random_reference``. The
    registry (``ur3_gym.tasks.TASKS``) builds the env id ``UR3<env_name>Tracking-v<version>`` from them.

    Attributes:
        name: Short key, e.g. "line".
        env_name: CamelCase name used in the env id and class, e.g. "Line".
        version: Env id version; bumped when the task's observation, action or reward semantics change.
        default_duration: Length of the fixed reference on the UR3 [s] (scaled by ``speed_scale``).
        summary: One sentence: what the flange must follow (the env docstring's Description).
        benchmark_text: What the fixed instance is and where it is hard for the classical controllers.
    """

    name: ClassVar[str]
    env_name: ClassVar[str]
    version: ClassVar[int] = 0
    default_duration: ClassVar[float]
    summary: ClassVar[str]
    benchmark_text: ClassVar[str]

    @property
    def env_id(self) -> str:
        """The Gymnasium id of this task's environment."""
        return f"UR3{self.env_name}Tracking-v{self.version}"

    def duration_for(self, robot: RobotSpec) -> float:
        """Default duration on ``robot`` [s]: the UR3's stretched by ``speed_scale``."""
        return self.default_duration * speed_scale(robot)

    @abc.abstractmethod
    def fixed_reference(self, robot: RobotSpec, duration: float, timing: str) -> traj.Reference:
        """The fixed benchmark instance, sized for ``robot``.

        Args:
            robot: Robot model; positions scale with its reach.
            duration: Length [s].
            timing: Timing law, a key of ``ur3_gym.trajectories.TIMING_LAWS``.

        Returns:
            The reference (checked against the robot's workspace).
        """

    @abc.abstractmethod
    def random_reference(self, rng: np.random.Generator, robot: RobotSpec, duration: float, timing: str):
        """A random instance of the training distribution, drawn from ``rng``, inside ``robot.workspace``.

        Args:
            rng: Random generator (an env's ``np_random``): all the randomness comes from it.
            robot: Robot model.
            duration: Length [s].
            timing: Timing law.

        Returns:
            The reference (checked against the robot's workspace).
        """

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def draw_reachable(build, tries: int = 200):
    """Call ``build()`` until it returns a reference inside the workspace (rejection sampling).

    Raises:
        RuntimeError: No reachable reference in ``tries`` draws.
    """
    for _ in range(tries):
        try:
            return build()
        except ValueError:
            continue  # unreachable draw: draw again
    raise RuntimeError(f"no reachable reference found in {tries} draws")
