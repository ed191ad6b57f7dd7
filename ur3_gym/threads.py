"""Torch's thread count: one policy for every entry point, one thread unless ``UR3_GYM_TORCH_THREADS`` says otherwise.

The networks here are small MLPs that act on one observation at a time (or update on batches of a few thousand
rows), where torch's default pool of one thread per core buys nothing and contends with everything else on the
machine: measured on a busy 2-core machine, a PPO run trained 7x faster and ``PPO.predict`` ran 100x faster
(248 us against 24,016 us) with one thread than with torch's default two. The thread count also changes the
floats of a training run (a sum split over two threads rounds differently), so it is part of what a result file
records (``ur3_gym.names.versions``).

``train.py``, ``evaluate.py``, ``leaderboard.py``, ``collect.py``, ``sweep.py``, the benchmarks and
``ur3_gym.evaluate_policy`` all take the count from ``torch_threads``: training, ``leaderboard.py``, ``collect.py``
and the scripts set it for their process with ``set_torch_threads``; the scoring functions (``evaluate``, which
``evaluate.py`` and ``evaluate_policy`` call) for their own duration with ``torch_threads_set``, and only where a
policy may use torch; a sweep passes it to its trials through the variable; the evaluation's worker processes
take the count of the process that starts them.
"""

from __future__ import annotations

import contextlib
import importlib.util
import numbers
import os
import sys
from collections.abc import Iterator

__all__ = ["DEFAULT_TORCH_THREADS", "TORCH_THREADS_VARIABLE", "set_torch_threads", "torch_threads",
           "torch_threads_set"]  # fmt: skip

TORCH_THREADS_VARIABLE = "UR3_GYM_TORCH_THREADS"
DEFAULT_TORCH_THREADS = 1


def torch_threads() -> int:
    """The torch thread count asked for: ``UR3_GYM_TORCH_THREADS`` if set (an integer >= 1), else 1.

    Raises:
        ValueError: The variable is set to something other than an integer >= 1.
    """
    asked = os.environ.get(TORCH_THREADS_VARIABLE, "").strip()
    if not asked:
        return DEFAULT_TORCH_THREADS
    if not asked.isdigit() or int(asked) < 1:
        raise ValueError(f"{TORCH_THREADS_VARIABLE}: expected an integer >= 1, got {asked!r}")
    return int(asked)


def _torch():
    """The torch module, imported if installed and not yet imported; None where torch is not installed."""
    if "torch" in sys.modules:
        return sys.modules["torch"]
    if importlib.util.find_spec("torch") is None:
        return None
    import torch

    return torch


def set_torch_threads(threads: int | None = None) -> int | None:
    """Set torch's intra-op thread count for this process: ``threads``, default ``torch_threads()``.

    What a command-line tool calls once, before it loads or trains a network. Without torch installed it does
    nothing (the classical controllers need no torch).

    Args:
        threads: The count; default ``torch_threads()`` (the variable, else 1).

    Returns:
        The count set, or None where torch is not installed.

    Raises:
        ValueError: ``threads`` (or the variable) is not an integer >= 1.
    """
    count = torch_threads() if threads is None else threads
    if not isinstance(count, numbers.Integral) or isinstance(count, bool) or count < 1:
        raise ValueError(f"torch threads: expected an integer >= 1, got {count!r}")
    count = int(count)
    torch = _torch()
    if torch is None:
        return None
    torch.set_num_threads(count)
    return count


@contextlib.contextmanager
def torch_threads_set(threads: int | None = None) -> Iterator[int | None]:
    """Within the block, torch runs on ``threads`` (default ``torch_threads()``); after it, as before.

    What a library function (``ur3_gym.evaluate_policy``, ``ur3_gym.evaluation.evaluate``) uses, so that scoring a
    policy does not change the thread count of the caller's own torch work.

    Yields:
        The count set, or None where torch is not installed.
    """
    torch = _torch()
    before = torch.get_num_threads() if torch is not None else None
    try:
        yield set_torch_threads(threads)
    finally:
        if before is not None:
            torch.set_num_threads(before)
