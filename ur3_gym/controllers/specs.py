"""Controller specs: ``parse_controller_spec``, ``make`` (a spec and an env -> the controller) and their checks.

The names and arguments a spec may give are the registry's (``registry.BUILTIN_CONTROLLERS``); this module
parses a spec against them, builds the controller for an env or a robot, and refuses an env that lacks an option
the controller needs or simulates another robot than the policy's.
"""

from __future__ import annotations

from dataclasses import dataclass

from ur3_gym.controllers.base import Controller
from ur3_gym.controllers.registry import BUILTIN_CONTROLLERS, Choice, load_plugins
from ur3_gym.env.observation import preview_steps_of
from ur3_gym.names import did_you_mean
from ur3_gym.robots import RobotSpec, resolve_robot

__all__ = ["ControllerSpec", "check_robot", "make", "parse_controller_spec", "required_env_options"]


@dataclass(frozen=True)
class ControllerSpec:
    """A parsed built-in controller spec.

    Attributes:
        text: The spec as given, e.g. ``"clik-dls:gain=10,damping=0.05"``.
        name: A key of ``BUILTIN_CONTROLLERS``.
        args: Every number argument of that controller, the spec's values over the defaults, and the word
            arguments (``Choice``: ``estimator``) the spec gives.
    """

    text: str
    name: str
    args: dict


def parse_controller_spec(text: str, label: str = "controller") -> ControllerSpec:
    """Parse a built-in controller spec ``name[:key=value,...]`` (``"clik-dls:gain=10,damping=0.05"``).

    Args:
        text: The spec.
        label: What the spec is, for the error messages (e.g. "policy", "--residual").

    Returns:
        The parsed spec, every number argument filled in (the defaults of ``BUILTIN_CONTROLLERS``).

    Raises:
        ValueError: Unknown name (with the close matches), unknown argument, or a value that is not a number
            (or not one of a ``Choice`` argument's words).
    """
    name, _, rest = str(text).partition(":")
    if name not in BUILTIN_CONTROLLERS:
        load_plugins()
    if name not in BUILTIN_CONTROLLERS:
        raise ValueError(
            f"{label} {text!r}: unknown controller {name!r}; expected a built-in controller spec, one of "
            f"{list(BUILTIN_CONTROLLERS)}.{did_you_mean(name, BUILTIN_CONTROLLERS)}"
        )
    allowed = BUILTIN_CONTROLLERS[name].defaults
    # The numbers at their defaults; a word (a Choice) only where the spec gives it, so that the arguments of a
    # spec written before the word existed stay what they were (its default is the factory's).
    args = {k: v for k, v in allowed.items() if not isinstance(v, Choice)}
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq or key not in allowed:
            words = "".join(f"{k}={'|'.join(v.choices)} or " for k, v in sorted(allowed.items())
                            if isinstance(v, Choice))  # fmt: skip
            numbers = sorted(k for k, v in allowed.items() if not isinstance(v, Choice))
            raise ValueError(
                f"{label} {text!r}: expected arguments {words}key=value with key in {numbers or 'none'}, got {item!r}"
            )
        if isinstance(allowed[key], Choice):
            choices = allowed[key].choices
            if value not in choices:
                raise ValueError(f"{label} {text!r}: expected {key} one of {list(choices)}, got {value!r}."
                                 + did_you_mean(value, choices))  # fmt: skip
            args[key] = Choice(value, choices)
            continue
        try:
            args[key] = float(value)
        except ValueError:
            raise ValueError(f"{label} {text!r}: expected a number for {key}, got {value!r}") from None
    return ControllerSpec(text, name, args)


def _env_settings(env) -> tuple[RobotSpec, float, str]:
    """The robot, control period and control mode of an env (single, wrapped or the native vector env)."""
    base = getattr(env, "unwrapped", env)
    try:
        robot, dt = base.robot, base.dt
    except AttributeError:
        raise TypeError(
            f"env: expected a ur3_gym tracking env (a single env, a wrapped one or the native vector env, with "
            f".robot and .dt), got {type(env).__name__}"
        ) from None
    # Envs from before the control option have velocity control only.
    return resolve_robot(robot), float(dt), getattr(base, "control_mode", "velocity")


def make(
    spec: str | ControllerSpec,
    env=None,
    *,
    robot: str | RobotSpec | None = None,
    control_period: float | None = None,
    control_mode: str | None = None,
) -> Controller:
    """Build a built-in controller from its spec, for an env or for a robot and control period.

    ``make("clik-dls:gain=10,damping=0.05", env)`` configures it for the env's robot
    (``env.unwrapped.robot``), control period (``.dt``) and control mode (``.control_mode``; "velocity" for an
    env that has none). Without an env (a residual base before its env exists, a controller for a study) give
    ``robot`` and ``control_period`` instead: ``make(spec, robot="ur5e", control_period=0.04)``.

    Args:
        spec: A spec string (``parse_controller_spec``) or a parsed ``ControllerSpec``.
        env: The env the controller acts in: a single env, a wrapped one, or the native vector env.
        robot: Without ``env``: the robot model or its name.
        control_period: Without ``env``: seconds between two actions.
        control_mode: Without ``env``: "velocity" (the default) or "position".

    Returns:
        The controller.

    Raises:
        ValueError: A bad spec or value; both ``env`` and ``robot``/``control_period``/``control_mode``, or
            neither; an env without an option the controller needs (``required_env_options``: the MPC's preview).
        TypeError: ``env`` is not a tracking env.
    """
    parsed = spec if isinstance(spec, ControllerSpec) else parse_controller_spec(spec)
    if env is not None:
        _check_env_options(parsed, env)
        if robot is not None or control_period is not None or control_mode is not None:
            raise ValueError(
                "make: expected an env or robot, control_period (and control_mode), not both: the env gives its "
                f"own; got robot={robot!r}, control_period={control_period!r}, control_mode={control_mode!r}"
            )
        robot, control_period, control_mode = _env_settings(env)
    elif robot is None or control_period is None:
        raise ValueError(
            f"make: expected an env, or robot and control_period; got robot={robot!r}, "
            f"control_period={control_period!r}"
        )
    elif control_mode is None:
        control_mode = "velocity"
    factory = BUILTIN_CONTROLLERS[parsed.name].factory
    return factory(robot, control_period, control_mode=control_mode, **parsed.args)


def required_env_options(spec: str | ControllerSpec) -> dict:
    """The env options a controller spec needs (``{}`` for most; the MPC's ``{"preview_steps": horizon}``).

    The evaluation builds the env of a controller with these over its own options, as it does a model's recorded
    ones (``policies.specs.policy_env_kwargs``); ``make`` refuses an env without them.
    """
    parsed = spec if isinstance(spec, ControllerSpec) else parse_controller_spec(spec)
    need = BUILTIN_CONTROLLERS[parsed.name].env_options
    return {} if need is None else dict(need(parsed.args))


def _env_preview_steps(env) -> int:
    """The ``preview_steps`` of an env (single, wrapped or vector): its config's, else its observation's size."""
    base = getattr(env, "unwrapped", env)
    config = getattr(base, "config", None)
    if config is not None and hasattr(config, "preview_steps"):
        return int(config.preview_steps)
    space = getattr(base, "single_observation_space", None) or getattr(base, "observation_space", None)
    return preview_steps_of(space.shape[-1]) if space is not None else 0


def _check_env_options(parsed: ControllerSpec, env) -> None:
    """Refuse an env without an option the spec needs: one line naming it (the preview only, so far)."""
    need = required_env_options(parsed)
    if "preview_steps" in need:
        have = _env_preview_steps(env)
        if have < need["preview_steps"]:
            raise ValueError(f"env: {parsed.text!r} needs preview_steps >= {need['preview_steps']} (the desired "
                             f"poses it plans over), the env has preview_steps={have}; build it with "
                             f"preview_steps={need['preview_steps']}")  # fmt: skip


def check_robot(policy, env) -> None:
    """Refuse a policy built for another robot than the env simulates.

    A policy that carries a robot model (a ``Controller``, a residual policy through its base) acts on that
    model's kinematics; on an env of another robot its actions are wrong without any error. Policies without
    one (learned agents) are not checked. A policy built from the env (``make(spec, env)``, ``make_policy``)
    always passes.

    Args:
        policy: The policy (anything with ``predict``; its ``robot`` attribute is read if it has one).
        env: The env it is about to act in.

    Raises:
        ValueError: The policy's robot is not the env's; the message names both.
    """
    robot = getattr(policy, "robot", None)
    if not isinstance(robot, RobotSpec):
        return
    env_robot = _env_settings(env)[0]
    if robot == env_robot:
        return
    which = f"{robot.name}, another model than the env's of that name" if robot.name == env_robot.name else robot.name
    raise ValueError(
        f"policy {policy!r}: built for the robot {which}, but the env simulates the {env_robot.name}; "
        f"build it for the env, e.g. ur3_gym.controllers.make(spec, env)"
    )
