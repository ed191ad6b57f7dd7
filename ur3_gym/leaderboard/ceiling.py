"""The ceiling rows: each track's reference that reads the truth (``Track.ceiling``), beside its tables.

The realistic track's ceiling is the privileged teacher (true joints, true DH table, the commands in flight),
what the students imitate: a reference, not an entry, and no bound (it looks 2 steps ahead; the MPC, which plans
over 10 previewed poses from the observation alone, is below it on the circle and the figure-eight).
"""

from __future__ import annotations

import pathlib
import sys

import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.leaderboard.rows import read_episodes, reference_metrics, reference_tags, step_times, table_row
from ur3_gym.leaderboard.tracks import MAIN_SIM, TRACKS

__all__ = ["score_ceiling"]


def score_ceiling(out: pathlib.Path, size: int | None = None, progress: bool = True) -> list[dict]:
    """The ceiling rows (``Track.ceiling``) of each track that has one: the teacher on the test suite, main backend.

    Scored episode by episode (the teacher reads its own env's truth), with the track's test seeds; the
    evaluations under ``out/<track folder>/ceiling/<task>/``.

    Args:
        out: The board's folder.
        size: The first K test references (default all).
        progress: Print each evaluation's progress.
    """
    rows = []
    for track in [t for t in TRACKS.values() if t.ceiling]:
        for env_id in ur3_gym.ENV_IDS:
            folder = out / track.folder / "ceiling" / env_id
            print(f"ceiling: {env_id} ({track.name} track), {track.ceiling}", file=sys.stderr)
            records = evaluate(EvaluationConfig([env_id], [track.ceiling], sims=(MAIN_SIM,), suites=("test",),
                                                suite_size=size, seed=track.test_seed,
                                                env_kwargs=dict(track.env_kwargs), out=folder, plots=False,
                                                progress=progress, batch=False))  # fmt: skip
            eps = read_episodes(folder)[(env_id, MAIN_SIM, track.ceiling)]
            rows.append({"env_id": env_id, "sim": MAIN_SIM, "track": track.name,
                         **table_row(track.ceiling_label, "ceiling", reference_metrics(eps), reference_tags(eps),
                                     step_times(records[0]), suite_size=size, spec=track.ceiling)})  # fmt: skip
    return rows
