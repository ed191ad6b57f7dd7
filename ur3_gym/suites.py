"""Held-out reference suites, per task: validation (model selection), test (the leaderboard), near-singular.

``near-singular-validation`` and ``near-singular-test`` hold feasible references that pass close to a singularity.

The design behind it: ``docs/design.md``, section ``ur3_gym.suites``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ur3_gym.env.single import episode_steps
from ur3_gym.robots import RobotSpec, get_robot
from ur3_gym.tasks import TASKS
from ur3_gym.tasks.difficulty import (
    HARD_SINGULARITY_DEG,
    NEAR_SINGULAR_DEG,
    ReferenceTags,
    difficulty_tags,
    exact_joint_paths,
    near_singular_variants,
)

__all__ = [
    "HARD_SINGULARITY_DEG",
    "NEAR_SINGULAR_DEG",
    "SUITES",
    "SUITE_ENTROPY",
    "SUITE_INDEX",
    "SUITE_SIZE",
    "SUITE_SIZES",
    "SUITE_VERSION",
    "VALIDATION_SUITES",
    "ReferenceTags",
    "Suite",
    "check_suite_name",
    "difficulty_tags",
    "exact_joint_paths",
    "suite",
    "suite_for_env",
    "suite_seed_sequence",
]

SUITES = ("fixed", "validation", "test", "near-singular-validation", "near-singular-test")
# The suites model selection may read during training; the test suites only ever score.
VALIDATION_SUITES = ("validation", "near-singular-validation")
SUITE_SIZE = 100  # references of the validation and test suites
# References of each held-out suite. A near-singular reference costs a search (about 2-5 candidate draws each).
SUITE_SIZES = {"validation": SUITE_SIZE, "test": SUITE_SIZE, "near-singular-validation": 50, "near-singular-test": 50}
# Fixed 128-bit entropy of each held-out suite (drawn once from os.urandom; never change them: bump
# SUITE_VERSION instead). No env seed reaches them: an env's generator is seeded from its integer seed, with no
# spawn key, and these streams are spawned from 128-bit entropies with (task, version, reference) keys.
SUITE_ENTROPY = {
    "validation": 0x5A0C6E3B1D2F47C8961E0B7A3C5D4E2F,
    "test": 0xC3E1A97F02B84D6E5F1A2B3C4D5E6F70,
    "near-singular-validation": 0x961944D4FE6EFE46B93975173A08ECCA,
    "near-singular-test": 0x9B284A7F581F80983CECC2E5B5CF8386,
}
# The suite index of each env id: the first word of its suites' spawn keys. Fixed for ever, and not the order
# of the task registry, so that adding a task anywhere there redraws no suite; a new task takes the next free
# index (values are never reused). 0, 1, 2 are the registry positions the suites were first drawn with.
SUITE_INDEX: dict[str, int] = {
    "UR3LineTracking-v0": 0,
    "UR3CircleTracking-v0": 1,
    "UR3FigureEightTracking-v0": 2,
}
# Version of each env's suites; it enters the spawn key, so bumping it redraws them.
SUITE_VERSION: dict[str, int] = {task.env_id: 0 for task in TASKS.values()}


def check_suite_name(name: str) -> str:
    """``name`` if it is a suite of ``SUITES``; ValueError naming them otherwise."""
    if name not in SUITES:
        raise ValueError(f"suite {name!r}: expected one of {list(SUITES)}")
    return name


def _task_of(env_id: str):
    """``(SUITE_INDEX[env_id], task)`` of a registered env id; ValueError for an unknown one or one without index."""
    task = next((t for t in TASKS.values() if t.env_id == env_id), None)
    if task is None:
        raise ValueError(f"env {env_id!r}: no suite; expected one of {[t.env_id for t in TASKS.values()]}")
    if env_id not in SUITE_INDEX:
        raise ValueError(
            f"env {env_id!r}: no suite index; add it to ur3_gym.suites.SUITE_INDEX with the next unused value "
            f"(after {max(SUITE_INDEX.values())}; never reuse or change one), which has {sorted(SUITE_INDEX)}"
        )
    return SUITE_INDEX[env_id], task


def suite_seed_sequence(env_id: str, name: str, i: int) -> np.random.SeedSequence:
    """The ``SeedSequence`` reference ``i`` of held-out suite ``name`` of ``env_id`` is drawn from.

    Raises:
        ValueError: Unknown env id or one without a ``SUITE_INDEX``, ``name`` not "validation" or "test", or
            ``i`` negative.
    """
    if name not in SUITE_ENTROPY:
        raise ValueError(f"suite {name!r}: expected one of {list(SUITE_ENTROPY)} (the fixed suite draws nothing)")
    if i < 0:
        raise ValueError(f"reference index: expected an integer >= 0, got {i}")
    index, task = _task_of(env_id)
    return np.random.SeedSequence(entropy=SUITE_ENTROPY[name], spawn_key=(index, SUITE_VERSION[env_id], int(i)))


@dataclass(frozen=True)
class Suite:
    """A tabulated suite: poses and tags of each reference, for one env configuration.

    Attributes:
        env_id: The env id.
        name: "validation" or "test".
        version: ``SUITE_VERSION[env_id]``.
        poses: (K, n_steps + 1, 4, 4) desired flange poses at the control instants (read-only).
        tags: One ``ReferenceTags`` per reference.
    """

    env_id: str
    name: str
    version: int
    poses: np.ndarray
    tags: tuple[ReferenceTags, ...]

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def hard(self) -> np.ndarray:
        """(K,) bools: the hard references."""
        return np.array([t.hard for t in self.tags], dtype=bool)


@functools.lru_cache(maxsize=64)
def _suite(env_id, name, size, robot_name, duration, control_freq, timing) -> Suite:
    _, task = _task_of(env_id)
    robot = get_robot(robot_name)
    n_steps = episode_steps(duration, control_freq)
    t = np.arange(n_steps + 1) / control_freq
    if name.startswith("near-singular"):
        poses, tags = _near_singular(env_id, name, size, task, robot, duration, timing, t)
    else:
        poses = np.empty((size, n_steps + 1, 4, 4))
        for i in range(size):
            rng = np.random.default_rng(suite_seed_sequence(env_id, name, i))
            poses[i] = task.random_reference(rng, robot, duration, timing).poses(t)
        tags = difficulty_tags(poses, robot, 1.0 / control_freq)
    poses.flags.writeable = False  # shared by every caller of the cache
    return Suite(env_id, name, SUITE_VERSION[env_id], poses, tuple(tags))


# Near-singular candidates are drawn this many at a time (``near_singular_variants`` works on a batch).
_CANDIDATE_CHUNK = 8


def _near_singular(env_id, name, size, task, robot, duration, timing, t):
    """The first ``size`` references of a near-singular suite: poses (size, n, 4, 4) and their tags.

    Candidate c (c = 0, 1, ...) is drawn from its own stream (``suite_seed_sequence(env_id, name, c)``) by
    ``difficulty.near_singular_variants``: a reference of the task's training distribution brought near the
    task's singularity, or none. The suite is the kept ones in candidate order, so its first K references do
    not depend on ``size``.
    """
    poses, tags = [], []
    c = 0
    while len(poses) < size:
        if c > 200 * size:
            raise RuntimeError(f"{name} of {env_id}: {len(poses)} references in {c} candidates, expected {size}")
        rngs = [np.random.default_rng(suite_seed_sequence(env_id, name, c + j)) for j in range(_CANDIDATE_CHUNK)]
        c += _CANDIDATE_CHUNK
        for hit in near_singular_variants(task, rngs, robot, duration, timing, t):
            if hit is not None and len(poses) < size:
                poses.append(hit[0])
                tags.append(hit[1])
    return np.stack(poses), tags


def suite(
    env_id: str,
    name: str,
    size: int | None = None,
    robot: str | RobotSpec = "ur3",
    duration: float | None = None,
    control_freq: float = 25.0,
    timing: str = "quintic",
) -> Suite:
    """Held-out suite ``name`` of ``env_id``, tabulated for an env configuration (cached per process).

    Args:
        env_id: Registered env id.
        name: A held-out suite: "validation", "test", "near-singular-validation" or "near-singular-test".
        size: Number of references (the first ``size`` of the suite); default all (``SUITE_SIZES[name]``).
        robot: Robot model or its name.
        duration: Reference length [s]; None for the task's default on this robot (as the env).
        control_freq: Control frequency [Hz] (the env's).
        timing: Timing law (the env's).

    Returns:
        The ``Suite``; its poses go to ``reset(options={"reference": suite.poses[i]})``.

    Raises:
        ValueError: Unknown env id or suite, ``size`` not in 1..SUITE_SIZES[name], bad duration or frequency.
    """
    if name not in SUITE_ENTROPY:
        raise ValueError(f"suite {name!r}: expected one of {list(SUITE_ENTROPY)}")
    _, task = _task_of(env_id)
    size = SUITE_SIZES[name] if size is None else int(size)
    if not 1 <= size <= SUITE_SIZES[name]:
        raise ValueError(f"suite size of {name!r}: expected 1..{SUITE_SIZES[name]}, got {size}")
    spec = get_robot(robot) if isinstance(robot, str) else robot
    if duration is None:
        duration = task.duration_for(spec)
    if not (np.isfinite(control_freq) and control_freq > 0):
        raise ValueError(f"control_freq: expected a positive frequency in Hz, got {control_freq}")
    return _suite(env_id, name, size, spec.name, float(duration), float(control_freq), timing)


def suite_for_env(env, name: str, size: int | None = None) -> Suite:
    """Held-out suite ``name`` tabulated for an env's robot, duration, control frequency and timing."""
    base = env.unwrapped
    return suite(base.task.env_id, name, size, base.robot, base.duration, base.control_freq, base.timing)
