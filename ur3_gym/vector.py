"""The native batched vector env: N tracking envs of the kinematic backend stepped as one set of array operations.

``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point", sim="kinematic", **kwargs)`` returns a
``TrackingVectorEnv`` (a ``gymnasium.vector.VectorEnv``). Its task logic is ``ur3_gym.tracking``, the same
functions as the single env's, so sub-env i with seed s + i follows the single env with seed s + i (to
rounding: a batch goes through vectorised numpy, one env through Python floats).

* Step: one call of the batched kinematics for all N envs; no Python loop over the envs.
* Reset: the envs that reset in a step are reset one by one (their reference is drawn from their own
  generator and tabulated; the start joints come from the IK), the others are not stalled by it. With the
  fixed reference a reset is a copy of the precomputed start; with ``randomize=True`` it costs what drawing,
  checking and tabulating one reference costs (``benchmarks/bench_vector.py`` measures it).
* Autoreset: ``AutoresetMode.NEXT_STEP`` by default (Gymnasium's default), ``SAME_STEP`` on request
  (``autoreset_mode=``), which the SB3 adapter (``ur3_gym.sb3``) uses.

PyBullet envs are not batched: ``gym.make_vec(id, N, vectorization_mode="async", sim="pybullet")`` runs them in
subprocesses.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ur3_gym import tracking
from ur3_gym.envs import configure_tracking
from ur3_gym.observation import observation_bounds
from ur3_gym.tasks import TASKS, Task

__all__ = ["TrackingVectorEnv", "VECTOR_ENV_CLASSES"]

_INFO_KEYS = ("time", "position_error", "orientation_error", "action_clipped", "joint_limit_violation", "is_success")


class _TableBank:
    """Reference tables of a batch: slot 0 holds the fixed reference, slot i + 1 env i's own (random or user)."""

    def __init__(self, fixed: tracking.ReferenceTable) -> None:
        self.fixed = fixed
        self.p, self.Q, self.twist = fixed.p[None], fixed.Q[None], fixed.twist[None]

    @property
    def length(self) -> int:
        return self.p.shape[1]

    def ensure(self, n_slots: int, length: int) -> None:
        """Grow to ``n_slots`` slots of ``length`` instants each (new room filled with the fixed table)."""
        if self.p.shape[0] >= n_slots and self.length >= length:
            return
        old_slots, old_len = self.p.shape[:2]  # read before the loop replaces p
        slots, new_len = max(n_slots, old_slots), max(length, old_len)
        for name, width in (("p", 3), ("Q", 4), ("twist", 6)):
            grown = np.zeros((slots, new_len, width))
            grown[:] = np.pad(getattr(self.fixed, name), ((0, new_len - len(self.fixed.p)), (0, 0)), mode="edge")
            grown[:old_slots, :old_len] = getattr(self, name)
            setattr(self, name, grown)

    def write(self, slot: int, table: tracking.ReferenceTable) -> None:
        n = len(table.p)
        self.ensure(slot + 1, n)
        self.p[slot, :n], self.Q[slot, :n], self.twist[slot, :n] = table.p, table.Q, table.twist

    @property
    def nbytes(self) -> int:
        return self.p.nbytes + self.Q.nbytes + self.twist.nbytes


class TrackingVectorEnv(VectorEnv):
    """N tracking envs of one task, kinematic backend, stepped together; arguments as the single env's.

    Args:
        num_envs: Number of envs N.
        sim: Must be "kinematic" (PyBullet envs are not batched: use ``vectorization_mode="async"``).
        render_mode: None or "rgb_array" (renders the first env).
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default) or ``SAME_STEP`` (or their string values).
        **kwargs: The single env's arguments (``randomize``, ``control_freq``, ``duration``, ``timing``,
            ``orientation_weight``, ``init_noise``, ``robot``, ``success_position_threshold``,
            ``success_orientation_threshold``, ``render_size``); see ``ur3_gym.envs.UR3TrackingEnv``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25, "autoreset_mode": AutoresetMode.NEXT_STEP}
    task: Task | None = None

    def __init__(
        self,
        num_envs: int,
        sim: str = "pybullet",
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        randomize: bool = False,
        control_freq: float = 25.0,
        duration: float | None = None,
        timing: str = "quintic",
        orientation_weight: float = 0.1,
        init_noise: float = 0.0,
        robot: str = "ur3",
        physics_time_step: float = 0.005,
        success_position_threshold: float = 0.005,
        success_orientation_threshold: float = math.radians(5.0),
        render_size: tuple[int, int] = (480, 360),
    ) -> None:
        if self.task is None:
            raise TypeError("TrackingVectorEnv is abstract: use gym.make_vec with a registered id")
        if sim != "kinematic":
            raise ValueError(
                f"sim: the native vector env (vectorization_mode='vector_entry_point') batches the kinematic "
                f"backend only, got sim={sim!r}; for PyBullet use subprocess envs: "
                f"gym.make_vec(id, num_envs, vectorization_mode='async', sim='pybullet')"
            )
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs: expected a positive integer, got {num_envs}")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if self.autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode: expected NEXT_STEP or SAME_STEP, got DISABLED")
        self.num_envs = int(num_envs)
        configure_tracking(
            self,
            type(self).metadata["render_modes"],
            sim=sim,
            render_mode=render_mode,
            randomize=randomize,
            control_freq=control_freq,
            duration=duration,
            timing=timing,
            orientation_weight=orientation_weight,
            init_noise=init_noise,
            robot=robot,
            physics_time_step=physics_time_step,
            success_position_threshold=success_position_threshold,
            success_orientation_threshold=success_orientation_threshold,
            render_size=render_size,
        )
        self.metadata = {
            **type(self).metadata,
            "render_fps": self.control_freq,
            "autoreset_mode": self.autoreset_mode,
        }
        self._bank = _TableBank(tracking.tabulate_reference(self._fixed_reference, self._default_n_steps, self.dt))
        if self.randomize:
            self._bank.ensure(self.num_envs + 1, self._default_n_steps + 1)

        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        low, high = observation_bounds(self.robot)
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

        n = self.num_envs
        self._dh = self.robot.dh
        self._qd_max = self.robot.qd_max_array
        self._q_min, self._q_max = self.robot.q_min_array, self.robot.q_max_array
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._q = np.zeros((n, 6))
        self._qd = np.zeros((n, 6))
        self._k = np.zeros(n, dtype=np.int64)
        self._n_steps = np.full(n, self._default_n_steps, dtype=np.int64)
        # Step at which each env's episode is truncated: n_steps, or earlier for a staggered first episode.
        self._limit = self._n_steps.copy()
        self._slot = np.zeros(n, dtype=np.int64)
        self._needs_reset = np.zeros(n, dtype=bool)
        self._started = False
        self._q0_fixed: np.ndarray | None = None
        self._renderer = None
        self._path_drawn = False

    # ---------------------------------------------------------------------------------------------- reset

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i] = seeding.np_random(None)[0]
        return self._rngs[i]

    def _reference_for(self, i: int, user) -> tracking.ReferenceTable | None:
        """Env i's table for this episode (written into its slot), or None for the fixed reference."""
        if user is not None:
            table = tracking.user_reference_table(user, self._default_n_steps, self.dt, self._dh)
        elif self.randomize:
            ref = self.task.random_reference(self._rng(i), self.robot, self.duration, self.timing)
            table = tracking.tabulate_reference(ref, self._default_n_steps, self.dt)
        else:
            self._slot[i] = 0
            self._n_steps[i] = self._default_n_steps
            return None
        self._bank.write(i + 1, table)
        self._slot[i] = i + 1
        self._n_steps[i] = table.n_steps
        return table

    def _reset_env(self, i: int, user=None) -> None:
        table = self._reference_for(i, user)
        if table is None:
            if self._q0_fixed is None:  # the start of the fixed reference, computed once
                self._q0_fixed = tracking.start_joints(self._bank.fixed.T[0], self.robot, None, 0.0)
            q0 = tracking.perturb_joints(self._q0_fixed, self.robot, self._rng(i), self.init_noise)
        else:
            q0 = tracking.start_joints(table.T[0], self.robot, self._rng(i), self.init_noise)
        self._q[i] = q0
        self._qd[i] = 0.0
        self._k[i] = 0
        self._limit[i] = self._n_steps[i]
        self._needs_reset[i] = False

    def _user_references(self, options: dict | None) -> list:
        user = (options or {}).get("reference")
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

        Returns:
            ``(observations (N, 39), info)``.
        """
        seeds = self._seeds(seed)
        super().reset(seed=seeds[0])  # the batch's own np_random (unused by the envs, seeded for completeness)
        mask = np.asarray((options or {}).get("reset_mask", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask']: expected shape ({self.num_envs},), got {mask.shape}")
        users = self._user_references(options)
        for i in np.flatnonzero(mask):
            if seeds[i] is not None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
            self._reset_env(int(i), users[i])
        self._stagger((options or {}).get("first_episode_steps"), mask)
        self._started = True
        obs, info, _ = self._observe(np.zeros(self.num_envs, dtype=np.int64))
        return obs, info

    def _stagger(self, steps, mask: np.ndarray) -> None:
        if steps is None:
            return
        steps = np.asarray(steps)
        if steps.shape != (self.num_envs,) or not np.issubdtype(steps.dtype, np.integer) or (steps < 1).any():
            raise ValueError(
                f"options['first_episode_steps']: expected ({self.num_envs},) integers >= 1, got {steps!r:.80}"
            )
        self._limit[mask] = np.minimum(steps[mask], self._n_steps[mask])

    def _seeds(self, seed) -> list:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int):
            return [seed + i for i in range(self.num_envs)]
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
        return a

    def step(self, actions):
        """Step every env one control period (autoresetting the finished ones); see the single env's ``step``.

        Returns:
            ``(observations (N, 39) float32, rewards (N,), terminated (N,), truncated (N,), info)``; info holds
            (N,) arrays ``time``, ``position_error``, ``orientation_error``, ``action_clipped``,
            ``joint_limit_violation``, ``is_success`` and their ``_key`` masks; in SAME_STEP mode also
            ``final_obs`` and ``final_info`` for the envs that ended.
        """
        a = self._check_actions(actions)
        clipped = np.count_nonzero((a > 1.0) | (a < -1.0), axis=1)
        qd = np.clip(a, -1.0, 1.0) * self._qd_max
        resetting = self._needs_reset.copy()  # NEXT_STEP: these envs reset now and ignore their action
        self._q = self._q + qd * self.dt  # the kinematic backend's exact integration, as KinematicSim.step
        self._qd = qd
        self._k += 1
        for i in np.flatnonzero(resetting):
            self._reset_env(int(i))
        clipped[resetting] = 0
        obs, info, (pos_err, ori_err) = self._observe(clipped)
        rewards = tracking.reward(pos_err, ori_err, self.orientation_weight)
        terminated = info["joint_limit_violation"] & ~resetting
        truncated = (self._k >= self._limit) & ~terminated & ~resetting
        rewards[resetting] = 0.0
        done = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            obs, info = self._reset_same_step(done, obs, info)
        else:
            self._needs_reset = done
        return obs, rewards, terminated, truncated, info

    def _reset_same_step(self, done: np.ndarray, obs: np.ndarray, info: dict):
        final_obs = np.full(self.num_envs, None, dtype=object)
        idx = np.flatnonzero(done)
        for i in idx:
            final_obs[i] = obs[i].copy()
        final_info = {key: value.copy() for key, value in info.items()}
        for key in _INFO_KEYS:
            final_info[f"_{key}"] = done.copy()
        for i in idx:
            self._reset_env(int(i))
        new_obs, new_info, _ = self._observe(np.zeros(self.num_envs, dtype=np.int64))
        obs[idx] = new_obs[idx]
        for key in _INFO_KEYS:
            info[key][idx] = new_info[key][idx]
        info.update(final_obs=final_obs, _final_obs=done, final_info=final_info, _final_info=done.copy())
        return obs, info

    def _observe(self, clipped: np.ndarray):
        k, slot, n_steps = self._k, self._slot, self._n_steps
        nxt = np.minimum(k + 1, n_steps)
        bank = self._bank
        obs, pos_err, ori_err, _ = tracking.observe(
            self._q,
            self._qd,
            (bank.p[slot, k], bank.Q[slot, k], bank.twist[slot, k]),
            (bank.p[slot, nxt], bank.Q[slot, nxt]),
            k / n_steps,
            self._dh,
        )
        limit = tracking.joint_limit_violation(self._q, self._q_min, self._q_max)
        info = {
            "time": k * self.dt,
            "position_error": pos_err,
            "orientation_error": ori_err,
            "action_clipped": clipped,
            "joint_limit_violation": limit,
            "is_success": tracking.success(
                pos_err, ori_err, self.success_position_threshold, self.success_orientation_threshold
            ),
        }
        every = np.ones(self.num_envs, dtype=bool)
        info.update({f"_{key}": every for key in _INFO_KEYS})
        return obs, info, (pos_err, ori_err)

    # ---------------------------------------------------------------------------------------------- misc

    @property
    def episode_steps(self) -> np.ndarray:
        """Length [control steps] of each env's current episode, (N,) (a copy)."""
        return self._n_steps.copy()

    @property
    def table_bytes(self) -> int:
        """Memory held by the reference tables [bytes]."""
        return self._bank.nbytes

    def render(self):
        """An (H, W, 3) uint8 frame of the first env with its reference, in ``rgb_array`` mode."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to gym.make_vec")
            return None
        from ur3_gym.sim import make_sim

        if self._renderer is None:
            self._renderer = make_sim("kinematic", spec=self.robot, time_step=self.dt, substeps=1)
        slot, k, n = self._slot[0], self._k[0], self._n_steps[0]
        self._renderer.reset(self._q[0], self._qd[0])
        if not self._path_drawn:  # beads stay in the scene: draw the path once
            self._renderer.show_reference(path=self._bank.p[slot, : n + 1 : max(1, n // 100)])
            self._path_drawn = True
        self._renderer.show_reference(target=self._bank.p[slot, min(k, n)])
        return self._renderer.render(*self.render_size)

    def close_extras(self, **kwargs) -> None:
        """Close the renderer's simulator, if one was opened."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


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

