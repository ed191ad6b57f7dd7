"""Imitation: experts and the privileged teacher (``teachers``), students and their fitting (``learners``), datasets.

Owns how a student is taught: the labellers, behaviour cloning and DAgger, and Minari datasets of any
policy's episodes (``datasets``). May import the policies, the controllers, the env package and everything
below. The students' model classes (``ur3_gym.policies.students``) are handed on here too, because model files
saved before they moved name them ``ur3_gym.imitation.<name>``; loaded only when asked for (no torch at import).
"""

import importlib


def __getattr__(name: str):
    students = importlib.import_module("ur3_gym.policies.students")
    try:
        return getattr(students, name)
    except AttributeError:
        raise AttributeError(f"module 'ur3_gym.imitation' has no attribute {name!r}") from None
