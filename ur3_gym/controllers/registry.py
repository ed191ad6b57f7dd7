"""The controllers' registry: ``BUILTIN_CONTROLLERS`` (name -> factory and spec arguments), plugins, ``Choice``.

A controller is named by a spec ``name:key=value,...``; this module holds the names, their arguments' defaults
and factories, ``register`` for a user's or a plugin's controller, and the entry-point loading of installed
ones. Parsing a spec and building its controller is ``specs``'s.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from ur3_gym.controllers.base import Controller
from ur3_gym.controllers.clik import CLIK, AdaptiveDLS, AnalyticIK, DelayCompensatedCLIK
from ur3_gym.controllers.estimator import ESTIMATORS, TYPICAL_DELAY, TYPICAL_LAG, with_estimator
from ur3_gym.controllers.predictive import MPC, MPCSettings
from ur3_gym.env.options import MAX_PREVIEW_STEPS

__all__ = [
    "BUILTIN_CONTROLLERS",
    "PLUGIN_GROUP",
    "BuiltinController",
    "Choice",
    "controller_spec_forms",
    "load_plugins",
    "register",
]


class Choice(str):
    """A spec argument that takes one word of a few (``estimator=kalman``): the word, knowing its choices.

    It formats as its word under any format spec, so the tables and help texts that write a number argument as
    ``f"{value:g}"`` write it too.

    Args:
        value: The word.
        choices: The words allowed.
    """

    choices: tuple[str, ...]

    def __new__(cls, value: str, choices) -> Choice:  # noqa: D102
        choices = tuple(choices)
        if value not in choices:
            raise ValueError(f"expected one of {list(choices)}, got {value!r}")
        made = super().__new__(cls, value)
        made.choices = choices
        return made

    def __getnewargs__(self) -> tuple:
        return str(self), self.choices

    def __format__(self, spec: str) -> str:
        return str(self)


class BuiltinController(NamedTuple):
    """One entry of ``BUILTIN_CONTROLLERS``.

    Attributes:
        factory: ``factory(robot, control_period, control_mode=..., **args)`` -> the controller.
        defaults: The spec's arguments (``name:key=value,...``) and their default values (numbers, or a
            ``Choice`` word); no others are taken.
        env_options: ``env_options(args) -> dict``: the env options the controller needs for its arguments
            (``{"preview_steps": H}`` for the MPC; ``required_env_options``), or None for none.
    """

    factory: Callable[..., Controller]
    defaults: dict[str, float | Choice]
    env_options: Callable[[dict], dict] | None = None


_NO_ESTIMATOR = Choice("none", ESTIMATORS)


def _clik(method: str):
    def factory(robot, dt, estimator="none", **kw):
        return with_estimator(CLIK(method, robot=robot, control_period=dt, **kw), estimator)

    return factory


def _delay_compensated(robot, dt, estimator="none", **kw):
    controller = DelayCompensatedCLIK(robot=robot, control_period=dt, **kw)
    return with_estimator(controller, estimator, controller.delay if controller.delay > 0 else TYPICAL_DELAY)


# name -> how to build it and which spec arguments it takes. The names are the policy names of evaluate.py and
# the bases of train.py --residual; never rename one (stored results and model zips name them).
BUILTIN_CONTROLLERS: dict[str, BuiltinController] = {
    "analytic-ik": BuiltinController(lambda robot, dt, **kw: AnalyticIK(robot, dt, **kw), {}),
    "clik-pinv": BuiltinController(_clik("pinv"), {"gain": 10.0, "estimator": _NO_ESTIMATOR}),
    "clik-transpose": BuiltinController(_clik("transpose"), {"gain": 10.0, "estimator": _NO_ESTIMATOR}),
    "clik-dls": BuiltinController(_clik("dls"), {"gain": 10.0, "damping": 0.05, "estimator": _NO_ESTIMATOR}),
    # DLS damped only near a singularity (sigma_min < eps): the pseudo-inverse elsewhere.
    "clik-adaptive-dls": BuiltinController(
        lambda robot, dt, estimator="none", **kw: with_estimator(
            AdaptiveDLS(robot=robot, control_period=dt, **kw), estimator),
        {"gain": 10.0, "damping": 0.05, "eps": 0.05, "estimator": _NO_ESTIMATOR},
    ),
    # The adaptive DLS with a Smith predictor of a command delay of `delay` seconds.
    "clik-delay-compensated": BuiltinController(
        _delay_compensated, {"gain": 10.0, "damping": 0.05, "eps": 0.05, "delay": 0.0, "estimator": _NO_ESTIMATOR}
    ),
    # Model-predictive control over the previewed reference; the env must preview `horizon` poses.
    "mpc": BuiltinController(
        lambda robot, dt, control_mode="velocity", **kw: MPC(MPCSettings(**kw), robot, dt, control_mode),
        {"horizon": 10.0, "delay": TYPICAL_DELAY, "lag": TYPICAL_LAG, "rate": 0.01, "smoothing": 0.1,
         "orientation_weight": 0.1, "acceleration": 40.0, "feedback": 0.3, "estimator": _NO_ESTIMATOR},
        lambda args: {"preview_steps": _mpc_preview(args["horizon"])},
    ),
}


def _mpc_preview(horizon: float) -> int:
    """The preview an MPC of ``horizon`` steps needs, or a ValueError naming the argument before any env is made."""
    if not (float(horizon) == int(horizon) and 1 <= horizon <= MAX_PREVIEW_STEPS):
        raise ValueError(f"mpc: horizon: expected an integer 1..{MAX_PREVIEW_STEPS} (the env previews at most "
                         f"{MAX_PREVIEW_STEPS} poses), got {horizon:g}")
    return int(horizon)


PLUGIN_GROUP = "ur3_gym.controllers"  # the entry-point group of installed packages' controllers
_plugins_loaded = False


def register(name: str, factory: Callable, arguments: dict[str, float] | None = None) -> None:
    """Register a controller under ``name``: a policy spec like the built-in ones (``name:key=value,...``).

    Args:
        name: The spec's name (``evaluate.py --policy name:horizon=10``); not one already registered.
        factory: ``factory(robot, control_period, control_mode="velocity", **arguments)`` -> the controller (a
            ``Controller`` subclass, or any object with SB3's ``predict``; ``robot`` is a ``RobotSpec``).
        arguments: The spec arguments it takes and their defaults (numbers); no others are accepted.

    Raises:
        ValueError: The name is taken or not a spec name, or an argument default is not a number.
    """
    if not isinstance(name, str) or not name or any(c in name for c in ":,= "):
        raise ValueError(f"register: expected a name without ':', ',', '=' or spaces, got {name!r}")
    if name in BUILTIN_CONTROLLERS:
        raise ValueError(f"register: {name!r} is already a controller; pick another name")
    if not callable(factory):
        raise ValueError(f"register {name!r}: expected a callable factory, got {type(factory).__name__}")
    defaults = dict(arguments or {})
    for key, value in defaults.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"register {name!r}: argument {key!r} needs a number as its default, got {value!r}")
    BUILTIN_CONTROLLERS[name] = BuiltinController(factory, {k: float(v) for k, v in defaults.items()})


def load_plugins() -> list[str]:
    """Load the installed packages' controllers (entry-point group ``ur3_gym.controllers``), once; their names.

    Each entry point names a callable, called with no argument, that registers its controllers (``register``).
    """
    global _plugins_loaded
    if _plugins_loaded:
        return []
    _plugins_loaded = True
    from importlib.metadata import entry_points

    before = set(BUILTIN_CONTROLLERS)
    for entry in entry_points(group=PLUGIN_GROUP):
        entry.load()()
    return sorted(set(BUILTIN_CONTROLLERS) - before)


def controller_spec_forms() -> list[str]:
    """Every built-in controller as a spec with its arguments at their defaults (``clik-dls:gain=10,damping=0.05``).

    The help texts of the command lines list these, so a controller added to ``BUILTIN_CONTROLLERS`` is named there.
    """
    return [name + (":" + ",".join(f"{k}={v:g}" for k, v in entry.defaults.items()) if entry.defaults else "")
            for name, entry in BUILTIN_CONTROLLERS.items()]  # fmt: skip (a Choice formats as its word)
