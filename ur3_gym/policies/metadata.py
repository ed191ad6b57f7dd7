"""What a model file says about itself, read once: its policy io, residual base, student frames and training conditions.

A model zip (``train.py``'s, SB3's format) keeps its JSON-able attributes in its ``data`` entry; this module owns the
names of the ones ur3_gym saves (``IO_ATTRIBUTE``, ``RESIDUAL_ATTRIBUTE``, ``IMITATION_KEY``,
``TRAINED_ON_ATTRIBUTE``), reads that entry without loading the model (``read_model_data``), and holds what it
says as one ``ModelMetadata``; an exported network (``ur3_gym.policies.exported``) carries the same in its own
metadata, read into the same object. A policy spec keeps it from its parse on (``ur3_gym.policies.specs``), so the
env options, the training conditions and the policy of one model file come from one read.

The training conditions (``TRAINED_ON``: the robot, backend and realism a model learned on) are compared with the
ones it is scored on here too (``env_mismatch``, ``mismatch_line``).
"""

from __future__ import annotations

import json
import pathlib
import zipfile
from dataclasses import dataclass

__all__ = ["IMITATION_KEY", "IO_ATTRIBUTE", "RESIDUAL_ATTRIBUTE", "TRAINED_ON", "TRAINED_ON_ATTRIBUTE",
           "EnvMismatchWarning", "ModelMetadata", "env_conditions", "env_mismatch", "mismatch_line",
           "model_trained_on", "read_model_data", "run_trained_on"]  # fmt: skip

# The SB3 model attributes that ur3_gym saves (JSON values: SB3 writes them into the zip's data and restores them
# on load). A model's PolicyIO (ur3_gym.policies.io):
IO_ATTRIBUTE = "ur3_gym_io"
# A residual agent's base controller, scale and gate (ur3_gym.policies.residual.ResidualSpec):
RESIDUAL_ATTRIBUTE = "ur3_gym_residual"
# A student's algorithm, expert and frame stack (ur3_gym.imitation.learners, ur3_gym.policies.students):
IMITATION_KEY = "ur3_gym_imitation"
# The env options a model is tied to: the arm it learned (its kinematics), the backend's dynamics and the
# realism it saw. A model scored under others runs zero-shot, which a record should say rather than hide.
TRAINED_ON = ("robot", "sim", "realism")
# The model attribute train.py saves them in (``env_conditions`` of the run's env), so a copied zip still says.
TRAINED_ON_ATTRIBUTE = "ur3_gym_trained_on"


def read_model_data(path: pathlib.Path) -> dict:
    """The JSON ``data`` entry of a model zip (SB3's), read without loading the model.

    Raises:
        ValueError: The file is not a zip file, not a stable-baselines3 model, or damaged.
    """
    if not zipfile.is_zipfile(path):
        raise ValueError(f"model file {str(path)!r} is not a zip file (train.py saves models as .zip)")
    try:
        with zipfile.ZipFile(path) as archive:
            return json.loads(archive.read("data"))
    except KeyError:
        raise ValueError(f"model file {str(path)!r} is a zip file but not a stable-baselines3 model") from None
    except (zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"model file {str(path)!r} is damaged: {err}") from None


@dataclass(frozen=True)
class ModelMetadata:
    """What a model file says about the policy it holds, as saved (JSON values; each None where it says nothing).

    The values are checked where they are used (``PolicyIO.from_dict``, ``ResidualSpec.from_dict``), so that a
    bad one fails with the spec that named the file.

    Attributes:
        policy_io: The saved ``PolicyIO`` dict (``IO_ATTRIBUTE``).
        residual: The saved residual spec dict (``RESIDUAL_ATTRIBUTE``): the model is a residual agent.
        imitation: A student's saved data (``IMITATION_KEY``) or, for an exported student, its frame stack: the
            model is a student.
        trained_on: The robot, backend and realism it was trained on (``TRAINED_ON``), from the file or, for a
            zip, from its run's ``config.yaml`` (``run_trained_on``).
    """

    policy_io: dict | None = None
    residual: dict | None = None
    imitation: dict | int | None = None
    trained_on: dict | None = None

    @property
    def student(self) -> bool:
        """Whether the model is an imitation student (it may read a stack of observations and past actions)."""
        return self.imitation is not None

    @classmethod
    def of_zip(cls, path: str | pathlib.Path, data: dict) -> ModelMetadata:
        """A model zip's metadata from its ``data`` entry (``read_model_data``); its run's config for ``trained_on``."""
        return cls(data.get(IO_ATTRIBUTE), data.get(RESIDUAL_ATTRIBUTE), data.get(IMITATION_KEY),
                   _trained_on(data.get(TRAINED_ON_ATTRIBUTE), path))  # fmt: skip

    @classmethod
    def of_model(cls, model) -> ModelMetadata:
        """A loaded SB3 model's metadata, from the attributes its load restored (``trained_on`` left out)."""
        return cls(getattr(model, IO_ATTRIBUTE, None), getattr(model, RESIDUAL_ATTRIBUTE, None),
                   getattr(model, IMITATION_KEY, None))  # fmt: skip

    @classmethod
    def of_network(cls, metadata: dict) -> ModelMetadata:
        """An exported network's metadata (``ur3_gym.policies.exported.export_model`` wrote it from the zip's)."""
        saved = metadata.get("trained_on")
        return cls(metadata.get("policy_io"), metadata.get("residual"), metadata.get("frame_stack"),
                   dict(saved) if isinstance(saved, dict) else None)  # fmt: skip


def _trained_on(saved, model_path) -> dict | None:
    return dict(saved) if isinstance(saved, dict) else run_trained_on(model_path)


def model_trained_on(model_path: str | pathlib.Path) -> dict | None:
    """The ``TRAINED_ON`` options a model zip saved (``TRAINED_ON_ATTRIBUTE``), else its run's; None if neither says."""
    try:
        saved = read_model_data(pathlib.Path(model_path)).get(TRAINED_ON_ATTRIBUTE)
    except ValueError:  # not a model zip: loading it says so, in its own words
        saved = None
    return _trained_on(saved, model_path)


def run_trained_on(model_path: str | pathlib.Path) -> dict | None:
    """The ``TRAINED_ON`` options of the ``train.py`` run a model zip is in, from its ``config.yaml``; else None.

    The run folder is the zip's (``RUN/best_model.zip``, ``RUN/final_model.zip``) or, for a checkpoint, the one
    above ``checkpoints/`` (``RunFolder.of_model``). A zip elsewhere (a copy, such as the shipped models) or beside
    a file that is no run's config gives None: nothing is known, so nothing is said.
    """
    import gymnasium as gym

    from ur3_gym.names import resolved_env_kwargs
    from ur3_gym.records import RunFolder

    try:
        cfg = RunFolder.of_model(model_path).config
    except (OSError, ValueError):  # not a run folder, or a config that does not parse
        return None
    if not (isinstance(cfg.get("env_kwargs"), dict) and cfg.get("env_id") in gym.registry):
        return None
    try:
        return env_conditions(resolved_env_kwargs(cfg["env_id"], cfg["env_kwargs"]))
    except (TypeError, ValueError):  # a config edited by hand into something no env takes
        return None


class EnvMismatchWarning(UserWarning):
    """A model scored on another robot, backend or realism than it was trained on (``TRAINED_ON``)."""


def _realism_name(value):
    """A realism as records name it: its preset's name where it is one unchanged, else its fields."""
    from ur3_gym.realism import PRESETS, resolve_realism

    realism = resolve_realism(value)
    return realism.preset if PRESETS.get(realism.preset) == realism else realism.as_dict()


def env_conditions(resolved: dict) -> dict:
    """The ``TRAINED_ON`` options of an env's resolved keyword arguments (``names.resolved_env_kwargs``)."""
    return {k: _realism_name(resolved.get(k)) if k == "realism" else resolved.get(k) for k in TRAINED_ON}


def _realism_fields(value) -> dict:
    """A recorded realism's fields, whatever its preset label: a modified preset records itself as ``NAME+``."""
    from ur3_gym.realism import resolve_realism

    if isinstance(value, dict):  # Realism.as_dict holds every field: the label adds nothing, and NAME+ resolves to none
        value = {k: v for k, v in value.items() if k != "preset"}
    return {k: v for k, v in resolve_realism(value).as_dict().items() if k != "preset"}


def env_mismatch(trained: dict, scored: dict) -> list[str]:
    """The ``TRAINED_ON`` options that differ between a model's training and its scoring (realisms by value)."""
    differ = []
    for key in TRAINED_ON:
        a, b = trained.get(key), scored.get(key)
        same = _realism_fields(a) == _realism_fields(b) if key == "realism" else a == b
        if not same:
            differ.append(key)
    return differ


def mismatch_line(policy: str, env_id: str, trained: dict, scored: dict) -> str | None:
    """The one line of a model scored off its training conditions, or None where they are the same."""
    differ = env_mismatch(trained, scored)
    if not differ:
        return None
    was = ", ".join(f"{k}={trained.get(k)}" for k in differ)
    now = ", ".join(f"{k}={scored.get(k)}" for k in differ)
    return (f"policy {policy!r} was trained with {was} and is scored on {env_id} with {now}: its scores are of a "
            "model out of its training conditions (the record keeps both, trained_on and scored_on)")  # fmt: skip
