"""Policy specs: ``analytic-ik``, ``clik-pinv:gain=10``, ... or ``ppo:PATH.zip``, parsed and turned into policies.

The built-in controllers and their specs are ``ur3_gym.controllers``' (``BUILTIN_CONTROLLERS``,
``parse_controller_spec``, ``make``); this module adds the SB3 models (``ppo|sac|td3:PATH.zip``), their
saved residual bases and their saved ``PolicyIO`` (``ur3_gym.policies.io``: the features, the action
scale and the ``preview_steps`` they were trained with), and the imitation students (``bc|dagger:PATH.zip``,
``ur3_gym.imitation.learners``) with their saved frame stack. ``policy_env_kwargs`` says which env options a model
needs (``evaluate`` builds that env for it), ``make_policy`` wraps the model so that it acts on the env's
observations.
"""

from __future__ import annotations

import os
import pathlib
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym

from ur3_gym import controllers
from ur3_gym.env.observation import observation_size, preview_steps_of
from ur3_gym.names import did_you_mean
from ur3_gym.policies.algorithms import (
    IMITATION_KEY,
    MODEL_ALGORITHMS,
    algorithm_class,
    saved_algorithm,
    saved_attribute,
)
from ur3_gym.policies.residual import RESIDUAL_ATTRIBUTE, ResidualPolicy, ResidualSpec, make_base

__all__ = ["BUILTIN_POLICIES", "DEFAULT_POLICIES", "EXTERNAL_PREFIXES", "SB3_ALGORITHMS", "TRAINED_ON",
           "EnvMismatchWarning", "PolicySpec", "env_conditions", "env_mismatch", "make_policy", "mismatch_line",
           "model_trained_on", "object_spec", "parse_policy_spec", "policy_env_kwargs", "python_factory",
           "run_trained_on", "TRAINED_ON_ATTRIBUTE", "trained_on"]  # fmt: skip

# The built-in controllers' registry (ur3_gym.controllers owns it): name -> (factory(robot, control_period,
# **args), allowed arguments with defaults).
BUILTIN_POLICIES = controllers.BUILTIN_CONTROLLERS
SB3_ALGORITHMS = MODEL_ALGORITHMS  # the model prefixes: the RL algorithms and the imitation students
DEFAULT_POLICIES = (
    "analytic-ik",
    "clik-pinv:gain=1",
    "clik-pinv:gain=10",
    "clik-transpose:gain=1",
    "clik-transpose:gain=10",
    "clik-dls:gain=1,damping=0.05",
    "clik-dls:gain=10,damping=0.05",
    "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05",
)


# Spec prefixes of policies from outside the project: an importable factory (runs that module's code), and
# exported networks (data: no pickle).
EXTERNAL_PREFIXES = ("python", "onnx", "torchscript")
_EXPORTED = {"onnx": (".onnx",), "torchscript": (".pt", ".pth")}


@dataclass(frozen=True)
class PolicySpec:
    """A parsed policy spec.

    Attributes:
        text: The spec as given (a user object's: its label).
        name: Built-in name, SB3 algorithm, ``python``, ``onnx``, ``torchscript`` or ``object``.
        args: Built-in arguments, or a ``python:`` factory's keyword arguments (empty for the others).
        path: Model file for SB3 algorithms and exported networks, else None.
        factory: For a user's policy object (``object_spec``): ``factory(env)`` gives the policy. Such a spec
            runs in this process (its object is not sent to worker processes).
    """

    text: str
    name: str
    args: dict
    path: pathlib.Path | None = None
    factory: Callable | None = field(default=None, compare=False, repr=False)

    @property
    def in_process(self) -> bool:
        """Whether its policy must act in this process (an object given in memory)."""
        return self.factory is not None

    @property
    def slug(self) -> str:
        """A file-name-safe label."""
        label = f"{self.name}_{self.path.stem}" if self.path else self.text
        return re.sub(r"[^A-Za-z0-9._-]+", "_", label)


def _parse_model_spec(text: str, name: str, rest: str) -> PolicySpec:
    if not rest:
        raise ValueError(f"policy {text!r}: expected {name}:PATH.zip, a model saved by train.py")
    path = pathlib.Path(rest)
    if not path.is_file() and path.with_suffix(".zip").is_file():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise ValueError(f"policy {text!r}: model file {str(path)!r} does not exist")
    try:
        saved = saved_algorithm(path)
    except ValueError as err:
        raise ValueError(f"policy {text!r}: {err}") from None
    if saved is not None and saved != name:
        raise ValueError(
            f"policy {text!r}: {str(path)!r} was saved by {saved.upper()}, not {name.upper()}; use {saved}:{rest}"
        )
    return PolicySpec(text, name, {}, path)


def parse_policy_spec(text: str) -> PolicySpec:
    """Parse ``name[:key=value,...]`` or ``algo:PATH.zip``.

    Args:
        text: The spec.

    Returns:
        The parsed spec.

    Raises:
        ValueError: Unknown name or argument, bad value, missing model file, or a model file saved by
            another algorithm than the spec names (or not a model at all).
    """
    name, _, rest = text.partition(":")
    if name in SB3_ALGORITHMS:
        return _parse_model_spec(text, name, rest)
    if name not in BUILTIN_POLICIES and name not in EXTERNAL_PREFIXES:
        controllers.load_plugins()  # an installed package's controller (entry points), registered on first need
    if name == "python":
        return _parse_python_spec(text, rest)
    if name in _EXPORTED:
        path = pathlib.Path(rest)
        if not rest or not path.is_file():
            raise ValueError(f"policy {text!r}: expected {name}:PATH{_EXPORTED[name][0]}, an existing file"
                             + (f"; {str(path)!r} does not exist" if rest else ""))  # fmt: skip
        return PolicySpec(text, name, {}, path)
    if name not in BUILTIN_POLICIES:
        valid = [*BUILTIN_POLICIES, *(f"{a}:PATH.zip" for a in SB3_ALGORITHMS), "python:MODULE:ATTRIBUTE",
                 "onnx:PATH.onnx", "torchscript:PATH.pt"]  # fmt: skip
        raise ValueError(
            f"policy {text!r}: unknown policy {name!r}; expected one of {valid}.{did_you_mean(name, valid)}"
        )
    parsed = controllers.parse_controller_spec(text, label="policy")
    return PolicySpec(text, parsed.name, parsed.args)


def _parse_python_spec(text: str, rest: str) -> PolicySpec:
    """``python:package.module:attribute[:key=value,...]``: the factory's module, attribute and arguments."""
    module, _, tail = rest.partition(":")
    attribute, _, arguments = tail.partition(":")
    if not module or not attribute:
        raise ValueError(f"policy {text!r}: expected python:package.module:attribute[:key=value,...]")
    return PolicySpec(text, "python", {"module": module, "attribute": attribute,
                                       "kwargs": _key_values(arguments, text)})  # fmt: skip


def _key_values(text: str, spec: str) -> dict:
    """``key=value,...`` with each value read as a Python literal (a number, a list, ...), else kept as text."""
    import ast

    out = {}
    for item in filter(None, text.split(",")):
        key, eq, value = item.partition("=")
        if not eq or not key.isidentifier():
            raise ValueError(f"policy {spec!r}: expected arguments key=value, got {item!r}")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def python_factory(spec: PolicySpec) -> Callable:
    """The factory a ``python:`` spec names, imported (this runs that module's code).

    Raises:
        ValueError: The module cannot be imported or has no such attribute (with close matches), or the
            attribute is not callable.
    """
    import importlib

    module, attribute = spec.args["module"], spec.args["attribute"]
    here = os.getcwd()
    added = here not in sys.path
    if added:  # a module of the current folder imports as with python -m (a script's folder is not the cwd)
        sys.path.append(here)
    try:
        mod = importlib.import_module(module)
    except ImportError as err:
        import pkgutil

        top = sorted({m.name for m in pkgutil.iter_modules()})
        missing = getattr(err, "name", None) or module
        hint = did_you_mean(missing.split(".")[0], top) if missing.split(".")[0] == module.split(".")[0] else ""
        raise ValueError(f"policy {spec.text!r}: cannot import {module!r} ({err}).{hint}") from None
    finally:
        if added:
            sys.path.remove(here)
    if not hasattr(mod, attribute):
        names = [n for n in dir(mod) if not n.startswith("_")]
        raise ValueError(f"policy {spec.text!r}: module {module!r} has no attribute {attribute!r}."
                         + did_you_mean(attribute, names))  # fmt: skip
    factory = getattr(mod, attribute)
    if not callable(factory):
        raise ValueError(f"policy {spec.text!r}: {module}.{attribute} is a {type(factory).__name__}, expected a "
                         "factory called as factory(env, **arguments) that returns a policy")  # fmt: skip
    return factory


def object_spec(policy, label: str) -> PolicySpec:
    """The spec of a user's policy object (``evaluate``'s ``policies`` may hold objects): labelled ``label``."""
    from ur3_gym.policies.user import user_policy

    wrapped = user_policy(policy, label)
    return PolicySpec(wrapped.label, "object", {}, None, factory=lambda env: wrapped)


def _policy_io(spec: PolicySpec, data, observation_shape=None):
    """The model's ``PolicyIO`` (``ur3_gym.policies.io``; needs SB3).

    The saved one (``data``), or for a model saved before models carried one, the raw observation of its shape
    (``observation_shape``).
    """
    from ur3_gym.policies.io import PolicyIO

    if data is None:
        k = preview_steps_of(observation_shape[0]) if observation_shape else 0
        return PolicyIO(preview_steps=k)
    try:
        return PolicyIO.from_dict(data)
    except ValueError as err:
        raise ValueError(f"policy {spec.text!r}: {err}") from None


def policy_env_kwargs(spec: PolicySpec) -> dict:
    """The env options the policy needs beyond the evaluation's.

    ``{"preview_steps": k}`` for a model trained with k previewed poses (0 included), read from the model file
    without loading it; ``{}`` for a model saved before models carried a ``PolicyIO`` (it observes 39 entries).
    For a built-in controller, the options its spec declares (``controllers.required_env_options``: the MPC's
    preview of its horizon; ``{}`` for the others).
    """
    if spec.path is None:
        if spec.factory is None and spec.name in controllers.BUILTIN_CONTROLLERS:
            return controllers.required_env_options(controllers.ControllerSpec(spec.text, spec.name, spec.args))
        return {}
    if spec.name in _EXPORTED:
        from ur3_gym.policies.exported import load_network

        data = load_network(spec.path, spec.name).metadata.get("policy_io")
        return {"preview_steps": _policy_io(spec, data).preview_steps} if data is not None else {}
    from ur3_gym.policies.io import IO_ATTRIBUTE

    data = saved_attribute(spec.path, IO_ATTRIBUTE)
    k = _policy_io(spec, data).preview_steps if data is not None else 0
    return {"preview_steps": k}


# The env options a model is tied to: the arm it learned (its kinematics), the backend's dynamics and the
# realism it saw. A model scored under others runs zero-shot, which a record should say rather than hide.
TRAINED_ON = ("robot", "sim", "realism")
# The model attribute train.py saves them in (``env_conditions`` of the run's env), so a copied zip still says.
TRAINED_ON_ATTRIBUTE = "ur3_gym_trained_on"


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


def run_trained_on(model_path: str | pathlib.Path) -> dict | None:
    """The ``TRAINED_ON`` options of the ``train.py`` run a model zip is in, from its ``config.yaml``; else None.

    The run folder is the zip's (``RUN/best_model.zip``, ``RUN/final_model.zip``) or, for a checkpoint, the one
    above ``checkpoints/``. A zip elsewhere (a copy, such as the shipped models) or beside a file that is no
    run's config gives None: nothing is known, so nothing is said.
    """
    import yaml

    from ur3_gym.names import resolved_env_kwargs

    path = pathlib.Path(model_path)
    config = (path.parent.parent if path.parent.name == "checkpoints" else path.parent) / "config.yaml"
    try:
        cfg = yaml.safe_load(config.read_text()) if config.is_file() else None
    except (OSError, yaml.YAMLError):
        return None
    if not (isinstance(cfg, dict) and isinstance(cfg.get("env_kwargs"), dict) and cfg.get("env_id") in gym.registry):
        return None
    try:
        return env_conditions(resolved_env_kwargs(cfg["env_id"], cfg["env_kwargs"]))
    except (TypeError, ValueError):  # a config edited by hand into something no env takes
        return None


def trained_on(spec: PolicySpec) -> dict | None:
    """The robot, backend and realism a model spec was trained on, or None where the model does not say.

    A model zip: what it saved (``TRAINED_ON_ATTRIBUTE``, every zip ``train.py`` writes), else its run's
    ``config.yaml`` (``run_trained_on``); an exported file: its metadata's ``trained_on`` (``export_model``
    copies it from the run); a controller or a user's policy: None.
    """
    if spec.path is None or spec.factory is not None:
        return None
    if spec.name in _EXPORTED:
        from ur3_gym.policies.exported import load_network

        saved = load_network(spec.path, spec.name).metadata.get("trained_on")
        return dict(saved) if isinstance(saved, dict) else None
    return model_trained_on(spec.path)


def model_trained_on(model_path: str | pathlib.Path) -> dict | None:
    """The ``TRAINED_ON`` options a model zip saved (``TRAINED_ON_ATTRIBUTE``), else its run's; None if neither says."""
    from ur3_gym.policies.algorithms import saved_attribute

    try:
        saved = saved_attribute(model_path, TRAINED_ON_ATTRIBUTE)
    except ValueError:  # not a model zip: loading it says so, in its own words
        saved = None
    return dict(saved) if isinstance(saved, dict) else run_trained_on(model_path)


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


def make_policy(spec: PolicySpec, env: gym.Env):
    """The policy object (with SB3's ``predict``) for a spec, configured for ``env``'s robot, period and control mode.

    Args:
        spec: Parsed spec.
        env: The environment the policy will act in; for a model, one with the model's ``preview_steps``
            (``policy_env_kwargs``).

    Returns:
        A built-in controller, a loaded SB3 model, or for a model with features or an action scale a
        ``TrainedPolicy`` around it (``ur3_gym.policies.io``), and for a model trained with
        ``train.py --residual`` a ``ResidualPolicy`` of that and its saved base controller, scale and gate; for
        a student (``train.py --algo bc|dagger``, frame-stacked with ``--frame-stack K``) a ``StudentPolicy``
        that keeps its last K observations.

    Raises:
        ValueError: The model observes another shape than the environment gives, or its saved residual spec
            or policy io is not one.
    """
    if spec.factory is not None:
        return spec.factory(env)
    if spec.name == "python":
        from ur3_gym.policies.user import PolicyFailure, user_policy

        factory = python_factory(spec)
        try:
            made = factory(env, **spec.args["kwargs"])
        except TypeError as err:
            raise ValueError(f"policy {spec.text!r}: the factory is called as factory(env, **arguments): {err}"
                             ) from None  # fmt: skip
        except Exception as err:
            raise PolicyFailure(f"policy {spec.text!r}: its factory raised {type(err).__name__}: {err}") from err
        return user_policy(made, spec.text)
    if spec.path is None:
        made = controllers.make(controllers.ControllerSpec(spec.text, spec.name, spec.args), env)
        if isinstance(made, controllers.Controller):
            return made
        from ur3_gym.policies.user import user_policy

        return user_policy(made, spec.text)  # a registered plugin's controller: its actions checked
    from ur3_gym.policies.inference import deterministic_actor
    from ur3_gym.policies.io import IO_ATTRIBUTE, TrainedPolicy

    if spec.name in _EXPORTED:  # data, no pickle: the network and what its metadata says
        from ur3_gym.policies.exported import load_network

        model = load_network(spec.path, spec.name)
        saved = {IMITATION_KEY: model.metadata.get("frame_stack"), IO_ATTRIBUTE: model.metadata.get("policy_io"),
                 RESIDUAL_ATTRIBUTE: model.metadata.get("residual")}  # fmt: skip
    else:
        model = algorithm_class(spec.name).load(spec.path, device="cpu")
        saved = {key: getattr(model, key, None) for key in (IMITATION_KEY, IO_ATTRIBUTE, RESIDUAL_ATTRIBUTE)}
    if saved[IMITATION_KEY] is not None:  # a student: it may read a stack of observations and past actions
        from ur3_gym.policies.students import student_policy

        commands = model.command_history  # a student's, or an exported student network's (its metadata)
        stacked = (model.frame_stack * env.observation_space.shape[0] + 6 * commands,)
        if model.observation_space.shape != stacked:
            raise ValueError(
                f"policy {spec.text!r}: student observes shape {model.observation_space.shape}, the environment "
                f"gives {env.observation_space.shape} (x {model.frame_stack} frames + {commands} commands: {stacked})"
            )
        return student_policy(model)
    io = _policy_io(spec, saved[IO_ATTRIBUTE], model.observation_space.shape)
    if env.observation_space.shape != (io.observation_size,) or model.observation_space.shape != (io.feature_size,):
        raise ValueError(
            f"policy {spec.text!r}: model observes shape {(io.observation_size,)} (preview_steps="
            f"{io.preview_steps}), the environment gives {env.observation_space.shape}"
            + (f"; build the env with preview_steps={io.preview_steps}" if io.observation_size != observation_size()
               else "")
        )
    acting = TrainedPolicy(model, io) if io.wraps else deterministic_actor(model)  # SB3's actions, without upkeep
    if saved[RESIDUAL_ATTRIBUTE] is None:
        return acting
    try:
        residual = ResidualSpec.from_dict(saved[RESIDUAL_ATTRIBUTE])
    except ValueError as err:
        raise ValueError(f"policy {spec.text!r}: {err}") from None
    return ResidualPolicy(acting, make_base(residual, env=env), residual.scale, residual)
