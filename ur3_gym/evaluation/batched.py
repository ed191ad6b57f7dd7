"""A suite's references as one batch of the native vector env: every episode of a policy in one rollout.

``run_batch`` resets N kinematic envs on N user references at once (``options={"reference": [...]}``), asks
the policy for the (N, 6) actions of the (N, obs) batch in one call (the CLIK laws are batched, SB3 agents take a
batch in ``predict``) and records each env's time series until its episode ends, in the layout of
``rollout.run_episode``; ``rollout.episode_metrics`` then scores each one as the per-episode path does.
Env i is seeded with ``seed + i``, so a realism draw is the same as for a single env seeded so.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

from ur3_gym.controllers import Controller, check_robot
from ur3_gym.observation import obs_slice

__all__ = ["batch_actions", "make_batch_env", "run_batch"]

_P_DES = obs_slice("desired_position")


def batch_actions(policy, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
    """The policy's actions (N, 6) for a batch of observations (N, obs), in one call where the law allows.

    The CLIK laws (pinv, transpose, DLS, adaptive DLS) go through ``residual.base_actions`` (batched
    Jacobians and solves), stateful controllers and SB3 models through their own batched ``predict``.
    """
    from ur3_gym.residual import base_actions

    if isinstance(policy, Controller) and type(policy).predict is Controller.predict:
        return base_actions(policy, obs)
    action, _ = policy.predict(obs, state=None, episode_start=episode_start, deterministic=True)
    return np.asarray(action, dtype=np.float32).reshape(len(obs), 6)


def make_batch_env(env_id: str, num_envs: int, env_kwargs: dict) -> gym.vector.VectorEnv:
    """The native vector env of ``env_id`` with the (kinematic) env kwargs of an evaluation."""
    kwargs = {k: v for k, v in env_kwargs.items() if k != "render_mode"}
    kwargs["sim"] = "kinematic"
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)


def run_batch(venv, policy, poses, seed: int) -> list[dict[str, np.ndarray]]:
    """Run one episode per reference, all at once; the episodes in ``rollout.run_episode``'s layout.

    Args:
        venv: A native vector env with one env per reference (``make_batch_env``).
        policy: An object with SB3's ``predict`` (a controller, a residual policy, an SB3 model).
        poses: N reference pose arrays ((n_steps + 1, 4, 4) each).
        seed: Env i is reset with ``seed + i``.

    Returns:
        N dicts of arrays: ``t``, ``q`` (true joints), ``position_error``, ``orientation_error``,
        ``desired_position``, ``position``, ``reward``, ``step_time`` (the batch's policy time over N),
        ``saturated``, ``joint_limit`` and ``terminated``.
    """
    base = venv.unwrapped
    n = base.num_envs
    if len(poses) != n:
        raise ValueError(f"poses: expected {n} references (one per env), got {len(poses)}")
    check_robot(policy, venv)
    obs, info = venv.reset(seed=seed, options={"reference": list(poses)})
    steps = base.episode_steps
    length = int(steps.max())
    rows = {
        "t": np.zeros((n, length + 1)),
        "q": np.zeros((n, length + 1, 6)),
        "position_error": np.zeros((n, length + 1)),
        "orientation_error": np.zeros((n, length + 1)),
        "desired_position": np.zeros((n, length + 1, 3)),
        "position": np.zeros((n, length + 1, 3)),
    }
    per_step = {
        "reward": np.zeros((n, length)),
        "step_time": np.zeros((n, length)),
        "saturated": np.zeros((n, length), dtype=bool),
        "joint_limit": np.zeros((n, length), dtype=bool),
    }
    T_des0 = np.array([p[0] for p in poses])

    def record(k: int, active: np.ndarray, info: dict, desired: np.ndarray) -> None:
        rows["t"][active, k] = info["time"][active]
        rows["q"][active, k] = info["q"][active]
        rows["position_error"][active, k] = info["position_error"][active]
        rows["orientation_error"][active, k] = info["orientation_error"][active]
        rows["desired_position"][active, k] = desired[active]
        rows["position"][active, k] = info["actual_pose"][active, :3, 3]

    record(0, np.ones(n, dtype=bool), info, T_des0[:, :3, 3])
    ended_at = np.full(n, -1)
    terminated = np.zeros(n, dtype=bool)
    active = np.ones(n, dtype=bool)
    start = np.ones(n, dtype=bool)
    k = 0
    while active.any():
        tic = time.perf_counter()
        actions = batch_actions(policy, obs, start)
        elapsed = (time.perf_counter() - tic) / n
        per_step["step_time"][active, k] = elapsed
        per_step["saturated"][active, k] = np.any(np.abs(actions) >= 1.0 - 1e-6, axis=1)[active]
        obs, reward, term, trunc, info = venv.step(actions)
        k += 1
        per_step["reward"][active, k - 1] = reward[active]
        per_step["joint_limit"][active, k - 1] = info["joint_limit_violation"][active]
        idx = np.minimum(k, steps)
        desired = np.array([poses[i][idx[i], :3, 3] for i in range(n)])
        record(k, active, info, desired)
        done = (term | trunc) & active
        terminated |= term & active
        ended_at[done] = k
        active &= ~done
        start[:] = False
    episodes = []
    for i in range(n):
        m = int(ended_at[i])
        ep = {key: value[i, : m + 1] for key, value in rows.items()}
        ep.update({key: value[i, :m] for key, value in per_step.items()})
        ep["terminated"] = np.asarray(bool(terminated[i]))
        episodes.append(ep)
    return episodes
