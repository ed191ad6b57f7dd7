"""Policy specs and the registry of their kinds: ``clik-dls:gain=10``, ``ppo:PATH.zip``, ``onnx:PATH.onnx``, ...

The design behind it: ``docs/design.md``, section ``ur3_gym.policies.specs``.
"""

from __future__ import annotations

import copy
import os
import pathlib
import re
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import gymnasium as gym

from ur3_gym import controllers
from ur3_gym.env.observation import observation_size, preview_steps_of
from ur3_gym.names import did_you_mean
from ur3_gym.policies.algorithms import ALGORITHMS, IMITATION_ALGORITHMS, algorithm_class, algorithm_of
from ur3_gym.policies.metadata import (
    TRAINED_ON,
    TRAINED_ON_ATTRIBUTE,
    EnvMismatchWarning,
    ModelMetadata,
    env_conditions,
    env_mismatch,
    mismatch_line,
    read_model_data,
)
from ur3_gym.policies.residual import ResidualPolicy, ResidualSpec, make_base

# TRAINED_ON ... mismatch_line: the metadata module's (the training conditions), re-exported for their importers.
__all__ = ["DEFAULT_POLICIES", "POLICY_KINDS", "TRAINED_ON", "TRAINED_ON_ATTRIBUTE", "EnvMismatchWarning",
           "PolicyKind", "PolicySpec", "env_conditions", "env_mismatch", "kind_of", "make_policy",
           "mismatch_line", "model_metadata", "object_spec", "parse_policy_spec", "policy_copy", "policy_env_kwargs",
           "policy_kind", "python_factory", "register_policy_kind", "stored_spec", "trained_on"]  # fmt: skip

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


@dataclass(frozen=True)
class PolicySpec:
    """A parsed policy spec.

    Attributes:
        text: The spec as given (a user object's: its label).
        name: Its prefix (a controller's name, an SB3 algorithm, ``python``, ``onnx``, ...; its kind's, see
            ``policy_kind``), or ``object``.
        args: A controller's arguments, or a ``python:`` factory's keyword arguments (empty for the models).
        path: Model file for SB3 algorithms and exported networks, else None.
        factory: For a user's policy object (``object_spec``): ``factory(env)`` gives the policy. Such a spec
            runs in this process (its object is not sent to worker processes).
        metadata: What the model file says about its policy (``ur3_gym.policies.metadata``), read at parse; None
            for a spec without a model file.
    """

    text: str
    name: str
    args: dict
    path: pathlib.Path | None = None
    factory: Callable | None = field(default=None, compare=False, repr=False)
    metadata: ModelMetadata | None = field(default=None, compare=False, repr=False)

    @property
    def in_process(self) -> bool:
        """Whether its policy must act in this process (an object given in memory)."""
        return self.factory is not None

    @property
    def slug(self) -> str:
        """A file-name-safe label."""
        label = f"{self.name}_{self.path.stem}" if self.path else self.text
        return re.sub(r"[^A-Za-z0-9._-]+", "_", label)


def _no_env_options(spec: PolicySpec) -> dict:
    return {}


@dataclass(frozen=True)
class PolicyKind:
    """One kind of policy spec: the prefixes it claims, and how its specs parse, shape their env and become policies.

    A spec's prefix is its text before the first ``:``; ``parse_policy_spec`` hands the spec to the kind that
    claims it. Every function gets the spec (``PolicySpec``) that the kind's ``parse`` returned, in this process or,
    pickled, in a worker's (a kind registered at runtime must then be registered there too: register it where
    its module is imported).

    Attributes:
        name: The kind's name, its key in ``POLICY_KINDS``.
        prefixes: The spec prefixes that are this kind's. The controllers' kind has none: a prefix that no kind
            claims is a controller's name (``ur3_gym.controllers``' registry, the installed plugins included).
        forms: How the error for an unknown spec lists the kind (``ppo:PATH.zip``), or a function that gives them
            then (the controllers': their registry's names); default ``PREFIX:...`` of each prefix.
        parse: ``parse(text, prefix, rest)`` -> its ``PolicySpec`` (``rest``: the text after the first ``:``);
            ValueError, one line starting ``policy 'TEXT':``, for bad input. None: not written as text (a policy
            object, ``object_spec``).
        make: ``make(spec, env)`` -> the policy (an object with SB3's ``predict``), configured for ``env``.
        env_options: ``env_options(spec)`` -> the env options the policy needs beyond the evaluation's (a model's
            ``preview_steps``, the MPC's preview); the evaluation builds that env for it.
        copy: ``copy(spec, policy, env)`` -> a second instance of a policy ``make`` gave (the batched suites time
            single observations with it); None: ``make`` again.
        read_metadata: ``read_metadata(path, prefix)`` -> the ``ModelMetadata`` of a kind with a model file (for a
            spec built without ``parse``); None: its specs have none.
        runs_torch: Whether its policies may run torch (the evaluation then sets torch's thread count).
    """

    name: str
    prefixes: tuple[str, ...]
    parse: Callable[[str, str, str], PolicySpec] | None
    make: Callable
    forms: tuple[str, ...] | Callable[[], Iterable[str]] = ()
    env_options: Callable[[PolicySpec], dict] = _no_env_options
    copy: Callable | None = None
    read_metadata: Callable[[pathlib.Path, str], ModelMetadata] | None = None
    runs_torch: bool = True

    def expected(self) -> list[str]:
        """The forms an error lists for the kind: its ``forms``, or ``PREFIX:...`` of each prefix."""
        forms = self.forms() if callable(self.forms) else self.forms
        return list(forms or (f"{prefix}:..." for prefix in self.prefixes))


# Every kind of spec by name, in the order an error lists them (the controllers first). ``register_policy_kind``
# adds one; nothing outside this module tells a spec's kind by its name.
POLICY_KINDS: dict[str, PolicyKind] = {}
_CONTROLLER, _OBJECT = "controller", "object"


def register_policy_kind(kind: PolicyKind) -> PolicyKind:
    """Add a kind of policy spec to ``POLICY_KINDS``: its prefixes become specs of ``parse_policy_spec``.

    Returns:
        ``kind``.

    Raises:
        ValueError: The name is a registered kind's, a prefix is another kind's or a controller's, or a prefix is
            no plain name (it may not hold ``:``).
    """
    if kind.name in POLICY_KINDS:
        raise ValueError(f"policy kind {kind.name!r}: already registered; expected a new name, not one of "
                         f"{list(POLICY_KINDS)}")  # fmt: skip
    for prefix in kind.prefixes:
        owner = _claimed(prefix)
        if owner is not None:
            raise ValueError(f"policy kind {kind.name!r}: prefix {prefix!r} is the {owner.name!r} kind's already")
        if not prefix or ":" in prefix:
            raise ValueError(f"policy kind {kind.name!r}: expected prefixes without ':', got {prefix!r}")
    POLICY_KINDS[kind.name] = kind
    return kind


def _claimed(prefix: str) -> PolicyKind | None:
    """The kind whose prefix ``prefix`` is, or the controllers' for a registered controller's name; else None."""
    for kind in POLICY_KINDS.values():
        if prefix in kind.prefixes:
            return kind
    return POLICY_KINDS[_CONTROLLER] if prefix in controllers.BUILTIN_CONTROLLERS else None


def kind_of(prefix: str) -> PolicyKind | None:
    """The kind a spec prefix names (``ppo`` -> the SB3 models', ``clik-dls`` -> the controllers'), or None.

    A prefix that no kind claims and no controller has loads the installed plugin controllers first (entry
    points, once).
    """
    kind = _claimed(prefix)
    if kind is None:
        controllers.load_plugins()  # an installed package's controller (entry points), registered on first need
        kind = _claimed(prefix)
    return kind


def policy_kind(spec: PolicySpec) -> PolicyKind:
    """The kind of a spec: a policy object's, or the one its prefix names.

    Raises:
        ValueError: No kind claims the spec's name (a spec built by hand, or read back, of an unknown kind).
    """
    kind = POLICY_KINDS[_OBJECT] if spec.factory is not None else kind_of(spec.name)
    if kind is None:
        raise ValueError(f"policy {spec.text!r}: unknown policy {spec.name!r}; expected one of {_expected()}")
    return kind


def _expected() -> list[str]:
    return [form for kind in POLICY_KINDS.values() for form in kind.expected()]


def parse_policy_spec(text: str) -> PolicySpec:
    """Parse ``name[:key=value,...]``, ``algo:PATH.zip`` or any registered kind's spec (``POLICY_KINDS``).

    Args:
        text: The spec.

    Returns:
        The parsed spec; a model file's metadata read with it.

    Raises:
        ValueError: Unknown name or argument, bad value, missing model file, or a model file saved by
            another algorithm than the spec names (or not a model at all).
    """
    name, _, rest = text.partition(":")
    kind = kind_of(name)
    if kind is None or kind.parse is None:
        valid = _expected()
        raise ValueError(
            f"policy {text!r}: unknown policy {name!r}; expected one of {valid}.{did_you_mean(name, valid)}"
        )
    return kind.parse(text, name, rest)


def stored_spec(text: str) -> PolicySpec:
    """The spec of a stored record's policy, parsed without its file (not read, nor checked): for names and slugs.

    A kind's spec with a model file (``read_metadata``) gets the path, so that its slug is the one its files were
    written under; any other text (a controller's, one of an unknown kind) keeps its text as its slug.
    """
    name, _, rest = text.partition(":")
    kind = _claimed(name)
    return PolicySpec(text, name, {}, pathlib.Path(rest) if kind is not None and kind.read_metadata else None)


def model_metadata(spec: PolicySpec) -> ModelMetadata | None:
    """What a spec's model file says (``ur3_gym.policies.metadata``): read at parse, or now for a hand-built spec."""
    if spec.metadata is not None or spec.path is None or spec.factory is not None:
        return spec.metadata
    read = policy_kind(spec).read_metadata
    return read(spec.path, spec.name) if read is not None else None


def policy_env_kwargs(spec: PolicySpec) -> dict:
    """The env options the policy needs beyond the evaluation's (its kind's ``env_options``).

    ``{"preview_steps": k}`` for a model trained with k previewed poses (0 included), from the metadata read at
    parse; ``{}`` for an exported network without a ``PolicyIO``. For a built-in controller, the options its spec
    declares (``controllers.required_env_options``: the MPC's preview of its horizon; ``{}`` for the others).
    """
    return policy_kind(spec).env_options(spec)


def trained_on(spec: PolicySpec) -> dict | None:
    """The robot, backend and realism a model spec was trained on, or None where the model does not say.

    A model zip: what it saved (``TRAINED_ON_ATTRIBUTE``, every zip ``train.py`` writes), else its run's
    ``config.yaml`` (``metadata.run_trained_on``); an exported file: its metadata's ``trained_on``
    (``export_model`` copies it from the run); a controller or a user's policy: None.
    """
    try:
        metadata = model_metadata(spec)
    except ValueError:  # not a model file: loading it says so, in its own words
        return None
    return metadata.trained_on if metadata is not None else None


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
        that keeps its last K observations; for another kind, what its ``make`` gives.

    Raises:
        ValueError: The model observes another shape than the environment gives, or its saved residual spec
            or policy io is not one.
    """
    return policy_kind(spec).make(spec, env)


def policy_copy(spec: PolicySpec, policy, env: gym.Env):
    """A second instance of ``policy`` (``make_policy(spec, env)``'s) for ``env``: its kind's ``copy``, else made again.

    A model's is a copy in memory, so its file is not read again.
    """
    kind = policy_kind(spec)
    return kind.copy(spec, policy, env) if kind.copy is not None else kind.make(spec, env)


def object_spec(policy, label: str) -> PolicySpec:
    """The spec of a user's policy object (``evaluate``'s ``policies`` may hold objects): labelled ``label``."""
    from ur3_gym.policies.user import user_policy

    wrapped = user_policy(policy, label)
    return PolicySpec(wrapped.label, _OBJECT, {}, None, factory=lambda env: wrapped)


# ------------------------------------------------------------------------------------------------ controllers


def _controller_spec(spec: PolicySpec) -> controllers.ControllerSpec:
    return controllers.ControllerSpec(spec.text, spec.name, spec.args)


def _parse_controller(text: str, name: str, rest: str) -> PolicySpec:
    parsed = controllers.parse_controller_spec(text, label="policy")
    return PolicySpec(text, parsed.name, parsed.args)


def _make_controller(spec: PolicySpec, env: gym.Env):
    made = controllers.make(_controller_spec(spec), env)
    if isinstance(made, controllers.Controller):
        return made
    from ur3_gym.policies.user import user_policy

    return user_policy(made, spec.text)  # a registered plugin's controller: its actions checked


# ------------------------------------------------------------------------------------ model files and networks


def _parse_model_spec(text: str, name: str, rest: str) -> PolicySpec:
    if not rest:
        raise ValueError(f"policy {text!r}: expected {name}:PATH.zip, a model saved by train.py")
    path = pathlib.Path(rest)
    if not path.is_file() and path.with_suffix(".zip").is_file():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise ValueError(f"policy {text!r}: model file {str(path)!r} does not exist")
    try:
        data = read_model_data(path)  # the one read of the file before its model is loaded
    except ValueError as err:
        raise ValueError(f"policy {text!r}: {err}") from None
    saved = algorithm_of(data)
    if saved is not None and saved != name:
        raise ValueError(
            f"policy {text!r}: {str(path)!r} was saved by {saved.upper()}, not {name.upper()}; use {saved}:{rest}"
        )
    return PolicySpec(text, name, {}, path, metadata=ModelMetadata.of_zip(path, data))


def _zip_metadata(path: pathlib.Path, name: str) -> ModelMetadata:
    return ModelMetadata.of_zip(path, read_model_data(path))


def _zip_env_options(spec: PolicySpec) -> dict:
    data = model_metadata(spec).policy_io
    k = _policy_io(spec, data).preview_steps if data is not None else 0
    return {"preview_steps": k}


def _make_zip_policy(spec: PolicySpec, env: gym.Env):
    model = algorithm_class(spec.name).load(spec.path, device="cpu")
    return _model_policy(spec, model, ModelMetadata.of_model(model), env)


_EXPORTED = {"onnx": (".onnx",), "torchscript": (".pt", ".pth")}


def _parse_network_spec(text: str, name: str, rest: str) -> PolicySpec:
    path = pathlib.Path(rest)
    if not rest or not path.is_file():
        raise ValueError(f"policy {text!r}: expected {name}:PATH{_EXPORTED[name][0]}, an existing file"
                         + (f"; {str(path)!r} does not exist" if rest else ""))  # fmt: skip
    return PolicySpec(text, name, {}, path, metadata=_network_metadata(path, name))


def _network_metadata(path: pathlib.Path, name: str) -> ModelMetadata:
    from ur3_gym.policies.exported import load_network

    return ModelMetadata.of_network(load_network(path, name).metadata)


def _network_env_options(spec: PolicySpec) -> dict:
    data = model_metadata(spec).policy_io
    return {"preview_steps": _policy_io(spec, data).preview_steps} if data is not None else {}


def _make_network_policy(spec: PolicySpec, env: gym.Env):
    from ur3_gym.policies.exported import load_network

    model = load_network(spec.path, spec.name)  # data, no pickle: the network and what its metadata says
    return _model_policy(spec, model, ModelMetadata.of_network(model.metadata), env)


def _copy_model_policy(spec: PolicySpec, policy, env: gym.Env):
    return copy.deepcopy(policy)  # the weights copied in memory: the file is not read again


def _model_policy(spec: PolicySpec, model, saved: ModelMetadata, env: gym.Env):
    """The policy of a loaded model (a zip's SB3 model or an exported ``Network``) as its metadata says."""
    from ur3_gym.policies.inference import deterministic_actor
    from ur3_gym.policies.io import TrainedPolicy

    if saved.student:  # a student: it may read a stack of observations and past actions
        from ur3_gym.policies.students import student_policy

        commands = model.command_history  # a student's, or an exported student network's (its metadata)
        stacked = (model.frame_stack * env.observation_space.shape[0] + 6 * commands,)
        if model.observation_space.shape != stacked:
            raise ValueError(
                f"policy {spec.text!r}: student observes shape {model.observation_space.shape}, the environment "
                f"gives {env.observation_space.shape} (x {model.frame_stack} frames + {commands} commands: {stacked})"
            )
        return student_policy(model)
    io = _policy_io(spec, saved.policy_io, model.observation_space.shape)
    if env.observation_space.shape != (io.observation_size,) or model.observation_space.shape != (io.feature_size,):
        raise ValueError(
            f"policy {spec.text!r}: model observes shape {(io.observation_size,)} (preview_steps="
            f"{io.preview_steps}), the environment gives {env.observation_space.shape}"
            + (f"; build the env with preview_steps={io.preview_steps}" if io.observation_size != observation_size()
               else "")
        )
    acting = TrainedPolicy(model, io) if io.wraps else deterministic_actor(model)  # SB3's actions, without upkeep
    if saved.residual is None:
        return acting
    try:
        residual = ResidualSpec.from_dict(saved.residual)
    except ValueError as err:
        raise ValueError(f"policy {spec.text!r}: {err}") from None
    return ResidualPolicy(acting, make_base(residual, env=env), residual.scale, residual)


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


# ------------------------------------------------------------------------------------ python: factories


def _parse_python_spec(text: str, name: str, rest: str) -> PolicySpec:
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


def _make_python_policy(spec: PolicySpec, env: gym.Env):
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


# ----------------------------------------------------------------------------------------- the built-in kinds

for _kind in (
    PolicyKind(_CONTROLLER, (), _parse_controller, _make_controller, lambda: controllers.BUILTIN_CONTROLLERS,
               lambda spec: controllers.required_env_options(_controller_spec(spec)), runs_torch=False),
    PolicyKind("sb3", ALGORITHMS, _parse_model_spec, _make_zip_policy, tuple(f"{a}:PATH.zip" for a in ALGORITHMS),
               _zip_env_options, _copy_model_policy, _zip_metadata),
    PolicyKind("student", IMITATION_ALGORITHMS, _parse_model_spec, _make_zip_policy,
               tuple(f"{a}:PATH.zip" for a in IMITATION_ALGORITHMS), _zip_env_options, _copy_model_policy,
               _zip_metadata),
    PolicyKind("python", ("python",), _parse_python_spec, _make_python_policy, ("python:MODULE:ATTRIBUTE",)),
    PolicyKind("onnx", ("onnx",), _parse_network_spec, _make_network_policy, ("onnx:PATH.onnx",),
               _network_env_options, _copy_model_policy, _network_metadata),
    PolicyKind("torchscript", ("torchscript",), _parse_network_spec, _make_network_policy,
               ("torchscript:PATH.pt",), _network_env_options, _copy_model_policy, _network_metadata),
    PolicyKind(_OBJECT, (), None, lambda spec, env: spec.factory(env)),
):
    register_policy_kind(_kind)
