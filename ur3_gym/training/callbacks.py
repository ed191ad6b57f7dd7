"""Training callbacks: tracking errors beside the reward, and model selection (fixed reference or validation suite).

Model selection: ``FixedReferenceEval`` (training on the fixed reference) scores one episode on it;
``ValidationSuiteEval`` (training with ``randomize=True``) scores the validation suite (``ur3_gym.suites``),
never the test suite, by the median over its references of the per-episode RMS position error. Both append a
row to ``RUN/eval/curve.csv`` and keep ``RUN/best_model.zip``.
"""

from __future__ import annotations

import csv
import os
import pathlib
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

from ur3_gym.evaluation import episode_metrics, run_episode
from ur3_gym.suites import suite_for_env

__all__ = [
    "FixedReferenceEval",
    "PrunedCheckpoints",
    "TrackingMetrics",
    "ValidationSuiteEval",
    "checkpoint_steps",
    "save_model",
]

CURVE_HEADER = "timesteps,rms_position_error_m,rms_orientation_error_rad,return,steps\n"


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


def checkpoint_steps(path: pathlib.Path) -> int:
    """The step count in a checkpoint's name (``ppo_57344_steps.zip`` -> 57344)."""
    return int(pathlib.Path(path).stem.rsplit("_", 2)[-2])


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
    SAC/TD3 is not saved (as with SB3's default).

    Args:
        save_freq: Calls (steps of the vector env) between two checkpoints.
        save_path: The checkpoint folder.
        name_prefix: Checkpoint names start with it (``PREFIX_STEPS_steps.zip``).
        keep: Checkpoints to keep (>= 1).
    """

    def __init__(self, save_freq: int, save_path: pathlib.Path, name_prefix: str, keep: int) -> None:
        if keep < 1:
            raise ValueError(f"keep_checkpoints: expected a positive int, got {keep!r}")
        super().__init__(save_freq=save_freq, save_path=str(save_path), name_prefix=name_prefix)
        self.keep = keep

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            save_model(self.model, pathlib.Path(self._checkpoint_path(extension="zip")))
            saved = sorted(pathlib.Path(self.save_path).glob("*_steps.zip"), key=checkpoint_steps)
            for old in saved[: -self.keep]:
                old.unlink(missing_ok=True)
        return True


class _ModelSelection(BaseCallback):
    """Scores the model every ``eval_freq`` steps (``score``); keeps the best model by RMS position error.

    Each evaluation appends a row to ``RUN/eval/curve.csv`` and logs ``eval/*``; a lower RMS position error
    than every earlier row (of this run, resumed runs included) saves ``RUN/best_model.zip``. A fresh run is
    scored before its first update too, so a residual agent that learns nothing useful is selected as its base.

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
        self.curve = self.run_dir / "eval" / "curve.csv"
        self.curve.parent.mkdir(parents=True, exist_ok=True)
        if not self.curve.exists():
            self.curve.write_text(CURVE_HEADER)
        else:  # resumed run: keep the best so far
            with self.curve.open() as f:
                rows = list(csv.DictReader(f))
            if rows:
                self.best = min(float(r["rms_position_error_m"]) for r in rows)

    def _on_training_start(self) -> None:
        self.next_eval = self.num_timesteps + self.eval_freq
        if self.num_timesteps == 0:  # a fresh run: the untrained model (a residual agent's base) is a candidate
            self.evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.eval_freq
            self.evaluate()
        return True

    def score(self, policy) -> dict:
        """``rms_position_error_m``, ``rms_orientation_error_rad``, ``return`` and ``steps`` of ``policy``."""
        raise NotImplementedError

    def evaluate(self) -> dict:
        """Run one evaluation now; return its metrics."""
        m = self.score(self.policy(self.model))
        rms_p, rms_o, ret = m["rms_position_error_m"], m["rms_orientation_error_rad"], m["return"]
        self.logger.record("eval/rms_position_error_m", rms_p)
        self.logger.record("eval/rms_orientation_error_rad", rms_o)
        self.logger.record("eval/return", ret)
        self.logger.dump(self.num_timesteps)
        with self.curve.open("a") as f:  # full precision: the leaderboard reads the selected step back from it
            f.write(f"{self.num_timesteps},{float(rms_p)!r},{float(rms_o)!r},{float(ret)!r},{m['steps']}\n")
        if rms_p < self.best:
            self.best = rms_p
            save_model(self.model, self.run_dir / "best_model.zip")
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
        return episode_metrics(run_episode(self.eval_env, policy, seed=0), self.eval_env)


class ValidationSuiteEval(_ModelSelection):
    """Evaluates the validation suite every ``eval_freq`` steps; keeps the best model by its median RMS error.

    The score is the median over the references of the per-episode RMS position error (the orientation
    error likewise; the return is the mean). With ``vector_env`` (a native ``TrackingVectorEnv`` of as many
    envs as references) every reference runs at once, one batched ``predict`` per step; otherwise the
    references run one after the other in ``eval_env``.

    Args:
        eval_env: A single env of the training configuration (robot, duration, frequency, timing).
        run_dir: The run folder.
        eval_freq: Timesteps between evaluations.
        size: Number of validation references (the first ``size`` of the suite).
        policy: Turns the model into the acting policy; default the model.
        vector_env: Native vector env with ``size`` envs, or None.
    """

    def __init__(self, eval_env, run_dir, eval_freq, size, policy=None, vector_env=None) -> None:
        super().__init__(run_dir, eval_freq, policy)
        self.eval_env = eval_env
        self.vector_env = vector_env
        self.suite = suite_for_env(eval_env, "validation", size)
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
        return {"rms_position_error_m": float(np.median(pos)), "rms_orientation_error_rad": float(np.median(ori)),
                "return": ret, "steps": steps}  # fmt: skip


def _batched_suite_errors(venv, policy, poses):
    """Per-reference RMS errors of ``policy`` on ``poses`` (K references) in a native vector env of K envs."""
    obs, _ = venv.reset(seed=list(range(len(poses))), options={"reference": list(poses)})
    K = len(poses)
    sq_p, sq_o, ret, n = np.zeros(K), np.zeros(K), np.zeros(K), np.zeros(K, dtype=int)
    running = np.ones(K, dtype=bool)
    while running.any():
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = venv.step(np.asarray(action, dtype=np.float32))
        sq_p[running] += np.asarray(info["position_error"])[running] ** 2
        sq_o[running] += np.asarray(info["orientation_error"])[running] ** 2
        ret[running] += np.asarray(reward)[running]
        n[running] += 1
        running &= ~(np.asarray(terminated) | np.asarray(truncated))
    return np.sqrt(sq_p / n), np.sqrt(sq_o / n), float(ret.mean()), int(n.sum())
