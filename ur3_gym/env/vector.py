"""The native batched vector env: N tracking envs of the kinematic backend stepped as one set of array operations.

The design behind it: ``docs/design.md``, section ``ur3_gym.env.vector``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ur3_gym.env.core import TrackingCore
from ur3_gym.env.observation import observation_bounds
from ur3_gym.env.options import EnvConfig, env_signature
from ur3_gym.env.single import check_reset_options
from ur3_gym.sim import BATCHED_BACKEND, DEFAULT_BACKEND, backend
from ur3_gym.tasks import TASKS, Task

__all__ = ["TrackingVectorEnv", "VECTOR_ENV_CLASSES"]


class TrackingVectorEnv(VectorEnv):
    """N tracking envs of one task, kinematic backend, stepped together; arguments as the single env's.

    Every behaviour of a step and a reset is the tracking core's (``ur3_gym.env.core``), the same code as the
    single env's: this class adds ``VectorEnv``'s API, the envs' generators and autoreset.

    Args:
        num_envs: Number of envs N.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default), ``SAME_STEP`` or ``DISABLED`` (or their
            string values). With DISABLED an env that ended must be reset with ``options["reset_mask"]``
            before it steps again.
        **kwargs: The single env's arguments (``ur3_gym.env.options.ENV_OPTIONS``); ``sim`` must be "kinematic"
            (PyBullet envs are not batched: use ``vectorization_mode="async"``), ``render_mode`` None or
            "rgb_array" (a tuple of frames, one per env).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25, "autoreset_mode": AutoresetMode.NEXT_STEP}
    task: Task | None = None

    def __init__(self, num_envs: int, *, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 **kwargs) -> None:
        # First, so that close() (which gymnasium before 1.3 calls from __del__) works on an env whose checks failed.
        self._renderers: list = []
        if self.task is None:
            raise TypeError("TrackingVectorEnv is abstract: use gym.make_vec with a registered id")
        sim = kwargs.get("sim", DEFAULT_BACKEND)
        if not backend(sim).batched:
            raise ValueError(
                f"sim: the native vector env (vectorization_mode='vector_entry_point') batches the kinematic "
                f"backend only, got sim={sim!r}; for PyBullet use subprocess envs: "
                f"gym.make_vec(id, num_envs, vectorization_mode='async', sim='pybullet')"
            )
        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs: expected a positive integer, got {num_envs}")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.num_envs = int(num_envs)
        self.config = EnvConfig.from_kwargs(kwargs, type(self).metadata["render_modes"], vector=True)
        c = self.config
        c.expose(self)
        self.core = TrackingCore(c, self.task, self.num_envs)
        self.duration = self.core.duration
        self._default_n_steps = self.core.default_n_steps
        self.metadata = {
            **type(self).metadata,
            "render_fps": self.control_freq,
            "autoreset_mode": self.autoreset_mode,
        }
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        low, high = observation_bounds(self.robot, c.preview_steps)
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        n = self.num_envs
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._needs_reset = np.zeros(n, dtype=bool)
        self._ended = np.zeros(n, dtype=bool)  # DISABLED mode: ended and not reset yet
        self._started = False
        self._paths_drawn: list[bool] = []

    __init__.__signature__ = env_signature(vector=True)

    # ---------------------------------------------------------------------------------------------- reset

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i] = seeding.np_random(None)[0]
        return self._rngs[i]

    def _reset_envs(self, idx: np.ndarray, users: list | None = None) -> None:
        """Reset the envs ``idx`` as one batch of the core, each from its own generator."""
        if len(idx) == 0:
            return
        self.core.reset_envs(idx, [self._rng(i) for i in idx.tolist()], users)
        self._needs_reset[idx] = False
        self._ended[idx] = False
        for i in idx.tolist() if self._paths_drawn else ():
            self._paths_drawn[i] = False

    def _user_references(self, options: dict) -> list:
        user = options.get("reference")
        if user is None:
            return [None] * self.num_envs
        if callable(user) or (isinstance(user, np.ndarray) and user.ndim == 3):
            return [user] * self.num_envs
        if isinstance(user, (list, tuple)) and len(user) == self.num_envs:
            return list(user)
        raise ValueError(
            f"options['reference']: expected one reference for every env ((n_steps + 1, 4, 4) poses or a callable) "
            f"or a list of {self.num_envs} (None for the default), got {type(user).__name__}"
            + (f" of length {len(user)}" if isinstance(user, (list, tuple)) else "")
        )

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Reset every env (or those of ``options["reset_mask"]``); env i is seeded with ``seed + i``.

        Args:
            seed: An int s (env i gets s + i, as ``SyncVectorEnv``), a list of N seeds, or None.
            options: ``"reference"``: one user reference for all envs or a list of N (None: the default);
                see the single env's ``reset``. ``"reset_mask"``: (N,) bools, reset only those envs.
                ``"first_episode_steps"``: (N,) ints, truncate each env's coming episode after that many
                steps (at most its length): envs that start together then end at different times, so
                that a batch of rollouts covers every phase of the reference rather than the same few
                steps of it (Isaac Lab randomises the initial episode length for the same reason).
                Other keys are refused.

        Returns:
            ``(observations (N, 39), info)``: info as ``step``'s, every ``_key`` mask True for the envs reset
            (Gymnasium's vector envs report only those; the others' values here are their current ones).
        """
        options = check_reset_options(options, _RESET_OPTIONS)
        seeds = self._seeds(seed)
        super().reset(seed=seeds[0])  # the batch's own np_random (unused by the envs, seeded for completeness)
        mask = np.asarray(options.get("reset_mask", np.ones(self.num_envs, dtype=bool)))
        if mask.shape != (self.num_envs,) or mask.dtype != bool:
            raise ValueError(f"options['reset_mask']: expected ({self.num_envs},) bools, got {mask.dtype} "
                             f"of shape {mask.shape}")
        users = self._user_references(options)
        idx = np.flatnonzero(mask)
        for i in idx.tolist():
            if seeds[i] is not None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self._reset_envs(idx, [users[i] for i in idx.tolist()])
        if options.get("first_episode_steps") is not None:
            self.core.stagger(options["first_episode_steps"], mask)
        self._started = True
        obs, info, _ = self._observe(np.zeros(self.num_envs, dtype=np.int64), mask)
        return obs, info

    def _seeds(self, seed) -> list:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        if isinstance(seed, (str, bytes)) or not hasattr(seed, "__len__"):
            raise TypeError(f"seed: expected an int, {self.num_envs} seeds or None, got {type(seed).__name__}")
        if len(seed) != self.num_envs:
            raise ValueError(f"seed: expected an int or {self.num_envs} seeds, got {len(seed)}")
        return list(seed)

    # ---------------------------------------------------------------------------------------------- step

    def _check_actions(self, actions) -> np.ndarray:
        if not self._started:
            raise RuntimeError("step() called before reset(): call reset() first")
        a = np.asarray(actions, dtype=float)
        if a.shape != (self.num_envs, 6):
            raise ValueError(f"actions: expected shape ({self.num_envs}, 6), got {a.shape}")
        finite = np.isfinite(a).all(axis=1)
        if not finite.all():
            bad = np.flatnonzero(~finite)
            raise ValueError(
                f"actions: expected finite values in [-1, 1]; {len(bad)} of {self.num_envs} envs have NaN or inf "
                f"(first: env {bad[0]}: {a[bad[0]].tolist()})"
            )
        if self._ended.any():
            bad = np.flatnonzero(self._ended)
            raise RuntimeError(
                f"step(): envs {bad[:8].tolist()} ended and autoreset_mode is DISABLED; reset them first with "
                f"reset(options={{'reset_mask': mask}})"
            )
        return a

    def step(self, actions):
        """Step every env one control period (autoresetting the finished ones); see the single env's ``step``.

        Returns:
            ``(observations (N, 39) float32, rewards (N,), terminated (N,), truncated (N,), info)``; info holds
            (N, ...) arrays ``time``, ``position_error``, ``orientation_error``, ``action_clipped``,
            ``joint_limit_violation``, ``self_collision``, ``on_track``, ``is_success``, ``q``, ``actual_pose``
            and ``desired_pose`` (``ur3_gym.env.core.INFO_KEYS``: the single env's keys, dtypes and shapes, so
            the same as in Gymnasium's Sync/Async vector envs of it), each with its own ``_key`` mask array;
            in SAME_STEP mode also ``final_obs`` and ``final_info`` for the envs that ended.
        """
        a = self._check_actions(actions)
        core = self.core
        resetting = self._needs_reset.copy()  # NEXT_STEP: these envs reset now and ignore their action
        clipped = core.apply(a)
        self._reset_envs(np.flatnonzero(resetting))
        clipped[resetting] = 0
        obs, info, (pos_err, ori_err) = self._observe(clipped)
        rewards = core.rewards(pos_err, ori_err)
        terminated = info["joint_limit_violation"] & ~resetting
        truncated = (core.k >= core.limit) & ~terminated & ~resetting
        rewards[resetting] = 0.0
        done = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            obs, info = self._reset_same_step(done, obs, info)
        elif self.autoreset_mode == AutoresetMode.DISABLED:
            self._ended |= done
        else:
            self._needs_reset = done
        return obs, rewards, terminated, truncated, info

    def _reset_same_step(self, done: np.ndarray, obs: np.ndarray, info: dict):
        final_obs = np.full(self.num_envs, None, dtype=object)
        idx = np.flatnonzero(done)
        for i in idx:
            final_obs[i] = obs[i].copy()
        final_info = {key: value.copy() for key, value in info.items() if not key.startswith("_")}
        for key in list(final_info):
            final_info[f"_{key}"] = done.copy()
        self._reset_envs(idx)
        new_obs, new_info, _ = self._observe(np.zeros(self.num_envs, dtype=np.int64))
        obs[idx] = new_obs[idx]
        for key in new_info:
            if not key.startswith("_"):
                info[key][idx] = new_info[key][idx]
        info.update(final_obs=final_obs, _final_obs=done, final_info=final_info, _final_info=done.copy())
        return obs, info

    def _observe(self, clipped: np.ndarray, mask: np.ndarray | None = None):
        obs, info, errors = self.core.observe(clipped)
        info["desired_pose"] = self._desired_poses()
        if mask is None:
            mask = np.ones(self.num_envs, dtype=bool)
        for key in list(info):
            info[f"_{key}"] = mask.copy()  # one mask array per key (edits stay local), as Gymnasium's _add_info
        return obs, info, errors

    def _desired_poses(self) -> np.ndarray:
        """The desired pose (N, 4, 4) of every env at its current instant, as the single env's ``desired_pose``.

        The envs of the fixed reference (slot 0) gather its tabulated poses, a copy of 128 bytes an env; the
        others (random or user references) build theirs from their table's quaternion and position.
        """
        core = self.core
        k, slot, bank = core.k, core.slot, core.bank
        own = np.flatnonzero(slot)

        def rows(table: np.ndarray, index: np.ndarray) -> np.ndarray:
            # (slot, instant) rows of a (slots, length, d) table: np.take on the flat view is several times
            # cheaper than fancy indexing with two index arrays.
            return np.take(table.reshape(-1, table.shape[-1]), slot[index] * table.shape[1] + k[index], axis=0)

        if own.size == self.num_envs:  # randomize=True: every env tracks its own reference
            return _poses(rows(bank.Q, own), rows(bank.p, own))
        # A new array, ours to fill; mode="clip" bounds the instants of the longer own references (overwritten
        # below) and is cheaper than np.minimum and fancy indexing.
        T = np.take(bank.fixed.T, k, axis=0, mode="clip")
        if own.size:
            T[own] = _poses(rows(bank.Q, own), rows(bank.p, own))
        return T

    # ---------------------------------------------------------------------------------------------- misc

    def privileged(self) -> dict:
        """The truth of every env, for a privileged teacher only (``TrackingCore.privileged``)."""
        return self.core.privileged()

    @property
    def episode_steps(self) -> np.ndarray:
        """Length [control steps] of each env's current episode, (N,) (a copy)."""
        return self.core.n_steps.copy()

    @property
    def table_bytes(self) -> int:
        """Memory held by the reference tables [bytes]."""
        return self.core.bank.nbytes

    def render(self):
        """A tuple of N (H, W, 3) uint8 frames, one per env with its reference, in ``rgb_array`` mode.

        Each env gets its own headless renderer on first use (a PyBullet client each: render few envs).
        """
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to gym.make_vec")
            return None
        from ur3_gym.sim import make_sim

        core = self.core
        if not self._renderers:
            self._renderers = [make_sim(BATCHED_BACKEND, spec=self.robot, time_step=self.dt, substeps=1)
                               for _ in range(self.num_envs)]
            self._paths_drawn = [False] * self.num_envs
        frames = []
        for i, renderer in enumerate(self._renderers):
            slot, k, n = core.slot[i], core.k[i], core.n_steps[i]
            renderer.reset(core.q[i], core.qd[i])
            if not self._paths_drawn[i]:  # beads stay in the scene: draw the path once an episode
                renderer.show_reference(path=core.bank.p[slot, : n + 1 : max(1, n // 100)])
                self._paths_drawn[i] = True
            renderer.show_reference(target=core.bank.p[slot, min(k, n)])
            frames.append(renderer.render(*self.render_size))
        return tuple(frames)

    def close_extras(self, **kwargs) -> None:
        """Close the renderers' simulators, if any were opened."""
        for renderer in self._renderers:
            renderer.close()
        self._renderers = []


_RESET_OPTIONS = ("reference", "reset_mask", "first_episode_steps")


def _poses(Q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Homogeneous poses (M, 4, 4) of unit quaternions (w, x, y, z) (M, 4) and positions (M, 3).

    ``kinematics.rotation_from_quaternion``'s algebra without its input checks and normalisation, which cost
    half as much again on every step of a random-reference batch: the reference tables' quaternions are unit
    by construction (``tracking.tabulate_reference``).
    """
    w, x, y, z = Q[:, 0], Q[:, 1], Q[:, 2], Q[:, 3]
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
    T = np.empty((len(Q), 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 0, 2] = 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)
    T[:, 1, 0], T[:, 1, 1], T[:, 1, 2] = 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)
    T[:, 2, 0], T[:, 2, 1], T[:, 2, 2] = 2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)
    T[:, :3, 3] = p
    T[:, 3] = (0.0, 0.0, 0.0, 1.0)
    return T


def _vector_class(task: Task) -> type[TrackingVectorEnv]:
    name = f"UR3{task.env_name}TrackingVectorEnv"
    doc = f"N envs of ``{task.env_id}`` (kinematic backend) stepped as one batch; see ``TrackingVectorEnv``."
    return type(name, (TrackingVectorEnv,), {"task": task, "__doc__": doc, "__module__": __name__})


# env id -> vector env class (the registered vector entry points), one per task.
VECTOR_ENV_CLASSES: dict[str, type[TrackingVectorEnv]] = {}
for _task in TASKS.values():
    _cls = _vector_class(_task)
    globals()[_cls.__name__] = _cls
    VECTOR_ENV_CLASSES[_task.env_id] = _cls
    __all__.append(_cls.__name__)

