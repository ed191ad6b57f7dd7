"""The task logic of the tracking environments, written once for one env and for a batch of them.

Observation, reward, success, termination, the reference tables and the start state are functions of arrays.
Every function takes either one env's arrays (``q: (6,)``) or a batch's (``q: (N, 6)``) and returns the same
algebra; the single env (``ur3_gym.env.single``) and the native vector env (``ur3_gym.env.vector``) both call them.
A single env goes through the kinematics' Python-float path and a batch through vectorised numpy, as
``ur3_gym.kinematics`` does everywhere: the two agree to rounding (about 1e-16 relative), not bit for bit.

Pure numpy, like the kinematics: no simulator, no Gymnasium.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.env.observation import OBS_FIELDS
from ur3_gym.kinematics.inverse import ik_closest_each
from ur3_gym.kinematics.rotations import rotation_vector_of_quaternion
from ur3_gym.robots import RobotSpec
from ur3_gym.tasks import references as traj

__all__ = [
    "MAX_EPISODE_STEPS",
    "ReferenceTable",
    "tabulate",
    "check_user_poses",
    "user_reference_table",
    "tabulate_reference",
    "tabulate_references",
    "start_joints",
    "start_joints_each",
    "perturb_joints",
    "observe",
    "observation",
    "orientation_angle",
    "reward",
    "success",
    "joint_limit_violation",
]

# Longest episode [control steps]: the tables take about 100 bytes a step (10 MB at the bound) and a reset
# tabulates and checks every instant, so an unbounded duration would be a MemoryError or a reset of minutes.
MAX_EPISODE_STEPS = 100_000


class ReferenceTable(NamedTuple):
    """A reference tabulated at the control instants t_k = k dt, k = 0..n_steps.

    Attributes:
        T: Desired flange poses, (n_steps + 1, 4, 4), DH base frame.
        p: Desired positions, (n_steps + 1, 3) [m].
        Q: Desired orientations as unit quaternions (w, x, y, z), (n_steps + 1, 4).
        twist: Mean desired twist over the period after each instant, (n_steps + 1, 6) [m/s, rad/s];
            zero after the last instant (there is no next period).
    """

    T: np.ndarray
    p: np.ndarray
    Q: np.ndarray
    twist: np.ndarray

    @property
    def n_steps(self) -> int:
        """Number of control periods: the episode length."""
        return len(self.T) - 1


def tabulate(T: np.ndarray, dt: float, held: bool | None = None) -> ReferenceTable:
    """Tabulate desired poses at the control instants: quaternions and the mean twists between instants.

    The twist is the finite difference of the poses over one period, so that a discrete-time controller's
    feedforward moves exactly onto the next desired pose.

    Args:
        T: Desired poses, (n_steps + 1, 4, 4), or a batch of references' (B, n_steps + 1, 4, 4).
        dt: Control period [s].
        held: Whether every reference holds its orientation (all of its rotations equal), if known; None
            compares the rotations.

    Returns:
        The table (its arrays with the batch's leading axis for a batch). Each reference's rows are what it
        gives alone, bit for bit: every operation is elementwise or per pose, on the same memory layout.
    """
    p, R = T[..., :3, 3], T[..., :3, :3]
    twist = np.zeros((*T.shape[:-2], 6))
    twist[..., :-1, :3] = np.diff(p, axis=-2) / dt
    if (R == R[..., :1, :, :]).all() if held is None else held:
        # Every reference holds its orientation (the line's, the circle's): the quaternion and the relative
        # rotation are those of the first instants, computed once instead of at every instant, both in one
        # quaternion call (the same numbers: the functions act pose by pose). Sliced, not copied, so that the
        # product sees the layout it sees on the whole table.
        relative = R[..., 1:2, :, :] @ np.swapaxes(R[..., :1, :, :], -1, -2)
        both = kin.quaternion_from_rotation(np.concatenate([R[..., :1, :, :], relative], axis=-3))
        Q = np.repeat(both[..., :1, :], R.shape[-3], axis=-2)
        twist[..., :-1, 3:] = rotation_vector_of_quaternion(both[..., 1:, :]) / dt
    else:
        relative = R[..., 1:, :, :] @ np.swapaxes(R[..., :-1, :, :], -1, -2)
        Q = kin.quaternion_from_rotation(R)
        twist[..., :-1, 3:] = kin.rotation_vector(relative) / dt
    return ReferenceTable(T, p, Q, twist)


def tabulate_reference(reference: traj.Reference, n_steps: int, dt: float) -> ReferenceTable:
    """``tabulate`` a built-in reference at its control instants k dt, k = 0..n_steps."""
    return tabulate(reference.poses(np.arange(n_steps + 1) * dt), dt)


def tabulate_references(references: list[traj.Reference], n_steps: int, dt: float) -> ReferenceTable:
    """``tabulate_reference`` of B references as one batch: a table of (B, n_steps + 1, ...) arrays.

    Row b equals ``tabulate_reference(references[b], n_steps, dt)`` bit for bit.
    """
    held = all(traj.batchable(ref) for ref in references)  # every rotation of each table its first
    return tabulate(traj.poses_of(references, np.arange(n_steps + 1) * dt), dt, held)


def _first_bad(bad: np.ndarray, dt: float, what: str, expected: str) -> None:
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"reference: expected {expected}; instant {i} (t = {i * dt:.3f} s) is not ({what}; "
            f"{int(bad.sum())} of {len(bad)} instants bad)"
        )


def check_user_poses(poses, dt: float, dh: kin.DHTable) -> np.ndarray:
    """Check desired flange poses given by a user, as the built-in references are checked.

    Args:
        poses: (n_steps + 1, 4, 4) homogeneous transforms in the DH base frame at the control instants.
        dt: Control period [s], for the times in the messages.
        dh: Robot whose workspace the poses must stay in.

    Returns:
        The poses as a float64 array.

    Raises:
        ValueError: Wrong shape, too short or too long, non-finite, not a rigid transform, below the floor
            margin or out of reach; the message names the first bad instant.
    """
    try:
        T = np.asarray(poses, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"reference: expected an (n_steps + 1, 4, 4) array of poses or a callable t -> (4, 4), got "
            f"{type(poses).__name__} {poses!r:.60}"
        ) from None
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"reference: expected poses of shape (n_steps + 1, 4, 4), got shape {T.shape}")
    if not 2 <= len(T) <= MAX_EPISODE_STEPS + 1:
        raise ValueError(f"reference: expected 2 to {MAX_EPISODE_STEPS + 1} poses (n_steps + 1), got {len(T)}")
    _first_bad(~np.isfinite(T).all(axis=(1, 2)), dt, "NaN or inf", "finite poses")
    R = T[:, :3, :3]
    orthonormal = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2)) <= 1e-6
    rigid = orthonormal & (np.linalg.det(R) > 0) & (np.abs(T[:, 3] - [0, 0, 0, 1]).max(axis=1) <= 1e-12)
    _first_bad(~rigid, dt, "a rotation with last row (0, 0, 0, 1)", "rigid transforms")
    traj.check_poses(T, np.arange(len(T)) * dt, dh, what="reference")
    return T


def user_reference_table(reference, n_steps: int, dt: float, dh: kin.DHTable) -> ReferenceTable:
    """The table of a user reference: an array of poses, or a callable t -> (4, 4) sampled at k dt.

    Args:
        reference: (m + 1, 4, 4) poses (the episode then lasts m steps), or a callable of the time [s]
            returning a (4, 4) pose, sampled at the env's ``n_steps + 1`` control instants.
        n_steps: The env's episode length, for a callable.
        dt: Control period [s].
        dh: Robot.

    Returns:
        The checked, tabulated reference.
    """
    if callable(reference):
        poses = []
        for k in range(n_steps + 1):
            pose = np.asarray(reference(k * dt), dtype=float)
            if pose.shape != (4, 4):
                raise ValueError(f"reference: the callable must return a (4, 4) pose; at t = {k * dt:.3f} s it "
                                 f"returned shape {pose.shape}")
            poses.append(pose)
        reference = np.stack(poses)
    return tabulate(check_user_poses(reference, dt, dh), dt)


def start_joints(T0: np.ndarray, robot: RobotSpec, rng: np.random.Generator, init_noise: float) -> np.ndarray:
    """The start configuration: the IK solution of the first desired pose nearest the robot's home pose.

    Args:
        T0: First desired pose (4, 4).
        robot: Robot model (home pose, joint limits).
        rng: Generator of the perturbation (drawn only when ``init_noise > 0``).
        init_noise: Half-width of the uniform perturbation of each joint [rad].

    Returns:
        Joint positions (6,) within the limits.
    """
    q0 = kin.ik_closest(T0, robot.home_q_array, robot.dh, robot.q_min_array, robot.q_max_array)
    return perturb_joints(q0, robot, rng, init_noise)


def perturb_joints(q0: np.ndarray, robot: RobotSpec, rng: np.random.Generator, init_noise: float) -> np.ndarray:
    """``q0`` plus a uniform perturbation of +-``init_noise`` rad per joint (drawn only when > 0), in the limits."""
    if init_noise > 0:
        q0 = np.clip(q0 + rng.uniform(-init_noise, init_noise, 6), robot.q_min_array, robot.q_max_array)
    return q0


def start_joints_each(T0: np.ndarray, robot: RobotSpec, rngs: list, init_noise: float) -> np.ndarray:
    """``start_joints`` of B first poses (B, 4, 4), one generator each: row b is ``start_joints(T0[b], rngs[b])``.

    Bit for bit: the IK runs on ``ik_closest_each`` (each pose's branch angles on the single-pose path),
    each perturbation is drawn from its own generator, and the sum and clip act elementwise.

    Returns:
        Joint positions (B, 6) within the limits.
    """
    home = np.broadcast_to(robot.home_q_array, (len(T0), 6))
    q0 = ik_closest_each(T0, home, robot.dh, robot.q_min_array, robot.q_max_array)
    return perturb_joints_each(q0, robot, rngs, init_noise)


def perturb_joints_each(q0: np.ndarray, robot: RobotSpec, rngs: list, init_noise: float) -> np.ndarray:
    """``perturb_joints`` of B configurations (B, 6), row b perturbed from ``rngs[b]``."""
    if init_noise > 0:
        noise = np.stack([rng.uniform(-init_noise, init_noise, 6) for rng in rngs])
        q0 = np.clip(q0 + noise, robot.q_min_array, robot.q_max_array)
    return q0


def _flange(q: np.ndarray, dh: kin.DHTable) -> tuple[np.ndarray, np.ndarray]:
    if q.ndim == 1:
        return kin.fk_with_quaternion(q, dh)
    T = kin.fk(q, dh)
    return T, kin.quaternion_from_rotation(T[:, :3, :3])


def _norm(x: np.ndarray):
    if x.ndim == 1:
        return math.sqrt(float(x @ x))
    return np.sqrt(np.einsum("ni,ni->n", x, x))


def orientation_angle(Q_desired, Q, e_o=None):
    """Angle [rad] of the rotation between desired and actual quaternions, from the quaternion error.

    ``|e_o| = sin(theta / 2)`` (the error quaternion's scalar part is kept >= 0); a float for (4,) inputs,
    (N,) for a batch. ``e_o``: the quaternion error, if already computed.
    """
    if e_o is None:
        e_o = kin.quaternion_error(Q_desired, Q)
    if e_o.ndim == 1:
        return 2.0 * math.asin(min(1.0, _norm(e_o)))
    return 2.0 * np.arcsin(np.minimum(1.0, _norm(e_o)))


def observation(q, qd, p, Q, table_now: tuple, table_next: tuple, phase, errors=None) -> np.ndarray:
    """The float32 observation vector(s) of joints ``q, qd`` and a seen flange pose ``p, Q``.

    Args:
        q: (Measured) joint positions [rad], (6,) or (N, 6).
        qd: Joint velocities [rad/s].
        p: Flange position [m] as the env sees it, (3,) or (N, 3).
        Q: Flange orientation quaternion as the env sees it, (4,) or (N, 4).
        table_now: ``(p, Q, twist)`` rows of the reference table at the current instant k.
        table_next: ``(p, Q)`` rows at the next instant.
        phase: k / n_steps.
        errors: ``(e_p, e_o)``, the position and quaternion errors of ``p, Q``, if already computed.

    Returns:
        The observation, fields in the order of ``ur3_gym.env.observation.OBS_FIELDS``.
    """
    p_now, Q_now, twist_now = table_now
    p_next, Q_next = table_next
    e_p, e_o = (p_now - p, kin.quaternion_error(Q_now, Q)) if errors is None else errors
    fields = {
        "q": q,
        "qd": qd,
        "position": p,
        "quaternion": Q,
        "desired_position": p_next,
        "desired_quaternion": Q_next,
        "desired_linear_velocity": twist_now[..., :3],
        "desired_angular_velocity": twist_now[..., 3:],
        "position_error": e_p,
        "orientation_error": e_o,
        "phase": np.asarray(phase, dtype=float)[..., None],
    }
    return np.concatenate([fields[f.name] for f in OBS_FIELDS], axis=-1, dtype=np.float32)


def observe(q, qd, table_now: tuple, table_next: tuple, phase, dh: kin.DHTable):
    """Observation vector and tracking errors of one env (``q: (6,)``) or a batch (``q: (N, 6)``).

    The flange pose is the FK of ``q`` on ``dh``: the ideal arm, whose model, joints and pose are exact.

    Args:
        q: Joint positions [rad].
        qd: Joint velocities [rad/s].
        table_now: ``(p, Q, twist)`` rows of the reference table at the current instant k.
        table_next: ``(p, Q)`` rows at the next instant min(k + 1, n_steps).
        phase: k / n_steps, a float or (N,).
        dh: Robot.

    Returns:
        ``(obs, position_error, orientation_error, T)``: the float32 observation (fields in the order of
        ``ur3_gym.env.observation.OBS_FIELDS``), the position error [m] and the orientation error angle [rad]
        (floats or (N,)), and the flange pose (4, 4) or (N, 4, 4).
    """
    T, Q = _flange(q, dh)
    p = T[..., :3, 3]
    e_p, e_o = table_now[0] - p, kin.quaternion_error(table_now[1], Q)
    obs = observation(q, qd, p, Q, table_now, table_next, phase, (e_p, e_o))
    return obs, _norm(e_p), orientation_angle(table_now[1], Q, e_o), T


def reward(position_error, orientation_error, orientation_weight: float):
    """``r = -(|e_p| + w * angle)``: the tracking cost, metres and radians weighted by w [m/rad]."""
    return -(position_error + orientation_weight * orientation_error)


def success(position_error, orientation_error, position_threshold: float, orientation_threshold: float):
    """On track: both errors under their thresholds (a bool or (N,) bools)."""
    return (position_error <= position_threshold) & (orientation_error <= orientation_threshold)


def joint_limit_violation(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray):
    """Whether any joint is outside its position limits ``q_min``, ``q_max`` (6,) (a bool or (N,) bools)."""
    return ((q < q_min) | (q > q_max)).any(axis=-1)
