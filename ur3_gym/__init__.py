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


# What the root exports from the layers above it, by name -> module: the evaluation's one-line entry point. Every
# module of the package runs this file first, so the root imports nothing above the envs it registers at import
# time; these are imported when first read (PEP 562), by then from a package that is whole.
_LAZY_EXPORTS = {"evaluate_policy": "ur3_gym.evaluation.quick"}


def __getattr__(name: str):
    """A lazy export (``ur3_gym.evaluate_policy``), imported from its module when it is first read."""
    if name not in _LAZY_EXPORTS:
        raise AttributeError(f"module 'ur3_gym' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_LAZY_EXPORTS[name]), name)
    globals()[name] = value  # read once: later reads find it as a plain attribute
    return value


def __dir__() -> list[str]:
    """The module's names and its lazy exports (``dir(ur3_gym)`` lists ``evaluate_policy`` too)."""
    return sorted({*globals(), *_LAZY_EXPORTS})


__all__ = ["ENV_IDS", "UR3_URDF", "__version__", "evaluate_policy"]
