"""How hard a reference is to track, from its exact joint path, and references brought near a singularity.

The held-out suites tag their references with it (``ur3_gym.suites``), and its near-singular draws make both the
near-singular suites and the envs' ``reference_distribution="near-singular"`` training references: one home for
the test of "near a singularity" that scoring and training share.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.robots import RobotSpec

__all__ = [
    "HARD_SINGULARITY_DEG",
    "NEAR_SINGULAR_DEG",
    "ReferenceTags",
    "difficulty_tags",
    "draw_near_singular",
    "exact_joint_paths",
    "near_singular_variants",
]

# A reference is hard when its exact path comes this close to the wrist or elbow singularity.
HARD_SINGULARITY_DEG = 3.0
# The near-singular suites' window: the exact path's closest approach to the task's singularity (``Task.
# near_singularity``), in degrees of q5 (wrist) or q3 (elbow).
NEAR_SINGULAR_DEG = (0.5, 3.0)
# Tilts of the tool axis off the shoulder axis (wrist) or stretches of the arm (elbow) tried per candidate [deg]:
# the closest approach of the whole path is below the tilt at the chosen instant, so the grid starts above it.
_APPROACH_GRID_DEG = np.geomspace(0.4, 6.0, 12)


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
    return kin.ik_path(T, np.tile(robot.home_q_array, (len(T), 1)), robot.dh, robot.q_min_array, robot.q_max_array)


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


def near_singular_variants(task, rngs: list, robot: RobotSpec, duration: float, timing: str,
                           t: np.ndarray) -> list[tuple[np.ndarray, ReferenceTags] | None]:  # fmt: skip
    """One near-singular candidate per generator: its poses and tags, or None where no variant qualified.

    Generator j draws, in this order: a reference of the task's training distribution (``Task.random_references``,
    every rejected candidate included), an instant of it and the approach's direction (``_approach``: one
    variant per step of ``_APPROACH_GRID_DEG`` brought that close to ``task.near_singularity``), and the pick
    among the variants whose exact path is feasible, within the speed limits and whose closest approach lies in
    ``NEAR_SINGULAR_DEG``. Each candidate depends on its own generator only.

    Args:
        task: The task (``ur3_gym.tasks``).
        rngs: One generator per candidate.
        robot: Robot model.
        duration: Reference length [s].
        timing: Timing law.
        t: The control instants (n,) [s], from 0 at the control period.
    """
    dt = float(t[1] - t[0])
    low, high = NEAR_SINGULAR_DEG
    bases = np.stack([ref.poses(t) for ref in task.random_references(rngs, robot, duration, timing)])
    q, valid = exact_joint_paths(bases, robot)
    variants = np.concatenate([_approach(bases[j], q[j], valid[j], task.near_singularity, robot, rngs[j])
                               for j in range(len(rngs))])  # fmt: skip
    variant_tags = difficulty_tags(variants, robot, dt)
    n = len(_APPROACH_GRID_DEG)
    out: list[tuple[np.ndarray, ReferenceTags] | None] = []
    for j in range(len(rngs)):
        ok = [i for i in range(j * n, (j + 1) * n) if _in_window(variant_tags[i], task.near_singularity, low, high)]
        if not ok:
            out.append(None)
            continue
        pick = ok[int(rngs[j].integers(len(ok)))]
        out.append((variants[pick], variant_tags[pick]))
    return out


def draw_near_singular(task, rngs: list, robot: RobotSpec, duration: float, timing: str, t: np.ndarray,
                       max_candidates: int = 200) -> np.ndarray:  # fmt: skip
    """One near-singular reference (n, 4, 4) per generator: its candidates in turn until one qualifies.

    The envs' training draws (``reference_distribution="near-singular"``): generator j's reference depends on it
    alone (``near_singular_variants``), whatever else is in the batch. About 2 to 5 candidates a reference.

    Raises:
        RuntimeError: A generator without a reference in ``max_candidates`` candidates.
    """
    out = np.empty((len(rngs), len(t), 4, 4))
    pending = list(range(len(rngs)))
    for _ in range(max_candidates):
        if not pending:
            break
        found = near_singular_variants(task, [rngs[j] for j in pending], robot, duration, timing, t)
        for j, hit in zip(pending, found, strict=True):
            if hit is not None:
                out[j] = hit[0]
        pending = [j for j, hit in zip(pending, found, strict=True) if hit is None]
    if pending:
        raise RuntimeError(f"{task.env_id}: no near-singular reference in {max_candidates} candidates for "
                           f"{len(pending)} of {len(rngs)} envs")  # fmt: skip
    return out
