"""Training callbacks: tracking errors beside the reward, and evaluation on the fixed reference."""

from __future__ import annotations

import csv
import pathlib

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from ur3_gym.evaluation import episode_metrics, run_episode

__all__ = ["TrackingMetrics", "FixedReferenceEval"]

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


class FixedReferenceEval(BaseCallback):
    """Evaluates on the fixed reference every ``eval_freq`` steps; keeps the best model by RMS position error.

    Each evaluation appends a row to ``RUN/eval/curve.csv`` and logs ``eval/*``; a lower RMS position error
    than every earlier row (of this run, resumed runs included) saves ``RUN/best_model.zip``.

    Args:
        eval_env: The environment to evaluate on (one episode, seed 0).
        run_dir: The run folder.
        eval_freq: Timesteps between evaluations.
    """

    def __init__(self, eval_env: gym.Env, run_dir: pathlib.Path, eval_freq: int) -> None:
        super().__init__()
        self.eval_env = eval_env
        self.run_dir = pathlib.Path(run_dir)
        self.eval_freq = eval_freq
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

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.eval_freq
            self.evaluate()
        return True

    def evaluate(self) -> dict:
        """Run one evaluation episode now; return its metrics."""
        m = episode_metrics(run_episode(self.eval_env, self.model, seed=0), self.eval_env)
        rms_p, rms_o, ret = m["rms_position_error_m"], m["rms_orientation_error_rad"], m["return"]
        self.logger.record("eval/rms_position_error_m", rms_p)
        self.logger.record("eval/rms_orientation_error_rad", rms_o)
        self.logger.record("eval/return", ret)
        self.logger.dump(self.num_timesteps)
        with self.curve.open("a") as f:
            f.write(f"{self.num_timesteps},{rms_p:.9g},{rms_o:.9g},{ret:.9g},{m['steps']}\n")
        if rms_p < self.best:
            self.best = rms_p
            self.model.save(self.run_dir / "best_model.zip")
        return m
