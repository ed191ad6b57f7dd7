"""``evaluate_policy``: one policy on one held-out suite, the one line for the common case (``ur3_gym``'s).

The root package re-exports it lazily, so that ``import ur3_gym`` (which every module of the package runs first)
does not import the evaluation.
"""

from __future__ import annotations

from ur3_gym.evaluation.config import EvaluationConfig
from ur3_gym.evaluation.runner import evaluate

__all__ = ["evaluate_policy"]


def evaluate_policy(policy, env_id: str, suite: str = "test", sim: str = "kinematic", suite_size: int | None = None,
                    *, label: str | None = None, env_kwargs: dict | None = None, out=None) -> dict:  # fmt: skip
    """Score one policy on a held-out suite with the protocol's statistics: its record, as a dict.

    The one line for the common case, as SB3's ``evaluate_policy`` is. ``policy`` is a policy spec
    (``"clik-dls"``, ``"onnx:policy.onnx"``) or an object: anything with SB3's ``predict``, a callable
    ``observation -> action``, a ``torch.nn.Module``, or one of these declared batched
    (``ur3_gym.policies.user.batched``). Nothing is written unless ``out`` names a folder.

    Args:
        policy: The policy (spec or object).
        env_id: The task.
        suite: "test" or "validation" (``ur3_gym.suites.SUITES``; "fixed": the env's own reference).
        sim: The backend.
        suite_size: The first K references of the suite; default all.
        label: How the record names an object (default its ``label`` attribute or its type's name).
        env_kwargs: More ``gym.make`` arguments (``realism="typical"``, ...).
        out: A folder for the evaluation's files, or None.

    Returns:
        The record: ``statistics`` (median, IQM and mean RMS errors with 95 % intervals, success rate), the
        ``hard``, ``near_singular`` and ``infeasible`` subsets, and the pooled metrics.
    """
    item = policy if isinstance(policy, str) or label is None else (label, policy)
    return evaluate(EvaluationConfig([env_id], [item], sims=(sim,), suites=(suite,), suite_size=suite_size,
                                     env_kwargs=env_kwargs, out=out, progress=False,
                                     plots=out is not None))[0]  # fmt: skip
