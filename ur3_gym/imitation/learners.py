"""How imitation students are taught: the regression, the label collection and DAgger, batched.

The design behind it: ``docs/design.md``, section ``ur3_gym.imitation.learners``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch

from ur3_gym.env.observation import episode_starts, obs_slice
from ur3_gym.imitation.adaptation import hidden_parameters
from ur3_gym.imitation.teachers import Expert
from ur3_gym.policies.io import History
from ur3_gym.policies.students import Student

_E = obs_slice("position_error")
_EO = obs_slice("orientation_error")

__all__ = [
    "FitConfig",
    "LabelCollector",
    "adaptation_loss",
    "dagger",
    "fit",
]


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
        adaptation_weight: The weight of the adaptation loss beside the imitation loss: the mean squared error
            of the student's adaptation head (``Student.actions_and_parameters``) against the episode's hidden
            parameters (``fit``'s ``hidden``); 0: none.
    """

    steps: int = 2000
    batch_size: int = 4096
    learning_rate: float = 1e-3
    final_learning_rate: float = 1e-5
    huber: float = 0.0
    adaptation_weight: float = 0.0

    def as_dict(self) -> dict:
        """The settings as a dict (for config.yaml)."""
        return asdict(self)


def fit(model: Student, obs: np.ndarray, actions: np.ndarray, config: FitConfig, seed: int = 0,
        progress: Callable[[int, float], None] | None = None, hidden: np.ndarray | None = None) -> float:  # fmt: skip
    """Fit the student's mean action to the expert's actions by mean squared error (Adam, cosine decay).

    (Or by the Huber loss: ``config.huber``.) With ``config.adaptation_weight`` > 0 the loss adds that weight
    times the mean squared error of the adaptation head against ``hidden``, the samples' hidden parameters.

    Args:
        model: The student (updated in place, warm: its current weights are the start).
        obs: (n, k * 39) observations.
        actions: (n, 6) expert actions.
        config: The settings.
        seed: Seed of the minibatch order.
        progress: Called as ``progress(step, loss)`` every 100 steps.
        hidden: (n, p) targets of the adaptation head (``ur3_gym.imitation.adaptation.hidden_parameters``);
            needed with ``config.adaptation_weight`` > 0, read only then.

    Returns:
        The mean squared error over ``obs`` after the fit (evaluated on every sample).
    """
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    y = torch.as_tensor(np.asarray(actions, dtype=np.float32))
    n = len(x)
    if n == 0 or y.shape != (n, 6):
        raise ValueError(f"fit: expected n >= 1 observations and (n, 6) actions, got {tuple(x.shape)}, "
                         f"{tuple(y.shape)}")
    weight = float(config.adaptation_weight)
    if weight > 0:
        if hidden is None or len(hidden) != n:
            raise ValueError("fit: adaptation_weight > 0 needs the hidden parameters of every sample (hidden)")
        h = torch.as_tensor(np.asarray(hidden, dtype=np.float32))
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
        if weight > 0:
            mean, estimate = model.actions_and_parameters(x[idx])
        else:
            mean = model.mean_actions(x[idx])
        residual = mean - y[idx]
        if config.huber > 0:
            loss = torch.nn.functional.huber_loss(residual, torch.zeros_like(residual), delta=config.huber)
        else:
            loss = torch.mean(residual**2)
        if weight > 0:
            loss = loss + weight * torch.mean((estimate - h[idx]) ** 2)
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


def adaptation_loss(model: Student, obs, hidden, chunk: int = 65536) -> float:
    """Mean squared error of the student's adaptation head against the hidden parameters, over every sample."""
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    h = torch.as_tensor(np.asarray(hidden, dtype=np.float32))
    total = 0.0
    with torch.no_grad():
        for i in range(0, len(x), chunk):
            total += float(torch.sum((model.actions_and_parameters(x[i : i + chunk])[1] - h[i : i + chunk]) ** 2))
    return total / h.numel()


# ---------------------------------------------------------------------------------------------- labels


class LabelCollector:
    """The expert's labels of the states that N envs visit, the envs driven by the expert, the student or both.

    The envs are a native vector env with ``autoreset_mode="SameStep"`` (an ended episode's row holds the next
    episode's first observation at once, so every step's action acts); they keep running from one ``collect``
    to the next (an episode may span two rounds). Env i is seeded ``seed + i`` at the first reset.

    Args:
        venv: The native vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point",
            autoreset_mode="SameStep")``).
        expert: The labeller (``ur3_gym.imitation.teachers``); a privileged one reads ``venv.unwrapped.privileged()``.
        frame_stack: Observations per student input.
        seed: Seed of the envs (env i: ``seed + i``) and of the expert/student mixing.
        command_history: Past executed actions per student input (``History``).
        parameters: The episode's hidden parameters (``adaptation.hidden_parameters`` of the truth the
            privileged teacher reads): "none"; "target" (each ``collect`` keeps them in ``hidden``, the
            adaptation head's targets); "input" (appended to every student input too: the student given them).

    Raises:
        ValueError: Not a SameStep native vector env, or hidden parameters of an expert that reads no truth.
    """

    def __init__(self, venv, expert: Expert, frame_stack: int = 1, seed: int = 0, command_history: int = 0,
                 parameters: str = "none") -> None:  # fmt: skip
        if getattr(venv.unwrapped, "autoreset_mode", None) != gym.vector.AutoresetMode.SAME_STEP:
            raise ValueError("LabelCollector: expected a native vector env with autoreset_mode='SameStep'")
        if parameters not in ("none", "target", "input"):
            raise ValueError(f"LabelCollector: parameters {parameters!r}: expected 'none', 'target' or 'input'")
        if parameters != "none" and not expert.privileged:
            raise ValueError(f"LabelCollector: the hidden parameters are what a privileged teacher reads; expert "
                             f"{expert.spec!r} reads the observation only (use privileged-clik)")  # fmt: skip
        self.venv = venv
        self.expert = expert
        self.parameters = parameters
        self.hidden: np.ndarray | None = None  # the last collect's hidden parameters (parameters != "none")
        # A frame is the env's whole observation: with the env option preview_steps, the reference ahead too.
        self.history = History(frame_stack, command_history, int(venv.single_observation_space.shape[0]))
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
            ``(obs (steps * N, k * (39 + 7 p) + m * 6) float32 (``History``; p previewed poses), labels
            (steps * N, 6) float32, stats)``;
            ``stats`` holds ``expert_fraction`` (the share of the actions that were the expert's),
            ``episodes_ended`` and ``mean_position_error_m`` (over the steps: the quality of the visited states).
        """
        if beta < 1.0 and student is None:
            raise ValueError("collect: beta < 1 needs a student")
        venv, n = self.venv, self.venv.num_envs
        xs, ys, hs, taken, err, ended = [], [], [], 0, 0.0, 0
        for _ in range(int(steps)):
            truth = venv.unwrapped.privileged() if self.expert.privileged else None
            stacked = self.history.push(self.obs, episode_starts(self.obs, self.start))
            if self.parameters != "none":  # the episode's: the truth is read before the step, as the label's
                hs.append(hidden_parameters(truth, venv.unwrapped.robot.dh))
                if self.parameters == "input":
                    stacked = np.concatenate([stacked, hs[-1]], axis=1)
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
            self.history.record(action)
            self.start = terminated | truncated
            pe = np.asarray(info["position_error"], dtype=float)
            if self.start.any():  # SameStep: info of an ended row is the new episode's; the step's is final_info
                pe = np.where(self.start, info["final_info"]["position_error"], pe)
            err += float(pe.mean())
            ended += int(self.start.sum())
        self.episodes += ended
        self.hidden = np.concatenate(hs) if hs else None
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
    xs, ys, hs, records = [], [], [], []
    adapting = config.fit.adaptation_weight > 0
    if adapting and collector.parameters == "none":
        raise ValueError("dagger: an adaptation weight > 0 needs a collector of the hidden parameters "
                         "(LabelCollector parameters='target')")  # fmt: skip
    for i in range(int(config.rounds)):
        tic = time.perf_counter()
        beta = float(config.beta_decay) ** i
        x, y, stats = collector.collect(config.steps_per_round, model if beta < 1 else None, beta, config.noise,
                                     config.takeover)
        xs.append(x)
        ys.append(y)
        X, Y = np.concatenate(xs), np.concatenate(ys)
        if adapting:
            hs.append(collector.hidden)
        collected = time.perf_counter() - tic

        def progress(step, loss, i=i):
            if log is not None and step % 1000 == 0:
                log(f"round {i}: step {step}/{config.fit.steps}, batch loss {loss:.3g}")

        H = np.concatenate(hs) if adapting else None
        loss = fit(model, X, Y, config.fit, seed + i, progress, hidden=H)
        record = {"round": i, "beta": beta, "samples": len(X), "loss": loss, "collect_s": collected,
                  "fit_s": time.perf_counter() - tic - collected, **stats}  # fmt: skip
        if adapting:
            record["adaptation_loss"] = adaptation_loss(model, X, H)
        records.append(record)
        if log is not None:
            log(f"round {i}: beta {beta:.3g}, {len(X):,} labels, training loss {loss:.3g}, visited-state error "
                f"{stats['mean_position_error_m'] * 1e3:.3g} mm ({record['collect_s']:.0f} s collect, "
                f"{record['fit_s']:.0f} s fit)")  # fmt: skip
        if after_round is not None:
            after_round(i, record)
    return np.concatenate(xs), np.concatenate(ys), records
