"""The one table of stable-baselines3 algorithms, shared by training and evaluation.

stable-baselines3 is an optional dependency (the ``train`` extra), so the table maps each name to the name of
its class and ``algorithm_class`` imports it on first use; nothing here imports SB3 at module import.
"""

from __future__ import annotations

import json
import pathlib
import zipfile

from ur3_gym.names import did_you_mean

__all__ = ["ALGORITHMS", "algorithm_class", "algorithm_table", "check_algorithm", "saved_algorithm", "saved_attribute",
           "saved_residual"]

# name -> class name in stable_baselines3. The one place that lists the algorithms.
_CLASS_NAMES = {"ppo": "PPO", "sac": "SAC", "td3": "TD3"}
ALGORITHMS: tuple[str, ...] = tuple(_CLASS_NAMES)


def check_algorithm(name: str) -> None:
    """Raise ValueError, naming the close matches, unless ``name`` is a key of the table."""
    if name not in _CLASS_NAMES:
        raise ValueError(f"algo {name!r}: expected one of {list(ALGORITHMS)}.{did_you_mean(name, ALGORITHMS)}")


def algorithm_class(name: str) -> type:
    """The stable-baselines3 class of ``name`` ("ppo" -> ``stable_baselines3.PPO``).

    Raises:
        ValueError: Unknown name.
        ImportError: stable-baselines3 is not installed (names the install command).
    """
    check_algorithm(name)
    try:
        import stable_baselines3
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError('stable-baselines3 is needed for trained models: pip install "ur3-gym[train]"') from err
    return getattr(stable_baselines3, _CLASS_NAMES[name])


def algorithm_table() -> dict[str, type]:
    """``{"ppo": PPO, "sac": SAC, "td3": TD3}`` (imports stable-baselines3)."""
    return {name: algorithm_class(name) for name in ALGORITHMS}


def _read_data(path: pathlib.Path) -> dict:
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

    The policy class recorded in the file's ``data`` names its module (``stable_baselines3.sac.policies``,
    ...), which belongs to one algorithm of the table.

    Args:
        path: A ``.zip`` saved by stable-baselines3.

    Returns:
        The algorithm's name, or None when the file's policy class is none of the table's (a custom policy).

    Raises:
        ValueError: The file is not a zip file or not a stable-baselines3 model.
    """
    data = _read_data(pathlib.Path(path))
    module = (data.get("policy_class") or {}).get("__module__")
    for name in ALGORITHMS:
        if module in {cls.__module__ for cls in algorithm_class(name).policy_aliases.values()}:
            return name
    return None


def saved_residual(path: str | pathlib.Path) -> dict | None:
    """The residual spec (``{"base": SPEC, "scale": S}``) saved in the model file ``path``, read without loading it.

    ``train.py --residual`` stores it as the model attribute ``ur3_gym.residual.RESIDUAL_ATTRIBUTE``, which SB3
    writes into the zip's ``data`` (and restores on ``load``).

    Returns:
        The dict, or None for a model trained without ``--residual``.

    Raises:
        ValueError: The file is not a zip file or not a stable-baselines3 model.
    """
    return _read_data(pathlib.Path(path)).get("ur3_gym_residual")


def saved_attribute(path: str | pathlib.Path, name: str):
    """The JSON value of the model attribute ``name`` saved in the model file ``path`` (None if absent).

    Read without loading the model: SB3 writes a model's JSON-able attributes into the zip's ``data``.

    Raises:
        ValueError: The file is not a zip file or not a stable-baselines3 model.
    """
    return _read_data(pathlib.Path(path)).get(name)
