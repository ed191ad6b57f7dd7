"""A suite's references as one batch of the native vector env: every episode of a policy in one rollout.

The design behind it: ``docs/design.md``, section ``ur3_gym.evaluation.batched``.
"""

from __future__ import annotations

import contextlib
import time
import types

import gymnasium as gym
import numpy as np

from ur3_gym.controllers import check_robot
from ur3_gym.records import EpisodeRecord, EpisodeRecorder
from ur3_gym.sim import BATCHED_BACKEND

__all__ = ["batch_actions", "make_batch_env", "row_exact", "run_batch", "run_policies"]


def _row_exact_linear(self, x):
    """``nn.Linear.forward`` as one (1, K) x (K, M) product per row: the single-observation arithmetic."""
    import torch

    rows = x.reshape(-1, 1, x.shape[-1])
    n = rows.shape[0]
    weight = self.weight.T.expand(n, -1, -1)
    if self.bias is None:
        y = torch.bmm(rows, weight)
    else:
        y = torch.baddbmm(self.bias.expand(n, 1, -1), rows, weight)
    return y.reshape(*x.shape[:-1], self.out_features)


def _torch_modules(policy) -> list:
    """The torch networks inside a policy: an SB3 model's ``policy``, down the ``model`` chain; else none.

    The chain: a residual policy holds a model, or a ``TrainedPolicy`` (features, action scale) holding one.
    """
    found = []
    obj = policy
    for _ in range(4):
        if obj is None:
            break
        net = getattr(obj, "policy", None)
        if net is not None and hasattr(net, "modules"):
            found.append(net)
        obj = getattr(obj, "model", None)
    return found


def _exported_networks(policy) -> list:
    """The exported networks (``policies.exported.Network``) down a policy's ``model`` chain."""
    from ur3_gym.policies.exported import Network

    found, obj = [], policy
    for _ in range(4):
        if isinstance(obj, Network):
            found.append(obj)
        obj = getattr(obj, "model", None)
    return found


@contextlib.contextmanager
def row_exact(policy):
    """Within the block, every ``torch.nn.Linear`` of the policy's networks multiplies a batch row by row.

    A batched matrix product sums in another order than a one-row product (another BLAS kernel), so a batch
    of observations would get actions differing from the single-observation ones in the last float32 bits;
    through the closed loop they grow to 1e-6 of the errors, and a record would no longer equal the
    per-episode path's. One (1, K) x (K, M) product per row (``torch.baddbmm`` over the batch) is the
    single-observation arithmetic at a fraction of the cost of N calls of ``predict``. A policy without torch
    networks is left as it is.
    """
    nets = _torch_modules(policy)
    patched = []
    networks = _exported_networks(policy)
    try:
        for network in networks:  # an exported network's graph cannot be patched: it is called row by row
            network.one_row_at_a_time = True
        if nets:
            from torch.nn import Linear

            for module in (m for net in nets for m in net.modules()):
                if isinstance(module, Linear) and "forward" not in vars(module):
                    module.forward = types.MethodType(_row_exact_linear, module)
                    patched.append(module)
        yield policy
    finally:
        for module in patched:
            del module.forward  # back to the class's forward
        for network in networks:
            network.one_row_at_a_time = False


def batch_actions(policy, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
    """The policy's actions (N, 6) for a batch of observations (N, obs), in one ``predict`` call.

    The controllers' laws are batched by construction (``Controller.velocities``); SB3 models (pure or
    residual) and user policies go through their own batched ``predict``, the networks row by row
    (``row_exact``).
    """
    with row_exact(policy):
        action, _ = policy.predict(obs, state=None, episode_start=episode_start, deterministic=True)
    return np.asarray(action, dtype=np.float32).reshape(len(obs), 6)


def make_batch_env(env_id: str, num_envs: int, env_kwargs: dict) -> gym.vector.VectorEnv:
    """The native vector env of ``env_id`` with the (kinematic) env kwargs of an evaluation."""
    kwargs = {k: v for k, v in env_kwargs.items() if k != "render_mode"}
    kwargs["sim"] = BATCHED_BACKEND
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)


def _step_time(timing_policy, obs: np.ndarray, start: bool) -> float:
    """Seconds of one single-observation ``predict`` of ``timing_policy`` (its action is not used)."""
    tic = time.perf_counter()
    timing_policy.predict(obs, state=None, episode_start=np.array([start]), deterministic=True)
    return time.perf_counter() - tic


def run_batch(venv, policy, poses, seed: int | list[int], timing_policy=None) -> list[EpisodeRecord]:
    """Run one episode per reference, all at once; the episodes as ``rollout.run_episode`` records them.

    Args:
        venv: A native vector env with one env per reference (``make_batch_env``).
        policy: An object with SB3's ``predict`` (a controller, a residual policy, an SB3 model).
        poses: N reference pose arrays ((n_steps + 1, 4, 4) each).
        seed: Env i is reset with ``seed + i``, or with ``seed[i]`` for a list of N seeds.
        timing_policy: A second instance of the policy, or None. Given, each step times its
            single-observation ``predict`` on one of the batch's observations (one still running) and records
            that as every running episode's step time: the compute of one control step, what the per-episode
            path measures. None: the batch's policy time over N (the amortised cost, far below the latency).

    Returns:
        N ``EpisodeRecord`` (``ur3_gym.records``): ``t``, ``q`` (true joints), ``position_error``,
        ``orientation_error``, ``desired_position``, ``position``, ``reward``, ``step_time``, ``saturated``,
        ``joint_limit`` and ``terminated``, recorded by the ``EpisodeRecorder`` that ``run_episode`` records with.

    Raises:
        ValueError: ``poses`` or ``seed`` is not one per env, or the policy is built for another robot.
    """
    return run_policies(venv, [policy], poses, seed, [timing_policy])[0]


def run_policies(venv, policies: list, poses, seed: int | list[int], timing_policies: list | None = None
                 ) -> list[list[EpisodeRecord]]:  # fmt: skip
    """``run_batch`` of P policies on the same N references in one vector env of P * N envs.

    Env ``p * N + i`` is policy p's episode on reference i, reset with the i-th seed (every policy's episode i
    with the same seed, as the per-episode path gives them). One env step of all P * N envs costs little more
    than one of N (the step's fixed cost is paid once), which is most of what the batch saves on a suite.

    Args:
        venv: A native vector env of P * N envs (``make_batch_env``).
        policies: P objects with SB3's ``predict``; each acts on its N rows of the batch in one call.
        poses: N reference pose arrays ((n_steps + 1, 4, 4) each).
        seed: Episode i is reset with ``seed + i``, or with ``seed[i]`` for a list of N seeds.
        timing_policies: P second instances (or None each) for the step times (``run_batch``), or None.

    Returns:
        P lists of N episodes (``run_batch``'s records).

    Raises:
        ValueError: The env count is not P * N, ``seed`` is not one per reference, or a policy is built for
            another robot.
    """
    base = venv.unwrapped
    total, n_pol, n = base.num_envs, len(policies), len(poses)
    if n_pol * n != total:
        raise ValueError(f"poses: expected {total} // {n_pol} = {total / n_pol:g} references for {n_pol} "
                         f"policies on {total} envs, got {n}")  # fmt: skip
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        seeds = [int(seed) + i for i in range(n)]
    else:
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"seed: expected an int or {n} seeds (one per reference), got {len(seeds)}")
    timing = list(timing_policies or [None] * n_pol)
    for policy in policies:
        check_robot(policy, venv)
    references = list(poses) * n_pol
    if total > 1:
        # The vector env's table bank grows one slot at a time on a first reset (a copy of every table per
        # env: quadratic in N, seconds at N = 500); resetting the last env alone first sizes it at once. The
        # full reset below redraws that env from its own seed.
        last = np.zeros(total, dtype=bool)
        last[-1] = True
        venv.reset(options={"reference": references, "reset_mask": last})
    obs, info = venv.reset(seed=seeds * n_pol, options={"reference": references})
    steps = base.episode_steps
    length = int(steps.max())
    # Every reference's desired positions padded to the longest episode (what the single env's info holds).
    desired_p = np.empty((total, length + 1, 3))
    for i, p in enumerate(references):
        m = int(steps[i])
        desired_p[i, : m + 1] = np.asarray(p)[: m + 1, :3, 3]
        desired_p[i, m + 1 :] = desired_p[i, m]
    recorder = EpisodeRecorder(total, length, desired_p)
    recorder.record_reset(info)
    actions = np.zeros((total, 6), dtype=np.float32)
    while recorder.running.any():
        start = np.full(total, recorder.step == 0)
        for p, policy in enumerate(policies):
            rows_p = slice(p * n, (p + 1) * n)
            running = recorder.running[rows_p]
            if not running.any():  # this policy's episodes are over: its rows only autoreset now
                continue
            tic = time.perf_counter()
            actions[rows_p] = batch_actions(policy, obs[rows_p], start[rows_p])
            elapsed = (time.perf_counter() - tic) / n
            if timing[p] is not None:
                j = p * n + int(np.argmax(running))  # the policy's first env still running
                elapsed = _step_time(timing[p], obs[j], bool(start[j]))
            recorder.record_step_time(rows_p, elapsed)
        # The envs that ended keep stepping (NEXT_STEP autoreset) in the batch; the recorder leaves their rows out.
        obs, reward, term, trunc, info = venv.step(actions)
        recorder.record_step(actions, reward, term, trunc, info)
    episodes = recorder.episodes()
    return [episodes[p * n : (p + 1) * n] for p in range(n_pol)]
