"""The one table of stable-baselines3 algorithms, shared by training and evaluation.

stable-baselines3 is an optional dependency (the ``train`` extra), so the table maps each name to the name of
its class and ``algorithm_class`` imports it on first use; nothing here imports SB3 at module import.

``ACTIVATIONS`` are the activation functions a network of either may use (``activation_fn`` of a training config,
a student's ``--activation``), ``activation_class`` the torch module of one.

``ALGORITHMS`` are the reinforcement-learning algorithms (``train.py``'s hyperparameter files, sweeps);
``IMITATION_ALGORITHMS`` the imitation students of ``ur3_gym.imitation.learners`` (``bc``, ``dagger``: SB3 policies in a
``BaseAlgorithm`` subclass, saved and loaded as SB3 models); ``MODEL_ALGORITHMS`` both, every prefix of a model
policy spec (``ppo:PATH.zip``, ``bc:PATH.zip``).
"""

from __future__ import annotations

import json
import pathlib
import zipfile

from ur3_gym.names import did_you_mean

__all__ = [
    "ACTIVATIONS",
    "ALGORITHMS",
    "IMITATION_ALGORITHMS",
    "MODEL_ALGORITHMS",
    "activation_class",
    "algorithm_class",
    "algorithm_table",
    "check_algorithm",
    "saved_algorithm",
    "saved_attribute",
    "saved_residual",
]

# name -> class name in stable_baselines3. The one place that lists the algorithms.
_CLASS_NAMES = {"ppo": "PPO", "sac": "SAC", "td3": "TD3"}
ALGORITHMS: tuple[str, ...] = tuple(_CLASS_NAMES)
# name -> class name in ur3_gym.imitation.learners (the students; their zips name the algorithm in IMITATION_KEY).
_IMITATION_CLASS_NAMES = {"bc": "BC", "dagger": "DAgger"}
IMITATION_ALGORITHMS: tuple[str, ...] = tuple(_IMITATION_CLASS_NAMES)
MODEL_ALGORITHMS: tuple[str, ...] = ALGORITHMS + IMITATION_ALGORITHMS
# name -> class name in torch.nn: the one table of the networks' activations, RL agents' and students' alike.
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "silu": "SiLU", "gelu": "GELU"}
# The model attribute a student saves its algorithm, expert and frame stack in (ur3_gym.imitation.learners).
IMITATION_KEY = "ur3_gym_imitation"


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
        import stable_baselines3
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError('stable-baselines3 is needed for trained models: pip install "ur3-gym[train]"') from err
    if name in _IMITATION_CLASS_NAMES:
        from ur3_gym.policies import students

        return getattr(students, _IMITATION_CLASS_NAMES[name])
    return getattr(stable_baselines3, _CLASS_NAMES[name])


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


def read_model_data(path: pathlib.Path) -> dict:
    if not zipfile.is_zipfile(path):
        raise ValueError(f"model file {str(path)!r} is not a zip file (train.py saves models as .zip)")
    try:
        with zipfile.ZipFile(path) as archive:
            return json.loads(archive.read("data"))
    except KeyError:
        raise ValueError(f"model file {str(path)!r} is a zip file but not a stable-baselines3 model") from None
    except (zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"model file {str(path)!r} is damaged: {err}") from None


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
    data = read_model_data(pathlib.Path(path))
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

    ``train.py --residual`` stores it as the model attribute ``ur3_gym.policies.residual.RESIDUAL_ATTRIBUTE``, which SB3
    writes into the zip's ``data`` (and restores on ``load``).

    Returns:
        The dict, or None for a model trained without ``--residual``.

    Raises:
        ValueError: The file is not a zip file or not a stable-baselines3 model.
    """
    return read_model_data(pathlib.Path(path)).get("ur3_gym_residual")


def saved_attribute(path: str | pathlib.Path, name: str):
    """The JSON value of the model attribute ``name`` saved in the model file ``path`` (None if absent).

    Read without loading the model: SB3 writes a model's JSON-able attributes into the zip's ``data``.

    Raises:
        ValueError: The file is not a zip file or not a stable-baselines3 model.
    """
    return read_model_data(pathlib.Path(path)).get(name)
