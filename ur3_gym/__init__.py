"""ur3_gym: a Gymnasium benchmark for Cartesian trajectory tracking with the UR arms.

``import ur3_gym`` registers one environment per task of ``ur3_gym.tasks.TASKS`` with Gymnasium, listed in
``ENV_IDS``; ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point", sim="kinematic")`` gives the
native batched vector env of each. The kinematics (``ur3_gym.kinematics``) is pure numpy and can be used on its
own.
"""

import gymnasium as gym

from ur3_gym.sim import UR3_URDF
from ur3_gym.tasks import TASKS

__version__ = "0.2.0"

# One id per registered task; options such as sim="kinematic" or robot="ur5" are keyword arguments of gym.make.
for _task in TASKS.values():
    if _task.env_id not in gym.registry:
        gym.register(
            id=_task.env_id,
            entry_point=f"ur3_gym.env.single:UR3{_task.env_name}TrackingEnv",
            vector_entry_point=f"ur3_gym.env.vector:UR3{_task.env_name}TrackingVectorEnv",
        )

ENV_IDS = tuple(task.env_id for task in TASKS.values())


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
    from ur3_gym.evaluation import EvaluationConfig, evaluate

    item = policy if isinstance(policy, str) or label is None else (label, policy)
    return evaluate(EvaluationConfig([env_id], [item], sims=(sim,), suites=(suite,), suite_size=suite_size,
                                     env_kwargs=env_kwargs, out=out, progress=False,
                                     plots=out is not None))[0]  # fmt: skip


__all__ = ["ENV_IDS", "UR3_URDF", "__version__", "evaluate_policy"]
