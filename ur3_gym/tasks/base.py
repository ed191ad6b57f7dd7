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

from ur3_gym.robots import UR3_SPEC, RobotSpec
from ur3_gym.tasks import references as traj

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

    Subclasses set the class attributes and implement ``fixed_reference`` and ``random_candidate`` (one draw
    of the training distribution, unchecked); ``random_reference`` and ``random_references`` keep the draws
    that stay in the workspace (rejection sampling, one env or a batch of them). The registry
    (``ur3_gym.tasks.TASKS``) builds the env id ``UR3<env_name>Tracking-v<version>`` from them.

    Attributes:
        name: Short key, e.g. "line".
        env_name: CamelCase name used in the env id and class, e.g. "Line".
        version: Env id version; bumped when the task's observation, action or reward semantics change.
        default_duration: Length of the fixed reference on the UR3 [s] (scaled by ``speed_scale``).
        summary: One sentence: what the flange must follow (the env docstring's Description).
        benchmark_text: What the fixed instance is and where it is hard for the classical controllers.
        near_singularity: The singularity the task's near-singular suites approach: "wrist" (sin q5 = 0) or
            "elbow" (q3 = 0, the arm stretched).
    """

    name: ClassVar[str]
    env_name: ClassVar[str]
    version: ClassVar[int] = 0
    default_duration: ClassVar[float]
    summary: ClassVar[str]
    benchmark_text: ClassVar[str]
    near_singularity: ClassVar[str] = "wrist"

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
            timing: Timing law, a key of ``ur3_gym.tasks.references.TIMING_LAWS``.

        Returns:
            The reference (checked against the robot's workspace).
        """

    @abc.abstractmethod
    def random_candidate(self, rng: np.random.Generator, robot: RobotSpec, duration: float, timing: str):
        """One draw of the training distribution from ``rng``, which may leave ``robot.workspace``.

        Called inside ``ur3_gym.tasks.references.deferred_workspace_checks``: the reference's constructor validates
        its arguments but leaves the workspace check to the caller (``random_reference`` and
        ``random_references`` redraw until it passes). Every draw from ``rng`` must happen here, so that a
        candidate is a function of the generator's state alone.

        Args:
            rng: Random generator (an env's ``np_random``): all the randomness comes from it.
            robot: Robot model.
            duration: Length [s].
            timing: Timing law.

        Returns:
            The reference (not yet checked against the workspace).

        Raises:
            ValueError: An invalid draw (e.g. a degenerate axis); it is redrawn like an unreachable one.
        """

    def random_reference(self, rng: np.random.Generator, robot: RobotSpec, duration: float, timing: str):
        """A random instance of the training distribution, drawn from ``rng``, inside ``robot.workspace``.

        Candidates are drawn from ``rng`` until one passes the workspace check (rejection sampling): the batch
        of one of ``random_references``.

        Args:
            rng: Random generator (an env's ``np_random``): all the randomness comes from it.
            robot: Robot model.
            duration: Length [s].
            timing: Timing law.

        Returns:
            The reference (checked against the robot's workspace).

        Raises:
            RuntimeError: No reachable candidate in 200 draws.
        """
        return self.random_references([rng], robot, duration, timing)[0]

    def random_references(self, rngs, robot: RobotSpec, duration: float, timing: str) -> list:
        """One random reference from each generator of ``rngs``, checked against the workspace as one batch.

        Reference j is exactly ``random_reference(rngs[j], ...)`` and leaves ``rngs[j]`` in the same state:
        see ``draw_reachable``.

        Args:
            rngs: Random generators, one per reference (each env's ``np_random``).
            robot: Robot model.
            duration: Length [s].
            timing: Timing law.

        Returns:
            The references, in the order of ``rngs``.

        Raises:
            RuntimeError: Some generator gave no reachable candidate in 200 draws.
        """
        return draw_reachable(lambda rng: self.random_candidate(rng, robot, duration, timing), rngs)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def draw_reachable(build, rngs, tries: int = 200) -> list:
    """Rejection sampling for a batch: ``build(rng)`` for each generator until its candidate is reachable.

    Round r builds one candidate for every generator still without a reachable one and checks the round's
    candidates in one ``trajectories.workspace_mask`` call; a rejected candidate is redrawn in the next round
    from the same generator. Each generator thus draws exactly the sequence of candidates that a loop of
    ``build(rng)`` until reachable draws alone, and ends in the same state, whatever the batch. A generator
    that appears twice in ``rngs`` would interleave its two sequences: such a batch is drawn one generator
    at a time instead.

    Args:
        build: ``rng -> Reference``, called inside ``deferred_workspace_checks``; a ValueError is a rejected
            draw.
        rngs: Random generators.
        tries: Candidates per generator before giving up.

    Returns:
        One reachable reference per generator, in the order of ``rngs``.

    Raises:
        RuntimeError: A generator gave no reachable reference in ``tries`` draws.
    """
    if len({id(rng) for rng in rngs}) < len(rngs):
        return [draw_reachable(build, [rng], tries)[0] for rng in rngs]
    found: list = [None] * len(rngs)
    pending = list(range(len(rngs)))
    for _ in range(tries):
        built, owners = [], []
        with traj.deferred_workspace_checks():
            for j in pending:
                try:
                    built.append(build(rngs[j]))
                except ValueError:
                    continue  # invalid draw: drawn again next round from the same generator
                owners.append(j)
        for j, ref, ok in zip(owners, built, traj.workspace_mask(built), strict=True):
            if ok:
                found[j] = ref
        pending = [j for j in pending if found[j] is None]
        if not pending:
            return found
    raise RuntimeError(f"no reachable reference found in {tries} draws")
