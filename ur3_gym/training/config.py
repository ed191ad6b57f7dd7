"""Hyperparameter files: read with ``yaml.safe_load``, checked at every level against SB3's signatures.

The design behind it: ``docs/design.md``, section ``ur3_gym.training.config``.
"""

from __future__ import annotations

import collections.abc
import copy
import dataclasses
import inspect
import pathlib
import re
import types
import typing
from dataclasses import dataclass

import gymnasium as gym
import yaml

import ur3_gym
from ur3_gym.names import did_you_mean
from ur3_gym.policies.algorithms import ACTIVATIONS, ALGORITHMS, algorithm_class
from ur3_gym.policies.io import PolicyIO, RewardSpec
from ur3_gym.suites import VALIDATION_SUITES
from ur3_gym.training.schedules import is_schedule_text, parse_schedule

__all__ = ["ACTIVATIONS", "DEFAULT_KEEP_CHECKPOINTS", "NATIVE_KEY", "RUN_KEYS", "SELECTIONS", "VARIANTS_KEY",
           "RunSettings", "apply_overrides", "check_config", "load_config", "parse_overrides",
           "read_config"]  # fmt: skip

# Model-selection scores of the validation suite (``callbacks.ValidationSuiteEval``).
SELECTIONS = ("median", "mean", "hard_mean")


def _check_with(build):
    def check(where: str, value) -> None:
        try:
            build(value)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: {err}") from None

    return check


def _unit_interval(where: str, value) -> None:
    if not 0 <= value <= 1:
        raise ValueError(f"{where}: expected a number in [0, 1], got {value!r}")


def _cap_pair(where: str, value) -> None:
    if isinstance(value, list) and len(value) != 2:
        raise ValueError(f"{where}: expected a number or [start, end] (linear in the progress), got {value!r}")


def _one_of(choices):
    def check(where: str, value) -> None:
        if value not in choices:
            raise ValueError(f"{where}: expected one of {list(choices)}, got {value!r}")

    return check


# Checkpoints kept when the config has no keep_checkpoints: enough to step back a few saves, not the 61 files
# of a 3 M-step run (best_model.zip and final_model.zip live beside checkpoints/ and are never pruned).
DEFAULT_KEEP_CHECKPOINTS = 5


def _run_key(default, check="", file_type=None):
    """A ``RunSettings`` field: its default, its check and, where a file may not write the default, its file type.

    Args:
        default: The value when the entry does not set the key.
        check: A rule name ("positive", "non-negative"; "": the type only) or a function ``(where, value)`` that
            raises ValueError.
        file_type: The type a file's value must have, where it is not the field's (a None default means "not set",
            which a file cannot write as null); None: the field's annotation.
    """
    return dataclasses.field(default=default, metadata={"check": check, "file_type": file_type})


@dataclass(frozen=True)
class RunSettings:
    """The run keys of an algorithm entry (the keys that are not SB3 constructor arguments), typed.

    The one table of them: each field's annotation, default and check (``_run_key``). ``check_config`` checks a
    file's run keys against it, and ``train`` reads a run's hyperparameters into it once
    (``from_hyperparameters``); the hyperparameters themselves stay a dict, as ``config.yaml`` stores them.
    """

    n_timesteps: int = _run_key(100_000, "positive")
    n_envs: int = _run_key(1, "positive")
    policy: str = _run_key("MlpPolicy")
    reward_scale: float = _run_key(1.0, "positive")
    # SAC and TD3: the std of a Gaussian noise on the actions while collecting; 0: none.
    action_noise_std: float = _run_key(0.0, "non-negative")
    eval_freq: int = _run_key(10_000, "positive")
    checkpoint_freq: int = _run_key(50_000, "positive")
    keep_checkpoints: int = _run_key(DEFAULT_KEEP_CHECKPOINTS, "positive")
    # None: the suite's first 100 references with a batched backend, 20 with one stepped env at a time.
    validation_size: int | None = _run_key(None, "positive", file_type=int)
    # The held-out suite model selection reads (a residual meant for the singularities: near-singular-validation).
    validation_suite: str = _run_key("validation", _one_of(VALIDATION_SUITES))
    # The precision training settings, all off by default (the transforms: ur3_gym.policies.io).
    action_scale: float | list[float] | None = _run_key(None, _check_with(lambda v: PolicyIO(action_scale=v)))
    log_std_max: float | list[float] | None = _run_key(None, _cap_pair, file_type=float | list[float])
    training_reward: dict | None = _run_key(None, _check_with(RewardSpec.from_config), file_type=dict)
    normalize_reward: bool = _run_key(False)
    features: tuple[str, ...] = _run_key((), _check_with(lambda v: PolicyIO(features=tuple(v))), file_type=list[str])
    # Memory: the last `history` steps of inputs and the agent's last `command_history` actions (policies.io.History).
    history: int = _run_key(1, "positive")
    command_history: int = _run_key(0, "non-negative")
    # None: the env's own preview_steps (the config does not set it).
    preview_steps: int | None = _run_key(None, "non-negative", file_type=int)
    selection: str = _run_key("median", _one_of(SELECTIONS))
    residual_log_std_init: float | None = _run_key(None, file_type=float)
    residual_gate: float | None = _run_key(None, "positive")
    residual_gate_floor: float = _run_key(0.0, _unit_interval)

    @classmethod
    def from_hyperparameters(cls, hp: dict, where: str = "hyperparameters") -> RunSettings:
        """The run keys of the hyperparameters ``hp`` (SB3's arguments are left out), each checked.

        Raises:
            ValueError: A run key of the wrong type or out of its range, naming it.
        """
        values = {}
        for key in [k for k in RUN_KEYS if k in hp]:  # in the table's order: the first bad key is the same each run
            value = hp[key]
            _check_run_key(f"{where}.{key}", key, value)
            kind = RUN_KEYS[key][0]
            if value is not None and kind in (int, float, float | None):  # YAML's 3 for a float key is 3.0
                value = int(value) if kind is int else float(value)
            values[key] = tuple(value) if key == "features" else value
        return cls(**values)


def _file_types() -> dict[str, tuple[object, object]]:
    hints = typing.get_type_hints(RunSettings)
    fields = dataclasses.fields(RunSettings)
    return {f.name: (f.metadata["file_type"] or hints[f.name], f.metadata["check"]) for f in fields}


# Each run key's file type and check (a rule name, or a function (where, value) that raises ValueError), from
# ``RunSettings``.
RUN_KEYS: dict[str, tuple[object, object]] = _file_types()

# SB3 constructor arguments that train() sets itself.
_SET_BY_TRAIN = ("env", "seed", "device", "tensorboard_log", "verbose", "_init_setup_model", "action_noise")
# An algorithm entry's named override sets (``TrainConfig(variant=NAME)``).
VARIANTS_KEY = "variants"
# Policy arguments that train() sets itself or that need objects YAML cannot hold.
_POLICY_SET_BY_TRAIN = ("observation_space", "action_space", "lr_schedule", "features_extractor_class",
                        "optimizer_class")  # fmt: skip
# An algorithm entry's overrides for training on the native vector env (``--vec native``): its large-batch
# settings (many envs, short rollouts, large minibatches) replace the entry's when the envs are batched.
NATIVE_KEY = "native"


def _matches(value, annotation) -> bool:
    """Whether a YAML value can be ``annotation``; unknown annotations (forward references, objects) pass."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is inspect.Parameter.empty or annotation is typing.Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, a) for a in args)
    if annotation is type(None):
        return value is None
    if annotation is bool:
        return isinstance(value, bool)
    if annotation is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation is str:
        return isinstance(value, str)
    if origin in (list, tuple, collections.abc.Sequence) or annotation in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return False
        if origin is tuple and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(_matches(v, a) for v, a in zip(value, args, strict=True))
        return not args or all(_matches(v, args[0]) for v in value)
    if origin is dict or annotation is dict:
        return isinstance(value, dict) and (not args or all(_matches(v, args[1]) for v in value.values()))
    if origin is collections.abc.Callable or origin is type:
        return False  # YAML holds no functions or classes
    return True


def _type_text(annotation) -> str:
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return " or ".join(_type_text(a) for a in typing.get_args(annotation))
    if typing.get_origin(annotation) is collections.abc.Callable:
        return "a schedule (lin_<number>)"
    if annotation is type(None):
        return "null"
    return getattr(annotation, "__name__", None) or str(annotation)


def _takes_callable(annotation) -> bool:
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return any(_takes_callable(a) for a in typing.get_args(annotation))
    return typing.get_origin(annotation) is collections.abc.Callable or annotation is collections.abc.Callable


def _check_value(where: str, value, annotation) -> None:
    if is_schedule_text(value) and _takes_callable(annotation):
        try:
            parse_schedule(value)
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None
        return
    if _matches(value, annotation):
        return
    hint = ""
    if isinstance(value, str) and re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?", value):
        hint = " (YAML reads a number without a dot, like 3e-4, as a string: write 3.0e-4)"
    raise ValueError(f"{where}: expected {_type_text(annotation)}, got {value!r}{hint}")


def _check_run_key(where: str, key: str, value) -> None:
    kind, rule = RUN_KEYS[key]
    _check_value(where, value, kind)
    if callable(rule):
        rule(where, value)
    elif value is not None and ((rule == "positive" and value <= 0) or (rule == "non-negative" and value < 0)):
        raise ValueError(f"{where}: expected a {rule} {_type_text(kind)}, got {value!r}")


def _check_policy_kwargs(where: str, raw, policy_class: type) -> None:
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: expected a mapping of policy arguments, got {raw!r}")
    params = inspect.signature(policy_class.__init__).parameters
    allowed = [k for k in params if k != "self" and k not in _POLICY_SET_BY_TRAIN]
    for key, value in raw.items():
        if key not in allowed:
            raise ValueError(
                f"{where}.{key}: not an argument of {policy_class.__name__}; expected one of {allowed}."
                + did_you_mean(str(key), allowed)
            )
        if key == "activation_fn":
            if value not in ACTIVATIONS:
                raise ValueError(f"{where}.activation_fn: expected one of {list(ACTIVATIONS)}, got {value!r}")
            continue
        _check_value(f"{where}.{key}", value, params[key].annotation)


def _check_algorithm_entry(where: str, algo: str, entry, nested: bool = False) -> None:
    if entry is None:
        return
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: expected a mapping of hyperparameters, got {entry!r}")
    cls = algorithm_class(algo)
    params = inspect.signature(cls.__init__).parameters
    allowed = [*RUN_KEYS, *(k for k in params if k not in ("self", "policy", *_SET_BY_TRAIN))]
    if not nested:
        allowed += [NATIVE_KEY, VARIANTS_KEY]
    for key, value in entry.items():
        here = f"{where}.{key}"
        if key == NATIVE_KEY and not nested:
            _check_algorithm_entry(here, algo, value, nested=True)
        elif key == VARIANTS_KEY and not nested:
            if not isinstance(value, dict):
                raise ValueError(f"{here}: expected a mapping of variant names to hyperparameters, got {value!r}")
            for name, variant in value.items():
                _check_algorithm_entry(f"{here}.{name}", algo, variant, nested=True)
        elif key in RUN_KEYS:
            _check_run_key(here, key, value)
        elif key not in allowed:
            raise ValueError(
                f"{here}: not a {cls.__name__} hyperparameter nor a run key.{did_you_mean(str(key), allowed)}"
            )
        elif key != "policy_kwargs":
            _check_value(here, value, params[key].annotation)
    policy = entry.get("policy", RunSettings.policy)
    if policy not in cls.policy_aliases:
        raise ValueError(f"{where}.policy: expected one of {list(cls.policy_aliases)}, got {policy!r}")
    if entry.get("policy_kwargs") is not None:
        _check_policy_kwargs(f"{where}.policy_kwargs", entry["policy_kwargs"], cls.policy_aliases[policy])


def _is_hyperparameter(key) -> bool:
    return key in RUN_KEYS or any(key in inspect.signature(algorithm_class(a).__init__).parameters for a in ALGORITHMS)


def check_config(data, name: str = "config") -> None:
    """Raise ValueError for the first wrong name or value in a parsed hyperparameter file, wherever it is.

    Args:
        data: The parsed YAML.
        name: How messages name the file.
    """
    if not isinstance(data, dict) or "default" not in data:
        keys = list(data) if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{name}: expected a mapping with a 'default' entry, got {keys}")
    for env_key, algos in data.items():
        if env_key != "default" and env_key not in gym.registry:
            raise ValueError(f"{name}: unknown env id {env_key!r}.{did_you_mean(str(env_key), ur3_gym.ENV_IDS)}")
        if algos is None:
            continue
        if not isinstance(algos, dict):
            raise ValueError(f"{name}: {env_key}: expected a mapping of algorithms {list(ALGORITHMS)}, got {algos!r}")
        for algo, entry in algos.items():
            if algo not in ALGORITHMS and _is_hyperparameter(algo):
                raise ValueError(
                    f"{name}: {env_key}.{algo}: a hyperparameter where an algorithm is expected (the algorithm "
                    f"level is missing); write {env_key}: {{ppo: {{{algo}: ...}}}}"
                )
            if algo not in ALGORITHMS:
                raise ValueError(
                    f"{name}: {env_key}.{algo}: not an algorithm; each entry maps an algorithm "
                    f"({', '.join(ALGORITHMS)}) to its hyperparameters.{did_you_mean(str(algo), ALGORITHMS)}"
                )
            _check_algorithm_entry(f"{name}: {env_key}.{algo}", algo, entry)


def read_config(path: str | pathlib.Path) -> dict:
    """Parse and check a hyperparameter file (``check_config``).

    Raises:
        ValueError: Missing file, YAML syntax error (with the line) or a wrong name or value.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"config {str(path)!r}: no such file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err)
        raise ValueError(f"config {str(path)!r}{where}: not valid YAML: {problem}") from None
    check_config(data, f"config {path.name}")
    return data


def _deep_merge(base: dict, override: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in (override or {}).items():
        out[key] = _deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_config(path: str | pathlib.Path, env_id: str, algo: str, vec: str | None = None,
                variant: str | None = None) -> dict:  # fmt: skip
    """Hyperparameters of ``algo`` on ``env_id``: the file's ``default`` entry overridden by the env's.

    With ``vec="native"`` the entry's ``native`` overrides (the large-batch settings) are applied on top;
    otherwise they are dropped. Then the ``variants`` entry ``variant`` (if given) on top of everything.

    Args:
        path: YAML file.
        env_id: Environment id.
        algo: Algorithm name.
        vec: How the training envs are vectorised ("native", "dummy", "subproc" or None).
        variant: A name of the entry's ``variants``, or None.

    Returns:
        The resolved hyperparameters (without ``native`` and ``variants``).

    Raises:
        ValueError: The file is missing, not YAML, has a wrong name or value anywhere, or has no entry for
            ``algo`` (neither under ``default`` nor under ``env_id``: an explicit ``algo: {}`` means SB3's
            defaults), or no variant ``variant``.
    """
    data = read_config(path)
    default, specific = data["default"] or {}, data.get(env_id) or {}
    if algo not in default and algo not in specific:
        raise ValueError(
            f"config {pathlib.Path(path).name}: no {algo} entry under default or {env_id} "
            f"(write '{algo}: {{}}' for stable-baselines3's defaults)"
        )
    hp = _deep_merge(default.get(algo) or {}, specific.get(algo) or {})
    native = hp.pop(NATIVE_KEY, None) or {}
    variants = hp.pop(VARIANTS_KEY, None) or {}
    if vec == "native":
        hp = _deep_merge(hp, native)
    if variant is None:
        return hp
    if variant not in variants:
        raise ValueError(
            f"config {pathlib.Path(path).name}: no variant {variant!r} of {algo} for {env_id}; "
            f"variants: {sorted(variants)}.{did_you_mean(str(variant), list(variants))}"
        )
    return _deep_merge(hp, variants[variant] or {})


def parse_overrides(items) -> dict:
    """``["KEY=VALUE", ...]`` (``train.py --hp``) -> a nested dict; values read as YAML, dotted keys nest.

    ``learning_rate=lin_6e-4``, ``target_kl=0.02``, ``features=[heading,sincos]``,
    ``policy_kwargs.log_std_init=-4`` (into ``policy_kwargs``), ``training_reward.action_rate=0.1``.

    Raises:
        ValueError: An item that is not KEY=VALUE, or a value that is not YAML.
    """
    out: dict = {}
    for item in items or ():
        key, eq, text = str(item).partition("=")
        if not eq or not key or any(not part.isidentifier() for part in key.split(".")):
            raise ValueError(f"--hp: expected KEY=VALUE (KEY may be dotted: policy_kwargs.log_std_init), got {item!r}")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ValueError(f"--hp {item}: the value is not YAML") from None
        *parents, last = key.split(".")
        here = out
        for part in parents:
            here = here.setdefault(part, {})
            if not isinstance(here, dict):
                raise ValueError(f"--hp {item}: {part} is given both as a value and as a mapping")
        here[last] = value
    return out


def apply_overrides(hp: dict, overrides: dict | None, algo: str, where: str = "--hp") -> dict:
    """``hp`` with ``overrides`` merged over it (mappings merge, values replace), checked as a config entry.

    Raises:
        ValueError: A wrong name or value, as in a file.
    """
    if not overrides:
        return hp
    if not isinstance(overrides, dict):
        raise ValueError(f"{where}: expected a mapping of hyperparameters, got {overrides!r}")
    merged = _deep_merge(hp, overrides)
    _check_algorithm_entry(where, algo, merged, nested=True)
    return merged
