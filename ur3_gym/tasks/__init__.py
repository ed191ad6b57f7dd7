"""The task registry: every tracking task, by name; the environments and their ids are generated from it.

Adding a task is one new module (a ``Task`` subclass) and one line in ``_TASK_CLASSES``.
"""

from __future__ import annotations

import importlib

from ur3_gym.tasks.base import Task

__all__ = ["Task", "TASKS", "get_task"]

# "module:Class" of every registered task, in the order of the env ids.
_TASK_CLASSES = (
    "ur3_gym.tasks.line:LineTask",
    "ur3_gym.tasks.circle:CircleTask",
    "ur3_gym.tasks.figure_eight:FigureEightTask",
)


def _load(path: str) -> Task:
    module, cls = path.split(":")
    return getattr(importlib.import_module(module), cls)()


TASKS: dict[str, Task] = {task.name: task for task in map(_load, _TASK_CLASSES)}


def get_task(name: str) -> Task:
    """The registered task called ``name``.

    Raises:
        ValueError: Unknown name; the message lists the tasks.
    """
    if name not in TASKS:
        raise ValueError(f"task: expected one of {sorted(TASKS)}, got {name!r}")
    return TASKS[name]
