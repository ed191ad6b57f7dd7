"""Training-only transforms of what a learned policy sees, outputs and is rewarded with; the env never changes.

The design behind it: ``docs/design.md``, section ``ur3_gym.policies.io``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ur3_gym.env.observation import (
    OBS_SIZE,
    PREVIEW_POSE_SIZE,
    episode_starts,
    obs_slice,
    observation_size,
    training_scale,
)
from ur3_gym.policies.inference import deterministic_actor
from ur3_gym.policies.metadata import IO_ATTRIBUTE  # the attribute a model saves its PolicyIO in; re-exported

__all__ = [
    "COMMAND_SIZE",
    "FEATURES",
    "INTEGRAL_SCALE",
    "INTEGRAL_TIME_CONSTANT",
    "IO_ATTRIBUTE",
    "ErrorIntegral",
    "History",
    "PolicyIO",
    "PolicyInputs",
    "RewardSpec",
    "TrainedPolicy",
    "action_rate_penalty",
    "feature_vector",
    "heading_frame",
    "precision_reward",
    "rotate_quaternions_z",
    "rotate_vectors_z",
]

COMMAND_SIZE = 6  # one action, one command of the arm's six joints
FEATURES = ("heading", "sincos", "error_integral")
# Leaky integral: 1 s forgets a transient within an episode (line 16 s, circle 6 s) yet holds a bias long
# enough to integrate it; the leak also bounds the state (|I| <= tau max|e|), where a plain sum would wind up.
INTEGRAL_TIME_CONSTANT = 1.0  # s
# The error fields' training scale (0.01) times the time constant: the integral of an error enters the network
# at the size the error itself does. (1e-3, to make a 1 mm bias a feature of 1, gave features of ~100 in the
# first phase, where the errors are 10 cm, and stalled learning on the fixed line: 27 mm instead of 0.8 mm
# after 300 k steps.)
INTEGRAL_SCALE = 0.01 * INTEGRAL_TIME_CONSTANT

_Q = obs_slice("q")
_ERRORS = slice(obs_slice("position_error").start, obs_slice("orientation_error").stop)
_VECTOR_FIELDS = ("position", "desired_position", "desired_linear_velocity", "desired_angular_velocity",
                  "position_error", "orientation_error")  # fmt: skip
_QUATERNION_FIELDS = ("quaternion", "desired_quaternion")


def _check_action_scale(value) -> tuple[float, ...] | None:
    if value is None:
        return None
    values = [value] * 6 if isinstance(value, (int, float)) and not isinstance(value, bool) else value
    if not isinstance(values, (list, tuple)) or len(values) != 6:
        raise ValueError(f"action_scale: expected a number or 6 numbers (one per joint), got {value!r}")
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v <= 1):
            raise ValueError(f"action_scale: expected numbers in (0, 1], got {value!r}")
        out.append(float(v))
    return tuple(out)


@dataclass(frozen=True)
class PolicyIO:
    """What a model observes and how its action reaches the env, beyond the env's own spaces.

    Attributes:
        preview_steps: The env option ``preview_steps`` the model was trained with (its observation has
            39 + 7 k entries).
        features: Feature transforms (a subset of ``FEATURES``, in that order); empty: the raw observation.
        action_scale: Per-joint factor of the model's action (the env gets ``scale * clip(a, -1, 1)``), or None.
        control_period: The env's control period [s] (the error integral's dt).
        history: Steps of inputs the network reads: the current one and the ``history - 1`` before it (memory;
            1: the current one alone).
        command_history: The model's own last actions it reads beside them (its memory of the commands in
            flight; in its own units, before the action scale), newest last.
    """

    preview_steps: int = 0
    features: tuple[str, ...] = ()
    action_scale: tuple[float, ...] | None = None
    control_period: float = 0.04
    history: int = 1
    command_history: int = 0

    def __post_init__(self) -> None:
        """Check every field; keep the features in ``FEATURES`` order."""
        if isinstance(self.preview_steps, bool) or not isinstance(self.preview_steps, int) or self.preview_steps < 0:
            raise ValueError(f"preview_steps: expected an integer >= 0, got {self.preview_steps!r}")
        features = list(self.features or ())
        for name in features:
            if name not in FEATURES:
                raise ValueError(f"features: {name!r} is none of {list(FEATURES)}")
        if len(set(features)) != len(features):
            raise ValueError(f"features: {features} names a feature twice")
        object.__setattr__(self, "features", tuple(f for f in FEATURES if f in features))
        object.__setattr__(self, "action_scale", _check_action_scale(self.action_scale))
        if not (math.isfinite(self.control_period) and self.control_period > 0):
            raise ValueError(f"control_period: expected a number > 0, got {self.control_period!r}")
        object.__setattr__(self, "control_period", float(self.control_period))
        for name, low in (("history", 1), ("command_history", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
            object.__setattr__(self, name, int(value))

    @property
    def memory(self) -> bool:
        """Whether the network reads past inputs or past actions (``history``, ``command_history``)."""
        return self.history > 1 or self.command_history > 0

    @property
    def step_size(self) -> int:
        """Length of one step's input: the features of one observation (or the scaled observation)."""
        if not self.features:
            return self.observation_size
        return self.observation_size + 12 * ("sincos" in self.features) + 6 * ("error_integral" in self.features)

    @property
    def observation_size(self) -> int:
        """Length of the env's observation the model reads (39 + 7 k)."""
        return observation_size(self.preview_steps)

    @property
    def feature_size(self) -> int:
        """Length of what the model's network receives."""
        return self.history * self.step_size + COMMAND_SIZE * self.command_history

    @property
    def transforms(self) -> bool:
        """Whether the network reads something else than the env's raw observation (features or memory)."""
        return bool(self.features) or self.memory

    @property
    def integrates(self) -> bool:
        """Whether the features hold the leaky error integral (``ErrorIntegral``)."""
        return "error_integral" in self.features

    @property
    def stateful(self) -> bool:
        """Whether the inputs keep a state across steps (the error integral, the memory)."""
        return "error_integral" in self.features or self.memory

    @property
    def wraps(self) -> bool:
        """Whether the model needs ``TrainedPolicy`` around it (features, memory or an action scale)."""
        return self.transforms or self.action_scale is not None

    def as_dict(self) -> dict:
        """The JSON dict saved with the model."""
        return {"preview_steps": self.preview_steps, "features": list(self.features),
                "action_scale": None if self.action_scale is None else list(self.action_scale),
                "control_period": self.control_period, "history": self.history,
                "command_history": self.command_history}  # fmt: skip

    @classmethod
    def from_dict(cls, data) -> PolicyIO:
        """The PolicyIO saved with a model (one saved before memory existed reads none); ValueError otherwise."""
        keys = {"preview_steps", "features", "action_scale", "control_period", "history", "command_history"}
        if not isinstance(data, dict) or not set(data) <= keys:
            raise ValueError(f"policy io: expected a dict with keys among {sorted(keys)}, got {data!r}")
        return cls(int(data.get("preview_steps", 0)), tuple(data.get("features") or ()), data.get("action_scale"),
                   float(data.get("control_period", 0.04)), int(data.get("history", 1)),
                   int(data.get("command_history", 0)))  # fmt: skip


def rotate_vectors_z(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Vectors (n, ..., 3) turned about z by ``angle`` (n,) [rad]: ``Rz(angle) v``."""
    c = np.cos(angle).reshape(-1, *([1] * (v.ndim - 2)))
    s = np.sin(angle).reshape(c.shape)
    x, y = v[..., 0], v[..., 1]
    return np.stack([c * x - s * y, s * x + c * y, v[..., 2]], axis=-1)


def rotate_quaternions_z(Q: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions (n, ..., 4) ``(w, x, y, z)`` of the rotations ``Rz(angle) R``, with w >= 0 as the env's."""
    c = np.cos(0.5 * angle).reshape(-1, *([1] * (Q.ndim - 2)))
    s = np.sin(0.5 * angle).reshape(c.shape)
    w, x, y, z = Q[..., 0], Q[..., 1], Q[..., 2], Q[..., 3]
    out = np.stack([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w], axis=-1)  # Qz(angle) * Q
    return np.where(out[..., :1] < 0.0, -out, out)


def heading_frame(obs: np.ndarray) -> np.ndarray:
    """Observations (n, 39 + 7 k) with every Cartesian field expressed in the base frame turned by q1.

    The vectors and quaternions are turned by Rz(-q1); joints, joint speeds and the phase are unchanged.
    """
    out = np.array(obs, dtype=np.float64)
    angle = -out[:, _Q][:, 0]
    for name in _VECTOR_FIELDS:
        sl = obs_slice(name)
        out[:, sl] = rotate_vectors_z(out[:, sl], angle)
    for name in _QUATERNION_FIELDS:
        sl = obs_slice(name)
        out[:, sl] = rotate_quaternions_z(out[:, sl], angle)
    k = (out.shape[1] - OBS_SIZE) // PREVIEW_POSE_SIZE
    if k:
        preview = out[:, OBS_SIZE:].reshape(len(out), k, PREVIEW_POSE_SIZE)
        preview[..., :3] = rotate_vectors_z(preview[..., :3], angle)
        preview[..., 3:] = rotate_quaternions_z(preview[..., 3:], angle)
        out[:, OBS_SIZE:] = preview.reshape(len(out), -1)
    return out


class ErrorIntegral:
    """The leaky error integral of a batch of episodes (``I_0 = dt e_0``, ``I_t = lam I_(t-1) + dt e_t``).

    Args:
        control_period: dt [s].
        time_constant: tau [s] of the leak (``lam = exp(-dt / tau)``).
    """

    def __init__(self, control_period: float, time_constant: float = INTEGRAL_TIME_CONSTANT) -> None:
        self.dt = float(control_period)
        self.decay = math.exp(-self.dt / time_constant)
        self.value: np.ndarray | None = None  # (n, 6): position error then orientation error, base frame

    def start(self, obs: np.ndarray, rows=None) -> None:
        """Begin the episodes of ``rows`` (default all) at their first observations ``obs`` (n, 39 + 7 k)."""
        obs = np.asarray(obs, dtype=np.float64)
        if self.value is None or len(self.value) != len(obs):
            self.value = np.zeros((len(obs), 6))
            rows = None
        rows = slice(None) if rows is None else rows
        self.value[rows] = self.dt * obs[rows, _ERRORS]

    def advance(self, obs: np.ndarray) -> None:
        """One step of every episode: fold in the errors of the observations ``obs`` (n, 39 + 7 k)."""
        if self.value is None or len(self.value) != len(obs):
            raise RuntimeError("ErrorIntegral.advance() before start() on a batch of this size")
        self.value = self.decay * self.value + self.dt * np.asarray(obs, dtype=np.float64)[:, _ERRORS]


def feature_vector(obs: np.ndarray, io: PolicyIO, integral: np.ndarray | None = None) -> np.ndarray:
    """One step's network input (n, ``io.step_size``) float32 of env observations (n, 39 + 7 k).

    The raw observation without features; with memory and no features, the observation over its training
    scale (the steps ``History`` stacks reach the network at similar sizes). ``History`` adds the past.

    Args:
        obs: The env's observations.
        io: The features.
        integral: The error integral (n, 6) in the base frame, with ``error_integral``.

    Raises:
        ValueError: Observations of another length than ``io`` reads, or no integral where one is needed.
    """
    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim != 2 or obs.shape[1] != io.observation_size:
        raise ValueError(
            f"observation: expected (n, {io.observation_size}) (preview_steps={io.preview_steps}), got {obs.shape}"
        )
    if not io.features:
        return (obs / training_scale(io.preview_steps) if io.memory else obs).astype(np.float32)
    x = heading_frame(obs) if "heading" in io.features else obs
    parts = [x / training_scale(io.preview_steps).astype(np.float64)]
    if "sincos" in io.features:
        q = obs[:, _Q]
        parts += [np.sin(q), np.cos(q)]
    if "error_integral" in io.features:
        if integral is None:
            raise ValueError("feature_vector: the error_integral feature needs the integral (n, 6)")
        integral = np.asarray(integral, dtype=np.float64)
        if "heading" in io.features:
            angle = -obs[:, _Q][:, 0]
            integral = np.concatenate([rotate_vectors_z(integral[:, :3], angle),
                                       rotate_vectors_z(integral[:, 3:], angle)], axis=1)  # fmt: skip
        parts.append(integral / INTEGRAL_SCALE)
    return np.concatenate(parts, axis=1).astype(np.float32)


class History:
    """Each batch row's memory: its last ``frames`` inputs and its last ``commands`` actions, newest last.

    A row of ``push``'s output is (frames * width + commands * 6,), the inputs first. A row that starts an
    episode forgets its past: its first input repeated, no command (zeros). ``record`` the actions after each
    step, so that the next ``push`` holds them.

    Args:
        frames: Inputs (>= 1).
        commands: Past actions (>= 0).
        width: Entries of one input (an env observation's 39, or a policy's step features).
    """

    def __init__(self, frames: int, commands: int = 0, width: int = OBS_SIZE) -> None:
        self.frames, self.commands, self.width = int(frames), int(commands), int(width)
        self._frames: np.ndarray | None = None
        self._commands: np.ndarray | None = None

    @property
    def size(self) -> int:
        """Entries of one row of ``push``'s output."""
        return self.frames * self.width + self.commands * COMMAND_SIZE

    def push(self, rows: np.ndarray, starts=None) -> np.ndarray:
        """Add the batch's inputs (n, width); the rows' memories (n, ``size``) float32.

        Rows where ``starts`` (n,) is true begin an episode; every row does on the first call or when the
        batch size changes.
        """
        rows = np.asarray(rows, dtype=np.float32).reshape(-1, self.width)
        if self.frames == 1 and self.commands == 0:
            return rows
        n = len(rows)
        if self._frames is None or len(self._frames) != n:
            self._frames = np.repeat(rows[:, None], self.frames, axis=1)
            self._commands = np.zeros((n, self.commands, COMMAND_SIZE), dtype=np.float32)
        else:
            start = np.zeros(n, dtype=bool) if starts is None else np.asarray(starts, dtype=bool).reshape(n)
            # Shifted in place (numpy copies overlapping slices safely): np.roll would allocate a new array a step.
            self._frames[:, :-1] = self._frames[:, 1:]
            self._frames[:, -1] = rows
            if start.any():
                self._frames[start] = rows[start, None]
                self._commands[start] = 0.0
        return self.memory()

    def memory(self) -> np.ndarray:
        """The rows' memories (n, ``size``) as the last ``push`` left them (with the actions recorded since)."""
        n = len(self._frames)
        return np.concatenate([self._frames.reshape(n, -1), self._commands.reshape(n, -1)], axis=1)

    def peek(self, i: int, row: np.ndarray) -> np.ndarray:
        """Row i's memory (``size``,) were ``row`` (width,) pushed into it, without pushing it (a terminal input)."""
        if self.frames == 1 and self.commands == 0:
            return np.asarray(row, dtype=np.float32).reshape(self.width)
        frames = np.concatenate([self._frames[i, 1:], np.asarray(row, dtype=np.float32).reshape(1, self.width)])
        return np.concatenate([frames.reshape(-1), self._commands[i].reshape(-1)])

    def record(self, actions: np.ndarray) -> None:
        """The actions (n, 6) of this step (clipped to [-1, 1]): the newest command of each row."""
        if self.commands == 0 or self._commands is None:
            return
        actions = np.clip(np.asarray(actions, dtype=np.float32).reshape(len(self._commands), COMMAND_SIZE), -1, 1)
        self._commands[:, :-1] = self._commands[:, 1:]
        self._commands[:, -1] = actions


class PolicyInputs:
    """What a model of ``io`` reads, for a batch of episodes, step by step: features, error integral and memory.

    One state for training (``training.vec.FeatureVecEnv``) and for scoring (``TrainedPolicy``), so the two build
    the same inputs: ``start`` at every row's first observation, ``advance`` once per step (rows that begin a
    new episode there start afresh), ``terminal`` for an ended episode's last observation (before ``advance``),
    ``record`` the model's actions after each step.

    Args:
        io: The model's PolicyIO.
    """

    def __init__(self, io: PolicyIO) -> None:
        self.io = io
        self.integral = ErrorIntegral(io.control_period) if io.integrates else None
        self.history = History(io.history, io.command_history, io.step_size) if io.memory else None

    def _inputs(self, obs: np.ndarray, starts: np.ndarray) -> np.ndarray:
        step = feature_vector(obs, self.io, None if self.integral is None else self.integral.value)
        return step if self.history is None else self.history.push(step, starts)

    def start(self, obs: np.ndarray) -> np.ndarray:
        """Every row begins an episode at ``obs`` (n, 39 + 7 k); the inputs (n, ``io.feature_size``)."""
        if self.integral is not None:
            self.integral.start(obs)
        return self._inputs(obs, np.ones(len(obs), dtype=bool))

    def advance(self, obs: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """One step of every row to ``obs``; rows where ``starts`` (n,) begin a new episode there. The inputs."""
        if self.integral is not None:
            self.integral.advance(obs)
            if starts.any():
                self.integral.start(obs, np.flatnonzero(starts))
        return self._inputs(obs, starts)

    def terminal(self, i: int, obs: np.ndarray) -> np.ndarray:
        """Row i's inputs (``io.feature_size``,) at its ended episode's last observation ``obs`` (39 + 7 k,)."""
        obs = np.asarray(obs, dtype=np.float64)[None]
        last = None
        if self.integral is not None:  # the ended episode's integral, one more step: on its last observation
            last = self.integral.decay * self.integral.value[i : i + 1] + self.integral.dt * obs[:, _ERRORS]
        step = feature_vector(obs, self.io, last)[0]
        return step if self.history is None else self.history.peek(i, step)

    def record(self, actions: np.ndarray) -> None:
        """The model's actions (n, 6) of this step, in its own units: its memory's newest commands."""
        if self.history is not None:
            self.history.record(actions)


class TrainedPolicy:
    """A model and its ``PolicyIO`` as one policy on the env's observations, with SB3's ``predict``.

    ``predict`` turns the observations into the model's features (keeping the error integral of each batch
    row: a row restarts where ``episode_start`` is true, and every row on the first call or when the batch
    size changes), asks the model, and scales its action. Call it once per control step with
    ``episode_start`` (``evaluation.run_episode`` and the batched rollouts do).

    Args:
        model: An SB3 model trained on the features (or anything with ``predict``).
        io: Its PolicyIO.
    """

    def __init__(self, model, io: PolicyIO) -> None:
        self.model = model
        self.io = io
        self._actor = deterministic_actor(model)  # predict's actions without its per-call upkeep
        self._inputs = PolicyInputs(io)
        self._batch: int | None = None

    def features(self, obs: np.ndarray, episode_start=None) -> np.ndarray:
        """The inputs (n, d) of a batch of observations (n, 39 + 7 k), advancing the integral and memory one step."""
        if self._batch != len(obs):  # the first call, or another batch size: every row starts
            self._batch = len(obs)
            return self._inputs.start(obs)
        return self._inputs.advance(obs, episode_starts(obs, episode_start))

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The action(s) for an observation (39 + 7 k,) or a batch (n, 39 + 7 k); ``(action, state)``."""
        obs = np.asarray(observation, dtype=np.float64)
        batch = obs.reshape(-1, obs.shape[-1])
        feats = self.features(batch, episode_start)
        action, state = self._actor.predict(feats, state=state, episode_start=episode_start,
                                            deterministic=deterministic)  # fmt: skip
        action = np.asarray(action, dtype=np.float32).reshape(len(batch), -1)
        self._inputs.record(action)  # the model's own action, before the scale: what it remembers
        if self.io.action_scale is not None:
            action = (np.asarray(self.io.action_scale, dtype=np.float32) * np.clip(action, -1.0, 1.0))
        return (action if obs.ndim == 2 else action[0]), state

    def __repr__(self) -> str:
        return f"TrainedPolicy({self.io})"


@dataclass(frozen=True)
class RewardSpec:
    """The training reward's terms beside the env's own reward (multiplied by the run's ``reward_scale``).

    Attributes:
        tanh_sigmas: The sigmas [m] of the precision terms ``1 - tanh(|e_p| / sigma)``.
        tanh_weight: Weight w of their sum.
        action_rate: Weight c of ``||a_t - a_(t-1)||^2`` (the action in the env's units, before a residual's
            base is added: a pure agent's whole action, a residual agent's ``scale * a``).
        residual_size: Weight of ``||scale * a||^2`` of a residual agent's action (ignored without a residual).
    """

    tanh_sigmas: tuple[float, ...] = field(default=())
    tanh_weight: float = 1.0
    action_rate: float = 0.0
    residual_size: float = 0.0

    def __post_init__(self) -> None:
        """Check the values."""
        sigmas = tuple(self.tanh_sigmas or ())
        for s in sigmas:
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not (math.isfinite(s) and s > 0):
                raise ValueError(f"training_reward.tanh_sigmas: expected numbers > 0 [m], got {list(sigmas)}")
        object.__setattr__(self, "tanh_sigmas", tuple(float(s) for s in sigmas))
        for name in ("tanh_weight", "action_rate", "residual_size"):
            value = getattr(self, name)
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and value >= 0):
                raise ValueError(f"training_reward.{name}: expected a number >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))

    @classmethod
    def from_config(cls, data) -> RewardSpec:
        """From the run key ``training_reward`` (a mapping of the attributes)."""
        allowed = ("tanh_sigmas", "tanh_weight", "action_rate", "residual_size")
        if not isinstance(data, dict) or not set(data) <= set(allowed):
            raise ValueError(f"training_reward: expected a mapping with keys among {list(allowed)}, got {data!r}")
        return cls(**{k: tuple(v) if k == "tanh_sigmas" else v for k, v in data.items()})

    @property
    def active(self) -> bool:
        """Whether any term is on."""
        return bool(self.tanh_sigmas and self.tanh_weight) or self.action_rate > 0 or self.residual_size > 0


def precision_reward(position_error, sigmas) -> np.ndarray:
    """``sum over sigma of (1 - tanh(|e_p| / sigma))`` for errors ``position_error`` [m] (n,)."""
    e = np.abs(np.asarray(position_error, dtype=np.float64))[:, None]
    return np.sum(1.0 - np.tanh(e / np.asarray(sigmas, dtype=np.float64)[None, :]), axis=1)


def action_rate_penalty(action, previous, has_previous) -> np.ndarray:
    """``||a_t - a_(t-1)||^2`` per env (n,), 0 where ``has_previous`` is false (an episode's first step)."""
    diff = np.asarray(action, dtype=np.float64) - np.asarray(previous, dtype=np.float64)
    return np.where(np.asarray(has_previous, dtype=bool), np.sum(diff * diff, axis=1), 0.0)
