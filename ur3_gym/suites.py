"""Held-out reference suites, per task: validation (model selection), test (the leaderboard), near-singular.

``near-singular-validation`` and ``near-singular-test`` hold feasible references that pass close to a singularity.

The design behind it: ``docs/design.md``, section ``ur3_gym.suites``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.env.single import episode_steps
from ur3_gym.robots import RobotSpec, get_robot
from ur3_gym.tasks import TASKS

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
# A reference is hard when its exact path comes this close to the wrist or elbow singularity.
HARD_SINGULARITY_DEG = 3.0
# The near-singular suites' window: the exact path's closest approach to the task's singularity (``Task.
# near_singularity``), in degrees of q5 (wrist) or q3 (elbow).
NEAR_SINGULAR_DEG = (0.5, 3.0)
# Tilts of the tool axis off the shoulder axis (wrist) or stretches of the arm (elbow) tried per candidate [deg]:
# the closest approach of the whole path is below the tilt at the chosen instant, so the grid starts above it.
_APPROACH_GRID_DEG = np.geomspace(0.4, 6.0, 12)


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
class ReferenceTags:
    """Difficulty of one reference, from its exact joint path.

    Attributes:
        wrist_deg: Closest approach to the wrist singularity, asin(min |sin q5|) [deg].
        elbow_deg: Closest approach to the elbow singularity (arm stretched), asin(min |sin q3|) [deg].
        shoulder_m: Closest approach to the shoulder singularity, min |a2 c2 + a3 c23 + d5 s234| [m] (the
            factor of det J = a2 a3 s3 s5 (a2 c2 + a3 c23 + d5 s234): the wrist centre on the base axis plane).
        max_speed_ratio: Largest joint speed of the path over its limit (> 1: no tracker within the limits
            follows it exactly).
        feasible: Every instant has an IK solution within the joint limits (else the path stops there and
            the other tags describe its feasible part).
        hard: Within ``HARD_SINGULARITY_DEG`` of the wrist or elbow singularity, over the speed limits, or
            not feasible.
    """

    wrist_deg: float
    elbow_deg: float
    shoulder_m: float
    max_speed_ratio: float
    feasible: bool
    hard: bool

    def as_dict(self) -> dict:
        """The tags as a JSON-ready dict."""
        return asdict(self)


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


def exact_joint_paths(T: np.ndarray, robot: RobotSpec) -> tuple[np.ndarray, np.ndarray]:
    """The exact joint paths of K references at once: IK per instant on the branch nearest the previous.

    The first instant takes the solution nearest ``robot.home_q`` (the env's start state); each later one the
    solution nearest the previous joints (``kinematics.ik_closest``, within the joint limits). The K paths
    advance together, one batched IK per instant.

    Args:
        T: (K, N, 4, 4) poses.
        robot: Robot model.

    Returns:
        ``(q, valid)``: joints (K, N, 6) and (K, N) bools, False from the first instant without a solution on
        (those joints repeat the last solved ones).
    """
    K, N = T.shape[:2]
    lim = (robot.dh, robot.q_min_array, robot.q_max_array)
    q = np.empty((K, N, 6))
    valid = np.ones((K, N), dtype=bool)
    prev = np.tile(robot.home_q_array, (K, 1))
    alive = np.ones(K, dtype=bool)
    for k in range(N):
        idx = np.flatnonzero(alive)
        try:
            prev[idx] = kin.ik_closest(T[idx, k], prev[idx], *lim)
        except kin.UnreachablePoseError:  # rare: solve this instant one reference at a time
            for j in idx:
                try:
                    prev[j] = kin.ik_closest(T[j, k], prev[j], *lim)
                except kin.UnreachablePoseError:
                    alive[j] = False
        valid[~alive, k] = False
        q[:, k] = prev
    return q, valid


def difficulty_tags(T: np.ndarray, robot: RobotSpec, dt: float) -> list[ReferenceTags]:
    """The difficulty tags of K references (``ReferenceTags``).

    Args:
        T: (K, N, 4, 4) poses at the control instants.
        robot: Robot model.
        dt: Control period [s].

    Returns:
        One ``ReferenceTags`` per reference.
    """
    q, valid = exact_joint_paths(T, robot)
    dh = robot.dh
    q2, q23 = q[..., 1], q[..., 1] + q[..., 2]
    shoulder = np.abs(dh.a[1] * np.cos(q2) + dh.a[2] * np.cos(q23) + dh.d[4] * np.sin(q23 + q[..., 3]))
    speed = np.abs(np.diff(q, axis=1)) / dt / robot.qd_max_array  # (K, N - 1, 6)
    step_valid = valid[:, 1:]
    out = []
    hard_sin = math.sin(math.radians(HARD_SINGULARITY_DEG))
    for j in range(len(T)):
        v = valid[j]
        if not v.any():  # not even the first instant has a solution: nothing to measure
            nan = float("nan")
            out.append(ReferenceTags(nan, nan, nan, nan, feasible=False, hard=True))
            continue
        wrist = float(np.abs(np.sin(q[j, v, 4])).min())
        elbow = float(np.abs(np.sin(q[j, v, 2])).min())
        ratio = float(speed[j, step_valid[j]].max()) if step_valid[j].any() else 0.0
        feasible = bool(v.all())
        out.append(
            ReferenceTags(
                wrist_deg=math.degrees(math.asin(min(wrist, 1.0))),
                elbow_deg=math.degrees(math.asin(min(elbow, 1.0))),
                shoulder_m=float(shoulder[j, v].min()),
                max_speed_ratio=ratio,
                feasible=feasible,
                hard=bool(min(wrist, elbow) < hard_sin or ratio > 1.0 or not feasible),
            )
        )
    return out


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


def _near_singular(env_id, name, size, task, robot, duration, timing, t, chunk: int = 8):
    """The first ``size`` references of a near-singular suite: poses (size, n, 4, 4) and their tags.

    Candidate c (c = 0, 1, ...) is drawn from its own stream (``suite_seed_sequence(env_id, name, c)``): a
    reference of the task's training distribution, an instant of it, and from the exact joints there, one
    variant per step of ``_APPROACH_GRID_DEG`` brought that close to the task's singularity (``_approach``).
    The variants whose exact path is feasible, within the speed limits, and whose closest approach lies in
    ``NEAR_SINGULAR_DEG`` are the candidate's; it keeps one of them, drawn from its stream, or none. The
    suite is the kept ones in candidate order, so its first K references do not depend on ``size``.
    """
    dt = float(t[1] - t[0])
    low, high = NEAR_SINGULAR_DEG
    poses, tags = [], []
    c = 0
    while len(poses) < size:
        if c > 200 * size:
            raise RuntimeError(f"{name} of {env_id}: {len(poses)} references in {c} candidates, expected {size}")
        rngs = [np.random.default_rng(suite_seed_sequence(env_id, name, c + j)) for j in range(chunk)]
        c += chunk
        bases = np.stack([ref.poses(t) for ref in task.random_references(rngs, robot, duration, timing)])
        q, valid = exact_joint_paths(bases, robot)
        variants = np.concatenate([_approach(bases[j], q[j], valid[j], task.near_singularity, robot, rngs[j])
                                   for j in range(chunk)])  # fmt: skip
        variant_tags = difficulty_tags(variants, robot, dt)
        n = len(_APPROACH_GRID_DEG)
        for j in range(chunk):
            ok = [i for i in range(j * n, (j + 1) * n) if _in_window(variant_tags[i], task.near_singularity, low, high)]
            if ok and len(poses) < size:
                pick = ok[int(rngs[j].integers(len(ok)))]
                poses.append(variants[pick])
                tags.append(variant_tags[pick])
    return np.stack(poses), tags


def _in_window(tags: ReferenceTags, singularity: str, low: float, high: float) -> bool:
    angle = tags.wrist_deg if singularity == "wrist" else tags.elbow_deg
    return tags.feasible and tags.max_speed_ratio <= 1.0 and low <= angle <= high


def _approach(T, q, valid, singularity: str, robot: RobotSpec, rng) -> np.ndarray:
    """Variants (G, n, 4, 4) of poses ``T`` (n, 4, 4) brought near a singularity at one instant of the path.

    The instant k is drawn from ``rng`` among the middle half of the path's solved instants. Wrist: the
    whole path turns by the constant rotation that tilts the tool axis at k to the grid's angle off the
    shoulder axis (joint 2's; the wrist singularity, sin q5 = 0, is the tool axis along it), about a drawn
    direction; three fixed-point passes follow the shoulder axis as the new orientation moves joint 1.
    Elbow: the whole path moves along the line from the shoulder to the wrist centre at the path's farthest
    instant, until the arm there is stretched to the grid's angle of q3 (the elbow singularity, q3 = 0).
    """
    dh = robot.dh
    n_ok = int(valid.sum())
    grid = np.radians(_APPROACH_GRID_DEG)
    out = np.repeat(T[None], len(grid), axis=0)
    if n_ok < 4:
        return out
    lim = (dh, robot.q_min_array, robot.q_max_array)
    if singularity == "wrist":
        k = int(rng.integers(n_ok // 4, 3 * n_ok // 4))
        psi = rng.uniform(-np.pi, np.pi)
        sign = 1.0 if rng.random() < 0.5 else -1.0
        for g, theta in enumerate(grid):
            qk, R = q[k], T[k, :3, :3]
            for _ in range(3):
                axis = sign * kin.jacobian(qk, dh)[3:, 1]  # joint 2's axis, unit, in the base frame
                u = np.cross(axis, [0.0, 0.0, 1.0])
                u = np.cos(psi) * u / np.linalg.norm(u) + np.sin(psi) * np.cross(axis, u / np.linalg.norm(u))
                z = np.cos(theta) * axis + np.sin(theta) * u
                x = R[:, 0] - (R[:, 0] @ z) * z
                x /= np.linalg.norm(x)
                R_new = np.column_stack([x, np.cross(z, x), z])
                Tk = T[k].copy()
                Tk[:3, :3] = R_new
                try:
                    qk = kin.ik_closest(Tk, q[k], *lim)
                except kin.UnreachablePoseError:
                    break
            turn = R_new @ R.T
            out[g, :, :3, :3] = turn @ T[:, :3, :3]
    else:
        shoulder = np.array([0.0, 0.0, dh.d[0]])
        wrist_centre = T[:n_ok, :3, 3] - dh.d[5] * T[:n_ok, :3, 2]
        far = int(np.argmax(np.linalg.norm(wrist_centre - shoulder, axis=1)))
        q3 = abs(float(kin.wrap_angle(q[far, 2])))
        a2, a3 = abs(dh.a[1]), abs(dh.a[2])
        reach = lambda angle: np.sqrt(a2**2 + a3**2 + 2 * a2 * a3 * np.cos(angle))  # noqa: E731
        direction = wrist_centre[far] - shoulder
        direction /= np.linalg.norm(direction)
        for g, theta in enumerate(grid):
            out[g, :, :3, 3] += (reach(theta) - reach(q3)) * direction
    return out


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
