"""The one place that creates the training VecEnv."""

from __future__ import annotations

import importlib

import gymnasium as gym
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper

from ur3_gym.cliutil import import_pybullet_quietly

__all__ = ["VEC_KINDS", "check_vec", "default_vec", "make_training_vec_env"]

VEC_KINDS = ("native", "subproc", "dummy")


class _ScaleReward:
    """``wrapper_class`` of ``make_vec_env``: the training reward multiplied by ``scale`` (picklable)."""

    def __init__(self, scale: float) -> None:
        self.scale = scale

    def __call__(self, env: gym.Env) -> gym.Env:
        scale = self.scale
        return gym.wrappers.TransformReward(env, lambda r: scale * r) if scale != 1.0 else env


class _MakeEnv:
    """Env factory for ``make_vec_env`` that imports PyBullet quietly first (in SubprocVecEnv workers too)."""

    def __init__(self, env_id: str) -> None:
        self.env_id = env_id

    def __call__(self, **kwargs) -> gym.Env:
        import_pybullet_quietly()
        return gym.make(self.env_id, **kwargs)


class _ScaleVecReward(VecEnvWrapper):
    def __init__(self, venv: VecEnv, scale: float) -> None:
        super().__init__(venv)
        self.scale = scale

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards * self.scale, dones, infos


def _native_maker():
    try:
        vector = importlib.import_module("ur3_gym.vector")
    except ImportError:
        vector = None
    return getattr(vector, "make_sb3_vec_env", None)


def default_vec(env_kwargs: dict, n_envs: int | None = None) -> str:
    """The vectorisation when none is asked for.

    The native batched env for the kinematic backend; subprocess envs for PyBullet when ``n_envs > 1``
    (one process each); otherwise the one env in this process.
    """
    if env_kwargs.get("sim", "pybullet") == "kinematic":
        return "native"
    return "subproc" if (n_envs or 1) > 1 else "dummy"


def check_vec(vec: str | None, env_kwargs: dict) -> None:
    """Raise ValueError unless ``make_training_vec_env`` can build ``vec`` for ``env_kwargs`` (checked first)."""
    if vec is not None and vec not in VEC_KINDS:
        raise ValueError(f"vec {vec!r}: expected one of {list(VEC_KINDS)}")
    if vec != "native":
        return
    if _native_maker() is None:
        raise ValueError(
            "--vec native: not available yet (ur3_gym.vector has no make_sb3_vec_env); use --vec dummy or subproc"
        )
    if env_kwargs.get("sim", "pybullet") != "kinematic":  # the env's default backend is PyBullet
        raise ValueError(
            "--vec native: the native vector env steps the kinematic backend only (add --sim kinematic); "
            "for PyBullet use --vec subproc"
        )


def make_training_vec_env(
    env_id: str,
    n_envs: int,
    seed: int,
    env_kwargs: dict | None = None,
    vec: str | None = None,
    reward_scale: float = 1.0,
) -> VecEnv:
    """The VecEnv that training steps: ``n_envs`` copies of ``env_id``, sub-env i seeded ``seed + i``.

    Args:
        env_id: Registered environment id.
        n_envs: Number of environments.
        seed: Seed of the first environment.
        env_kwargs: ``gym.make`` keyword arguments.
        vec: "dummy" (``DummyVecEnv``: the environments stepped in turn in this process), "subproc"
            (``SubprocVecEnv``: one process each), "native" (``ur3_gym.vector.make_sb3_vec_env``: one batched
            environment of the kinematic backend, which fills ``info["episode"]`` and the tracking ``info`` keys
            itself), or None: "dummy", today's behaviour (the shipped budgets run two trainings side by side
            on 2 cores, where worker processes only add overhead).
        reward_scale: Factor of the training reward (the Monitor statistics keep the env's own reward).

    Returns:
        An SB3 ``VecEnv`` (with per-env Monitor statistics for "dummy" and "subproc").

    Raises:
        ValueError: Unknown ``vec``; "native" for the PyBullet backend, or while ``ur3_gym.vector`` does not
            provide it.
    """
    env_kwargs = dict(env_kwargs or {})
    check_vec(vec, env_kwargs)
    vec = vec or "dummy"
    if vec == "native":
        venv = _native_maker()(env_id, n_envs, seed, **env_kwargs)
        return _ScaleVecReward(venv, reward_scale) if reward_scale != 1.0 else venv
    return make_vec_env(
        _MakeEnv(env_id),
        n_envs=n_envs,
        seed=seed,
        env_kwargs=env_kwargs,
        wrapper_class=_ScaleReward(reward_scale),
        vec_env_cls=SubprocVecEnv if vec == "subproc" else DummyVecEnv,
    )
