"""The realism settings: ``Realism`` (the terms of a real arm's imperfections), its presets and its parsing.

A ``Realism`` names what differs from the ideal arm (calibration error, sensor noise, command delay, speed-loop
lag, position control, the dynamics' payload and friction); ``PRESETS`` are the named ones, ``resolve_realism``
and ``parse_realism`` read what a user writes.
"""

from __future__ import annotations

import ast
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ur3_gym.names import did_you_mean

__all__ = ["CONTROL_MODES", "DYNAMICS_FIELDS", "PRESETS", "Realism", "parse_realism", "resolve_realism"]

CONTROL_MODES = ("velocity", "position")  # how the arm reads an action (the servoj/speedj of UR_FACTS.md)
# Fields of the arm's dynamics: only the backends with dynamics model them (``Backend.payload_and_friction``;
# the kinematic backend has no masses or joint torques).
DYNAMICS_FIELDS = ("payload_mass", "payload_com", "joint_friction", "joint_damping")


def _finite_nonneg(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"realism.{name}: expected a number >= 0, got {value!r} ({type(value).__name__})")
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"realism.{name}: expected a finite number >= 0, got {value}")
    return value


def _vector(name: str, value, size: int, nonneg: bool = True) -> tuple[float, ...]:
    if isinstance(value, (str, bytes, bool)) or np.ndim(value) == 0:
        raise TypeError(f"realism.{name}: expected {size} numbers, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"realism.{name}: expected {size} numbers, got {value!r}") from None
    if arr.shape != (size,):
        raise ValueError(f"realism.{name}: expected {size} numbers, got shape {arr.shape}")
    if not np.isfinite(arr).all() or (nonneg and (arr < 0).any()):
        raise ValueError(f"realism.{name}: expected finite numbers{' >= 0' if nonneg else ''}, got {arr.tolist()}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class Realism:
    """The imperfections of the simulated arm; every field is off by default.

    Attributes:
        dh_error: (6, 4) deviations [a (m), d (m), alpha (rad), theta offset (rad)] per joint added to the
            nominal table for the simulated arm, fixed for the env's life; None for none.
        dh_error_std: Standard deviations (a, d, alpha, offset) [m, m, rad, rad] of a new Gaussian draw of the
            deviations at every reset (a controller without its calibration file), on top of ``dh_error``.
        joint_noise_std: Standard deviation of the white noise on each measured joint position, each step [rad].
        joint_bias_std: Standard deviation of a constant offset of each measured joint, drawn at reset [rad].
        encoder_resolution: Quantisation step of the measured joint positions [rad]; 0 for none.
        pose_sensor_noise: (position std [m], orientation std [rad]) of an external tracker that measures the
            true flange pose; when given, the observation's flange pose is that measurement instead of the
            nominal FK of the measured joints. None for no tracker.
        action_delay: Time from a command's issue to its effect [s]; any value, not only whole periods.
        action_delay_jitter: Extra delay drawn uniformly in [0, jitter] per command [s]; commands never
            overtake each other (an arrival is never earlier than the previous one's).
        velocity_time_constant: First-order lag of each joint's speed behind its command [s]; 0 for none.
        max_joint_acceleration: Bound on each joint's acceleration [rad/s^2]; None for none.
        control: "velocity" (speedj: the action is the joint speed over the speed limits) or "position"
            (servoj: the action is a joint position increment a * qd_max * dt for the period, added to the
            previous target; the servo moves to each target within one period at most the speed limit).
        payload_mass: Mass of a tool at the flange [kg]; 0 for none (backends with dynamics). A point mass rigidly
            attached at ``payload_com``, as UR's own payload setting (mass and centre of gravity): the inertial
            of the URDF's ``tool0`` link, so it loads the joints with its weight and its inertia ``m r^2``.
        payload_com: Its centre of mass in the flange frame (DH frame 6, the URDF's ``tool0``) [m]
            (backends with dynamics; read only with a payload).
        joint_friction: Coulomb friction torque of each joint [Nm]; 0 for none (backends with dynamics). A torque
            against each joint's commanded speed, at every physics step, which the velocity motor overcomes
            within its effort (its torque grows by it; at its effort bound the joint gains speed at
            ``effort - friction``). Less than every joint's effort (12 Nm at the UR3's wrists).
            ``ur3_gym.sim.bullet`` says why this form; MuJoCo's ``dof_frictionloss`` (``ur3_gym.sim.mujoco``).
        joint_damping: Viscous damping of each joint [Nm s/rad]; 0 for none (backends with dynamics). The joint
            damping (PyBullet's; MuJoCo's ``dof_damping``): ``-joint_damping * qd`` from the speed at the start of
            each physics step (MuJoCo: implicitly, at its end), which the motor overcomes within its effort (a
            saturated joint then settles at ``effort / joint_damping``).
    """

    dh_error: tuple | None = None
    dh_error_std: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    joint_noise_std: float = 0.0
    joint_bias_std: float = 0.0
    encoder_resolution: float = 0.0
    pose_sensor_noise: tuple[float, float] | None = None
    action_delay: float = 0.0
    action_delay_jitter: float = 0.0
    velocity_time_constant: float = 0.0
    max_joint_acceleration: float | None = None
    control: str = "velocity"
    payload_mass: float = 0.0
    payload_com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    joint_friction: float = 0.0
    joint_damping: float = 0.0
    preset: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        """Check every field; store numbers as floats and arrays as tuples (hashable, picklable, JSON-able)."""
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen dataclass)
        if self.dh_error is not None:
            arr = np.asarray(self.dh_error, dtype=float) if not isinstance(self.dh_error, str) else None
            if arr is None or arr.shape != (6, 4) or not np.isfinite(arr).all():
                shape = None if arr is None else arr.shape
                raise ValueError(f"realism.dh_error: expected a finite (6, 4) array [a, d, alpha, offset], got "
                                 f"{self.dh_error!r:.80}" + (f" of shape {shape}" if shape is not None else ""))
            put("dh_error", tuple(tuple(float(v) for v in row) for row in arr))
        put("dh_error_std", _vector("dh_error_std", self.dh_error_std, 4))
        for name in ("joint_noise_std", "joint_bias_std", "encoder_resolution", "action_delay",
                     "action_delay_jitter", "velocity_time_constant", "payload_mass", "joint_friction",
                     "joint_damping"):
            put(name, _finite_nonneg(name, getattr(self, name)))
        if self.pose_sensor_noise is not None:
            put("pose_sensor_noise", _vector("pose_sensor_noise", self.pose_sensor_noise, 2))
        if self.max_joint_acceleration is not None:
            value = _finite_nonneg("max_joint_acceleration", self.max_joint_acceleration)
            if value <= 0:
                raise ValueError("realism.max_joint_acceleration: expected a number > 0 rad/s^2 or None, got 0")
            put("max_joint_acceleration", value)
        if self.control not in CONTROL_MODES:
            raise ValueError(f"realism.control: expected one of {CONTROL_MODES}, got {self.control!r}")
        put("payload_com", _vector("payload_com", self.payload_com, 3, nonneg=False))

    # ------------------------------------------------------------------------------------------ derived

    @property
    def is_ideal(self) -> bool:
        """Every term off: the simulated arm is the nominal model, commands act at once, sensors are exact."""
        return self == Realism()

    @property
    def draws_calibration(self) -> bool:
        """The true DH table differs from the nominal one."""
        return self.dh_error is not None or any(s > 0 for s in self.dh_error_std)

    @property
    def shapes_commands(self) -> bool:
        """Commands go through the pipeline (delay, lag, acceleration bound, position servo)."""
        return (
            self.action_delay > 0
            or self.action_delay_jitter > 0
            or self.velocity_time_constant > 0
            or self.max_joint_acceleration is not None
            or self.control == "position"
        )

    @property
    def corrupts_joints(self) -> bool:
        """The measured joints differ from the true ones."""
        return self.joint_noise_std > 0 or self.joint_bias_std > 0 or self.encoder_resolution > 0

    def dynamics_fields(self) -> list[str]:
        """The fields of the arm's dynamics that are set (not at their off value)."""
        off = Realism()
        return [name for name in DYNAMICS_FIELDS if getattr(self, name) != getattr(off, name)]

    def as_dict(self) -> dict:
        """The fields as a JSON-ready dict (tuples as lists), ``preset`` first; ``resolve_realism`` reads it back."""
        out = {"preset": self.preset}
        for f in dataclasses.fields(self):
            if f.name == "preset":
                continue
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                value = [list(v) if isinstance(v, tuple) else v for v in value]
            out[f.name] = value
        return out

    def replace(self, **changes) -> Realism:
        """A copy with some fields changed (checked); its preset becomes "custom" unless given."""
        changes.setdefault("preset", "custom")
        return dataclasses.replace(self, **changes)


PRESETS: dict[str, Realism] = {
    "ideal": Realism(preset="ideal"),
    "typical": Realism(
        dh_error_std=(0.5e-3, 0.5e-3, 1e-3, 1e-3),
        joint_noise_std=2e-5,
        encoder_resolution=2 * math.pi / 2**18,
        pose_sensor_noise=(1e-4, 1e-3),
        action_delay=0.008,
        action_delay_jitter=0.008,
        velocity_time_constant=0.03,
        preset="typical",
    ),
}
_FIELDS = tuple(f.name for f in dataclasses.fields(Realism) if f.name != "preset")


def resolve_realism(value) -> Realism:
    """A ``Realism`` from a preset name, a dict of fields (optionally with ``"preset"``), a Realism or None.

    Raises:
        ValueError: Unknown preset or field (with close matches), or a bad value (naming the field).
        TypeError: Neither a name, a dict nor a Realism.
    """
    if value is None:
        return PRESETS["ideal"]
    if isinstance(value, Realism):
        return value
    if isinstance(value, str):
        if value not in PRESETS:
            raise ValueError(f"realism: expected a preset {list(PRESETS)} or a dict of fields, got {value!r}."
                             + did_you_mean(value, PRESETS))
        return PRESETS[value]
    if isinstance(value, dict):
        fields = dict(value)
        preset = fields.pop("preset", "ideal")
        base = resolve_realism(preset if preset != "custom" else "ideal")
        for key in fields:
            if key not in _FIELDS:
                raise ValueError(
                    f"realism: no field {key!r}; expected one of {list(_FIELDS)}." + did_you_mean(key, _FIELDS)
                )
        if not fields:
            return base
        return base.replace(preset="custom" if preset in ("ideal", "custom") else f"{preset}+", **fields)
    raise TypeError(f"realism: expected a preset name {list(PRESETS)}, a dict of fields or a Realism, got "
                    f"{type(value).__name__}")


def _split_top(text: str) -> list[str]:
    """Split on commas outside brackets: ``a=1,b=(2,3)`` -> ``["a=1", "b=(2,3)"]``."""
    items, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += ch in "([{"
        depth -= ch in ")]}"
        if ch == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    items.append(text[start:])
    return [item.strip() for item in items if item.strip()]


def parse_realism(text: str) -> Realism:
    """The command-line form: ``typical``, ``typical,action_delay=0.04`` or ``joint_noise_std=1e-4,control=position``.

    A bare word is a preset, ``field=value`` overrides it (values are Python literals: numbers, tuples
    ``(1e-4,1e-3)``, ``None``; a bare word is a string); a ``{...}`` text is read as a dict literal.

    Raises:
        ValueError: Bad syntax, unknown preset or field, or a bad value.
    """
    text = text.strip()
    if text.startswith("{"):
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            raise ValueError(f"realism: expected a dict literal, got {text!r}") from None
        return resolve_realism(value)
    fields: dict = {}
    for item in _split_top(text):
        key, eq, raw = item.partition("=")
        if not eq:
            if "preset" in fields:
                raise ValueError(f"realism: expected one preset, got {fields['preset']!r} and {item!r}")
            fields["preset"] = key
            continue
        try:
            fields[key.strip()] = ast.literal_eval(raw.strip())
        except (ValueError, SyntaxError):
            fields[key.strip()] = raw.strip()
    try:
        return resolve_realism(fields)
    except TypeError as err:
        raise ValueError(str(err)) from None
