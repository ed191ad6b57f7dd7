"""Imitation students as models: behaviour cloning and DAgger students on stable-baselines3's policy classes.

The design behind it: ``docs/design.md``, section ``ur3_gym.policies.students``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from ur3_gym.env.observation import episode_starts, obs_slice, observation_size, training_scale
from ur3_gym.policies.algorithms import ACTIVATIONS, activation_class
from ur3_gym.policies.inference import deterministic_actor
from ur3_gym.policies.io import History, PolicyIO
from ur3_gym.policies.metadata import IMITATION_KEY, IO_ATTRIBUTE

__all__ = [
    "ACTIVATIONS",
    "BC",
    "DAgger",
    "IMITATION_ATTRIBUTE",
    "Student",
    "StudentFeatures",
    "StudentPolicy",
    "input_scale",
    "make_student",
    "normalisation",
    "student_policy",
]

# The model attribute (saved in the zip's data) that marks a student and records how it was trained: its
# algorithm, expert, frame stack, command history. ``ur3_gym.policies.algorithms.saved_algorithm`` reads it
# without loading the model.
IMITATION_ATTRIBUTE = IMITATION_KEY
_Q = obs_slice("q")
_E = obs_slice("position_error")
_EO = obs_slice("orientation_error")


class StudentFeatures(BaseFeaturesExtractor):
    """``(obs - mean) / scale`` per entry, and the sines and cosines of every frame's joints.

    The constants are fixed at construction and saved as buffers. The joints enter a second time as
    ``sin q, cos q``: the kinematics (and so every expert's law) is a polynomial in them, which an MLP fits far
    more precisely than the same function of the angles.

    Args:
        observation_space: The student's observation space: (frame_stack * (39 + 7 k) + commands * 6,), k the
            previewed poses of each frame.
        mean: Per-entry offsets (``normalisation``); default 0.
        scale: Per-entry scales; default the observation's training scale, tiled over the frames (1 for the
            commands, already in [-1, 1]).
        trig: Append ``sin q, cos q`` of each frame (12 features a frame).
        commands: Past actions at the end of the input (``History``).
        preview_steps: The env option ``preview_steps`` = k of the observations it reads (a student of the MPC
            reads the reference ahead as its teacher does).
    """

    def __init__(self, observation_space: gym.spaces.Box, mean=None, scale=None, trig: bool = True,
                 commands: int = 0, preview_steps: int = 0) -> None:  # fmt: skip
        size = int(np.prod(observation_space.shape))
        width = observation_size(preview_steps)
        if commands < 0 or (size - 6 * commands) % width or size - 6 * commands < width:
            raise ValueError(f"StudentFeatures: expected k * {width} + {commands} * 6 entries (k >= 1 frames of "
                             f"preview_steps={preview_steps}, {commands} commands), got {size}")  # fmt: skip
        frames = (size - 6 * commands) // width
        super().__init__(observation_space, features_dim=size + (12 * frames if trig else 0))
        mean = np.zeros(size) if mean is None else np.asarray(mean, dtype=np.float64)
        scale = input_scale(frames, commands, preview_steps) if scale is None else np.asarray(scale, dtype=np.float64)
        if mean.shape != (size,) or scale.shape != (size,) or not (scale > 0).all():
            raise ValueError(f"StudentFeatures: expected mean and positive scale of {size} entries")
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("inv_scale", torch.as_tensor(1.0 / scale, dtype=torch.float32))
        joints = np.concatenate([np.arange(_Q.start, _Q.stop) + width * f for f in range(frames)]) if trig else []
        self.register_buffer("joints", torch.as_tensor(np.asarray(joints, dtype=np.int64)))
        # A Python bool fixed here, not the buffer's length read in forward: a branch on a tensor's shape is what
        # torch.jit.trace warns about (the export traces this module), and this one never changes after __init__.
        self.trig = bool(len(joints))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Normalised observations, then ``sin q, cos q``."""
        x = (observations - self.mean) * self.inv_scale
        if not self.trig:
            return x
        q = observations[:, self.joints]
        return torch.cat([x, torch.sin(q), torch.cos(q)], dim=1)


def input_scale(frames: int, commands: int = 0, preview_steps: int = 0) -> np.ndarray:
    """The training scale of a student's input: each frame's fields (``training_scale``), then 1 per command."""
    frame = training_scale(preview_steps).astype(np.float64)
    return np.concatenate([np.tile(frame, frames), np.ones(6 * commands)])


def normalisation(obs: np.ndarray, floor: float = 0.1, commands: int = 0,
                  preview_steps: int = 0) -> tuple[list[float], list[float]]:  # fmt: skip
    """Per-entry mean and scale of (stacked) observations: the deviation, floored at ``floor`` x the field's scale.

    The scale is the standard deviation of the entry over ``obs``, but at least ``floor`` times the training
    scale of its field (``ur3_gym.env.observation.training_scale``).

    Args:
        obs: (n, k * (39 + 7 p) + commands * 6) inputs (``History``), p = ``preview_steps``.
        floor: Fraction of the training scale below which a deviation is not taken (constant entries, the
            micrometre errors of an expert).
        commands: Past actions at the end of each input.
        preview_steps: The previewed poses of each frame.

    Returns:
        ``(mean, scale)`` as lists (JSON-able: they go into the model's saved ``policy_kwargs``).
    """
    obs = np.asarray(obs, dtype=np.float64)
    base = input_scale((obs.shape[1] - 6 * commands) // observation_size(preview_steps), commands, preview_steps)
    return obs.mean(axis=0).tolist(), np.maximum(obs.std(axis=0), floor * base).tolist()


class Student(BaseAlgorithm):
    """An imitation student: an SB3 ``ActorCriticPolicy`` trained by regression on expert actions (``fit``).

    ``learn`` is not its training (there is no reward to learn from): ``dagger`` and ``fit`` of this module are.
    It saves and loads like every SB3 model; ``predict(obs, deterministic=True)`` is the policy's mean action.

    Args:
        policy: "MlpPolicy" (``ActorCriticPolicy``) or the class.
        env: Unused (a student is built from spaces); kept for SB3's ``load``.
        learning_rate: Adam's initial learning rate (``fit`` schedules it).
        policy_kwargs: ``ActorCriticPolicy`` arguments (net_arch, activation_fn, features extractor).
        observation_space: The student's observation space.
        action_space: The env's action space.
        seed: Seed of the network's initialisation.
        device: Torch device ("cpu").
    """

    policy_aliases = {"MlpPolicy": ActorCriticPolicy}

    def __init__(self, policy="MlpPolicy", env=None, learning_rate: float = 1e-3, policy_kwargs: dict | None = None,
                 observation_space: gym.spaces.Box | None = None, action_space: gym.spaces.Box | None = None,
                 seed: int | None = None, device: str = "cpu", _init_setup_model: bool = True) -> None:  # fmt: skip
        super().__init__(policy, env=None, learning_rate=learning_rate, policy_kwargs=policy_kwargs, device=device,
                         seed=seed, support_multi_env=True)  # fmt: skip
        if observation_space is not None:
            self.observation_space, self.action_space = observation_space, action_space
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule,
                                        **self.policy_kwargs).to(self.device)  # fmt: skip

    def learn(self, *args, **kwargs):
        """Not how a student trains: use ``ur3_gym.imitation.learners``' ``dagger`` or ``fit`` (or ``train.py``)."""
        raise NotImplementedError(f"{type(self).__name__} learns by regression: see ur3_gym.imitation.learners")

    def mean_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """The policy's mean action (before the action space's clipping) of a batch of observations."""
        policy = self.policy
        features = policy.extract_features(obs, policy.pi_features_extractor)
        return policy.action_net(policy.mlp_extractor.forward_actor(features))

    @property
    def frame_stack(self) -> int:
        """Observations the student reads at once (1: the current one)."""
        width = observation_size(self.preview_steps)
        return (int(np.prod(self.observation_space.shape)) - 6 * self.command_history) // width

    @property
    def preview_steps(self) -> int:
        """The previewed poses of each observation it reads (the env option it needs; 0: none)."""
        return PolicyIO.from_dict(getattr(self, IO_ATTRIBUTE, None) or {}).preview_steps

    @property
    def command_history(self) -> int:
        """Past actions the student reads beside its observations (0: none)."""
        return int((getattr(self, IMITATION_ATTRIBUTE, None) or {}).get("command_history", 0))


class BC(Student):
    """A behaviour-cloning student (``Student``): regression on the expert's own episodes."""


class DAgger(Student):
    """A DAgger student (``Student``): regression on the expert's labels of the states the student visits."""


_CLASSES = {"bc": BC, "dagger": DAgger}


def make_student(algo: str, frame_stack: int = 1, net_arch=(256, 256), activation: str = "silu",
                 mean=None, scale=None, learning_rate: float = 1e-3, seed: int = 0,
                 command_history: int = 0, preview_steps: int = 0) -> Student:  # fmt: skip
    """A fresh student for the tracking envs' action space.

    Args:
        algo: "bc" or "dagger".
        frame_stack: Observations it reads at once (>= 1).
        net_arch: Hidden layer widths of the policy's MLP (the value head is unused: a single linear layer).
        activation: A key of ``ACTIVATIONS``.
        mean: ``StudentFeatures``' offsets (``normalisation`` of the first data); default 0.
        scale: Its scales; default the training scale.
        learning_rate: Adam's initial learning rate.
        seed: Seed of the initialisation.
        command_history: Past actions it reads beside the observations (>= 0; ``History``).
        preview_steps: The env option of the observations it reads (>= 0): a student of the MPC reads the
            reference ahead, as its teacher. The model's ``IO_ATTRIBUTE`` records it (as every model's), so that
            the evaluation builds its env with that preview.

    Returns:
        The student (its ``IMITATION_ATTRIBUTE`` holds the algorithm, frame stack and command history; callers
        add the expert).
    """
    if algo not in _CLASSES:
        raise ValueError(f"algo {algo!r}: expected one of {list(_CLASSES)}")
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation {activation!r}: expected one of {list(ACTIVATIONS)}")
    if int(frame_stack) != frame_stack or frame_stack < 1:
        raise ValueError(f"frame_stack: expected an integer >= 1, got {frame_stack}")
    if int(command_history) != command_history or command_history < 0:
        raise ValueError(f"command_history: expected an integer >= 0, got {command_history}")
    io = PolicyIO(preview_steps=preview_steps)  # checks it: an integer >= 0
    size = observation_size(io.preview_steps) * int(frame_stack) + 6 * int(command_history)
    obs_space = gym.spaces.Box(-np.inf, np.inf, (size,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
    kwargs = {
        "net_arch": {"pi": [int(w) for w in net_arch], "vf": []},
        "activation_fn": activation_class(activation),
        "features_extractor_class": StudentFeatures,
        "features_extractor_kwargs": {"mean": mean, "scale": scale, "commands": int(command_history)},
    }
    if io.preview_steps:  # absent otherwise: the saved policy_kwargs of a student without preview stay as they were
        kwargs["features_extractor_kwargs"]["preview_steps"] = io.preview_steps
    model = _CLASSES[algo]("MlpPolicy", learning_rate=learning_rate, policy_kwargs=kwargs, observation_space=obs_space,
                           action_space=act_space, seed=seed)  # fmt: skip
    setattr(model, IMITATION_ATTRIBUTE, {"algo": algo, "frame_stack": int(frame_stack),
                                         "command_history": int(command_history)})  # fmt: skip
    if io.preview_steps:
        setattr(model, IO_ATTRIBUTE, io.as_dict())
    return model


# ---------------------------------------------------------------------------------------------- memory


class StudentPolicy:
    """A student with memory as a policy of the env's own observation (SB3's ``predict``).

    It keeps each batch row's last observations and actions (``History``): call it once per control step,
    with ``episode_start`` where an episode begins (the phase-0 observation of a reset counts as one too); the
    actions it returns are the commands it remembers (the env executes them, clipped).

    Args:
        model: The student.
    """

    def __init__(self, model: Student) -> None:
        self.model = model
        commands = model.command_history
        # One frame's width from the input's size: a student's, or an exported student network's (its metadata).
        width = (int(np.prod(model.observation_space.shape)) - 6 * commands) // model.frame_stack
        self.history = History(model.frame_stack, commands, width)
        self._actor = deterministic_actor(model)  # predict's actions without its per-call upkeep

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The action(s) (6,) or (n, 6) of an observation (39 + 7 k,) or a batch (n, 39 + 7 k)."""
        obs = np.asarray(observation, dtype=np.float32)
        memory = self.history.push(obs, episode_starts(obs, episode_start))
        action, _ = self._actor.predict(memory, deterministic=True)
        self.history.record(action)
        return (action[0] if obs.ndim == 1 else action), state

    def __repr__(self) -> str:
        return (f"StudentPolicy({type(self.model).__name__}, frame_stack={self.model.frame_stack}, "
                f"command_history={self.history.commands})")  # fmt: skip


def student_policy(model: Student):
    """The policy that acts for a student in an env: the model (``deterministic_actor``), or a ``StudentPolicy``."""
    if model.frame_stack == 1 and model.command_history == 0:
        return deterministic_actor(model)
    return StudentPolicy(model)
