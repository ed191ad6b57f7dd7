"""The env's keyword arguments, declared once: name, type, default, check, docstring row.

``ENV_OPTIONS`` is the one table of every argument of the tracking envs. The single env and the native vector
env check their arguments with ``EnvConfig.from_kwargs`` (strict types: a bool is a bool, a number a number;
ranges; unknown names refused with close matches); their signatures (``inspect.signature``, which the CLIs'
typed ``--env-kwargs`` read), their pickled state and the docstring's argument table all come from here.
Adding an argument is one ``EnvOption`` row (and the code that uses it).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ur3_gym.names import did_you_mean
from ur3_gym.realism import Realism, parse_realism, resolve_realism
from ur3_gym.robots import ROBOTS, RobotSpec, get_robot
from ur3_gym.sim import BACKENDS, SIMS, backend
from ur3_gym.tasks import references as traj

__all__ = ["ENV_OPTIONS", "EnvConfig", "EnvOption", "SIMS", "env_signature", "markdown_table"]

MAX_RENDER_SIDE = 4096  # pixels: TinyRenderer allocates width x height x 4 bytes up front


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _number(name: str, value, *, positive: bool, allow_none: bool = False, unit: str = "") -> float | None:
    if value is None and allow_none:
        return None
    what = f"a {'positive' if positive else 'non-negative'} number{f' [{unit}]' if unit else ''}"
    if not _is_number(value):
        raise TypeError(f"{name}: expected {what}{' or None' if allow_none else ''}, got {value!r} "
                        f"({type(value).__name__})")
    value = float(value)
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ValueError(f"{name}: expected {what}, got {value}")
    return value


def _choice(name: str, value, choices) -> str:
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected one of {list(choices)}, got {value!r} ({type(value).__name__})")
    if value not in choices:
        raise ValueError(f"{name}: expected one of {list(choices)}, got {value!r}.{did_you_mean(value, choices)}")
    return value


def _check_bool(name, value):
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: expected a bool (True or False), got {value!r} ({type(value).__name__})")
    return bool(value)


def _check_render_size(name, value):
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise TypeError(f"{name}: expected (width, height), two integers, got {value!r}")
    out = []
    for v in value:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"{name}: expected (width, height), two integers, got {value!r}")
        if not 1 <= int(v) <= MAX_RENDER_SIDE:
            raise ValueError(f"{name}: expected width and height in 1..{MAX_RENDER_SIDE} pixels, got {tuple(value)}")
        out.append(int(v))
    return tuple(out)


def _check_robot(name, value):
    if isinstance(value, RobotSpec):
        return value
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected a model name {list(ROBOTS)} or a RobotSpec, got {type(value).__name__}")
    if value.lower() not in ROBOTS:
        raise ValueError(f"{name}: expected one of {list(ROBOTS)} or a RobotSpec, got {value!r}."
                         + did_you_mean(value.lower(), ROBOTS))
    return get_robot(value.lower())


MAX_PREVIEW_STEPS = 50


def _check_preview(name, value):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected an integer number of poses, got {value!r} ({type(value).__name__})")
    if not 0 <= int(value) <= MAX_PREVIEW_STEPS:
        raise ValueError(f"{name}: expected 0..{MAX_PREVIEW_STEPS} poses, got {value}")
    return int(value)


def _check_realism(name, value):
    if isinstance(value, str) and ("=" in value or "," in value or value.strip().startswith("{")):
        return parse_realism(value)
    return resolve_realism(value)


@dataclass(frozen=True)
class EnvOption:
    """One keyword argument of the tracking envs.

    Attributes:
        name: The keyword.
        annotation: Its type, for the signature (the CLIs read ``--env-kwargs`` values by it).
        default: The default value.
        check: ``(name, value) -> value``: the checked, normalised value; raises TypeError or ValueError
            naming the argument, with what was expected and what came.
        doc: The docstring table's description (with the unit).
        vector: The native vector env takes it too.
        held: The type of the checked value, ``EnvConfig``'s field (None: ``annotation``; a robot name is held
            as its ``RobotSpec``).
        attribute: The env shows it as an attribute (``env.NAME``: ``EnvConfig.expose``).
    """

    name: str
    annotation: Any
    default: Any
    check: Callable[[str, Any], Any]
    doc: str
    vector: bool = True
    held: Any = None
    attribute: bool = True


# What ``randomize=True`` draws references from (``reference_distribution``).
REFERENCE_DISTRIBUTIONS = ("task", "near-singular")
ENV_OPTIONS: tuple[EnvOption, ...] = (
    EnvOption("sim", str, "pybullet", lambda n, v: _choice(n, v, SIMS),
              '`"pybullet"`: dynamics, motors within the efforts; `"mujoco"`: MuJoCo\'s dynamics, servos within the '
              'efforts; `"kinematic"`: exact integration', attribute=False),
    EnvOption("render_mode", str | None, None, lambda n, v: v,  # checked against each class's modes
              '`None`, `"rgb_array"` (headless frames) or `"human"` (the backend\'s window: PyBullet\'s GUI, '
              "MuJoCo's viewer)"),
    EnvOption("randomize", bool, False, _check_bool,
              "`False`: the fixed benchmark reference; `True`: a random one from `np_random` each reset"),
    EnvOption("control_freq", float, 25.0, lambda n, v: _number(n, v, positive=True, unit="Hz"),
              "control frequency [Hz] (0.04 s per step, as panda-gym)"),
    EnvOption("duration", float | None, None, lambda n, v: _number(n, v, positive=True, allow_none=True, unit="s"),
              "length of the reference [s]; `None`: the task's default on the UR3 (x speed ratio)", attribute=False),
    EnvOption("timing", str, "quintic", lambda n, v: _choice(n, v, sorted(traj.TIMING_LAWS)),
              'timing law: `"quintic"`, `"trapezoidal"` or `"linear"`'),
    EnvOption("orientation_weight", float, 0.1, lambda n, v: _number(n, v, positive=False, unit="m/rad"),
              "weight w of the orientation error in the reward [m/rad]"),
    EnvOption("init_noise", float, 0.0, lambda n, v: _number(n, v, positive=False, unit="rad"),
              "half-width of the uniform initial joint perturbation [rad]"),
    EnvOption("robot", str | RobotSpec, "ur3", _check_robot,
              "robot model: a key of `ur3_gym.robots.ROBOTS` or a `RobotSpec`", held=RobotSpec),
    EnvOption("physics_time_step", float, 0.005, lambda n, v: _number(n, v, positive=True, unit="s"),
              "physics time step of the backends with dynamics [s]; the control period must be a whole multiple",
              attribute=False),
    EnvOption("success_position_threshold", float, 0.005, lambda n, v: _number(n, v, positive=True, unit="m"),
              "position error [m] under which a step is on track"),
    EnvOption("success_orientation_threshold", float, math.radians(5.0),
              lambda n, v: _number(n, v, positive=True, unit="rad"),
              "orientation error [rad] (5 deg) under which a step is on track"),
    EnvOption("render_size", tuple[int, int], (480, 360), _check_render_size,
              f"width and height of `rgb_array` frames (1..{MAX_RENDER_SIDE} pixels each)"),
    EnvOption("preview_steps", int, 0, _check_preview,
              "number k of desired poses after the next instant added to the observation (the preview row group "
              "of the observation table); 0: none, the v0 observation"),
    EnvOption("realism", str | dict | Realism, "ideal", _check_realism,
              'the real arm\'s imperfections (`ur3_gym.realism`): `"ideal"` (all off), `"typical"`, a dict of '
              "fields (with an optional `\"preset\"`) or a `Realism`", held=Realism),
    EnvOption("reference_distribution", str, "task", lambda n, v: _choice(n, v, REFERENCE_DISTRIBUTIONS),
              'what `randomize=True` draws: `"task"`, the task\'s random references; `"near-singular"`, references '
              "brought 0.5-3 deg from the task's singularity (wrist: line, circle; elbow: figure-eight) as the "
              "near-singular suites' are, from `np_random` (training where the singularities are)", attribute=False),
)
OPTIONS_BY_NAME = {option.name: option for option in ENV_OPTIONS}


def env_signature(vector: bool = False) -> inspect.Signature:
    """The keyword-only signature of the envs' ``__init__`` built from ``ENV_OPTIONS`` (vector: after num_envs)."""
    params = [inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)]
    if vector:
        params.append(inspect.Parameter("num_envs", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=int))
    for option in ENV_OPTIONS:
        if vector and not option.vector:
            continue
        params.append(inspect.Parameter(option.name, inspect.Parameter.KEYWORD_ONLY if vector else
                                        inspect.Parameter.POSITIONAL_OR_KEYWORD, default=option.default,
                                        annotation=option.annotation))
    return inspect.Signature(params)


def _field(option: EnvOption):
    """``EnvConfig``'s field of ``option``: its checked default (a fresh one each time where it is an object)."""
    default = option.check(option.name, option.default)
    if default is None or isinstance(default, (str, bool, int, float, tuple)):
        return dataclasses.field(default=default)
    return dataclasses.field(default_factory=lambda: option.check(option.name, option.default))


class _EnvConfigMethods:
    """What ``EnvConfig`` does with its fields (which ``ENV_OPTIONS`` declares)."""

    @classmethod
    def from_kwargs(cls, kwargs: dict, render_modes=("rgb_array", "human"), vector: bool = False) -> EnvConfig:
        """Check keyword arguments against ``ENV_OPTIONS``; the defaults fill the rest.

        Raises:
            TypeError: A value of the wrong type, or an unknown argument (with close matches), naming it.
            ValueError: A value out of its range, naming it, with what was expected.
        """
        allowed = {o.name: o for o in ENV_OPTIONS if o.vector or not vector}
        for key in kwargs:
            if key not in allowed:
                raise TypeError(f"unexpected keyword argument {key!r}; expected one of {list(allowed)}."
                                + did_you_mean(key, allowed))
        values = {}
        for name, option in allowed.items():
            values[name] = option.check(name, kwargs.get(name, option.default))
        mode = values["render_mode"]
        if mode is not None and mode not in render_modes:
            raise ValueError(f"render_mode: expected None or one of {list(render_modes)}, got {mode!r}")
        if values["reference_distribution"] != "task" and not values["randomize"]:
            raise ValueError(f"reference_distribution={values['reference_distribution']!r} is what the random "
                             "references are drawn from: it needs randomize=True, got randomize=False")  # fmt: skip
        realism = values["realism"]
        if not backend(values["sim"]).payload_and_friction and realism.dynamics_fields():
            takers = [b.name for b in BACKENDS.values() if b.payload_and_friction]
            raise ValueError(
                f"realism: {realism.dynamics_fields()} act on masses and joint torques, which the "
                f"{values['sim']} backend does not model; use sim={takers[0]!r} or leave them at 0"
            )
        return cls(**values)

    def kwargs(self) -> dict:
        """Keyword arguments that rebuild this config (a built-in robot by name)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        robot = self.robot
        if robot.name.lower() in ROBOTS and ROBOTS[robot.name.lower()] == robot:
            out["robot"] = robot.name.lower()
        return out

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_freq

    def expose(self, env) -> None:
        """Set the settings an env shows as attributes (``env.robot``, ``env.dt``, ``env.control_mode``, ...)."""
        for option in ENV_OPTIONS:
            if option.attribute:
                setattr(env, option.name, getattr(self, option.name))
        env.control_mode = self.realism.control
        env.dt = self.dt


# One field per option, in ENV_OPTIONS's order: an option is added, renamed or given another default in its row only.
EnvConfig = dataclasses.make_dataclass(
    "EnvConfig", [(o.name, o.held or o.annotation, _field(o)) for o in ENV_OPTIONS], bases=(_EnvConfigMethods,),
    frozen=True,
)  # fmt: skip
EnvConfig.__module__ = __name__  # make_dataclass's class would say "types": pickle finds it here
EnvConfig.__doc__ = """Every argument of a tracking env, checked and normalised: one field per ``ENV_OPTIONS`` row.

``from_kwargs`` checks keyword arguments into one; ``kwargs()`` gives them back as keyword arguments that rebuild
the same env (pickling, run configs).
"""


def markdown_table(vector: bool = False) -> str:
    """The docstring's argument table: argument, default, description."""
    rows = ["| Argument | Default | Description |", "|---|---|---|"]
    for option in ENV_OPTIONS:
        if vector and not option.vector:
            continue
        default = option.default
        text = f'"{default}"' if isinstance(default, str) else repr(default)
        rows.append(f"| `{option.name}` | `{text}` | {option.doc} |")
    return "\n".join(rows)
