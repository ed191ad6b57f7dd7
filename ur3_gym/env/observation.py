"""The observation table: the one definition of the fields that every environment and controller reads.

Each field has a name, a size, a bound (the observation space is ``[-bound, bound]``, or ``[0, bound]`` for
non-negative fields), a training scale (a typical magnitude: the learned policies divide the field by it), a
unit and a description. The order of the observation vector, the space bounds, the training scaling, the
controllers' slices and the environments' docstring table are all derived from ``OBS_FIELDS``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ur3_gym.robots import RobotSpec

__all__ = [
    "ObsField",
    "OBS_FIELDS",
    "OBS_LAYOUT",
    "OBS_SIZE",
    "PREVIEW_POSE_SIZE",
    "episode_starts",
    "obs_slice",
    "obs_span",
    "observation_bounds",
    "observation_size",
    "preview_steps_of",
    "training_scale",
    "markdown_table",
]

_UR3_REACH = 0.24365 + 0.21325  # |a2| + |a3| of the UR3: the v0 bounds were written for it


@dataclass(frozen=True)
class ObsField:
    """One field of the observation vector.

    Attributes:
        name: Key of the field.
        size: Number of entries.
        bound: Half-width of the space per entry, or a function ``robot -> (size,) array`` for bounds that
            depend on the robot (speeds, distances).
        scale: Typical magnitude: the learned policies' feature extractor divides the field by it.
        unit: Unit of the entries ("-" for none).
        description: What the field holds, for the docstring table.
        non_negative: The lower bound is 0 instead of ``-bound``.
    """

    name: str
    size: int
    bound: float | object
    scale: float
    unit: str
    description: str
    non_negative: bool = False

    def bound_for(self, robot: RobotSpec) -> np.ndarray:
        """The (size,) upper bound of this field for ``robot``."""
        value = self.bound(robot) if callable(self.bound) else self.bound
        return np.broadcast_to(np.asarray(value, dtype=float), (self.size,))


def _reach_ratio(robot: RobotSpec) -> float:
    # Distances are bounded relative to the robot's reach; exactly the v0 numbers for the UR3.
    return max(1.0, robot.reach / _UR3_REACH)


OBS_FIELDS: tuple[ObsField, ...] = (
    # 4 pi: beyond the +-2 pi limits, a violation ends the episode one step later at most.
    ObsField("q", 6, 4 * math.pi, math.pi, "rad", "joint positions q"),
    # PyBullet may overshoot the commanded speed briefly.
    ObsField("qd", 6, lambda r: 4 * r.qd_max_array, math.pi, "rad/s", "joint velocities"),
    ObsField("position", 3, lambda r: 1.5 * _reach_ratio(r), 0.5, "m", "flange position"),
    ObsField("quaternion", 4, 1.0, 1.0, "-", "flange orientation quaternion"),
    ObsField(
        "desired_position", 3, lambda r: 1.5 * _reach_ratio(r), 0.5, "m", "desired position at the next control instant"
    ),
    ObsField("desired_quaternion", 4, 1.0, 1.0, "-", "desired orientation quaternion at the next control instant"),
    ObsField(
        "desired_linear_velocity", 3, 10.0, 0.1, "m/s", "desired linear velocity: mean over the next control period"
    ),
    ObsField(
        "desired_angular_velocity",
        3,
        50.0,
        0.5,
        "rad/s",
        "desired angular velocity: mean over the next control period",
    ),
    ObsField(
        "position_error",
        3,
        lambda r: 3.0 * _reach_ratio(r),
        0.01,
        "m",
        "position error: desired position now minus flange position",
    ),
    ObsField(
        "orientation_error",
        3,
        1.0,
        0.01,
        "-",
        "orientation error: quaternion error (Chiaverini & Siciliano) of desired now vs flange",
    ),
    ObsField("phase", 1, 1.0, 1.0, "-", "phase: time / duration", non_negative=True),
)

# name -> (start, stop), in the order of OBS_FIELDS.
OBS_LAYOUT: dict[str, tuple[int, int]] = {}
for _field in OBS_FIELDS:
    _start = max((stop for _, stop in OBS_LAYOUT.values()), default=0)
    OBS_LAYOUT[_field.name] = (_start, _start + _field.size)
OBS_SIZE = max(stop for _, stop in OBS_LAYOUT.values())


# The preview row group (the env option ``preview_steps`` = k, off by default): after the fields above, the k
# desired poses that follow the next control instant, each as position (3) and quaternion (4).
PREVIEW_POSE_SIZE = 7


def _preview_bound(robot: RobotSpec, k: int) -> np.ndarray:
    one = np.concatenate([np.full(3, 1.5 * _reach_ratio(robot)), np.ones(4)])
    return np.tile(one, k)


def observation_size(preview_steps: int = 0) -> int:
    """Length of the observation vector with ``preview_steps`` previewed poses."""
    return OBS_SIZE + PREVIEW_POSE_SIZE * int(preview_steps)


def preview_steps_of(size: int) -> int:
    """The ``preview_steps`` of an observation of ``size`` entries.

    Raises:
        ValueError: ``size`` is not 39 + 7 k.
    """
    k, rest = divmod(int(size) - OBS_SIZE, PREVIEW_POSE_SIZE)
    if k < 0 or rest:
        raise ValueError(
            f"observation: expected {OBS_SIZE} + {PREVIEW_POSE_SIZE} k entries (k previewed poses), got {size}"
        )
    return k


def obs_slice(name: str) -> slice:
    """The slice of the observation vector that holds ``name`` (a key of ``OBS_LAYOUT``)."""
    if name not in OBS_LAYOUT:
        raise KeyError(f"observation has no field {name!r}; fields: {list(OBS_LAYOUT)}")
    return slice(*OBS_LAYOUT[name])


def obs_span(*names: str) -> slice:
    """One slice over fields that are adjacent in the table, in the given order (e.g. the twist's two halves).

    Raises:
        ValueError: The fields are not consecutive in ``OBS_FIELDS``.
    """
    slices = [obs_slice(name) for name in names]
    for i in range(1, len(slices)):
        if slices[i - 1].stop != slices[i].start:
            raise ValueError(f"obs_span: field {names[i]!r} does not follow {names[i - 1]!r} in OBS_FIELDS")
    return slice(slices[0].start, slices[-1].stop)


def episode_starts(obs: np.ndarray, episode_start=None) -> np.ndarray:
    """Which rows of a batch of observations (n, 39 + 7 k) begin an episode: (n,) bools.

    A row begins one where ``episode_start`` says so, or where its observation is a reset's (the phase at 0).
    ``episode_start=None`` means "no row is told to start", as SB3's recurrent policies read it, so a stateful
    policy called as ``predict(obs)`` in a loop still notices each new episode by its phase-0 observation.
    """
    obs = np.asarray(obs)
    starts = obs.reshape(-1, obs.shape[-1])[:, obs_slice("phase")][:, 0] == 0.0
    if episode_start is not None:
        starts = starts | np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), starts.shape)
    return starts


def observation_bounds(robot: RobotSpec, preview_steps: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 bounds of the observation space for ``robot`` (and ``preview_steps`` poses)."""
    high = np.concatenate([f.bound_for(robot) for f in OBS_FIELDS] + [_preview_bound(robot, preview_steps)])
    low = np.concatenate([np.zeros(f.size) if f.non_negative else -f.bound_for(robot) for f in OBS_FIELDS]
                         + [-_preview_bound(robot, preview_steps)])
    return low.astype(np.float32), high.astype(np.float32)


def training_scale(preview_steps: int = 0) -> np.ndarray:
    """Typical magnitude of every entry, float32 of the observation's length: a policy sees obs divided by it."""
    preview = np.tile(np.concatenate([np.full(3, 0.5), np.ones(4)]), preview_steps)
    return np.concatenate([np.full(f.size, f.scale) for f in OBS_FIELDS] + [preview]).astype(np.float32)


def markdown_table() -> str:
    """The docstring table of the fields: index range, description, unit (the preview group last)."""
    rows = ["| Index | Observation | Unit |", "|---|---|---|"]
    for f in OBS_FIELDS:
        start, stop = OBS_LAYOUT[f.name]
        index = str(start) if stop - start == 1 else f"{start}-{stop - 1}"
        rows.append(f"| {index} | {f.description} | {f.unit} |")
    rows.append(f"| {OBS_SIZE}-{OBS_SIZE}+{PREVIEW_POSE_SIZE}k-1 | with `preview_steps` = k > 0 only: the k desired "
                "poses after the next control instant (position [m], then quaternion, each; the last pose repeats "
                "past the end) | m, - |")
    return "\n".join(rows)
