"""Training callbacks: tracking errors beside the reward, and model selection (fixed reference or validation suite).

Model selection: ``FixedReferenceEval`` (training on the fixed reference) scores one episode on it;
``ValidationSuiteEval`` (training with ``randomize=True``) scores the validation suite (``ur3_gym.suites``),
never the test suite, by the median over its references of the per-episode RMS position error (or, with
``selection``, their mean or the mean over the hard references, where a residual agent's gain is). Both append
a row to ``RUN/eval/curve.csv`` (``rms_position_error_m`` is the median; ``score`` the selection's figure;
``wall_s`` the seconds since the run started) and keep ``RUN/best_model.zip``. ``LogStdCap`` caps PPO's
exploration std.
"""

from __future__ import annotations

import csv
import math
import os
import pathlib
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

from ur3_gym.policies.rollout import episode_metrics, run_episode
from ur3_gym.records import RunFolder, checkpoint_steps
from ur3_gym.suites import VALIDATION_SUITES, suite_for_env

__all__ = [
    "CURVE_HEADER",
    "FixedReferenceEval",
    "LogStdCap",
    "PrunedCheckpoints",
    "TrackingMetrics",
    "ValidationSuiteEval",
    "save_model",
]

CURVE_HEADER = ("timesteps,rms_position_error_m,rms_orientation_error_rad,return,steps,"
                "mean_rms_position_error_m,hard_mean_rms_position_error_m,score,wall_s\n")  # fmt: skip
# The header of the curves written before the selection columns (a resumed run keeps its file's columns).
_OLD_HEADER = "timesteps,rms_position_error_m,rms_orientation_error_rad,return,steps\n"


class LogStdCap(BaseCallback):
    """Caps PPO's state-independent exploration std: ``log_std <= cap`` before every rollout.

    SB3's Gaussian policy learns ``log_std`` freely; on these tasks its std stays above the size of the error
    the policy has to resolve (0.056-0.088 in normalised joint speed, 3-6 mm of flange motion a
    step). A clamp before each rollout bounds the noise the rollouts see. A cap ``[start, end]`` moves linearly
    with the progress (``start`` at the first rollout, ``end`` at the last): a small std from the start slows
    the first phase, where the errors are centimetres, many times over (measured on the fixed line: 186 mm
    instead of 2.7 mm after 300 k steps with ``log_std_init -4``), while the last phase needs it small.

    Args:
        log_std_max: The cap (e.g. -4.0: std <= 0.018), or ``[start, end]``.
    """

    def __init__(self, log_std_max) -> None:
        super().__init__()
        if isinstance(log_std_max, (list, tuple)):
            self.start, self.end = (float(v) for v in log_std_max)
        else:
            self.start = self.end = float(log_std_max)

    def cap(self, progress_remaining: float) -> float:
        """The cap at ``progress_remaining`` (1 at the start of training, 0 at its end)."""
        return self.end + (self.start - self.end) * float(progress_remaining)

    def _clamp(self) -> None:
        log_std = getattr(self.model.policy, "log_std", None)
        if log_std is None:
            raise ValueError("log_std_max: the policy has no state-independent log_std (PPO and A2C have)")
        with torch.no_grad():
            log_std.clamp_(max=self.cap(self.model._current_progress_remaining))

    def _on_training_start(self) -> None:
        self._clamp()

    def _on_rollout_start(self) -> None:
        self._clamp()

    def _on_step(self) -> bool:
        return True


class TrackingMetrics(BaseCallback):
    """Logs the mean tracking errors of the training steps (``tracking/*``) beside the reward.

    Args:
        every: Steps (summed over the environments) between two logged means; also logged at each rollout end.
    """

    def __init__(self, every: int = 1000) -> None:
        super().__init__()
        self.every = every
        self._pos: list[float] = []
        self._ori: list[float] = []

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            self._pos.append(info["position_error"])
            self._ori.append(info["orientation_error"])
        if len(self._pos) >= self.every:
            self._flush()
        return True

    def _flush(self) -> None:
        if self._pos:
            self.logger.record("tracking/position_error_m", float(np.mean(self._pos)))
            self.logger.record("tracking/orientation_error_rad", float(np.mean(self._ori)))
            self._pos, self._ori = [], []

    def _on_rollout_end(self) -> None:
        self._flush()


def save_model(model, path: pathlib.Path) -> None:
    """``model.save(path)`` that never leaves a partial file at ``path``.

    The model is written beside ``path`` and renamed over it (atomic on POSIX), so that a Ctrl-C during a
    save (KeyboardInterrupt can land inside SB3's zip writer) leaves the previous file or none, never a
    truncated zip that ``--resume`` would then pick as the newest model.
    """
    path = pathlib.Path(path)
    partial = path.with_name(f".{path.name}.partial")
    try:
        model.save(partial)
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


class PrunedCheckpoints(CheckpointCallback):
    """SB3's ``CheckpointCallback`` that saves whole files only and keeps the ``keep`` with the most steps.

    Each save (``save_model``: never a partial file) deletes the older checkpoints (``*_steps.zip``) of
    ``save_path``; a long run keeps a few to step back to, not one per ``save_freq`` (a 3 M-step run left 61).
    The best and final models live outside ``save_path`` and are never touched. The replay buffer of
    SAC/TD3 is not saved (as with SB3's default). With ``save_vecnormalize`` the return-normalisation
    statistics go beside each checkpoint (``PREFIX_vecnormalize_STEPS_steps.pkl``, SB3's name), pruned with it.

    Args:
        save_freq: Calls (steps of the vector env) between two checkpoints.
        save_path: The checkpoint folder.
        name_prefix: Checkpoint names start with it (``PREFIX_STEPS_steps.zip``).
        keep: Checkpoints to keep (>= 1).
        save_vecnormalize: Save the model's ``VecNormalize`` statistics with each checkpoint.
    """

    def __init__(self, save_freq: int, save_path: pathlib.Path, name_prefix: str, keep: int,
                 save_vecnormalize: bool = False) -> None:  # fmt: skip
        if keep < 1:
            raise ValueError(f"keep_checkpoints: expected a positive int, got {keep!r}")
        super().__init__(save_freq=save_freq, save_path=str(save_path), name_prefix=name_prefix,
                         save_vecnormalize=save_vecnormalize)  # fmt: skip
        self.keep = keep

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            save_model(self.model, pathlib.Path(self._checkpoint_path(extension="zip")))
            normalize = self.model.get_vec_normalize_env() if self.save_vecnormalize else None
            if normalize is not None:
                normalize.save(self._checkpoint_path("vecnormalize_", extension="pkl"))
            saved = sorted(pathlib.Path(self.save_path).glob("*_steps.zip"), key=checkpoint_steps)
            for old in saved[: -self.keep]:
                old.unlink(missing_ok=True)
                old.with_name(old.name.replace(f"{self.name_prefix}_", f"{self.name_prefix}_vecnormalize_", 1)
                              ).with_suffix(".pkl").unlink(missing_ok=True)  # fmt: skip
        return True


class _ModelSelection(BaseCallback):
    """Scores the model every ``eval_freq`` steps (``score``); keeps the best model by RMS position error.

    Each evaluation appends a row to ``RUN/eval/curve.csv`` and logs ``eval/*``; a lower RMS position error
    than every earlier row (of this run, resumed runs included) saves ``RUN/best_model.zip``. A fresh run is
    scored before its first update too, so a residual agent that learns nothing useful is selected as its base,
    and every run is scored at the end of its budget, so its last model is a candidate as well.

    Args:
        run_dir: The run folder.
        eval_freq: Timesteps between evaluations.
        policy: Turns the model into the policy that acts (e.g. a residual agent with its base); default the
            model itself.
    """

    def __init__(self, run_dir: pathlib.Path, eval_freq: int, policy: Callable | None = None) -> None:
        super().__init__()
        self.run_dir = pathlib.Path(run_dir)
        self.eval_freq = eval_freq
        self.policy = policy or (lambda model: model)
        self.best = np.inf
        self.next_eval = 0
        self.last_evaluated: int | None = None  # num_timesteps of the latest evaluation
        self.wall_offset = 0.0
        self.started = time.time()
        self.curve = RunFolder(self.run_dir).curve_path
        self.curve.parent.mkdir(parents=True, exist_ok=True)
        self.columns = CURVE_HEADER
        if not self.curve.exists():
            self.curve.write_text(CURVE_HEADER)
        else:  # resumed run: keep the best so far, and the file's columns
            with self.curve.open() as f:
                self.columns = f.readline()
                f.seek(0)
                rows = list(csv.DictReader(f))
            if rows:
                self.best = min(float(r.get("score") or r["rms_position_error_m"]) for r in rows)
                self.wall_offset = float(rows[-1].get("wall_s") or 0.0)

    def _on_training_start(self) -> None:
        self.started = time.time()
        self.next_eval = self.num_timesteps + self.eval_freq
        if self.num_timesteps == 0:  # a fresh run: the untrained model (a residual agent's base) is a candidate
            self.evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.eval_freq
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        # The end of the budget is scored too, so the model the run ends with is a candidate: a run shorter than
        # eval_freq would otherwise keep its untrained model as best_model.zip.
        if self.last_evaluated != self.num_timesteps:
            self.evaluate()

    def score(self, policy) -> dict:
        """``rms_position_error_m``, ``rms_orientation_error_rad``, ``return``, ``steps`` and ``score`` of ``policy``.

        ``score`` is what selection minimises; ``mean_rms_position_error_m`` and
        ``hard_mean_rms_position_error_m`` (NaN without hard references) are recorded beside it.
        """
        raise NotImplementedError

    def evaluate(self) -> dict:
        """Run one evaluation now; return its metrics."""
        m = self.score(self.policy(self.model))
        self.last_evaluated = self.num_timesteps
        rms_p, rms_o, ret, score = m["rms_position_error_m"], m["rms_orientation_error_rad"], m["return"], m["score"]
        wall = self.wall_offset + time.time() - self.started
        self.logger.record("eval/rms_position_error_m", rms_p)
        self.logger.record("eval/rms_orientation_error_rad", rms_o)
        self.logger.record("eval/return", ret)
        self.logger.record("eval/score", score)
        self.logger.dump(self.num_timesteps)
        row = f"{self.num_timesteps},{float(rms_p)!r},{float(rms_o)!r},{float(ret)!r},{m['steps']}"
        if self.columns != _OLD_HEADER:
            mean, hard = m.get("mean_rms_position_error_m", rms_p), m.get("hard_mean_rms_position_error_m", math.nan)
            row += f",{float(mean)!r},{float(hard)!r},{float(score)!r},{wall:.2f}"
        with self.curve.open("a") as f:  # full precision: the leaderboard reads the selected step back from it
            f.write(row + "\n")
        if score < self.best:
            self.best = score
            save_model(self.model, RunFolder(self.run_dir).best_model)
        return m


class FixedReferenceEval(_ModelSelection):
    """Evaluates one episode (seed 0) on the fixed reference every ``eval_freq`` steps; keeps the best model.

    Args:
        eval_env: The environment to evaluate on (its fixed reference).
        run_dir: The run folder.
        eval_freq: Timesteps between evaluations.
        policy: Turns the model into the acting policy; default the model.
    """

    def __init__(self, eval_env: gym.Env, run_dir: pathlib.Path, eval_freq: int, policy: Callable | None = None):
        super().__init__(run_dir, eval_freq, policy)
        self.eval_env = eval_env

    def score(self, policy) -> dict:  # noqa: D102
        m = episode_metrics(run_episode(self.eval_env, policy, seed=0), self.eval_env)
        return {**m, "score": m["rms_position_error_m"], "mean_rms_position_error_m": m["rms_position_error_m"]}


class ValidationSuiteEval(_ModelSelection):
    """Evaluates the validation suite every ``eval_freq`` steps; keeps the best model by its median RMS error.

    The curve's error is the median over the references of the per-episode RMS position error (the
    orientation error likewise; the return is the mean). The selection score is that median, or with
    ``selection="mean"`` the mean over the references (a residual's gain on the few hard references moves the
    mean, rarely the median), or with ``"hard_mean"`` the mean over the hard references (``suites``' tags; the
    mean of all where the first ``size`` hold none). With ``vector_env`` (a native ``TrackingVectorEnv`` of as
    many envs as references) every reference runs at once, one batched ``predict`` per step; otherwise the
    references run one after the other in ``eval_env``.

    Args:
        eval_env: A single env of the training configuration (robot, duration, frequency, timing).
        run_dir: The run folder.
        eval_freq: Timesteps between evaluations.
        size: Number of validation references (the first ``size`` of the suite).
        policy: Turns the model into the acting policy; default the model.
        vector_env: Native vector env with ``size`` envs, or None.
        selection: "median", "mean" or "hard_mean".
        suite_name: The held-out suite: "validation" or "near-singular-validation" (never a test suite).
    """

    def __init__(self, eval_env, run_dir, eval_freq, size, policy=None, vector_env=None, selection="median",
                 suite_name="validation") -> None:  # fmt: skip
        super().__init__(run_dir, eval_freq, policy)
        if selection not in ("median", "mean", "hard_mean"):
            raise ValueError(f"selection: expected 'median', 'mean' or 'hard_mean', got {selection!r}")
        self.selection = selection
        self.eval_env = eval_env
        self.vector_env = vector_env
        if suite_name not in VALIDATION_SUITES:
            raise ValueError(f"suite_name: expected one of {list(VALIDATION_SUITES)}, got {suite_name!r}")
        self.suite = suite_for_env(eval_env, suite_name, size)
        self.hard = np.array([tags.hard for tags in self.suite.tags], dtype=bool)
        if vector_env is not None and vector_env.num_envs != len(self.suite):
            raise ValueError(f"vector_env: expected {len(self.suite)} envs, got {vector_env.num_envs}")

    def score(self, policy) -> dict:  # noqa: D102
        if self.vector_env is None:
            eps = [run_episode(self.eval_env, policy, i, {"reference": p}) for i, p in enumerate(self.suite.poses)]
            ms = [episode_metrics(ep, self.eval_env) for ep in eps]
            pos, ori = [m["rms_position_error_m"] for m in ms], [m["rms_orientation_error_rad"] for m in ms]
            ret, steps = float(np.mean([m["return"] for m in ms])), int(sum(m["steps"] for m in ms))
        else:
            pos, ori, ret, steps = _batched_suite_errors(self.vector_env, policy, self.suite.poses)
        pos = np.asarray(pos)
        mean = float(np.mean(pos))
        hard = float(np.mean(pos[self.hard])) if self.hard.any() else math.nan
        score = {"median": float(np.median(pos)), "mean": mean,
                 "hard_mean": hard if self.hard.any() else mean}[self.selection]  # fmt: skip
        return {"rms_position_error_m": float(np.median(pos)), "rms_orientation_error_rad": float(np.median(ori)),
                "return": ret, "steps": steps, "mean_rms_position_error_m": mean,
                "hard_mean_rms_position_error_m": hard, "score": score}  # fmt: skip


def _batched_suite_errors(venv, policy, poses):
    """Per-reference RMS errors of ``policy`` on ``poses`` (K references) in a native vector env of K envs."""
    obs, _ = venv.reset(seed=list(range(len(poses))), options={"reference": list(poses)})
    K = len(poses)
    sq_p, sq_o, ret, n = np.zeros(K), np.zeros(K), np.zeros(K), np.zeros(K, dtype=int)
    running = np.ones(K, dtype=bool)
    start = np.ones(K, dtype=bool)  # stateful policies (the error integral, a Smith predictor) restart here
    while running.any():
        action, _ = policy.predict(obs, episode_start=start, deterministic=True)
        start = np.zeros(K, dtype=bool)
        obs, reward, terminated, truncated, info = venv.step(np.asarray(action, dtype=np.float32))
        sq_p[running] += np.asarray(info["position_error"])[running] ** 2
        sq_o[running] += np.asarray(info["orientation_error"])[running] ** 2
        ret[running] += np.asarray(reward)[running]
        n[running] += 1
        running &= ~(np.asarray(terminated) | np.asarray(truncated))
    return np.sqrt(sq_p / n), np.sqrt(sq_o / n), float(ret.mean()), int(n.sum())
