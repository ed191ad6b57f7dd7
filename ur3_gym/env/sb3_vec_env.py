"""Stable-baselines3 adapter for the native vector env: ``TrackingVectorEnv`` as an SB3 ``VecEnv``.

SB3 resets a finished env in the same step and expects, in that env's info, the observation it ended on
(``terminal_observation``), whether it was cut by the time limit (``TimeLimit.truncated``, for bootstrapping)
and, as ``Monitor`` would add, the episode statistics (``episode``: return ``r``, length ``l``, time ``t``).
This adapter runs the vector env in ``SAME_STEP`` autoreset mode and writes those keys, so no ``Monitor`` or
``VecMonitor`` is needed (Isaac Lab's and ManiSkill's SB3 wrappers do the same for their batched envs).
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from ur3_gym.env.vector import TrackingVectorEnv
from ur3_gym.sim import BATCHED_BACKEND

__all__ = ["SB3VecEnv", "make_sb3_vec_env"]


class SB3VecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a native ``TrackingVectorEnv`` (which must autoreset in ``SAME_STEP`` mode).

    Every step's infos carry ``position_error`` and ``orientation_error`` (as the single env's do); a finished
    env's info also carries ``terminal_observation``, ``TimeLimit.truncated``, ``is_success`` and ``episode``.

    Args:
        venv: The vector env.
        stagger: At each ``reset()``, truncate env i's first episode after a number of steps drawn uniformly
            from 1..n_steps (from the seed's generator), so that the envs run out of phase: without it, every
            env of a fixed reference is at the same instant of it and each rollout holds the same few steps
            of the trajectory (PPO then forgets the rest). The truncation bootstraps (``TimeLimit.truncated``).
    """

    def __init__(self, venv: TrackingVectorEnv, stagger: bool = True) -> None:
        if venv.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"venv: expected autoreset_mode SAME_STEP, got {venv.autoreset_mode}")
        self.venv = venv
        self.stagger = bool(stagger)
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.render_mode = venv.render_mode
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.time()

    def reset(self) -> np.ndarray:
        """Reset every env (seeded by ``seed()`` if it was called: env i gets seed + i); the observations."""
        seeds = list(self._seeds) if any(s is not None for s in self._seeds) else None
        options = dict(self._options[0]) if self._options and self._options[0] else {}
        if self.stagger:
            rng = np.random.default_rng(None if seeds is None else seeds[0])
            options["first_episode_steps"] = rng.integers(1, self.venv.episode_steps + 1)
        obs, _ = self.venv.reset(seed=seeds, options=options)
        self._reset_seeds()
        self._reset_options()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions for ``step_wait``."""
        self._actions = actions

    def step_wait(self):
        """Step the batch; SB3's ``(obs, rewards, dones, infos)``."""
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        self._returns += rewards
        self._lengths += 1
        pos, ori = info["position_error"].tolist(), info["orientation_error"].tolist()
        infos = [{"position_error": p, "orientation_error": o} for p, o in zip(pos, ori, strict=True)]
        if dones.any():
            final = info["final_info"]
            elapsed = round(time.time() - self._t0, 6)
            for i in np.flatnonzero(dones):
                infos[i].update(
                    position_error=float(final["position_error"][i]),
                    orientation_error=float(final["orientation_error"][i]),
                    terminal_observation=info["final_obs"][i],
                    is_success=bool(final["is_success"][i]),
                    episode={"r": float(self._returns[i]), "l": int(self._lengths[i]), "t": elapsed},
                )
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            self._returns[dones] = 0.0
            self._lengths[dones] = 0
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        """Close the vector env."""
        self.venv.close()

    def render(self, mode: str | None = None):
        """A frame of the first env (``rgb_array``)."""
        return self.venv.render()

    def get_images(self):
        """Frames of the envs: only the first is rendered (the batch shares one renderer)."""
        return [self.venv.render()]

    def _indices_list(self, indices) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices=None) -> list:
        """The vector env's attribute, once per requested env (the envs share their settings)."""
        return [getattr(self.venv, attr_name)] * len(self._indices_list(indices))

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        """Set an attribute of the vector env (it applies to every env)."""
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        """Call a method of the vector env once per requested env."""
        return [getattr(self.venv, method_name)(*method_args, **method_kwargs) for _ in self._indices_list(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        """False for every env: the batch is not made of wrapped single envs."""
        return [False] * len(self._indices_list(indices))


def make_sb3_vec_env(
    env_id: str, n_envs: int, seed: int | None = None, stagger: bool = True, **env_kwargs
) -> SB3VecEnv:
    """A native vector env of ``env_id`` (kinematic backend) as an SB3 ``VecEnv``, seeded with seed + i.

    Args:
        env_id: A registered ur3_gym id.
        n_envs: Number of envs.
        seed: Seed of env 0 (env i gets seed + i) at the first reset; None for random seeds.
        stagger: Stagger the envs' first episodes (``SB3VecEnv``).
        **env_kwargs: The env's arguments (``sim`` must be "kinematic" if given).

    Returns:
        The SB3 vector env.
    """
    env_kwargs = {"sim": BATCHED_BACKEND, **env_kwargs}
    venv = gym.make_vec(
        env_id,
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        **env_kwargs,
    )
    vec = SB3VecEnv(venv.unwrapped if hasattr(venv, "unwrapped") else venv, stagger=stagger)
    if seed is not None:
        vec.seed(seed)
    return vec
