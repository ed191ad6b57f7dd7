"""The one place that creates the training VecEnv."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper

from ur3_gym.env.sb3_vec_env import make_sb3_vec_env
from ur3_gym.names import resolved_env_kwargs
from ur3_gym.policies.io import (
    PolicyInputs,
    PolicyIO,
    RewardSpec,
    action_rate_penalty,
    precision_reward,
)
from ur3_gym.policies.residual import ResidualSpec, combine, gate_factors, make_base
from ur3_gym.robots import get_robot
from ur3_gym.sim import backend_of

__all__ = [
    "VEC_KINDS",
    "ActionScaleVecEnv",
    "FeatureVecEnv",
    "ResidualVecEnv",
    "TrainingRewardVecEnv",
    "check_vec",
    "default_vec",
    "TrainingWrappers",
    "make_training_vec_env",
]


VEC_KINDS = ("native", "subproc", "dummy")


class _ScaleReward:
    """``wrapper_class`` of ``make_vec_env``: the training reward multiplied by ``scale`` (picklable)."""

    def __init__(self, scale: float) -> None:
        self.scale = scale

    def __call__(self, env: gym.Env) -> gym.Env:
        scale = self.scale
        return gym.wrappers.TransformReward(env, lambda r: scale * r) if scale != 1.0 else env


class _MakeEnv:
    """Env factory for ``make_vec_env`` that prepares the process for its backend first (SubprocVecEnv workers too)."""

    def __init__(self, env_id: str) -> None:
        self.env_id = env_id

    def __call__(self, **kwargs) -> gym.Env:
        backend_of(kwargs).prepare()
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
    """A VecEnv whose actions are residuals on a base controller (``ur3_gym.policies.residual``), for any VecEnv kind.

    The base controller's actions are computed from the last observations of all envs at once
    (its ``predict`` on the whole batch: the controllers' laws are batched), and the envs receive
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
        self.robot = get_robot(robot) if isinstance(robot, str) else robot
        self._obs = None

    def reset(self):
        """Reset every env; remember the observations."""
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions) -> None:
        """Send ``clip(base(obs) + scale * gate(obs) * actions, -1, 1)`` to the envs (gate 1 without one)."""
        if self._obs is None:
            raise RuntimeError("step_async() called before reset(): call reset() first")
        gate = gate_factors(self.residual, self.robot, self._obs)
        self.venv.step_async(combine(self.base.predict(self._obs)[0], actions, self.residual.scale, gate))

    def step_wait(self):
        """Step the envs; remember the observations."""
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rewards, dones, infos


class ActionScaleVecEnv(VecEnvWrapper):
    """The envs receive ``scale * clip(action, -1, 1)`` per joint: the policy's unit range covers ``scale``.

    Args:
        venv: The VecEnv.
        scale: (6,) factors in (0, 1].
    """

    def __init__(self, venv: VecEnv, scale) -> None:
        super().__init__(venv)
        self.scale = np.asarray(scale, dtype=np.float32)

    def reset(self):
        """Reset every env."""
        return self.venv.reset()

    def step_async(self, actions) -> None:
        """Send the scaled actions."""
        self.venv.step_async(self.scale * np.clip(np.asarray(actions, dtype=np.float32), -1.0, 1.0))

    def step_wait(self):
        """Step the envs."""
        return self.venv.step_wait()


class TrainingRewardVecEnv(VecEnvWrapper):
    """The training reward: the env's reward plus ``RewardSpec``'s terms, times the run's ``reward_scale``.

    The envs' own reward reaches this wrapper already multiplied by ``reward_scale`` (``_make_vec``); the
    terms are added at the same scale. The episode statistics (``info["episode"]``) keep the env's own return.

    Args:
        venv: The VecEnv (inside any ``ActionScaleVecEnv``: the actions seen here are the env's units).
        spec: The terms.
        reward_scale: The run's reward factor.
        agent_gain: The factor between this wrapper's actions and the env's (a residual agent's scale; 1
            for a pure agent): the penalties are on ``agent_gain * action``.
    """

    def __init__(self, venv: VecEnv, spec: RewardSpec, reward_scale: float = 1.0, agent_gain: float = 1.0) -> None:
        super().__init__(venv)
        self.spec = spec
        self.reward_scale = float(reward_scale)
        self.agent_gain = float(agent_gain)
        self._previous = np.zeros((self.num_envs, 6))
        self._has_previous = np.zeros(self.num_envs, dtype=bool)
        self._actions = np.zeros((self.num_envs, 6))

    def reset(self):
        """Reset every env; no previous action."""
        self._has_previous[:] = False
        return self.venv.reset()

    def step_async(self, actions) -> None:
        """Remember the actions (for the penalties) and send them unchanged."""
        self._actions = self.agent_gain * np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        self.venv.step_async(actions)

    def step_wait(self):
        """Step the envs; add the terms to the reward."""
        obs, rewards, dones, infos = self.venv.step_wait()
        extra = np.zeros(self.num_envs)
        if self.spec.tanh_sigmas and self.spec.tanh_weight:
            errors = np.array([info["position_error"] for info in infos])
            extra += self.spec.tanh_weight * precision_reward(errors, self.spec.tanh_sigmas)
        if self.spec.action_rate:
            extra -= self.spec.action_rate * action_rate_penalty(self._actions, self._previous, self._has_previous)
        if self.spec.residual_size:
            extra -= self.spec.residual_size * np.sum(self._actions**2, axis=1)
        self._previous = self._actions
        self._has_previous = ~np.asarray(dones, dtype=bool)  # the next step of an ended env is a new episode's first
        return obs, (rewards + self.reward_scale * extra).astype(np.float32), dones, infos


class FeatureVecEnv(VecEnvWrapper):
    """The agent observes its inputs (``PolicyIO``): the features of the envs' observations and its memory.

    The inputs are ``PolicyInputs``', as when the agent is scored (``TrainedPolicy``): each env's error
    integral and memory (past inputs and the agent's own past actions) start at every reset and are carried
    through each step; a terminal observation's inputs are computed with the ended episode's integral and memory.

    Args:
        venv: The VecEnv of raw observations (39 + 7 k).
        io: The inputs (``io.transforms``: features or memory).
    """

    def __init__(self, venv: VecEnv, io: PolicyIO) -> None:
        space = gym.spaces.Box(-np.inf, np.inf, (io.feature_size,), np.float32)
        super().__init__(venv, observation_space=space)
        if venv.observation_space.shape != (io.observation_size,):
            raise ValueError(f"FeatureVecEnv: expected observations of shape ({io.observation_size},) "
                             f"(preview_steps={io.preview_steps}), got {venv.observation_space.shape}")  # fmt: skip
        self.io = io
        self.inputs = PolicyInputs(io)

    def reset(self):
        """Reset every env; start every integral and memory."""
        return self.inputs.start(self.venv.reset())

    def step_async(self, actions) -> None:
        """Remember the agent's actions (its memory's commands) and send them unchanged."""
        self.inputs.record(actions)
        self.venv.step_async(actions)

    def step_wait(self):
        """Step the envs; their inputs, and the terminal observations' inputs in the infos."""
        obs, rewards, dones, infos = self.venv.step_wait()
        for i in np.flatnonzero(dones):
            terminal = infos[i].get("terminal_observation")
            if terminal is not None:
                infos[i]["terminal_observation"] = self.inputs.terminal(i, terminal)
        return self.inputs.advance(obs, np.asarray(dones, dtype=bool)), rewards, dones, infos


def default_vec(env_kwargs: dict, n_envs: int | None = None) -> str:
    """The vectorisation when none is asked for.

    The native batched env for the kinematic backend; subprocess envs for PyBullet when ``n_envs > 1``
    (one process each); otherwise the one env in this process.
    """
    if backend_of(env_kwargs).vector_mode == "native":
        return "native"
    return "subproc" if (n_envs or 1) > 1 else "dummy"


def check_vec(vec: str | None, env_kwargs: dict) -> None:
    """Raise ValueError unless ``make_training_vec_env`` can build ``vec`` for ``env_kwargs`` (checked first)."""
    if vec is not None and vec not in VEC_KINDS:
        raise ValueError(f"vec {vec!r}: expected one of {list(VEC_KINDS)}")
    if vec == "native" and not backend_of(env_kwargs).batched:
        raise ValueError(
            "--vec native: the native vector env steps the kinematic backend only (add --sim kinematic); "
            "for PyBullet use --vec subproc"
        )


@dataclasses.dataclass(frozen=True)
class TrainingWrappers:
    """What ``make_training_vec_env`` wraps the envs in: the residual's base, the reward's terms, the features.

    Attributes:
        reward_scale: Factor of the training reward (the Monitor statistics keep the env's own reward).
        residual: Make the agent's actions residuals on this base controller (``ResidualVecEnv``).
        io: The agent's features and action scale (``policies.io.PolicyIO``); None: the raw observation.
        reward: The training reward's terms (``policies.io.RewardSpec``); None: the env's reward alone.
    """

    reward_scale: float = 1.0
    residual: ResidualSpec | None = None
    io: PolicyIO | None = None
    reward: RewardSpec | None = None


def make_training_vec_env(env_id: str, n_envs: int, seed: int, env_kwargs: dict | None = None,
                          vec: str | None = None, wrappers: TrainingWrappers | None = None) -> VecEnv:  # fmt: skip
    """The VecEnv that training steps: ``n_envs`` copies of ``env_id``, sub-env i seeded ``seed + i``.

    The wrappers, from the envs outwards: the residual's base (``ResidualVecEnv``, on the raw observations),
    the training reward's terms (``TrainingRewardVecEnv``), the action scale (``ActionScaleVecEnv``) and the
    features (``FeatureVecEnv``). Return normalisation (``VecNormalize``) is the caller's, outermost.

    Args:
        env_id: Registered environment id.
        n_envs: Number of environments.
        seed: Seed of the first environment.
        env_kwargs: ``gym.make`` keyword arguments.
        vec: "dummy" (``DummyVecEnv``: the environments stepped in turn in this process), "subproc"
            (``SubprocVecEnv``: one process each), "native" (``ur3_gym.env.sb3_vec_env.make_sb3_vec_env``: one batched
            environment of the kinematic backend, which fills ``info["episode"]`` and the tracking ``info`` keys
            itself), or None: "dummy", today's behaviour (the shipped budgets run two trainings side by side
            on 2 cores, where worker processes only add overhead).
        wrappers: The residual, reward and feature wrappers (``TrainingWrappers``); None: the plain envs.

    Returns:
        An SB3 ``VecEnv`` (with per-env Monitor statistics for "dummy" and "subproc").

    Raises:
        ValueError: Unknown ``vec``, or "native" for the PyBullet backend.
    """
    env_kwargs = dict(env_kwargs or {})
    w = TrainingWrappers() if wrappers is None else wrappers
    reward_scale, residual, io, reward = w.reward_scale, w.residual, w.io, w.reward
    check_vec(vec, env_kwargs)
    venv = _make_vec(env_id, n_envs, seed, env_kwargs, vec or "dummy", reward_scale)
    if residual is not None:
        resolved = resolved_env_kwargs(env_id, env_kwargs)
        venv = ResidualVecEnv(venv, residual, get_robot(resolved["robot"]), 1.0 / float(resolved["control_freq"]))
    if reward is not None and reward.active:
        venv = TrainingRewardVecEnv(venv, reward, reward_scale, residual.scale if residual is not None else 1.0)
    if io is not None and io.action_scale is not None:
        venv = ActionScaleVecEnv(venv, io.action_scale)
    if io is not None and io.transforms:
        venv = FeatureVecEnv(venv, io)
    return venv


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
