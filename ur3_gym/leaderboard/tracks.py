"""The tracks of the leaderboard, one registry: what each scores, on which arm, and which goals its tables read.

A track is the arm an agent is trained and scored on: the *ideal* track (the simulated arm is the controllers'
model) and the *realistic* one (``realism="typical"``: a new calibration draw, delay, jitter, lag and noise each
episode). Everything that differs between tracks is an attribute of its ``Track`` here (its env options, its
test seeds, its controllers, its folders, its ceiling row, the goals under its tables), so that the scoring and
the rendering ask the track and never compare its name; a new track is one ``register_track`` call.

A run's track is its realism (``track_of_realism``). The realistic test episodes are reset with seeds
``test_seed + i`` (their realism draws), apart from training's (env i of a run of seed s: s * n_envs + i, below
10^4 here) and validation's (0 .. 99); the realistic track runs on the kinematic backend (the agents were trained
there, and its realism terms are the exact ones).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ur3_gym.realism import PRESETS
from ur3_gym.sim import BATCHED_BACKEND

__all__ = ["DELAY_COMPENSATED", "DELAY_COMPENSATED_KALMAN", "IDEAL", "IDEAL_MPC", "MAIN_SIM", "NOMINAL",
           "REALISTIC", "REALISTIC_MPC", "TRACKS", "TYPICAL_DELAY", "Track", "TrackGoals", "get_track",
           "register_track", "track_name", "track_of_realism"]  # fmt: skip

# The board's main backend: every track is scored on it and the goals are read there (the batched one: every
# test reference of every task in minutes); a track with ``every_backend`` adds the others.
MAIN_SIM = BATCHED_BACKEND
# The controllers of the nominal model, scored on both tracks.
NOMINAL = (
    "analytic-ik",
    "clik-pinv:gain=10",
    "clik-transpose:gain=10",
    "clik-dls:gain=10,damping=0.05",
    "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05",
)
# The MPC of the ideal arm: its defaults model the typical arm's command delay and speed-loop lag, which the ideal
# arm has not (with them it trails clik-pinv there), so the ideal track scores it told there are none.
IDEAL_MPC = "mpc:delay=0,lag=0"
TYPICAL_DELAY = PRESETS["typical"].action_delay + 0.5 * PRESETS["typical"].action_delay_jitter  # its mean
DELAY_COMPENSATED = f"clik-delay-compensated:gain=10,damping=0.05,eps=0.05,delay={TYPICAL_DELAY:g}"
# The realistic track's model-based controllers, each with and without the Kalman filter of the measurements, so
# that the gain of the filter and that of the MPC's look-ahead show apart: the delay-compensated CLIK (the delay,
# no preview), then the MPC with its defaults (the preset's delay and lag, the preview of its horizon).
DELAY_COMPENSATED_KALMAN = f"{DELAY_COMPENSATED},estimator=kalman"
REALISTIC_MPC = ("mpc", "mpc:estimator=kalman")


@dataclass(frozen=True)
class TrackGoals:
    """Which goals the tables of a track read (``ur3_gym.leaderboard.goals``), under its main-backend tables.

    Attributes:
        protocol: The protocol's three goals (``goals.goals``: the best agent against the anchor controller, the
            hard references, the analytic IK), under every table of the track.
        pure_agent: The best pure agent's median against ``goals.PURE_GOAL_M`` and its success against the best
            controller's.
        dagger: The DAgger student's median against ``goals.DAGGER_GOAL_M``, trained within
            ``goals.STUDENT_TIME_GOAL_S``.
        time_to_accuracy: The fastest pure line run to a validation median of 1 mm (under the line's table).
        below_controllers: The best learned agent, and each student of the privileged teacher, below every
            controller's median with the 95 % intervals apart; and the track's count of tasks where it is met.
        controller_copy: A controller's student (the MPC's) against its teacher: as accurate within a factor, at
            a fraction of its step time.
        rtde: The MPC's one-step p99 against a UR's RTDE control periods.
    """

    protocol: bool = False
    pure_agent: bool = False
    dagger: bool = False
    time_to_accuracy: bool = False
    below_controllers: bool = False
    controller_copy: bool = False
    rtde: bool = False


@dataclass(frozen=True)
class Track:
    """One track of the board: the arm its agents are trained and scored on, and what its tables hold.

    Attributes:
        name: The track's name (``--track``, the rows' and runs' ``track``).
        realism: The ``realism`` values of a run's env options that put the run on this track.
        env_kwargs: The env options of the track's test episodes (the realistic track's realism preset).
        test_seed: Test episode i is reset with seed ``test_seed + i`` (its realism draws, on the realistic track).
        classical: The controllers scored beside the agents, in table order.
        every_backend: Scored on every backend the command line names (and compared across them:
            ``ur3_gym.leaderboard.engines``); else on ``MAIN_SIM`` only.
        folder: The track's subfolder of the board's evaluations and of the shipped models (``""``: the board's
            own folder).
        goals: The goals under its tables (``TrackGoals``).
        ceiling: The policy spec of its ceiling row (a reference that reads the truth, no entry), or None.
        ceiling_label: The ceiling row's label in the tables.
        intro: The paragraph under the track's own heading in RESULTS.md; ``""``: no heading (the first track's
            tables follow the board's introduction).
    """

    name: str
    realism: tuple[Any, ...]
    env_kwargs: Mapping[str, Any]
    test_seed: int
    classical: tuple[str, ...]
    every_backend: bool = False
    folder: str = ""
    goals: TrackGoals = field(default_factory=TrackGoals)
    ceiling: str | None = None
    ceiling_label: str = ""
    intro: str = ""

    @property
    def title(self) -> str:
        """The track's heading in RESULTS.md (``Realistic track``)."""
        return f"{self.name.capitalize()} track"


# The tracks by name, in the order the board scores and renders them.
TRACKS: dict[str, Track] = {}


def register_track(track: Track) -> Track:
    """Add ``track`` to ``TRACKS`` (after those there) and return it; ValueError if its name is taken."""
    if track.name in TRACKS:
        raise ValueError(f"track {track.name!r}: already registered ({', '.join(TRACKS)})")
    TRACKS[track.name] = track
    return track


def get_track(name: str) -> Track:
    """The registered track ``name``; KeyError naming the registered ones otherwise."""
    try:
        return TRACKS[name]
    except KeyError:
        raise KeyError(f"no track {name!r}; expected one of {list(TRACKS)}") from None


def track_name(record: Mapping[str, Any]) -> str:
    """The track of a row or a run record; a record of a board from before the tracks is the ideal track's."""
    return record.get("track", IDEAL.name)


def track_of_realism(realism: Any) -> str:
    """The name of the track whose runs train under ``realism`` (a run's ``env_kwargs["realism"]``).

    A realism no track claims names a track of its own (its text), which no registered track scores.
    """
    for track in TRACKS.values():
        if realism in track.realism:
            return track.name
    return str(realism)


IDEAL = register_track(Track(
    name="ideal",
    realism=(None, "ideal"),
    env_kwargs={},
    test_seed=0,
    classical=(*NOMINAL, IDEAL_MPC),
    every_backend=True,
    goals=TrackGoals(protocol=True, pure_agent=True, dagger=True, time_to_accuracy=True),
))  # fmt: skip

_REALISTIC_TEST_SEED = 1_000_000
REALISTIC = register_track(Track(
    name="realistic",
    realism=("typical",),
    env_kwargs={"realism": "typical"},
    test_seed=_REALISTIC_TEST_SEED,
    classical=(*NOMINAL, DELAY_COMPENSATED, DELAY_COMPENSATED_KALMAN, *REALISTIC_MPC),
    folder="realistic",
    goals=TrackGoals(below_controllers=True, controller_copy=True, rtde=True),
    # The privileged teacher reads the truth (true joints, true DH table, the commands in flight), what the
    # students imitate, so it is a reference and not an entry. It is no bound: it looks 2 steps ahead, and the
    # MPC, which plans over 10 previewed poses from the observation alone, is below it on the circle and the
    # figure-eight.
    ceiling="python:ur3_gym.imitation.teachers:privileged_policy:horizon=2",
    ceiling_label="privileged teacher, horizon 2 (reads the truth: the students' teacher, not an entry)",
    intro=(
        "Agents trained under `realism=\"typical\"` (a new calibration draw each episode, the command delay "
        "and its jitter, the speed loop's lag, joint noise; `ur3_gym.realism`), scored on the test suite "
        f"with fixed seeded realism draws (test episode i reset with seed {_REALISTIC_TEST_SEED:,} + i) "
        "that training and validation never see, beside the classical controllers (which know only the "
        f"nominal model), the delay-compensated CLIK told the preset's mean delay ({TYPICAL_DELAY:g} s) and "
        "the MPC over the previewed reference (`mpc`: its defaults model the preset's delay and speed-loop "
        "lag), each also with the Kalman filter of the joint and pose measurements (`estimator=kalman`), so "
        "that the filter's gain and the look-ahead's show apart. Kinematic backend."
    ),
))  # fmt: skip
