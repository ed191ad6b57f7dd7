"""The one table of stable-baselines3 algorithms, shared by training and evaluation.

stable-baselines3 is an optional dependency (the ``train`` extra), so the table maps each name to where its
class lives (``module:class``) and ``algorithm_class`` imports it on first use; nothing here imports SB3 (or the
students' module) at module import. What a model zip says beyond its algorithm is ``ur3_gym.policies.metadata``'s.

``ACTIVATIONS`` are the activation functions a network of either may use (``activation_fn`` of a training config,
a student's ``--activation``), ``activation_class`` the torch module of one.

``ALGORITHMS`` are the reinforcement-learning algorithms (``train.py``'s hyperparameter files, sweeps);
``IMITATION_ALGORITHMS`` the imitation students of ``ur3_gym.imitation.learners`` (``bc``, ``dagger``: SB3 policies in a
``BaseAlgorithm`` subclass, saved and loaded as SB3 models); ``MODEL_ALGORITHMS`` both, every prefix of a model
policy spec (``ppo:PATH.zip``, ``bc:PATH.zip``).
"""

from __future__ import annotations

import importlib
import pathlib

from ur3_gym.names import did_you_mean
from ur3_gym.policies.metadata import IMITATION_KEY, RESIDUAL_ATTRIBUTE, read_model_data

# IMITATION_KEY and read_model_data: the metadata module's, re-exported for the modules that import them here.
__all__ = [
    "ACTIVATIONS",
    "ALGORITHMS",
    "IMITATION_ALGORITHMS",
    "IMITATION_KEY",
    "MODEL_ALGORITHMS",
    "activation_class",
    "algorithm_class",
    "algorithm_of",
    "algorithm_table",
    "check_algorithm",
    "read_model_data",
    "saved_algorithm",
    "saved_attribute",
    "saved_residual",
]

# name -> "module:class" of its model class, imported on first use. The one place that lists the algorithms.
_CLASSES = {"ppo": "stable_baselines3:PPO", "sac": "stable_baselines3:SAC", "td3": "stable_baselines3:TD3"}
ALGORITHMS: tuple[str, ...] = tuple(_CLASSES)
# The students, likewise (their zips name the algorithm in IMITATION_KEY). Named by entry, not imported: the
# students' module sits above this table (it builds its networks with ACTIVATIONS), as a backend's module sits
# above the backends' registry.
_IMITATION_CLASSES = {"bc": "ur3_gym.policies.students:BC", "dagger": "ur3_gym.policies.students:DAgger"}
IMITATION_ALGORITHMS: tuple[str, ...] = tuple(_IMITATION_CLASSES)
MODEL_ALGORITHMS: tuple[str, ...] = ALGORITHMS + IMITATION_ALGORITHMS
# name -> class name in torch.nn: the one table of the networks' activations, RL agents' and students' alike.
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "silu": "SiLU", "gelu": "GELU"}


def check_algorithm(name: str, imitation: bool = False) -> None:
    """Raise ValueError, naming the close matches, unless ``name`` is a key of the table.

    Args:
        name: The algorithm.
        imitation: Accept the imitation students too (``MODEL_ALGORITHMS``), not only ``ALGORITHMS``.
    """
    valid = MODEL_ALGORITHMS if imitation else ALGORITHMS
    if name not in valid:
        raise ValueError(f"algo {name!r}: expected one of {list(valid)}.{did_you_mean(name, valid)}")


def algorithm_class(name: str) -> type:
    """The model class of ``name`` ("ppo" -> ``stable_baselines3.PPO``, "bc" -> ``ur3_gym.imitation.learners.BC``).

    Raises:
        ValueError: Unknown name.
        ImportError: stable-baselines3 is not installed (names the install command).
    """
    check_algorithm(name, imitation=True)
    try:
        import stable_baselines3  # noqa: F401  (every model class is one of its, the students' included)
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError('stable-baselines3 is needed for trained models: pip install "ur3-gym[train]"') from err
    module, _, attribute = {**_CLASSES, **_IMITATION_CLASSES}[name].partition(":")
    return getattr(importlib.import_module(module), attribute)


def activation_class(name: str) -> type:
    """The torch module of an activation of ``ACTIVATIONS`` ("silu" -> ``torch.nn.SiLU``; imports torch).

    Raises:
        ValueError: A name not in ``ACTIVATIONS``, with the close matches.
    """
    if name not in ACTIVATIONS:
        raise ValueError(f"activation {name!r}: expected one of {list(ACTIVATIONS)}.{did_you_mean(name, ACTIVATIONS)}")
    import torch

    return getattr(torch.nn, ACTIVATIONS[name])


def algorithm_table() -> dict[str, type]:
    """``{"ppo": PPO, "sac": SAC, "td3": TD3}`` (imports stable-baselines3): the reinforcement-learning ones."""
    return {name: algorithm_class(name) for name in ALGORITHMS}


def saved_algorithm(path: str | pathlib.Path) -> str | None:
    """The algorithm (a key of the table) that saved the model file ``path``, read without loading it.

    An imitation student's ``data`` names its algorithm (``IMITATION_KEY``: its policy class is PPO's
    ``ActorCriticPolicy``); otherwise the policy class recorded in the file's ``data`` names its module
    (``stable_baselines3.sac.policies``, ...), which belongs to one algorithm of the table.

    Args:
        path: A ``.zip`` saved by stable-baselines3.

    Returns:
        The algorithm's name, or None when the file's policy class is none of the table's (a custom policy).

    Raises:
        ValueError: The file is not a zip file or not a stable-baselines3 model.
    """
    return algorithm_of(read_model_data(pathlib.Path(path)))


def algorithm_of(data: dict) -> str | None:
    """The algorithm that saved a model zip, from its ``data`` entry (``read_model_data``): ``saved_algorithm``.

    Returns:
        The algorithm's name, or None when the file's policy class is none of the table's (a custom policy).
    """
    student = data.get(IMITATION_KEY)
    if isinstance(student, dict) and student.get("algo") in IMITATION_ALGORITHMS:
        return student["algo"]
    module = (data.get("policy_class") or {}).get("__module__")
    for name in ALGORITHMS:
        if module in {cls.__module__ for cls in algorithm_class(name).policy_aliases.values()}:
            return name
    return None


def saved_residual(path: str | pathlib.Path) -> dict | None:
    """The residual spec (``{"base": SPEC, "scale": S}``) saved in the model file ``path``, read without loading it.

    ``train.py --residual`` stores it as the model attribute ``ur3_gym.policies.metadata.RESIDUAL_ATTRIBUTE``, which
    SB3 writes into the zip's ``data`` (and restores on ``load``).

    Returns:
        The dict, or None for a model trained without ``--residual``.

    Raises:
        ValueError: The file is not a zip file or not a stable-baselines3 model.
    """
    return read_model_data(pathlib.Path(path)).get(RESIDUAL_ATTRIBUTE)


def saved_attribute(path: str | pathlib.Path, name: str):
    """The JSON value of the model attribute ``name`` saved in the model file ``path`` (None if absent).

    Read without loading the model: SB3 writes a model's JSON-able attributes into the zip's ``data``.

    Raises:
        ValueError: The file is not a zip file or not a stable-baselines3 model.
    """
    return read_model_data(pathlib.Path(path)).get(name)
