"""An evaluation's records: one episode's time series (``EpisodeRecord``), and a combination's (``SuiteRecord``).

``EpisodeRecorder`` records the time series of N episodes stepped together, from the env's ``info``: the
per-episode rollout (``policies.rollout.run_episode``, N = 1) and the batched evaluation
(``evaluation.batched.run_policies``, N = P x references) both record through it, so the two paths cannot
disagree on what an episode's record holds. ``SuiteRecord`` is what ``evaluate`` scores for one (environment,
backend, policy, suite): its ``to_json`` is the record of ``summary.json``, key for key and float for float.

Each record's ``from_json`` reads back what ``to_json`` wrote, and names the key that is missing or unexpected.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["EPISODE_SERIES", "EpisodeRecord", "EpisodeRecorder", "SuiteRecord"]

# The series of a state (the reset's, then each step's): n + 1 rows. Each step's series: n rows.
STATE_SERIES = ("t", "q", "position_error", "orientation_error", "desired_position", "position")
STEP_SERIES = ("reward", "step_time", "saturated", "joint_limit")
# Every key of an episode's record, in ``to_json``'s order (``run_episode``'s dict before the records were typed).
EPISODE_SERIES = (*STATE_SERIES, *STEP_SERIES, "terminated")
# The trailing shape of a series' rows (a scalar where absent) and its dtype.
_ROW_SHAPE = {"q": (6,), "desired_position": (3,), "position": (3,)}
_BOOL_SERIES = ("saturated", "joint_limit")
# An action at this fraction of its bound or beyond holds a joint at its speed limit.
SATURATION_LEVEL = 1.0 - 1e-6


def _check_keys(kind: str, data, required: tuple[str, ...], groups: tuple[tuple[str, ...], ...] = ()) -> None:
    """Refuse a ``from_json`` input that is not a dict, has a key no record has, or lacks one it needs.

    Args:
        kind: The record's class name, for the messages.
        data: The input.
        required: The keys every record holds.
        groups: Keys that a record holds all together or not at all (a held-out suite's statistics).

    Raises:
        TypeError: ``data`` is not a mapping.
        ValueError: Naming the unexpected or the missing keys.
    """
    if not isinstance(data, Mapping):
        raise TypeError(f"{kind}.from_json: expected a dict, got {type(data).__name__}")
    known = [*required, *(key for group in groups for key in group)]
    unexpected = [key for key in data if key not in known]
    if unexpected:
        raise ValueError(f"{kind}.from_json: unexpected key(s) {unexpected}; a {kind} holds {known}")
    missing = [key for key in required if key not in data]
    for group in groups:
        if any(key in data for key in group):
            missing += [key for key in group if key not in data]
    if missing:
        together = [group for group in groups if set(group) & set(missing)]
        note = "".join(f"; {', '.join(group)} go together" for group in together)
        raise ValueError(f"{kind}.from_json: missing key(s) {missing}{note}")


@dataclass(frozen=True, eq=False)
class EpisodeRecord:
    """One episode's time series: its n + 1 states (the reset's, then each step's) and its n steps.

    Attributes:
        t: Env time [s] of each state, (n + 1,).
        q: True joint angles [rad] (the env's ``info["q"]``: under realism the observation holds measured ones),
            (n + 1, 6).
        position_error: Position error [m], (n + 1,).
        orientation_error: Orientation error [rad], (n + 1,).
        desired_position: The reference's position [m], (n + 1, 3).
        position: The flange's position [m], (n + 1, 3).
        reward: Each step's reward, (n,).
        step_time: Each step's policy compute [s], (n,).
        saturated: Whether a joint was at its speed limit (an action at its bound), (n,).
        joint_limit: Whether the step hit a joint limit, (n,).
        terminated: Whether the episode ended by a termination (not a truncation).
    """

    t: np.ndarray
    q: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    desired_position: np.ndarray
    position: np.ndarray
    reward: np.ndarray
    step_time: np.ndarray
    saturated: np.ndarray
    joint_limit: np.ndarray
    terminated: bool

    @property
    def steps(self) -> int:
        """The number of steps n."""
        return len(self.reward)

    def to_json(self) -> dict:
        """The record as JSON values: every series a list, keyed as ``EPISODE_SERIES``."""
        out = {name: getattr(self, name).tolist() for name in (*STATE_SERIES, *STEP_SERIES)}
        out["terminated"] = bool(self.terminated)
        return out

    @classmethod
    def from_json(cls, data: Mapping) -> EpisodeRecord:
        """The record that ``to_json`` gave ``data``.

        Raises:
            TypeError: ``data`` is not a dict.
            ValueError: A key missing or unexpected, or a series of another length or shape than the others'.
        """
        _check_keys(cls.__name__, data, EPISODE_SERIES)
        series = {}
        for name in (*STATE_SERIES, *STEP_SERIES):
            dtype = bool if name in _BOOL_SERIES else float
            series[name] = np.asarray(data[name], dtype=dtype)
        n = len(series["reward"])
        for name, value in series.items():
            expected = (n + 1 if name in STATE_SERIES else n, *_ROW_SHAPE.get(name, ()))
            if value.shape != expected:
                raise ValueError(f"EpisodeRecord.from_json: {name!r} has shape {value.shape}, expected {expected} "
                                 f"({n} steps, as 'reward' has)")  # fmt: skip
        return cls(**series, terminated=bool(data["terminated"]))


class EpisodeRecorder:
    """The time series of N episodes stepped together, kept until each ends; then N ``EpisodeRecord``.

    What a batch of envs reports is what it records: ``info`` holds one entry per episode (``time``, ``q``,
    ``position_error``, ``orientation_error``, ``actual_pose``, ``desired_pose``, and after a step
    ``joint_limit_violation``), and a single env's info is a batch of one (``policies.rollout`` makes it one).
    An episode that has ended is no longer recorded (a vector env's row goes on stepping: its autoreset).

    Args:
        num_episodes: N.
        capacity: Steps to make room for at the start (more are added as the episodes go on).
        desired_position: The references' positions (N, capacity + 1, 3), the last one repeated past each
            episode's end; None: read from each ``info["desired_pose"]``.

    Attributes:
        step: The steps recorded so far (of the episodes still running then).
        running: (N,) bool, the episodes that have not ended.
    """

    def __init__(self, num_episodes: int, capacity: int = 64, desired_position: np.ndarray | None = None) -> None:
        n, capacity = int(num_episodes), max(int(capacity), 1)
        self.step = 0
        self.running = np.ones(n, dtype=bool)
        self._terminated = np.zeros(n, dtype=bool)
        self._ended_at = np.full(n, -1)
        self._desired_from_info = desired_position is None
        self._states = {name: np.zeros((n, capacity + 1, *_ROW_SHAPE.get(name, ()))) for name in STATE_SERIES}
        if desired_position is not None:
            self._states["desired_position"] = np.asarray(desired_position, dtype=float)
        self._steps = {name: np.zeros((n, capacity), dtype=bool if name in _BOOL_SERIES else float)
                       for name in STEP_SERIES}  # fmt: skip

    def _make_room(self, steps: int) -> None:
        """Room for ``steps`` steps (and their ``steps + 1`` states): the capacity doubled while it is short."""
        capacity = self._steps["reward"].shape[1]
        if steps <= capacity:
            return
        more = max(capacity, steps - capacity)
        for name, value in self._states.items():
            mode = "edge" if name == "desired_position" and not self._desired_from_info else "constant"
            self._states[name] = np.pad(value, [(0, 0), (0, more)] + [(0, 0)] * (value.ndim - 2), mode=mode)
        for name, value in self._steps.items():
            self._steps[name] = np.pad(value, [(0, 0), (0, more)])

    def _record_state(self, k: int, active: np.ndarray, info: Mapping) -> None:
        states = self._states
        states["t"][active, k] = info["time"][active]
        states["q"][active, k] = info["q"][active]
        states["position_error"][active, k] = info["position_error"][active]
        states["orientation_error"][active, k] = info["orientation_error"][active]
        states["position"][active, k] = info["actual_pose"][active, :3, 3]
        if self._desired_from_info:
            states["desired_position"][active, k] = info["desired_pose"][active, :3, 3]

    def record_reset(self, info: Mapping) -> None:
        """The reset's state of every episode (state 0)."""
        self._record_state(0, self.running, info)

    def record_step_time(self, rows: slice, seconds: float) -> None:
        """The policy's compute of the coming step [s], for the running episodes among ``rows``."""
        self._make_room(self.step + 1)
        self._steps["step_time"][rows, self.step][self.running[rows]] = seconds

    def record_step(self, actions: np.ndarray, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                    info: Mapping) -> None:  # fmt: skip
        """One step of the running episodes: the actions (N, 6) taken, then what the env returned for them.

        The episodes that end at this step (``terminated`` or ``truncated``) keep its state and stop.
        """
        k, active = self.step, self.running
        self._make_room(k + 1)
        self._steps["saturated"][active, k] = np.any(np.abs(actions) >= SATURATION_LEVEL, axis=1)[active]
        self._steps["reward"][active, k] = reward[active]
        self._steps["joint_limit"][active, k] = info["joint_limit_violation"][active]
        self.step = k + 1
        self._record_state(k + 1, active, info)
        done = (terminated | truncated) & active
        self._terminated |= terminated & active
        self._ended_at[done] = k + 1
        self.running = active & ~done

    def episodes(self) -> list[EpisodeRecord]:
        """The N records, once every episode has ended.

        Raises:
            RuntimeError: An episode is still running.
        """
        if self.running.any():
            raise RuntimeError(f"EpisodeRecorder.episodes: {int(self.running.sum())} episode(s) still running")
        records = []
        for i, m in enumerate(int(end) for end in self._ended_at):
            states = {name: value[i, : m + 1] for name, value in self._states.items()}
            steps = {name: value[i, :m] for name, value in self._steps.items()}
            records.append(EpisodeRecord(**states, **steps, terminated=bool(self._terminated[i])))
        return records


# A held-out suite's statistics (``evaluation.stats.subset_statistics``): all references, then the subsets.
HELD_OUT_KEYS = ("statistics", "hard", "near_singular", "infeasible")
# A model's training conditions beside the evaluation's (``policies.specs.trained_on``, ``env_conditions``).
CONDITION_KEYS = ("trained_on", "scored_on")


@dataclass(frozen=True, kw_only=True)
class SuiteRecord:
    """What ``evaluate`` scores for one (environment, backend, policy, suite): the record of ``summary.json``.

    The metrics pool every step of the combination's episodes (the errors), or average over its episodes
    (``final_*``, the return, the success rate); ``evaluation.runner`` and ``policies.rollout.aggregate`` say
    how. A held-out suite adds its statistics (medians, IQMs and means with their 95 % bootstrap intervals,
    ``evaluation.stats``), a model that records its training conditions adds them beside the evaluation's.
    The fields are in ``to_json``'s order; the optional groups are left out of it when absent.

    Attributes:
        env_id: The task.
        sim: The backend.
        suite: "fixed" (the env's own references) or a held-out suite's name.
        policy: The policy's spec text.
        episodes: Episodes scored.
        steps: Steps over all of them.
        rms_position_error_m: RMS position error over every step [m].
        rms_position_error_std_m: Standard deviation of the episodes' RMS position errors [m].
        max_position_error_m: Largest position error of any step [m].
        final_position_error_m: Mean over the episodes of the last step's position error [m].
        rms_orientation_error_rad: RMS orientation error over every step [rad].
        max_orientation_error_rad: Largest orientation error of any step [rad].
        final_orientation_error_rad: Mean over the episodes of the last step's orientation error [rad].
        mean_step_time_s: Mean policy compute of a step [s].
        p50_step_time_s: Its median [s].
        p95_step_time_s: Its 95th percentile [s].
        p99_step_time_s: Its 99th percentile [s].
        min_manipulability: Smallest Yoshikawa manipulability of any state.
        saturation_steps: Steps with a joint at its speed limit.
        joint_limit_hits: Steps that hit a joint limit.
        terminated_episodes: Episodes ended by a termination.
        mean_return: Mean of the episodes' returns.
        std_return: Their standard deviation.
        success_rate: Fraction of the episodes that succeeded (``policies.rollout``'s threshold).
        statistics: A held-out suite's statistics over all its references; None for the fixed suite.
        hard: The same over its hard references (None with ``statistics``).
        near_singular: The same over its hard but feasible references.
        infeasible: The same over its infeasible references.
        env_kwargs: Every env option the policy was scored under (``names.resolved_env_kwargs``).
        trained_on: The robot, backend and realism a model was trained on; None when it does not say.
        scored_on: The same of the evaluation (None with ``trained_on``).
    """

    env_id: str
    sim: str
    suite: str
    policy: str
    episodes: int
    steps: int
    rms_position_error_m: float
    rms_position_error_std_m: float
    max_position_error_m: float
    final_position_error_m: float
    rms_orientation_error_rad: float
    max_orientation_error_rad: float
    final_orientation_error_rad: float
    mean_step_time_s: float
    p50_step_time_s: float
    p95_step_time_s: float
    p99_step_time_s: float
    min_manipulability: float
    saturation_steps: int
    joint_limit_hits: int
    terminated_episodes: int
    mean_return: float
    std_return: float
    success_rate: float
    statistics: dict | None = None
    hard: dict | None = None
    near_singular: dict | None = None
    infeasible: dict | None = None
    env_kwargs: dict
    trained_on: dict | None = None
    scored_on: dict | None = None

    @property
    def held_out(self) -> bool:
        """Whether the record is a held-out suite's (it has ``statistics``)."""
        return self.statistics is not None

    def to_json(self) -> dict:
        """The record as ``summary.json`` stores it: the fields in order, an absent optional group left out."""
        absent = {key for group in (HELD_OUT_KEYS, CONDITION_KEYS)
                  if all(getattr(self, key) is None for key in group) for key in group}  # fmt: skip
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in absent}

    @classmethod
    def from_json(cls, data: Mapping) -> SuiteRecord:
        """The record of a ``summary.json`` entry (or of ``evaluate``'s dicts): what ``to_json`` gave.

        Raises:
            TypeError: ``data`` is not a dict.
            ValueError: A key missing or unexpected, naming it: a record of an older ``summary.json`` (before the
                step-time percentiles, the suite or the env kwargs were recorded) lacks some.
        """
        optional = set(HELD_OUT_KEYS) | set(CONDITION_KEYS)
        required = tuple(f.name for f in dataclasses.fields(cls) if f.name not in optional)
        _check_keys(cls.__name__, data, required, (HELD_OUT_KEYS, CONDITION_KEYS))
        return cls(**data)
