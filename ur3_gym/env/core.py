"""The tracking core: the state of N tracking envs and every law of the task, written once for both envs.

``TrackingCore`` holds N envs' joints, reference tables, episode clocks, realism draws and command pipeline,
and implements, for all N at once, what a step does: action mapping and clipping, the realism terms
(``ur3_gym.realism``), the motion (handed to the backend: a batched backend's array motion, or the simulator
of one env), termination, observation, reward, success, and what a reset does (reference, start joints,
draws). The single env (``ur3_gym.env.single``) is a core of N = 1 behind Gymnasium's ``Env`` API, the native
vector env (``ur3_gym.env.vector``) a core of N behind ``VectorEnv``'s: neither implements any of these
behaviours itself.

For N = 1 the kinematics runs on the Python-float path of ``ur3_gym.kinematics`` (the single env's speed and
its v0 numbers, bit for bit); a batch runs vectorised numpy. The two agree to rounding (about 1e-16 relative).
With realism, one env's observation and command pipeline run on Python floats too (``_observe_real_one``,
``realism.OneEnvPipeline``), with a batch's operations in a batch's order: the numbers of a batch of one.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.env import laws as tracking
from ur3_gym.env.core_kinematics import fk_each, fk_rows, quaternion_error_rows
from ur3_gym.env.options import EnvConfig
from ur3_gym.env.tables import EpisodeTables, TableBank, rows_at
from ur3_gym.kinematics.inverse import ik_closest_each
from ur3_gym.kinematics.rotations import (
    quaternion_error_unchecked,
    quaternion_from_rotation_unchecked,
    quaternion_from_rows,
)
from ur3_gym.realism import (
    CommandPipeline,
    OneEnvPipeline,
    draw_episode_arrays,
    measure_joints,
    perturbed_table,
)
from ur3_gym.sim import backend
from ur3_gym.tasks import Task
from ur3_gym.tasks import references as traj
from ur3_gym.tasks.difficulty import draw_near_singular

__all__ = ["INFO_KEYS", "TableBank", "TrackingCore", "episode_steps"]

# The per-step info keys of both envs, every step, each of a fixed shape and dtype: a numpy scalar or 0-d array,
# (6,) or (4, 4) in the single env; (N,), (N, 6) or (N, 4, 4) arrays, each with its ``_key`` mask, in a batch.
INFO_KEYS = (
    "time",
    "position_error",
    "orientation_error",
    "action_clipped",
    "joint_limit_violation",
    "self_collision",
    "on_track",
    "is_success",
    "q",
    "actual_pose",
    "desired_pose",
)


# Envs reset in one batch at most (``TrackingCore.reset_envs``).
_RESET_CHUNK = 256


def episode_steps(duration: float, control_freq: float) -> int:
    """Number of control steps of a reference of ``duration`` seconds, checked against the bound.

    Raises:
        ValueError: ``duration`` not positive, or longer than ``tracking.MAX_EPISODE_STEPS`` steps.
    """
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration: expected a positive number of seconds, got {duration}")
    n_steps = max(1, round(duration * control_freq))
    if n_steps > tracking.MAX_EPISODE_STEPS:
        raise ValueError(
            f"duration: expected at most {tracking.MAX_EPISODE_STEPS} control steps "
            f"({tracking.MAX_EPISODE_STEPS / control_freq:g} s at {control_freq:g} Hz), got {duration} s "
            f"({n_steps} steps)"
        )
    return n_steps


_OBS_ORDER = ("q", "qd", "position", "quaternion", "desired_position", "desired_quaternion", "desired_linear_velocity",
             "desired_angular_velocity", "position_error", "orientation_error", "phase")


# What ``observe`` reports of a step: INFO_KEYS but desired_pose (which the envs add), in that order.
_STEP_INFO_KEYS = INFO_KEYS[:-1]


def _info(values: tuple) -> dict:
    """The per-step info of ``_STEP_INFO_KEYS`` from its values in that order, for one env or a batch."""
    return dict(zip(_STEP_INFO_KEYS, values, strict=True))


class _Drawn(NamedTuple):
    """The random references of a batch: their positions in it, the references and their (b, n + 1, ...) table."""

    positions: list[int]
    refs: list[traj.Reference]
    table: tracking.ReferenceTable


class TrackingCore:
    """N tracking envs of one task: their state, and every behaviour of a step and a reset.

    Args:
        config: The envs' checked arguments.
        task: The task (which references).
        num_envs: N.
        sim: The simulator of a backend that is not batched (then N must be 1), which moves the env; None for
            a batched backend, whose array motion (``Backend.array_motion``) moves the N envs.
    """

    def __init__(self, config: EnvConfig, task: Task, num_envs: int, sim=None) -> None:
        if sim is not None and num_envs != 1:
            raise ValueError(f"num_envs: a core with its own simulator holds one env, got {num_envs}")
        self.config = config
        self.task = task
        self.n = int(num_envs)
        self.sim = sim
        # What moves the joints each period: the env's simulator, or a batched backend's motion of all N envs.
        self.motion = sim if sim is not None else backend(config.sim).array_motion()
        robot = config.robot
        self.robot = robot
        self.dh = robot.dh
        self.dt = config.dt
        self.duration = float(task.duration_for(robot) if config.duration is None else config.duration)
        self.default_n_steps = episode_steps(self.duration, config.control_freq)
        self.fixed_reference = task.fixed_reference(robot, self.duration, config.timing)
        self.bank = TableBank(tracking.tabulate_reference(self.fixed_reference, self.default_n_steps, self.dt))
        if config.randomize:
            self.bank.ensure(self.n + 1, self.default_n_steps + 1)
        self.realism = config.realism
        self.ideal = config.realism.is_ideal  # read every step: computed once
        self._corrupts_joints = config.realism.corrupts_joints
        self.qd_max = robot.qd_max_array
        self.q_min, self.q_max = robot.q_min_array, robot.q_max_array
        n = self.n
        self.q = np.zeros((n, 6))  # true joints [rad]
        self.qd = np.zeros((n, 6))  # true joint speeds [rad/s]
        self.k = np.zeros(n, dtype=np.int64)
        self.n_steps = np.full(n, self.default_n_steps, dtype=np.int64)
        self.limit = self.n_steps.copy()  # step at which each episode is truncated (staggered first episodes)
        self.slot = np.zeros(n, dtype=np.int64)
        self.on_track_so_far = np.ones(n, dtype=bool)
        self.references: list[traj.Reference | None] = [self.fixed_reference] * n
        self._q0_fixed: np.ndarray | None = None
        self.last_table: tracking.ReferenceTable | None = None
        self.contact_pairs: list = []
        # Realism: the true tables, the measured joints' bias and the per-step draws of each env.
        # Each env's true table; a batch's drawn ones are made when first read (true_dh) from their deviations.
        self._true_dh: list[kin.DHTable | None] = [self.dh] * n
        self._deviation: dict[int, np.ndarray] = {}  # the envs whose DHTable is still to be made
        self._dh_arrays: np.ndarray | None = None  # (4, N, 6) d, a, alpha, offset when the tables differ
        self._nominal_columns = np.array([self.dh.d, self.dh.a, self.dh.alpha, self.dh.offset])
        self._fk_rows: np.ndarray | None = None  # (4, 6, 3, N) their a, d, cos alpha, sin alpha for fk_each
        # One env: the rotations (n_steps + 1, 3, 3) of its tracker's noise this episode, made once at the draw
        # (the same function on the whole table gives each row's numbers, at a fraction of a call per step).
        self._pose_rotation: np.ndarray | None = None
        self.bias = np.zeros((n, 6))
        self.draws = EpisodeTables(n)
        # One env's pipeline runs on Python floats (the same numbers; numpy's calls cost more on rows of six).
        pipeline = OneEnvPipeline if n == 1 else CommandPipeline
        self.pipeline = pipeline(self.realism, n, self.dt, self.qd_max) if self.realism.shapes_commands else None

    # ---------------------------------------------------------------------------------------------- reset

    def reset_env(self, i: int, rng: np.random.Generator, user=None) -> None:
        """Start env i's episode: its reference, start joints and realism draws, in that order from ``rng``.

        The batch of one of ``reset_envs``: the single env resets through the same code as a vector env.
        """
        self.reset_envs(np.array([i]), [rng], [user])

    def reset_envs(self, idx, rngs: list, users: list | None = None) -> None:
        """Start the episodes of the distinct envs ``idx`` as one batch: references, start joints, realism draws.

        Env ``idx[j]`` draws from ``rngs[j]`` (its own generator) in the order of a reset alone: its reference
        (every rejected candidate included), then the start perturbation, then the realism draws. Its
        episode is therefore the one it gets reset alone, bit for bit, whatever else is in the batch: the
        random references are drawn and checked against the workspace by ``Task.random_references`` (one IK
        call per rejection round), tabulated by ``tracking.tabulate_references`` and started by
        ``tracking.start_joints_each``, each operation elementwise or per env over the batch.

        Args:
            idx: Env indices (B,), distinct.
            rngs: Their generators (B).
            users: Their user references (B; None for the task's), or None for none at all.
        """
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        users = [None] * len(idx) if users is None else list(users)
        # Chunks bound the batch's temporaries (poses, quaternion candidates: ~150 kB an env at 400 steps) when
        # every env resets at once; past a few hundred envs a larger batch is no cheaper per env.
        for start in range(0, len(idx), _RESET_CHUNK):
            end = start + _RESET_CHUNK
            self._reset_chunk(idx[start:end], rngs[start:end], users[start:end])

    def _reset_chunk(self, idx: np.ndarray, rngs: list, users: list) -> None:
        """``reset_envs`` of at most ``_RESET_CHUNK`` envs."""
        # References, tables and start joints first, the state after: a bad user reference (ValueError) leaves
        # every env of the batch as it was.
        if self.config.reference_distribution == "near-singular":  # drawn here, then tabulated as given ones
            users = self._near_singular_users(rngs, users)
        own = np.array([user is not None or self.config.randomize for user in users])  # not the fixed table
        user_tables = {j: tracking.user_reference_table(user, self.default_n_steps, self.dt, self.dh)
                       for j, user in enumerate(users) if user is not None}
        drawn = self._draw_references(rngs, users)
        q0 = tracking.perturb_joints_each(self._start_joints(own, user_tables, drawn), self.robot, rngs,
                                          self.config.init_noise)
        self._write_tables(idx, own, user_tables, drawn)
        if not self.ideal:  # the realism draws, env by env (an episode's tables each, from its own generator)
            for j, i in enumerate(idx.tolist()):
                self._draw(i, rngs[j])
        self.q[idx] = q0
        self.qd[idx] = 0.0
        self.k[idx] = 0
        self.limit[idx] = self.n_steps[idx]
        self.on_track_so_far[idx] = True
        if self.pipeline is not None:
            self.pipeline.reset(idx, q0)
        if self.sim is not None:
            self.sim.reset(q0[0])

    def _near_singular_users(self, rngs: list, users: list) -> list:
        """``users`` with a near-singular reference (poses at the control instants) for each env without one."""
        positions = [j for j, user in enumerate(users) if user is None]
        if not positions:
            return users
        t = np.arange(self.default_n_steps + 1) * self.dt
        poses = draw_near_singular(self.task, [rngs[j] for j in positions], self.robot, self.duration,
                                   self.config.timing, t)  # fmt: skip
        users = list(users)
        for j, pose in zip(positions, poses, strict=True):
            users[j] = pose
        return users

    def _draw_references(self, rngs: list, users: list) -> _Drawn | None:
        """The random references of a batch's envs without a user one: drawn, checked and tabulated as one batch."""
        if not self.config.randomize:
            return None
        positions = [j for j, user in enumerate(users) if user is None]
        if not positions:
            return None
        refs = self.task.random_references([rngs[j] for j in positions], self.robot, self.duration,
                                           self.config.timing)
        return _Drawn(positions, refs, tracking.tabulate_references(refs, self.default_n_steps, self.dt))

    def _start_joints(self, own: np.ndarray, user_tables: dict, drawn: _Drawn | None) -> np.ndarray:
        """The unperturbed start joints (B, 6): the IK of each first pose, the fixed reference's computed once."""
        q0 = np.empty((len(own), 6))
        if not own.all():
            if self._q0_fixed is None:
                self._q0_fixed = tracking.start_joints(self.bank.fixed.T[0], self.robot, None, 0.0)
            q0[~own] = self._q0_fixed
        if own.any():
            T0 = np.empty((len(own), 4, 4))
            for j, table in user_tables.items():
                T0[j] = table.T[0]
            if drawn is not None:
                T0[drawn.positions] = drawn.table.T[:, 0]
            home = np.broadcast_to(self.robot.home_q_array, (int(own.sum()), 6))
            # Each pose's branch angles on the single-pose path: the start the env gets when reset alone.
            q0[own] = ik_closest_each(T0[own], home, self.dh, self.q_min, self.q_max)
        return q0

    def _write_tables(self, idx: np.ndarray, own: np.ndarray, user_tables: dict, drawn: _Drawn | None) -> None:
        """Put a batch's references and tables in the envs' slots (slot 0: the fixed reference's)."""
        for j, table in user_tables.items():
            i = int(idx[j])
            self.bank.write(i + 1, table)
            self.references[i], self.n_steps[i] = None, table.n_steps
        if drawn is not None:
            envs = idx[drawn.positions]
            self.bank.write_many(envs + 1, drawn.table)
            self.n_steps[envs] = self.default_n_steps
            for i, ref in zip(envs.tolist(), drawn.refs, strict=True):
                self.references[i] = ref
        for i in idx[~own].tolist():
            self.references[i] = self.fixed_reference
        self.n_steps[idx[~own]] = self.default_n_steps
        self.slot[idx] = np.where(own, idx + 1, 0)
        if self.n == 1 and own[0]:  # the single env reports the desired pose (4, 4) of every step
            self.last_table = user_tables[0] if 0 in user_tables else tracking.ReferenceTable(
                *(x[0] for x in drawn.table))

    def _draw(self, i: int, rng: np.random.Generator) -> None:
        draws = draw_episode_arrays(self.realism, rng, int(self.n_steps[i]))
        self._deviation.pop(i, None)
        if draws.deviation is None:
            self._true_dh[i] = self.dh
        else:
            if self._dh_arrays is None:
                self._dh_arrays = np.tile(self._nominal_columns[:, None], (1, self.n, 1))
                self._fk_rows = fk_rows(self._dh_arrays)
            # The columns d, a, alpha, offset of perturbed_table(self.dh, deviation), which a DHTable would hold.
            columns = self._nominal_columns + draws.deviation[:, (1, 0, 2, 3)].T
            self._dh_arrays[:, i] = columns
            d, a, alpha = columns[:3]
            self._fk_rows[..., i] = np.array([a, d, np.cos(alpha), np.sin(alpha)])[:, :, None]
            if self.n == 1:  # one env reads its table every step (FK on Python floats; a simulator's arm)
                self._true_dh[i] = perturbed_table(self.dh, draws.deviation)
                if self.sim is not None:
                    self.sim.set_true_table(self._true_dh[i])
            else:  # a batch computes from the arrays: the table is made if read (true_dh)
                self._true_dh[i], self._deviation[i] = None, draws.deviation
        self.bias[i] = draws.bias
        self.draws.write(i, draws)
        if self.n == 1 and draws.pose_noise is not None:
            self._pose_rotation = kin.rotation_from_rotation_vector(draws.pose_noise[:, 3:])

    @property
    def true_dh(self) -> list[kin.DHTable]:
        """The true DH table of each env this episode (the nominal one without calibration error), a new list."""
        for i, deviation in self._deviation.items():
            self._true_dh[i] = perturbed_table(self.dh, deviation)
        self._deviation.clear()
        return list(self._true_dh)

    def stagger(self, steps, mask: np.ndarray) -> None:
        """Truncate the coming episode of the envs of ``mask`` after ``steps`` (N,) steps (at most its length)."""
        steps = np.asarray(steps)
        if steps.shape != (self.n,) or not np.issubdtype(steps.dtype, np.integer) or (steps < 1).any():
            raise ValueError(f"options['first_episode_steps']: expected ({self.n},) integers >= 1, got {steps!r:.80}")
        self.limit[mask] = np.minimum(steps[mask], self.n_steps[mask])

    # ---------------------------------------------------------------------------------------------- step

    def apply(self, actions: np.ndarray) -> np.ndarray:
        """Apply checked, finite actions (N, 6) for one control period; returns the clipped-entry counts (N,).

        Velocity control without realism is the v0 integration ``q <- q + clip(a) qd_max dt`` (PyBullet:
        the velocity motors); otherwise the commands go through the pipeline of ``ur3_gym.realism``.
        """
        outside = (actions > 1.0) | (actions < -1.0)
        if outside.any():
            clipped, a = outside.sum(axis=1), np.clip(actions, -1.0, 1.0)
        else:  # the common case: nothing to clip (np.clip and a count cost more than the test)
            clipped, a = np.zeros(self.n, dtype=np.int64), actions
        if self.pipeline is None:
            self.q, self.qd = self.motion.drive(self.q, a * self.qd_max, self.dt)
        else:
            pipe = self.pipeline
            jitter = None
            if self.draws.delay_jitter is not None:
                table = self.draws.delay_jitter
                if self.n == 1:
                    jitter = table[:, min(int(self.k[0]), table.shape[1] - 1)]
                else:
                    jitter = rows_at(table[:, :, None], np.minimum(self.k, table.shape[1] - 1))[:, 0]
            pipe.send(a, jitter)
            pipe.begin_period()
            self.q, self.qd = self.motion.follow(pipe, self.dt)
            pipe.end_period()
        self.k += 1
        return clipped

    # ---------------------------------------------------------------------------------------------- observe

    def _true_pose(self):
        """The true flange poses (T, Q) of every env: (N, 4, 4) and (N, 4)."""
        if self.n == 1:
            T, Q = kin.fk_with_quaternion(self.q[0], self._true_dh[0])
            return T[None], Q[None]
        if self._dh_arrays is None:
            T = kin.fk(self.q, self.dh)
        else:
            T = fk_each(self.q, self._dh_arrays[3], self._fk_rows)
        return T, quaternion_from_rotation_unchecked(T[:, :3, :3])

    def measured_joints(self) -> np.ndarray:
        """The encoders' reading of every env's joints (N, 6): the true joints when no sensor term is on."""
        r = self.realism
        if not self._corrupts_joints:
            return self.q
        noise = None
        if self.draws.joint_noise is not None:
            noise = rows_at(self.draws.joint_noise, self.k)
        return measure_joints(self.q, self.bias, noise, r.encoder_resolution)

    def observe(self, clipped: np.ndarray):
        """Observations (N, obs) float32, the info arrays and the true errors ``(pos_err, ori_err)`` (N,).

        The observation holds the measured joints and the nominal model's (or the external tracker's) flange
        pose; the errors in ``info`` and the reward come from the true flange pose.
        """
        k, slot, n_steps, bank = self.k, self.slot, self.n_steps, self.bank
        c = self.config
        nxt = np.minimum(k + 1, n_steps)
        now = (bank.p[slot, k], bank.Q[slot, k], bank.twist[slot, k])
        later = (bank.p[slot, nxt], bank.Q[slot, nxt])
        phase = k / n_steps
        if self.ideal:
            obs, pos_err, ori_err, T = tracking.observe(self.q, self.qd, now, later, phase, self.dh)
        else:
            obs, pos_err, ori_err, T = self._observe_real(now, later, phase)
        if c.preview_steps:
            obs = np.concatenate([obs, self._preview(slot, k, n_steps)], axis=1)
        on_track = tracking.success(pos_err, ori_err, c.success_position_threshold, c.success_orientation_threshold)
        limit = tracking.joint_limit_violation(self.q, self.q_min, self.q_max)
        contacts = np.zeros(self.n, dtype=np.int64)
        is_success = self._episode_success(on_track, limit, contacts > 0, k > 0)
        info = _info((k * self.dt, pos_err, ori_err, clipped, limit, contacts, on_track, is_success, self.q.copy(), T))
        return obs, info, (pos_err, ori_err)

    def observe_one(self, clipped: int):
        """``observe`` of a core of one env, as the single env reports it: (39,), and numpy scalars in ``info``.

        The same laws as ``observe`` (the functions of ``ur3_gym.env.laws``) on the Python-float path of the
        kinematics, which is several times cheaper than numpy on arrays of one row.
        """
        bank, c = self.bank, self.config
        s, k, n = int(self.slot[0]), int(self.k[0]), int(self.n_steps[0])
        nx = min(k + 1, n)
        now = (bank.p[s, k], bank.Q[s, k], bank.twist[s, k])
        later = (bank.p[s, nx], bank.Q[s, nx])
        if self.ideal:
            obs, pos_err, ori_err, T = tracking.observe(self.q[0], self.qd[0], now, later, k / n, self.dh)
        else:
            obs, pos_err, ori_err, T = self._observe_real_one(s, k, nx, n)
        if c.preview_steps:
            obs = np.concatenate([obs, self._preview(self.slot, self.k, self.n_steps)[0]])
        on_track = bool(tracking.success(pos_err, ori_err, c.success_position_threshold,
                                         c.success_orientation_threshold))
        q = self.q[0]
        limit = bool(tracking.joint_limit_violation(q, self.q_min, self.q_max))
        self.contact_pairs = self.sim.self_contacts() if self.sim is not None and k > 0 else []
        contacts = len(self.contact_pairs)
        is_success = bool(self._episode_success(on_track, limit, contacts > 0, k > 0)[0])
        # Every value has a dtype (torchrl's info reader reads ``.dtype``) that Gymnasium's Sync/Async vector
        # envs batch into a typed (N,) array: numbers as numpy scalars, flags as 0-d arrays (a numpy bool
        # scalar is not an ``np.number``, so those vector envs would batch it into an object array).
        info = _info((np.float64(k * self.dt), np.float64(pos_err), np.float64(ori_err), np.int64(clipped),
                      np.array(limit), np.int64(contacts), np.array(on_track), np.array(is_success), q.copy(), T))
        return obs, info, (pos_err, ori_err)

    def _preview(self, slot, k, n_steps) -> np.ndarray:
        """The preview row group (N, 7 p): desired poses at k + 2 .. k + 1 + p (the last one past the end)."""
        p = self.config.preview_steps
        idx = np.minimum(k[:, None] + 2 + np.arange(p), n_steps[:, None])  # (N, p)
        poses = np.concatenate([self.bank.p[slot[:, None], idx], self.bank.Q[slot[:, None], idx]], axis=2)
        return poses.reshape(self.n, -1).astype(np.float32)

    def _episode_success(self, on_track, limit, collision, started):
        """The episode's success so far: every step since the reset on track and no termination (N,)."""
        if self.n == 1 and isinstance(on_track, bool):  # one env: Python bools (numpy's per-call cost dominates)
            so_far = bool(self.on_track_so_far[0]) and (on_track or not started)
            self.on_track_so_far[0] = so_far
            return np.array([so_far and not (limit or collision)])
        self.on_track_so_far &= np.logical_or(on_track, np.logical_not(started))
        return self.on_track_so_far & np.logical_not(np.logical_or(limit, collision))

    def _observe_rows(self, q, qd, now, later, phase, dh):
        """``tracking.observe`` of N envs: one env on the Python-float path, a batch vectorised."""
        if self.n == 1:
            obs, pos_err, ori_err, T = tracking.observe(
                q[0], qd[0], tuple(x[0] for x in now), tuple(x[0] for x in later), float(phase[0]), dh
            )
            return obs[None], np.array([pos_err]), np.array([ori_err]), T[None]
        return tracking.observe(q, qd, now, later, phase, dh)

    def _observe_real(self, now, later, phase):
        """The observation (N, 39), true errors (N,) and true flange poses (N, 4, 4) of envs with realism.

        The quaternions are the core's own (tables, FK): their errors skip the library's input checks.
        """
        r = self.realism
        T_true, Q_true = self._true_pose()
        p_true = T_true[:, :3, 3]
        d = now[0] - p_true
        # np.linalg.norm(d, axis=1): its sum of the three squares, first to last, without the short reduction.
        pos_err = np.sqrt((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2])
        ori_err = tracking.orientation_angle(now[1], Q_true, quaternion_error_unchecked(now[1], Q_true))
        q_meas = self.measured_joints()
        if r.pose_sensor_noise is None:
            obs, _, _, _ = self._observe_rows(q_meas, self.qd, now, later, phase, self.dh)
        else:
            noise = rows_at(self.draws.pose_noise, self.k)
            p_seen = p_true + noise[:, :3]
            R_seen = kin.rotation_from_rotation_vector(noise[:, 3:]) @ T_true[:, :3, :3]
            Q_seen = quaternion_from_rotation_unchecked(R_seen)
            errors = (now[0] - p_seen, quaternion_error_unchecked(now[1], Q_seen))
            obs = tracking.observation(q_meas, self.qd, p_seen, Q_seen, now, later, phase, errors)
        return obs, pos_err, ori_err, T_true

    def _observe_real_one(self, s: int, k: int, nx: int, n: int):
        """``_observe_real`` of a core of one env (table slot s, instant k, next nx of n) on Python floats.

        The same operations in the same order as a batch of one, so the same numbers: the norms sum their
        squares first to last as ``np.linalg.norm`` does, the orientation angle's norm is ``np.einsum``'s (as
        ``tracking.orientation_angle``'s) and its arcsine numpy's, the tracker's noise rotation is the episode's
        table row (``_pose_rotation``) and its product with the flange's ``np.matmul``'s.

        Returns:
            ``(obs (39,) float32, position_error, orientation_error, T (4, 4))``.
        """
        r, bank = self.realism, self.bank
        T, Q_true = kin.fk_with_quaternion(self.q[0], self._true_dh[0])
        p_true = T[:3, 3].tolist()
        p_now, Q_now = bank.p[s, k].tolist(), bank.Q[s, k].tolist()
        d0, d1, d2 = (a - b for a, b in zip(p_now, p_true, strict=True))
        pos_err = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        e = np.array([quaternion_error_rows(Q_now, Q_true.tolist())])
        ori_err = float(2.0 * np.arcsin(min(1.0, math.sqrt(np.einsum("ni,ni->n", e, e)[0]))))
        q_meas = self.q[0].tolist()
        if self._corrupts_joints:  # measure_joints, joint by joint: (q + bias) + noise, then the encoder's step
            bias = self.bias[0].tolist()
            if self.draws.joint_noise is None:
                q_meas = [x + b for x, b in zip(q_meas, bias, strict=True)]
            else:
                noise = self.draws.joint_noise[0, k].tolist()
                q_meas = [x + b + v for x, b, v in zip(q_meas, bias, noise, strict=True)]
            res = r.encoder_resolution
            if res > 0:
                # np.round's: half to even, and a zero keeps the sign of x (Python's round gives the int 0).
                q_meas = [(round(x / res) or math.copysign(0.0, x)) * res for x in q_meas]
        if r.pose_sensor_noise is None:
            now = (bank.p[s, k], bank.Q[s, k], bank.twist[s, k])
            later = (bank.p[s, nx], bank.Q[s, nx])
            obs, _, _, _ = tracking.observe(np.array(q_meas), self.qd[0], now, later, k / n, self.dh)
            return obs, pos_err, ori_err, T
        noise = self.draws.pose_noise[0, k].tolist()
        p_seen = [a + b for a, b in zip(p_true, noise[:3], strict=True)]
        Q_seen = list(quaternion_from_rows((self._pose_rotation[k] @ T[:3, :3]).tolist()))
        e_p = [a - b for a, b in zip(p_now, p_seen, strict=True)]
        # The fields in _OBS_ORDER; the twist is the linear then the angular velocity.
        values = (q_meas + self.qd[0].tolist() + p_seen + Q_seen + bank.p[s, nx].tolist() + bank.Q[s, nx].tolist()
                  + bank.twist[s, k].tolist() + e_p + quaternion_error_rows(Q_now, Q_seen) + [k / n])
        return np.array(values, dtype=np.float32), pos_err, ori_err, T

    def privileged(self) -> dict:
        """The truth of N envs, for teachers only (never the observation, never the classical baselines).

        Returns:
            ``q`` and ``qd`` (N, 6): the true (noise-free) joints and speeds; ``dh``: the true DH table of each
            env (N ``DHTable``); ``flange``: the true flange poses (N, 4, 4); ``realism``: the env's terms
            (the delay, the noise figures); ``pending``: (N,) the number of commands in flight (0 without a
            delay).
        """
        T, _ = self._true_pose()
        pending = np.zeros(self.n, dtype=np.int64)
        if self.pipeline is not None:
            pending = np.isfinite(self.pipeline.arrival).sum(axis=1)
        return {"q": self.q.copy(), "qd": self.qd.copy(), "dh": list(self.true_dh), "flange": T,
                "realism": self.realism, "pending": pending}

    def rewards(self, pos_err, ori_err) -> np.ndarray:
        """The env's reward of the true errors (N,)."""
        return tracking.reward(pos_err, ori_err, self.config.orientation_weight)

    # ---------------------------------------------------------------------------------------------- state

    def get_state(self) -> dict:
        """Every mutable array of the core (copies), for pickling and deepcopy."""
        state = {k: np.copy(getattr(self, k)) for k in ("q", "qd", "k", "n_steps", "limit", "slot",
                                                        "on_track_so_far", "bias")}
        state["bank"] = {k: getattr(self.bank, k).copy() for k in ("p", "Q", "twist")}
        state["references"] = list(self.references)
        state["true_dh"] = list(self.true_dh)
        state["dh_arrays"] = None if self._dh_arrays is None else self._dh_arrays.copy()
        state["draws"] = self.draws.get_state()
        state["pipeline"] = None if self.pipeline is None else self.pipeline.get_state()
        return state

    def set_state(self, state: dict) -> None:
        """Restore ``get_state()``."""
        for key in ("q", "qd", "k", "n_steps", "limit", "slot", "on_track_so_far", "bias"):
            setattr(self, key, np.copy(state[key]))
        for key, value in state["bank"].items():
            setattr(self.bank, key, value.copy())
        self.references = list(state["references"])
        self._true_dh, self._deviation = list(state["true_dh"]), {}
        self._dh_arrays = None if state["dh_arrays"] is None else np.array(state["dh_arrays"], dtype=float)
        self._fk_rows = None if self._dh_arrays is None else fk_rows(self._dh_arrays)
        self.draws.set_state(state["draws"])
        if self.n == 1 and self.draws.pose_noise is not None:
            self._pose_rotation = kin.rotation_from_rotation_vector(self.draws.pose_noise[0, :, 3:])
        if self.pipeline is not None:
            self.pipeline.set_state(state["pipeline"])

