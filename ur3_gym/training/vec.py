"""The one place that creates the training VecEnv."""

from __future__ import annotations

import gymnasium as gym
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper

from ur3_gym.names import resolved_env_kwargs
from ur3_gym.quiet import import_pybullet_quietly
from ur3_gym.residual import ResidualSpec, base_actions, combine, make_base
from ur3_gym.robots import get_robot
from ur3_gym.sb3 import make_sb3_vec_env

__all__ = ["VEC_KINDS", "ResidualVecEnv", "check_vec", "default_vec", "make_training_vec_env"]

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


class ResidualVecEnv(VecEnvWrapper):
    """A VecEnv whose actions are residuals on a base controller (``ur3_gym.residual``), for any VecEnv kind.

    The base controller's actions are computed from the last observations of all envs at once
    (``residual.base_actions``: batched Jacobians for the CLIK laws), and the envs receive
    ``clip(base + scale * action, -1, 1)``. After an automatic reset the last observation is the new
    episode's first, so the base acts on the right state.

    Args:
        venv: The VecEnv of tracking envs (dummy, subproc or native).
        spec: Base spec and scale.
        robot: Robot model of the envs.
        control_period: Their control period [s].
    """

    def __init__(self, venv: VecEnv, spec: ResidualSpec, robot, control_period: float) -> None:
        super().__init__(venv)
        self.residual = spec
        self.base = make_base(spec, robot, control_period)
        self._obs = None

    def reset(self):
        """Reset every env; remember the observations."""
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions) -> None:
        """Send ``clip(base(obs) + scale * actions, -1, 1)`` to the envs."""
        if self._obs is None:
            raise RuntimeError("step_async() called before reset(): call reset() first")
        self.venv.step_async(combine(base_actions(self.base, self._obs), actions, self.residual.scale))

    def step_wait(self):
        """Step the envs; remember the observations."""
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rewards, dones, infos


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
    if vec == "native" and env_kwargs.get("sim", "pybullet") != "kinematic":  # the env's default backend is PyBullet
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
    residual: ResidualSpec | None = None,
) -> VecEnv:
    """The VecEnv that training steps: ``n_envs`` copies of ``env_id``, sub-env i seeded ``seed + i``.

    Args:
        env_id: Registered environment id.
        n_envs: Number of environments.
        seed: Seed of the first environment.
        env_kwargs: ``gym.make`` keyword arguments.
        vec: "dummy" (``DummyVecEnv``: the environments stepped in turn in this process), "subproc"
            (``SubprocVecEnv``: one process each), "native" (``ur3_gym.sb3.make_sb3_vec_env``: one batched
            environment of the kinematic backend, which fills ``info["episode"]`` and the tracking ``info`` keys
            itself), or None: "dummy", today's behaviour (the shipped budgets run two trainings side by side
            on 2 cores, where worker processes only add overhead).
        reward_scale: Factor of the training reward (the Monitor statistics keep the env's own reward).
        residual: Make the agent's actions residuals on this base controller (``ResidualVecEnv``).

    Returns:
        An SB3 ``VecEnv`` (with per-env Monitor statistics for "dummy" and "subproc").

    Raises:
        ValueError: Unknown ``vec``, or "native" for the PyBullet backend.
    """
    env_kwargs = dict(env_kwargs or {})
    check_vec(vec, env_kwargs)
    venv = _make_vec(env_id, n_envs, seed, env_kwargs, vec or "dummy", reward_scale)
    if residual is None:
        return venv
    resolved = resolved_env_kwargs(env_id, env_kwargs)
    return ResidualVecEnv(venv, residual, get_robot(resolved["robot"]), 1.0 / float(resolved["control_freq"]))


def _make_vec(env_id: str, n_envs: int, seed: int, env_kwargs: dict, vec: str, reward_scale: float) -> VecEnv:
    if vec == "native":
        venv = make_sb3_vec_env(env_id, n_envs, seed, **env_kwargs)
        return _ScaleVecReward(venv, reward_scale) if reward_scale != 1.0 else venv
    return make_vec_env(
        _MakeEnv(env_id),
        n_envs=n_envs,
        seed=seed,
        env_kwargs=env_kwargs,
        wrapper_class=_ScaleReward(reward_scale),
        vec_env_cls=SubprocVecEnv if vec == "subproc" else DummyVecEnv,
    )
