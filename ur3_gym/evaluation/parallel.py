"""PyBullet episodes in worker processes: one env per worker, a policy's episodes split by reference.

``episode_pool(workers)`` is a ``concurrent.futures.ProcessPoolExecutor`` of the forkserver context (spawn
where there is none, on Windows): PyBullet's clients do not survive a fork (the child would share the parent's
physics server connection), so no worker is forked from the caller. The fork server is a fresh interpreter
that imports this module (numpy, gymnasium, PyBullet's module, ur3_gym) and the main module once, with no
PyBullet client, and forks each worker from that: a worker starts in milliseconds instead of an
interpreter's import time, and makes its own env. ``submit_episodes`` cuts one (policy, suite) plan into
contiguous chunks of references, one task each; ``collect`` gathers their episodes back in plan order. An
episode depends only on its reset seed and options (a PyBullet env's reset rebuilds its state), so any split
gives the serial run's episodes, bit for bit.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import sys

from ur3_gym.policies.rollout import run_episode
from ur3_gym.policies.specs import PolicySpec, make_policy
from ur3_gym.records import EpisodeRecord
from ur3_gym.threads import torch_threads

__all__ = ["collect", "default_workers", "episode_pool", "submit_episodes"]

# The worker's env and policies: made on its first task, kept while the tasks are of the same env.
_WORKER: dict = {"key": None, "env": None, "policies": {}}


def default_workers() -> int:
    """The default number of worker processes: the machine's cores (``os.cpu_count()``, at least 1)."""
    return max(1, os.cpu_count() or 1)


def _init_worker(threads: int) -> None:
    # The process's torch thread count (ur3_gym.threads: one unless UR3_GYM_TORCH_THREADS says), which the
    # records' versions block states: the workers share the cores, and a pool of threads in each would only
    # contend (an SB3 agent ran 1.7x slower in two workers of two threads than in this process). torch reads
    # the variables when it is imported; the main module may have imported it already.
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = str(threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


def _context():
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    # What the server imports once for every worker (read when it starts, the first pool's first worker).
    context.set_forkserver_preload(["__main__", __name__])
    return context


def episode_pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """A pool of ``workers`` processes (forked from a fork server, or spawned) for ``submit_episodes``."""
    return concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=_context(),
                                                  initializer=_init_worker, initargs=(torch_threads(),))  # fmt: skip


def _worker_episodes(env_id: str, kwargs: dict, spec: PolicySpec, plan: list) -> list[EpisodeRecord]:
    """The episodes of ``plan`` ([(seed, options, ...)]) of one policy on the worker's env of ``env_id``."""
    import gymnasium as gym

    key = (env_id, repr(sorted(kwargs.items())))
    if _WORKER["key"] != key:  # one env per worker: the previous task's env goes first
        if _WORKER["env"] is not None:
            _WORKER["env"].close()
        _WORKER.update(key=None, env=None, policies={})  # a failed make below leaves no stale env
        _WORKER.update(key=key, env=gym.make(env_id, **kwargs))
    env, policies = _WORKER["env"], _WORKER["policies"]
    try:
        if spec.text not in policies:
            policies[spec.text] = make_policy(spec, env)
        return [run_episode(env, policies[spec.text], seed, options) for seed, options, *_ in plan]
    except Exception:
        # An env whose reset or step failed may be half reset: the worker's next task makes a fresh one.
        env.close()
        _WORKER.update(key=None, env=None, policies={})
        raise


def _chunks(plan: list, n: int) -> list[list]:
    """``plan`` cut into at most ``n`` contiguous chunks of nearly equal length."""
    n = max(1, min(n, len(plan)))
    size, extra = divmod(len(plan), n)
    out, start = [], 0
    for i in range(n):
        stop = start + size + (i < extra)
        out.append(plan[start:stop])
        start = stop
    return out


def submit_episodes(pool, workers: int, env_id: str, kwargs: dict, spec: PolicySpec, plan: list) -> list:
    """Futures of one policy's episodes on ``plan``, in ``workers`` chunks of references (``collect`` them)."""
    return [pool.submit(_worker_episodes, env_id, kwargs, spec, chunk) for chunk in _chunks(plan, workers)]


def collect(futures: list) -> list[EpisodeRecord]:
    """The episodes of ``submit_episodes``' futures, in plan order (a worker's exception is raised here).

    Raises:
        RuntimeError: A worker process died; most often a script without the ``if __name__ == "__main__":``
            guard, which every spawned worker imports again.
    """
    try:
        return [ep for future in futures for ep in future.result()]
    except concurrent.futures.process.BrokenProcessPool as err:
        raise RuntimeError(
            "a PyBullet worker process died before it finished its episodes; a script that calls evaluate() "
            "must run it under `if __name__ == '__main__':` (the workers are spawned and import the main module "
            "again), or pass workers=1 (--workers 1) to run the episodes in this process"
        ) from err
