"""Imitation students: behaviour cloning and DAgger on stable-baselines3's policy classes, batched.

A student is a plain SB3 ``ActorCriticPolicy`` (an MLP from the observation to the action; its Gaussian's mean
is the action, ``predict(deterministic=True)`` returns it) inside a ``BaseAlgorithm`` subclass, ``BC`` or
``DAgger``, so that it saves and loads as every SB3 model does (``BC.load(path)``, ``evaluate.py --policy
bc:PATH.zip``). It is trained by regression on expert actions (``fit``: the Huber loss of the mean action,
threshold ``huber`` = 0.01 action units by default in ``train.py``; 0 gives the mean squared error),
not by ``learn``.

Who sees what (``ur3_gym.teachers`` says it for the experts):

* The student sees the env's observation only, optionally stacked with the previous ``frame_stack - 1``
  observations of its episode (``FrameStack``: a short history of what a real arm's sensors give). It never
  sees the truth of ``env.unwrapped.privileged()``, at training or at test time.
* Its expert (the labels) is a built-in controller (the observation and the nominal model) or a privileged
  teacher (the truth through ``privileged()``, which only teachers get).

The learners, on the native vector env (N envs stepped as one batch; the expert labels the batch at once):

* ``LabelCollector.collect``: N envs step ``steps`` control periods; at each step the expert labels the
  batch's observations, and the envs receive the expert's action on a fraction ``beta`` of the rows (drawn
  per row and step) and the student's elsewhere (Ross et al. 2011: ``pi_i = beta_i pi* + (1 - beta_i) pi_i^``).
  ``beta = 1`` is the expert's own episodes (behaviour cloning's data).
* ``dagger``: round 0 with ``beta = 1``, then ``beta_i = beta_decay ** i``; the labels of every round are
  aggregated and the student is refitted on all of them after each round (warm-started).

Observation scaling (``StudentFeatures``): each entry minus the data's mean, over its standard deviation, the
deviation floored at a tenth of the field's training scale (``ur3_gym.observation.training_scale``): the errors,
a few micrometres in an expert's episodes, are then read in millimetres, not blown up.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from ur3_gym.algorithms import IMITATION_ALGORITHMS, IMITATION_KEY
from ur3_gym.observation import OBS_SIZE, episode_starts, obs_slice, training_scale
from ur3_gym.teachers import Expert

__all__ = [
    "ACTIVATIONS",
    "BC",
    "DAgger",
    "FitConfig",
    "FrameStack",
    "IMITATION_ALGORITHMS",
    "IMITATION_ATTRIBUTE",
    "LabelCollector",
    "Student",
    "StudentFeatures",
    "StudentPolicy",
    "dagger",
    "fit",
    "make_student",
    "normalisation",
    "student_policy",
]

# The model attribute (saved in the zip's data) that marks a student and records how it was trained: its
# algorithm, expert, frame stack. ``ur3_gym.algorithms.saved_algorithm`` reads it without loading the model.
IMITATION_ATTRIBUTE = IMITATION_KEY
ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "silu": torch.nn.SiLU, "gelu": torch.nn.GELU}
_Q = obs_slice("q")
_E = obs_slice("position_error")
_EO = obs_slice("orientation_error")


class StudentFeatures(BaseFeaturesExtractor):
    """``(obs - mean) / scale`` per entry, and the sines and cosines of every frame's joints.

    The constants are fixed at construction and saved as buffers. The joints enter a second time as
    ``sin q, cos q``: the kinematics (and so every expert's law) is a polynomial in them, which an MLP fits far
    more precisely than the same function of the angles.

    Args:
        observation_space: The student's observation space: (frame_stack * 39,).
        mean: Per-entry offsets (``normalisation``); default 0.
        scale: Per-entry scales; default the observation's training scale, tiled over the frames.
        trig: Append ``sin q, cos q`` of each frame (12 features a frame).
    """

    def __init__(self, observation_space: gym.spaces.Box, mean=None, scale=None, trig: bool = True) -> None:
        size = int(np.prod(observation_space.shape))
        if size % OBS_SIZE:
            raise ValueError(f"StudentFeatures: expected k * {OBS_SIZE} entries (k frames), got {size}")
        frames = size // OBS_SIZE
        super().__init__(observation_space, features_dim=size + (12 * frames if trig else 0))
        mean = np.zeros(size) if mean is None else np.asarray(mean, dtype=np.float64)
        scale = np.tile(training_scale(), frames) if scale is None else np.asarray(scale, dtype=np.float64)
        if mean.shape != (size,) or scale.shape != (size,) or not (scale > 0).all():
            raise ValueError(f"StudentFeatures: expected mean and positive scale of {size} entries")
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("inv_scale", torch.as_tensor(1.0 / scale, dtype=torch.float32))
        joints = np.concatenate([np.arange(_Q.start, _Q.stop) + OBS_SIZE * f for f in range(frames)]) if trig else []
        self.register_buffer("joints", torch.as_tensor(np.asarray(joints, dtype=np.int64)))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Normalised observations, then ``sin q, cos q``."""
        x = (observations - self.mean) * self.inv_scale
        if not len(self.joints):
            return x
        q = observations[:, self.joints]
        return torch.cat([x, torch.sin(q), torch.cos(q)], dim=1)


def normalisation(obs: np.ndarray, floor: float = 0.1) -> tuple[list[float], list[float]]:
    """Per-entry mean and scale of (stacked) observations: the deviation, floored at ``floor`` x the field's scale.

    The scale is the standard deviation of the entry over ``obs``, but at least ``floor`` times the training
    scale of its field (``ur3_gym.observation.training_scale``).

    Args:
        obs: (n, k * 39) observations.
        floor: Fraction of the training scale below which a deviation is not taken (constant entries, the
            micrometre errors of an expert).

    Returns:
        ``(mean, scale)`` as lists (JSON-able: they go into the model's saved ``policy_kwargs``).
    """
    obs = np.asarray(obs, dtype=np.float64)
    base = np.tile(training_scale().astype(np.float64), obs.shape[1] // OBS_SIZE)
    return obs.mean(axis=0).tolist(), np.maximum(obs.std(axis=0), floor * base).tolist()


class Student(BaseAlgorithm):
    """An imitation student: an SB3 ``ActorCriticPolicy`` trained by regression on expert actions (``fit``).

    ``learn`` is not its training (there is no reward to learn from): ``ur3_gym.imitation.dagger`` and ``fit`` are.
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
        """Not how a student trains: use ``ur3_gym.imitation.dagger`` or ``fit`` (or ``train.py --algo bc``)."""
        raise NotImplementedError(f"{type(self).__name__} learns by regression: ur3_gym.imitation.fit / dagger")

    def mean_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """The policy's mean action (before the action space's clipping) of a batch of observations."""
        policy = self.policy
        features = policy.extract_features(obs, policy.pi_features_extractor)
        return policy.action_net(policy.mlp_extractor.forward_actor(features))

    @property
    def frame_stack(self) -> int:
        """Observations the student reads at once (1: the current one)."""
        return int(np.prod(self.observation_space.shape)) // OBS_SIZE


class BC(Student):
    """A behaviour-cloning student (``Student``): regression on the expert's own episodes."""


class DAgger(Student):
    """A DAgger student (``Student``): regression on the expert's labels of the states the student visits."""


_CLASSES = {"bc": BC, "dagger": DAgger}


def make_student(algo: str, frame_stack: int = 1, net_arch=(256, 256), activation: str = "silu",
                 mean=None, scale=None, learning_rate: float = 1e-3, seed: int = 0) -> Student:  # fmt: skip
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

    Returns:
        The student (its ``IMITATION_ATTRIBUTE`` holds the algorithm and frame stack; callers add the expert).
    """
    if algo not in _CLASSES:
        raise ValueError(f"algo {algo!r}: expected one of {list(_CLASSES)}")
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation {activation!r}: expected one of {list(ACTIVATIONS)}")
    if int(frame_stack) != frame_stack or frame_stack < 1:
        raise ValueError(f"frame_stack: expected an integer >= 1, got {frame_stack}")
    size = OBS_SIZE * int(frame_stack)
    obs_space = gym.spaces.Box(-np.inf, np.inf, (size,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
    kwargs = {
        "net_arch": {"pi": [int(w) for w in net_arch], "vf": []},
        "activation_fn": ACTIVATIONS[activation],
        "features_extractor_class": StudentFeatures,
        "features_extractor_kwargs": {"mean": mean, "scale": scale},
    }
    model = _CLASSES[algo]("MlpPolicy", learning_rate=learning_rate, policy_kwargs=kwargs, observation_space=obs_space,
                           action_space=act_space, seed=seed)  # fmt: skip
    setattr(model, IMITATION_ATTRIBUTE, {"algo": algo, "frame_stack": int(frame_stack)})
    return model


# ---------------------------------------------------------------------------------------------- frame stack


class FrameStack:
    """The last k observations of each batch row, newest last: (n, k * 39); a new episode repeats its first.

    Args:
        k: Frames (>= 1).
    """

    def __init__(self, k: int) -> None:
        self.k = int(k)
        self._frames: np.ndarray | None = None

    def push(self, obs: np.ndarray, episode_start=None) -> np.ndarray:
        """Add the batch's observations (n, 39); the stacked observations (n, k * 39) float32.

        Rows that start an episode (``episode_start``, or an observation at phase 0) forget their past.
        """
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, OBS_SIZE)
        if self.k == 1:
            return obs
        n = len(obs)
        start = episode_starts(obs, episode_start)
        if self._frames is None or len(self._frames) != n:
            self._frames = np.repeat(obs[:, None], self.k, axis=1)
        else:
            self._frames = np.roll(self._frames, -1, axis=1)
            self._frames[:, -1] = obs
            self._frames[start] = obs[start, None]
        return self._frames.reshape(n, -1).copy()


class StudentPolicy:
    """A frame-stacked student as a policy of the env's own observation (SB3's ``predict``).

    It keeps each batch row's last observations (``FrameStack``): call it once per control step, with
    ``episode_start`` where an episode begins (the phase-0 observation of a reset counts as one too).

    Args:
        model: The student.
    """

    def __init__(self, model: Student) -> None:
        self.model = model
        self.stack = FrameStack(model.frame_stack)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The action(s) (6,) or (n, 6) of an observation (39,) or a batch (n, 39)."""
        obs = np.asarray(observation, dtype=np.float32)
        stacked = self.stack.push(obs, episode_start)
        action, _ = self.model.predict(stacked, deterministic=True)
        return (action[0] if obs.ndim == 1 else action), state

    def __repr__(self) -> str:
        return f"StudentPolicy({type(self.model).__name__}, frame_stack={self.model.frame_stack})"


def student_policy(model: Student):
    """The policy that acts for a student in an env: the model itself, or a ``StudentPolicy`` with frames."""
    return model if model.frame_stack == 1 else StudentPolicy(model)


# ---------------------------------------------------------------------------------------------- regression


@dataclass
class FitConfig:
    """Regression settings of one fit.

    Attributes:
        steps: Gradient steps.
        batch_size: Samples per step (drawn uniformly from the data, without repeats within a pass).
        learning_rate: Adam's rate at the start; it decays on a cosine to ``final_learning_rate``.
        final_learning_rate: The rate at the last step.
        huber: 0 for the mean squared error; else the Huber loss with this threshold [action units]: quadratic
            below it, linear above, so that the few states whose labels the student cannot follow (references
            beyond the speed limits, where the expert itself fails) do not dominate the fit.
    """

    steps: int = 2000
    batch_size: int = 4096
    learning_rate: float = 1e-3
    final_learning_rate: float = 1e-5
    huber: float = 0.0

    def as_dict(self) -> dict:
        """The settings as a dict (for config.yaml)."""
        return asdict(self)


def fit(model: Student, obs: np.ndarray, actions: np.ndarray, config: FitConfig, seed: int = 0,
        progress: Callable[[int, float], None] | None = None) -> float:  # fmt: skip
    """Fit the student's mean action to the expert's actions by mean squared error (Adam, cosine decay).

    (Or by the Huber loss: ``config.huber``.)

    Args:
        model: The student (updated in place, warm: its current weights are the start).
        obs: (n, k * 39) observations.
        actions: (n, 6) expert actions.
        config: The settings.
        seed: Seed of the minibatch order.
        progress: Called as ``progress(step, loss)`` every 100 steps.

    Returns:
        The mean squared error over ``obs`` after the fit (evaluated on every sample).
    """
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    y = torch.as_tensor(np.asarray(actions, dtype=np.float32))
    n = len(x)
    if n == 0 or y.shape != (n, 6):
        raise ValueError(f"fit: expected n >= 1 observations and (n, 6) actions, got {tuple(x.shape)}, "
                         f"{tuple(y.shape)}")
    policy = model.policy
    policy.set_training_mode(True)
    opt = policy.optimizer
    gen = torch.Generator().manual_seed(int(seed))
    batch = min(int(config.batch_size), n)
    order, cursor = torch.randperm(n, generator=gen), 0
    lr0, lr1 = config.learning_rate, config.final_learning_rate
    for step in range(int(config.steps)):
        lr = lr1 + 0.5 * (lr0 - lr1) * (1.0 + math.cos(math.pi * step / max(1, config.steps)))
        for group in opt.param_groups:
            group["lr"] = lr
        if cursor + batch > n:
            order, cursor = torch.randperm(n, generator=gen), 0
        idx = order[cursor : cursor + batch]
        cursor += batch
        residual = model.mean_actions(x[idx]) - y[idx]
        if config.huber > 0:
            loss = torch.nn.functional.huber_loss(residual, torch.zeros_like(residual), delta=config.huber)
        else:
            loss = torch.mean(residual**2)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if progress is not None and (step + 1) % 100 == 0:
            progress(step + 1, float(loss.detach()))
    policy.set_training_mode(False)
    return training_loss(model, x, y)


def training_loss(model: Student, obs, actions, chunk: int = 65536) -> float:
    """Mean squared error of the student's mean action over every sample."""
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    y = torch.as_tensor(np.asarray(actions, dtype=np.float32))
    total = 0.0
    with torch.no_grad():
        for i in range(0, len(x), chunk):
            total += float(torch.sum((model.mean_actions(x[i : i + chunk]) - y[i : i + chunk]) ** 2))
    return total / (len(x) * 6)


# ---------------------------------------------------------------------------------------------- labels


class LabelCollector:
    """The expert's labels of the states that N envs visit, the envs driven by the expert, the student or both.

    The envs are a native vector env with ``autoreset_mode="SameStep"`` (an ended episode's row holds the next
    episode's first observation at once, so every step's action acts); they keep running from one ``collect``
    to the next (an episode may span two rounds). Env i is seeded ``seed + i`` at the first reset.

    Args:
        venv: The native vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point",
            autoreset_mode="SameStep")``).
        expert: The labeller (``ur3_gym.teachers``); a privileged one reads ``venv.unwrapped.privileged()``.
        frame_stack: Observations per student input.
        seed: Seed of the envs (env i: ``seed + i``) and of the expert/student mixing.
    """

    def __init__(self, venv, expert: Expert, frame_stack: int = 1, seed: int = 0) -> None:
        if getattr(venv.unwrapped, "autoreset_mode", None) != gym.vector.AutoresetMode.SAME_STEP:
            raise ValueError("LabelCollector: expected a native vector env with autoreset_mode='SameStep'")
        self.venv = venv
        self.expert = expert
        self.stack = FrameStack(frame_stack)
        self.rng = np.random.default_rng(seed)
        self.obs, _ = venv.reset(seed=seed)
        self.start = np.ones(venv.num_envs, dtype=bool)
        self.episodes = 0

    def collect(self, steps: int, student: Student | None = None, beta: float = 1.0, noise: float = 0.0,
                takeover: float | None = None):
        """Step every env ``steps`` times; return the (stacked) observations, the expert's labels and stats.

        Args:
            steps: Control steps of every env.
            student: The student that acts on the rows the expert does not (needed when ``beta < 1``).
            beta: Probability that a row's action at a step is the expert's.
            noise: Standard deviation of a Gaussian added to the expert's actions the envs receive (not to the
                labels, not to the student's actions): the visited states then spread around the expert's path,
                where the student will stray (DART, Laskey et al. 2017); 0 for none.
            takeover: A tracking error [m] above which the expert drives the row (its last observed error, weighted
                as the reward weighs it: ``|e_p| + 0.1 theta``, theta the orientation error in radians): the
                student's excursions stay within it, where the labels teach it to come back rather than to act
                far off the path (the gating of HG-DAgger, Kelly et al. 2019); None for none.

        Returns:
            ``(obs (steps * N, k * 39) float32, labels (steps * N, 6) float32, stats)``; ``stats`` holds
            ``expert_fraction`` (the share of the actions that were the expert's), ``episodes_ended`` and
            ``mean_position_error_m`` (over the steps: the quality of the visited states).
        """
        if beta < 1.0 and student is None:
            raise ValueError("collect: beta < 1 needs a student")
        venv, n = self.venv, self.venv.num_envs
        xs, ys, taken, err, ended = [], [], 0, 0.0, 0
        for _ in range(int(steps)):
            truth = venv.unwrapped.privileged() if self.expert.privileged else None
            stacked = self.stack.push(self.obs, self.start)
            label = self.expert.act(self.obs, self.start, truth)
            action = label
            mine = np.ones(n, dtype=bool)
            if beta < 1.0:
                mine = self.rng.random(n) < beta
                if takeover is not None:  # the reward's error, |e_p| + 0.1 theta (|e_o| is sin(theta / 2))
                    off = np.linalg.norm(self.obs[:, _E], axis=1) + 0.2 * np.linalg.norm(self.obs[:, _EO], axis=1)
                    mine |= off > takeover
                student_action, _ = student.predict(stacked, deterministic=True)
                action = np.where(mine[:, None], label, student_action).astype(np.float32)
                taken += int(mine.sum())
            else:
                taken += n
            if noise > 0:  # on the expert's actions (DART perturbs the supervisor), not the student's
                kick = noise * self.rng.standard_normal(action.shape) * mine[:, None]
                action = np.clip(action + kick, -1, 1).astype(np.float32)
            xs.append(stacked)
            ys.append(label)
            self.obs, _, terminated, truncated, info = venv.step(action)
            self.expert.executed(action)
            self.start = terminated | truncated
            pe = np.asarray(info["position_error"], dtype=float)
            if self.start.any():  # SameStep: info of an ended row is the new episode's; the step's is final_info
                pe = np.where(self.start, info["final_info"]["position_error"], pe)
            err += float(pe.mean())
            ended += int(self.start.sum())
        self.episodes += ended
        stats = {"expert_fraction": taken / (n * steps), "episodes_ended": ended, "mean_position_error_m": err / steps}
        return np.concatenate(xs), np.concatenate(ys), stats


@dataclass
class DAggerConfig:
    """DAgger's schedule.

    Attributes:
        rounds: Rounds (the first with ``beta = 1``: the expert's own episodes).
        steps_per_round: Control steps of every env per round (the task's episode length covers every phase).
        beta_decay: ``beta_i = beta_decay ** i`` for round i.
        noise: ``LabelCollector.collect``'s action noise, every round.
        takeover: ``LabelCollector.collect``'s takeover error [m] (None: the mixing alone decides).
        fit: The regression after each round (on every label so far).
    """

    rounds: int = 8
    steps_per_round: int = 150
    beta_decay: float = 0.5
    noise: float = 0.0
    takeover: float | None = None
    fit: FitConfig = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.fit is None:
            self.fit = FitConfig()

    def as_dict(self) -> dict:
        """The settings as a dict (for config.yaml)."""
        return {"rounds": self.rounds, "steps_per_round": self.steps_per_round, "beta_decay": self.beta_decay,
                "noise": self.noise, "takeover": self.takeover, "fit": self.fit.as_dict()}  # fmt: skip


def dagger(collector: LabelCollector, model: Student, config: DAggerConfig, seed: int = 0,
           after_round: Callable[[int, dict], None] | None = None,
           log: Callable[[str], None] | None = None):  # fmt: skip
    """DAgger (Ross et al. 2011): collect with ``beta_i``, label, aggregate, refit; ``config.rounds`` rounds.

    Args:
        collector: The envs and the expert.
        model: The student (refitted in place after every round; round 0's fit is behaviour cloning).
        config: The schedule.
        seed: Seed of the minibatch orders (round i: ``seed + i``).
        after_round: Called as ``after_round(i, record)`` after round i's fit (model selection, files).
        log: Progress lines.

    Returns:
        ``(obs, labels, records)``: the aggregated data and one record per round (beta, samples, loss, stats,
        seconds).
    """
    xs, ys, records = [], [], []
    for i in range(int(config.rounds)):
        tic = time.perf_counter()
        beta = float(config.beta_decay) ** i
        x, y, stats = collector.collect(config.steps_per_round, model if beta < 1 else None, beta, config.noise,
                                     config.takeover)
        xs.append(x)
        ys.append(y)
        X, Y = np.concatenate(xs), np.concatenate(ys)
        collected = time.perf_counter() - tic

        def progress(step, loss, i=i):
            if log is not None and step % 1000 == 0:
                log(f"round {i}: step {step}/{config.fit.steps}, batch loss {loss:.3g}")

        loss = fit(model, X, Y, config.fit, seed + i, progress)
        record = {"round": i, "beta": beta, "samples": len(X), "loss": loss, "collect_s": collected,
                  "fit_s": time.perf_counter() - tic - collected, **stats}  # fmt: skip
        records.append(record)
        if log is not None:
            log(f"round {i}: beta {beta:.3g}, {len(X):,} labels, training loss {loss:.3g}, visited-state error "
                f"{stats['mean_position_error_m'] * 1e3:.3g} mm ({record['collect_s']:.0f} s collect, "
                f"{record['fit_s']:.0f} s fit)")  # fmt: skip
        if after_round is not None:
            after_round(i, record)
    return np.concatenate(xs), np.concatenate(ys), records
