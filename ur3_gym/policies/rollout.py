"""One episode's time series (``run_episode``), its metrics (``episode_metrics``) and their aggregate over episodes.

Success (documented threshold): an episode succeeds when it reaches the end of the reference without a
termination and its position and orientation errors stay within the environment's
``success_position_threshold`` (5 mm) and ``success_orientation_threshold`` (5 deg) at every step.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.controllers import check_robot
from ur3_gym.env.observation import obs_slice
from ur3_gym.records import EpisodeRecord, EpisodeRecorder

__all__ = ["run_episode", "episode_metrics", "aggregate", "step_time_statistics", "STEP_TIME_KEYS"]

# The step-time statistics of a record, in seconds: the mean (what older result files hold), p50 and p99 (what a
# controller's deadline is read against: one step's latency, its tail included) and p95.
STEP_TIME_KEYS = ("mean_step_time_s", "p50_step_time_s", "p95_step_time_s", "p99_step_time_s")


def _as_batch(obs: np.ndarray, info: dict) -> dict[str, np.ndarray]:
    """A single env's ``info`` as a batch of one, what ``EpisodeRecorder`` records from.

    The true joints are ``info["q"]`` (under realism the observation holds the measured ones); an env whose
    info has none gives the observation's.
    """
    q = np.asarray(info["q"], dtype=float) if "q" in info else obs[obs_slice("q")].astype(float)
    batch = {"q": q[None]}
    for key in ("time", "position_error", "orientation_error", "actual_pose", "desired_pose", "joint_limit_violation"):
        if key in info:
            batch[key] = np.asarray(info[key])[None]
    return batch


def run_episode(env: gym.Env, policy, seed: int, options: dict | None = None) -> EpisodeRecord:
    """Run one episode; return its time series.

    Args:
        env: Environment.
        policy: Object with SB3's ``predict``.
        seed: Reset seed.
        options: ``reset`` options (e.g. ``{"reference": poses}``).

    Returns:
        The episode's record (``ur3_gym.records.EpisodeRecord``): ``t``, ``q`` (n+1, 6), ``position_error``,
        ``orientation_error``, ``reward``, ``step_time`` (policy only, s), ``saturated`` (a joint at its speed
        limit), ``joint_limit``, ``desired_position``, ``position`` (n+1, 3), and ``terminated`` (bool), as the
        batched evaluation records them (one ``EpisodeRecorder`` for both).

    Raises:
        ValueError: The policy carries a robot model (a controller) of another robot than the env's.
    """
    check_robot(policy, env)
    obs, info = env.reset(seed=seed, options=options)
    recorder = EpisodeRecorder(1, capacity=int(getattr(env.unwrapped, "n_steps", 0) or 0))
    recorder.record_reset(_as_batch(obs, info))
    state = None
    while recorder.running[0]:
        start = np.array([recorder.step == 0])
        tic = time.perf_counter()
        action, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
        recorder.record_step_time(slice(None), time.perf_counter() - tic)
        action = np.asarray(action, dtype=np.float32).reshape(1, 6)
        obs, reward, terminated, truncated, info = env.step(action[0])
        recorder.record_step(action, np.array([reward], dtype=float), np.array([bool(terminated)]),
                             np.array([bool(truncated)]), _as_batch(obs, info))  # fmt: skip
    return recorder.episodes()[0]


def step_time_statistics(step_times) -> dict[str, float]:
    """The mean and the 50th, 95th and 99th percentiles of per-step compute times [s], keyed as ``STEP_TIME_KEYS``.

    The percentiles are numpy's linear interpolation between the closest ranks, over the steps given (an
    episode's, or every step of a combination's episodes).
    """
    st = np.asarray(step_times, dtype=float)
    p50, p95, p99 = np.percentile(st, (50, 95, 99))
    return dict(zip(STEP_TIME_KEYS, (float(st.mean()), float(p50), float(p95), float(p99)), strict=True))


def episode_metrics(ep: EpisodeRecord, env: gym.Env) -> dict:
    """Errors, compute time, manipulability, saturation, return and success of one ``run_episode`` result."""
    base = env.unwrapped
    pe, oe = ep.position_error[1:], ep.orientation_error[1:]  # errors after each step
    return {
        "steps": len(pe),
        "rms_position_error_m": float(np.sqrt(np.mean(pe**2))),
        "max_position_error_m": float(pe.max()),
        "final_position_error_m": float(pe[-1]),
        "rms_orientation_error_rad": float(np.sqrt(np.mean(oe**2))),
        "max_orientation_error_rad": float(oe.max()),
        "final_orientation_error_rad": float(oe[-1]),
        **step_time_statistics(ep.step_time),
        "min_manipulability": float(kin.manipulability(ep.q, base.robot.dh).min()),
        "saturation_steps": int(ep.saturated.sum()),
        "joint_limit_hits": int(ep.joint_limit.sum()),
        "terminated": bool(ep.terminated),
        "return": float(ep.reward.sum()),
        "success": bool(
            not ep.terminated
            and pe.max() <= base.success_position_threshold
            and oe.max() <= base.success_orientation_threshold
        ),
    }


def aggregate(episodes: list[EpisodeRecord], metrics: list[dict]) -> dict:
    """The metrics of several episodes of one combination: errors over all their steps, means of the rest."""
    pe = np.concatenate([ep.position_error[1:] for ep in episodes])
    oe = np.concatenate([ep.orientation_error[1:] for ep in episodes])
    st = np.concatenate([ep.step_time for ep in episodes])
    returns = np.array([m["return"] for m in metrics])
    rms_per_episode = np.array([m["rms_position_error_m"] for m in metrics])
    return {
        "episodes": len(episodes),
        "steps": int(sum(m["steps"] for m in metrics)),
        "rms_position_error_m": float(np.sqrt(np.mean(pe**2))),
        "rms_position_error_std_m": float(rms_per_episode.std()),
        "max_position_error_m": float(pe.max()),
        "final_position_error_m": float(np.mean([m["final_position_error_m"] for m in metrics])),
        "rms_orientation_error_rad": float(np.sqrt(np.mean(oe**2))),
        "max_orientation_error_rad": float(oe.max()),
        "final_orientation_error_rad": float(np.mean([m["final_orientation_error_rad"] for m in metrics])),
        **step_time_statistics(st),
        "min_manipulability": float(min(m["min_manipulability"] for m in metrics)),
        "saturation_steps": int(sum(m["saturation_steps"] for m in metrics)),
        "joint_limit_hits": int(sum(m["joint_limit_hits"] for m in metrics)),
        "terminated_episodes": int(sum(m["terminated"] for m in metrics)),
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std()),
        "success_rate": float(np.mean([m["success"] for m in metrics])),
    }
