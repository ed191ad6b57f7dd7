"""The real arm's imperfections: calibration error, sensor noise, command delay, speed-loop lag, position control.

The design behind it: ``docs/design.md``, section ``ur3_gym.realism``.
"""

from __future__ import annotations

import ast
import dataclasses
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.names import did_you_mean

__all__ = [
    "CONTROL_MODES",
    "PRESETS",
    "DYNAMICS_FIELDS",
    "Realism",
    "EpisodeDraws",
    "EpisodeArrays",
    "CommandPipeline",
    "OneEnvPipeline",
    "resolve_realism",
    "parse_realism",
    "draw_episode",
    "draw_episode_arrays",
    "perturbed_table",
    "measure_joints",
]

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


# ---------------------------------------------------------------------------------------------- draws


@dataclass
class EpisodeDraws:
    """The random draws of one env's episode, made at reset from the env's generator.

    Attributes:
        dh: The true DH table of the simulated arm this episode (the nominal one without calibration error).
        bias: Constant offsets of the measured joints (6,) [rad].
        joint_noise: (n_steps + 1, 6) white noise of the measured joints at each instant [rad], or None.
        delay_jitter: (n_steps,) extra delay of each command [s], or None.
        pose_noise: (n_steps + 1, 6) tracker noise at each instant: position [m], rotation vector [rad], or None.
    """

    dh: kin.DHTable
    bias: np.ndarray
    joint_noise: np.ndarray | None
    delay_jitter: np.ndarray | None
    pose_noise: np.ndarray | None


class EpisodeArrays(NamedTuple):
    """``EpisodeDraws`` with the calibration error as its deviation from the nominal table, not a table.

    Attributes:
        deviation: (6, 4) deviations [a, d, alpha, offset] of the true table (``perturbed_table``), or None
            (the nominal table: no calibration error).
        bias, joint_noise, delay_jitter, pose_noise: As ``EpisodeDraws``'s.
    """

    deviation: np.ndarray | None
    bias: np.ndarray
    joint_noise: np.ndarray | None
    delay_jitter: np.ndarray | None
    pose_noise: np.ndarray | None


def perturbed_table(dh: kin.DHTable, deviation: np.ndarray) -> kin.DHTable:
    """``dh`` with (6, 4) deviations [a, d, alpha, offset] added (a table the IK no longer solves; FK does)."""
    dev = np.asarray(deviation, dtype=float)
    return kin.DHTable(
        d=np.add(dh.d, dev[:, 1]),
        a=np.add(dh.a, dev[:, 0]),
        alpha=np.add(dh.alpha, dev[:, 2]),
        offset=np.add(dh.offset, dev[:, 3]),
        name=f"{dh.name} (true)",
    )


def draw_episode(realism: Realism, rng: np.random.Generator, n_steps: int, dh: kin.DHTable) -> EpisodeDraws:
    """The episode's draws from ``rng``, in the documented order; a term that is off draws nothing.

    Args:
        realism: The terms.
        rng: The env's generator.
        n_steps: Episode length [control steps].
        dh: The nominal table.

    Returns:
        The draws.
    """
    draws = draw_episode_arrays(realism, rng, n_steps)
    true_dh = dh if draws.deviation is None else perturbed_table(dh, draws.deviation)
    return EpisodeDraws(true_dh, *draws[1:])


def draw_episode_arrays(realism: Realism, rng: np.random.Generator, n_steps: int) -> EpisodeArrays:
    """``draw_episode``'s draws (the same numbers from ``rng``), the true table as its deviation.

    For a batch of envs that holds its true tables as arrays: a ``DHTable`` checks its columns when made.
    """
    deviation = None
    if realism.draws_calibration:
        deviation = np.zeros((6, 4)) if realism.dh_error is None else np.array(realism.dh_error)
        if any(s > 0 for s in realism.dh_error_std):
            deviation = deviation + rng.standard_normal((6, 4)) * np.asarray(realism.dh_error_std)
    bias = rng.standard_normal(6) * realism.joint_bias_std if realism.joint_bias_std > 0 else np.zeros(6)
    noise = rng.standard_normal((n_steps + 1, 6)) * realism.joint_noise_std if realism.joint_noise_std > 0 else None
    jitter = rng.uniform(0.0, realism.action_delay_jitter, n_steps) if realism.action_delay_jitter > 0 else None
    pose = None
    if realism.pose_sensor_noise is not None:
        position, rotation = realism.pose_sensor_noise
        pose = rng.standard_normal((n_steps + 1, 6)) * np.array([position] * 3 + [rotation] * 3)
    return EpisodeArrays(deviation, bias, noise, jitter, pose)


def measure_joints(q_true: np.ndarray, bias: np.ndarray, noise, resolution: float) -> np.ndarray:
    """Encoder reading: ``round((q + bias + noise) / resolution) * resolution`` (no rounding when 0)."""
    q = q_true + bias
    if noise is not None:
        q = q + noise
    if resolution > 0:
        q = np.round(q / resolution) * resolution
    return q


# ---------------------------------------------------------------------------------------------- commands


def _lag_piece(qd, u, h, tau: float, acc):
    """Exact motion over ``h`` of a speed that follows ``u`` with lag ``tau`` and acceleration bound ``acc``.

    ``qd' = clip((u - qd) / tau, -acc, acc)`` (with ``tau = 0``: a ramp at ``acc`` onto ``u``; with no bound
    the first-order lag; with neither the speed jumps to ``u``). Returns ``(dq, qd_end)``.
    """
    if tau == 0 and acc is None:
        return u * h, np.broadcast_to(u, np.shape(qd)).copy()
    e = u - qd
    mag = np.abs(e)
    sign = np.sign(e)
    if acc is None:
        t_sat = np.zeros_like(mag)
    else:
        t_sat = np.maximum(0.0, (mag - acc * tau) / acc)
    t1 = np.minimum(h, t_sat)
    a1 = 0.0 if acc is None else acc
    dq = qd * t1 + 0.5 * sign * a1 * t1**2
    qd1 = qd + sign * a1 * t1
    h2 = h - t1
    e1 = u - qd1
    if tau > 0:
        decay = np.exp(-h2 / tau)
        dq = dq + u * h2 - e1 * tau * (1.0 - decay)
        qd2 = u - e1 * decay
    else:  # the ramp reached u: the speed is u from there on
        dq = dq + u * h2
        qd2 = np.where(h2 > 0, u, qd1)
    return dq, qd2


def _lag_only_piece(qd, u, h, tau: float):
    """``_lag_piece`` of a lag without an acceleration bound (``tau > 0``, no ``acc``), in a third of the operations.

    The general form's ramp then lasts zero seconds: its terms (``qd * 0``, ``sign * 0 * 0``) are zeros, which
    leave every sum they enter as it is (but for the sign of a zero result), so the numbers are the same.
    """
    decay = np.exp(-h / tau)
    e = u - qd
    # u * h - e * tau * (1 - decay) and u - e * decay, in place where a temporary can be reused.
    dq = e * tau
    dq *= 1.0 - decay
    np.subtract(u * h, dq, out=dq)
    e *= decay
    return dq, np.subtract(u, e, out=e)


def _lag_piece_floats(qd: list, u: list, h: float, tau: float, acc) -> tuple[list, list]:
    """``_lag_piece`` (``_lag_only_piece`` where it applies) of one env on Python floats: the same operations.

    The exponential is numpy's (``math.exp`` differs from it in the last bit now and then); ``t1**2`` is
    ``t1 * t1`` as numpy computes a square.
    """
    if tau == 0 and acc is None:
        return [w * h for w in u], list(u)
    if acc is None:
        decay = float(np.exp(-h / tau))
        c = 1.0 - decay
        dq, qd2 = [], []
        for v, w in zip(qd, u, strict=True):
            e = w - v
            dq.append(w * h - e * tau * c)
            qd2.append(w - e * decay)
        return dq, qd2
    dq, qd2 = [], []
    for v, w in zip(qd, u, strict=True):
        e = w - v
        sign = 1.0 if e > 0 else (-1.0 if e < 0 else 0.0)
        t1 = min(h, max(0.0, (abs(e) - acc * tau) / acc))
        d = v * t1 + 0.5 * sign * acc * (t1 * t1)
        qd1 = v + sign * acc * t1
        h2 = h - t1
        e1 = w - qd1
        if tau > 0:
            decay = float(np.exp(-h2 / tau))
            dq.append(d + w * h2 - e1 * tau * (1.0 - decay))
            qd2.append(w - e1 * decay)
        else:  # the ramp reached u: the speed is u from there on
            dq.append(d + w * h2)
            qd2.append(w if h2 > 0 else qd1)
    return dq, qd2


class CommandPipeline:
    """What happens to N envs' commands between the action and the joints: delay, servo, lag, acceleration.

    A command issued at the start of a period arrives ``action_delay`` (+ jitter) later; until the first
    arrival the joints hold still. In velocity control an arrived command is a joint speed held until the next
    arrival; in position control it is a target (the previous target plus the period's increment) that the
    servo reaches within one period at a constant speed (at most the speed limit) and then holds. The speed
    that results follows with the first-order lag and the acceleration bound. The motion is integrated
    exactly, piece by piece between arrivals (``advance``), so any delay works, not only whole periods.

    State arrays are (N, ...) and every method works on all N envs at once (the single env is N = 1;
    ``OneEnvPipeline`` runs one env's on Python floats).

    Args:
        realism: The terms.
        num_envs: N.
        dt: Control period [s].
        qd_max: Joint speed limits (6,) [rad/s].
    """

    def __init__(self, realism: Realism, num_envs: int, dt: float, qd_max: np.ndarray) -> None:
        self.realism = realism
        self.n = num_envs
        self.dt = float(dt)
        self.qd_max = np.asarray(qd_max, dtype=float)
        self.position = realism.control == "position"
        self.tau = realism.velocity_time_constant
        self.acc = realism.max_joint_acceleration
        # Commands in flight at once: those issued within the longest delay, plus the one issued now.
        self.slots = int(math.ceil((realism.action_delay + realism.action_delay_jitter) / self.dt + 1e-9)) + 1
        n, m = num_envs, self.slots
        self.pending = np.zeros((n, m, 6))  # FIFO of commands in flight (speeds or targets)
        self.arrival = np.full((n, m), np.inf)  # their arrival times, relative to the current period's start
        self.last_arrival = np.full(n, -np.inf)  # the latest queued arrival (commands never overtake)
        self.q = np.zeros((n, 6))  # the joints the speed loop has reached (the kinematic backend's true joints)
        self.qd = np.zeros((n, 6))  # their speed
        self.active = np.zeros((n, 6))  # the speed command in force
        self.until = np.full(n, np.inf)  # end of the active position move (relative time), inf in velocity mode
        self.target = np.zeros((n, 6))  # position control: the latest target issued
        self._t = np.zeros(n)  # how far into the current period each env has been integrated [s]
        self._rows = np.arange(n)
        self._lag_only = self.tau > 0 and self.acc is None  # the typical speed loop: _lag_only_piece

    def reset(self, idx, q0: np.ndarray) -> None:
        """Envs ``idx`` start at rest at ``q0`` ((len(idx), 6) or (6,)) with nothing in flight."""
        self.pending[idx] = 0.0
        self.arrival[idx] = np.inf
        self.last_arrival[idx] = -np.inf
        self.q[idx] = q0
        self.qd[idx] = 0.0
        self.active[idx] = 0.0
        self.until[idx] = np.inf
        self.target[idx] = q0

    def send(self, actions: np.ndarray, jitter: np.ndarray | None) -> None:
        """Queue the period's commands: actions (N, 6) in [-1, 1], extra delays (N,) [s] or None."""
        if self.position:
            self.target = self.target + actions * self.qd_max * self.dt
            command = self.target
        else:
            command = actions * self.qd_max
        delay = self.realism.action_delay + (0.0 if jitter is None else jitter)
        arrival = np.maximum(delay, self.last_arrival)  # a new (N,) array
        self.last_arrival = arrival
        if np.isinf(self.arrival[:, 0]).all():  # every FIFO empty (the usual case): slot 0, without the gathers
            self.pending[:, 0] = command
            self.arrival[:, 0] = arrival
            return
        free = np.argmax(np.isinf(self.arrival), axis=1)  # the FIFO's first empty slot
        self.pending[self._rows, free] = command
        self.arrival[self._rows, free] = arrival

    def _arrive(self, hit: np.ndarray, command: np.ndarray, at: np.ndarray) -> None:
        every = hit.all()  # the usual case: the same values as the wheres, without them
        if self.position:
            speed = np.clip((command - self.q) / self.dt, -self.qd_max, self.qd_max)
            self.active = speed if every else np.where(hit[:, None], speed, self.active)
            self.until = at + self.dt if every else np.where(hit, at + self.dt, self.until)
        else:
            self.active = command.copy() if every else np.where(hit[:, None], command, self.active)

    def _piece(self, t0: np.ndarray, t1: np.ndarray) -> None:
        """Integrate from t0 to t1 (N,) under the active command."""
        h = (t1 - t0)[:, None]
        if not self._lag_only:
            dq, self.qd = _lag_piece(self.qd, self.active, h, self.tau, self.acc)
        elif h.any():
            dq, self.qd = _lag_only_piece(self.qd, self.active, h, self.tau)
        else:  # no time (an arrival at the period's end, a slot consumed before): exp(0) = 1 and dq = 0
            self.qd = self.active - (self.active - self.qd)
            return
        self.q = self.q + dq

    def _move(self, t0: np.ndarray, t1: np.ndarray) -> None:
        """Integrate from t0 to t1 (N,) under the active command (a position move ends at ``until``)."""
        if self.position:
            mid = np.clip(self.until, t0, t1)
            self._piece(t0, mid)
            ended = self.until <= t1
            self.active = np.where(ended[:, None], 0.0, self.active)
            self.until = np.where(ended, np.inf, self.until)
            t0 = mid
        self._piece(t0, t1)

    def advance(self, t_end: float) -> None:
        """Move every env from the period's current time to ``t_end`` [s after the period's start], in order.

        Call it with increasing ``t_end`` up to ``dt`` (PyBullet: once a substep; kinematic: once), then
        ``end_period()``.
        """
        t_end = float(t_end)
        t = self._t
        for m in range(self.slots):
            column = self.arrival[:, m]
            at = np.maximum(np.minimum(column, t_end), t)
            hit = column <= t_end
            self._move(t, at)
            if hit.any():  # else nothing arrives and nothing is consumed
                arrived = hit & np.isfinite(column)
                if arrived.any():
                    self._arrive(arrived, self.pending[:, m], at)
                self.arrival[:, m] = np.where(hit, -np.inf, column)  # consumed
            t = at
        t_end_arr = np.full(self.n, t_end)
        self._move(t, t_end_arr)
        self._t = t_end_arr

    def begin_period(self) -> None:
        """Start a control period at relative time 0."""
        self._t = np.zeros(self.n)

    def end_period(self) -> None:
        """Drop the consumed commands and shift every time by one period."""
        consumed = self.arrival == -np.inf
        # The order that puts the in-flight commands first, in FIFO order, as a stable argsort of ``consumed``
        # gives it. Commands arrive in the order they were queued, so the consumed ones are each row's first c
        # and the order is the rotation by c: slices when every row has the same c (the usual case: one command
        # a period), else a gather. A row that breaks the rule (a command queued into a consumed slot before
        # the period ended) takes the sort.
        first = consumed[0].tolist()
        c = first.count(True)
        if first == [True] * c + [False] * (self.slots - c) and (consumed == consumed[0]).all():
            arrival = self.arrival
            if c:
                arrival = np.concatenate([arrival[:, c:], np.full((self.n, c), np.inf)], axis=1)
                self.pending = np.concatenate([self.pending[:, c:], self.pending[:, :c]], axis=1)
            self.arrival = arrival - self.dt
        else:
            if (consumed[:, 1:] <= consumed[:, :-1]).all():
                order = (np.arange(self.slots) + consumed.sum(axis=1)[:, None]) % self.slots
            else:
                order = np.argsort(consumed, axis=1, kind="stable")
            flat = (self._rows * self.slots)[:, None] + order
            self.arrival = np.where(consumed, np.inf, self.arrival).reshape(-1)[flat] - self.dt
            self.pending = self.pending.reshape(-1, 6)[flat]
        self.last_arrival = self.last_arrival - self.dt
        self.until = self.until - self.dt

    # ------------------------------------------------------------------------------------------ state

    def get_state(self) -> dict:
        """Copies of every state array (for pickling and deepcopy)."""
        return {k: np.copy(getattr(self, k)) for k in ("pending", "arrival", "last_arrival", "q", "qd", "active",
                                                      "until", "target")}

    def set_state(self, state: dict) -> None:
        """Restore ``get_state()``."""
        for key, value in state.items():
            setattr(self, key, np.copy(value))


def _state_property(name: str, ndim: int) -> property:
    """A state array of ``OneEnvPipeline``, (1, ...) of ``ndim`` dimensions, held as ``_one_<name>``.

    A float for (1,), else the env's row as (nested) lists; a new array when read, stored whole when written.
    """
    key = f"_one_{name}"

    def get(self):
        return np.array([getattr(self, key)])

    def put(self, value) -> None:
        value = np.asarray(value, dtype=float)
        if ndim == 1:
            setattr(self, key, float(value.reshape(1)[0]))
        else:
            setattr(self, key, (value[0] if value.ndim == ndim else value).tolist())

    return property(get, put, doc=f"``CommandPipeline.{name}`` of the one env.")


class OneEnvPipeline(CommandPipeline):
    """``CommandPipeline`` of one env (N = 1) on Python floats: the same operations in the same order.

    On rows of six numbers numpy's per-call cost is most of the work, so the state lives in lists and floats;
    the (1, ...) state arrays of ``CommandPipeline`` (``q``, ``qd``, ``arrival``, ...) are properties, a new
    array when read and stored whole when written (``pipe.q = q``; writing into the array read changes
    nothing). The numbers are those of ``CommandPipeline`` with N = 1, bit for bit: numpy's exponential, and
    every sum and product in the batch's order.
    """

    pending = _state_property("pending", 3)
    arrival = _state_property("arrival", 2)
    last_arrival = _state_property("last_arrival", 1)
    q = _state_property("q", 2)
    qd = _state_property("qd", 2)
    active = _state_property("active", 2)
    until = _state_property("until", 1)
    target = _state_property("target", 2)
    _t = _state_property("t", 1)

    def __init__(self, realism: Realism, num_envs: int, dt: float, qd_max: np.ndarray) -> None:
        if num_envs != 1:
            raise ValueError(f"num_envs: OneEnvPipeline holds one env, got {num_envs}")
        self._qd_max_list = np.asarray(qd_max, dtype=float).tolist()
        super().__init__(realism, num_envs, dt, qd_max)

    def reset(self, idx, q0: np.ndarray) -> None:  # noqa: D102
        if np.arange(1)[idx].size == 0:
            return
        q0 = np.asarray(q0, dtype=float).reshape(6).tolist()
        m = self.slots
        self._one_pending, self._one_arrival = [[0.0] * 6 for _ in range(m)], [math.inf] * m
        self._one_last_arrival = -math.inf
        self._one_q, self._one_qd, self._one_active = list(q0), [0.0] * 6, [0.0] * 6
        self._one_until, self._one_target = math.inf, list(q0)

    def send(self, actions: np.ndarray, jitter) -> None:  # noqa: D102
        a = np.asarray(actions).reshape(6).tolist()
        if self.position:
            dt = self.dt
            self._one_target = [t + x * m * dt for t, x, m in zip(self._one_target, a, self._qd_max_list, strict=True)]
            command = list(self._one_target)
        else:
            command = [x * m for x, m in zip(a, self._qd_max_list, strict=True)]
        delay = self.realism.action_delay + (0.0 if jitter is None else float(jitter[0]))
        arrival = max(delay, self._one_last_arrival)
        self._one_last_arrival = arrival
        times = self._one_arrival
        free = next((m for m, at in enumerate(times) if math.isinf(at)), 0)  # np.argmax's first, or 0
        self._one_pending[free] = command
        times[free] = arrival

    def begin_period(self) -> None:  # noqa: D102
        self._one_t = 0.0

    def advance(self, t_end: float) -> None:  # noqa: D102
        t_end = float(t_end)
        times = self._one_arrival
        t = self._one_t
        for m, arrival in enumerate(times):
            at = max(min(arrival, t_end), t)
            self._move_one(t, at)
            if arrival <= t_end:
                if arrival != -math.inf:  # hit and finite
                    self._arrive_one(self._one_pending[m], at)
                times[m] = -math.inf
            t = at
        self._move_one(t, t_end)
        self._one_t = t_end

    def _arrive_one(self, command: list, at: float) -> None:
        if self.position:
            dt = self.dt
            self._one_active = [min(max((c - x) / dt, -m), m)
                                for c, x, m in zip(command, self._one_q, self._qd_max_list, strict=True)]
            self._one_until = at + dt
        else:
            self._one_active = list(command)

    def _move_one(self, t0: float, t1: float) -> None:
        if self.position:
            until = self._one_until
            mid = min(max(until, t0), t1)
            self._piece_one(mid - t0)
            if until <= t1:
                self._one_active, self._one_until = [0.0] * 6, math.inf
            t0 = mid
        self._piece_one(t1 - t0)

    def _piece_one(self, h: float) -> None:
        qd, active = self._one_qd, self._one_active
        if self._lag_only and h == 0:  # as CommandPipeline._piece: no time, no motion
            self._one_qd = [w - (w - v) for v, w in zip(qd, active, strict=True)]
            return
        dq, self._one_qd = _lag_piece_floats(qd, active, h, self.tau, self.acc)
        self._one_q = [x + d for x, d in zip(self._one_q, dq, strict=True)]

    def end_period(self) -> None:  # noqa: D102
        times = self._one_arrival
        order = [m for m, at in enumerate(times) if at != -math.inf] + [m for m, at in enumerate(times)
                                                                         if at == -math.inf]
        dt = self.dt
        self._one_arrival = [(math.inf if times[m] == -math.inf else times[m]) - dt for m in order]
        self._one_pending = [self._one_pending[m] for m in order]
        self._one_last_arrival -= dt
        self._one_until -= dt
