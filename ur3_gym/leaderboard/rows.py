"""The board's rows: a policy's statistics on a table's test references, built from an evaluation's episodes.

A row is a dict (as ``leaderboard.json`` stores it): its policy's label and kind, the statistics over all
references, the hard ones and their two parts (``evaluation.stats.subset_statistics``), the step times, and
more fields of its kind. The functions here read an evaluation's ``episodes.csv`` into rows, pool seeds, count
the references where an agent beats every controller, and read a row's RMS statistics back for the goals and
tables.
"""

from __future__ import annotations

import csv
import pathlib

import numpy as np

from ur3_gym.evaluation.reports import ci_cell
from ur3_gym.evaluation.stats import subset_statistics
from ur3_gym.leaderboard.tracks import track_name

__all__ = ["EPISODE_KEYS", "STEP_KEYS", "mean", "median", "median_ci", "mm_text", "pool_seeds", "read_episodes",
           "reference_metrics", "reference_tags", "rms_cell", "step_times", "table_key", "table_row",
           "wins"]  # fmt: skip

EPISODE_KEYS = ("rms_position_error_m", "rms_orientation_error_rad", "max_position_error_m", "success")
# A row's step times [s] (``rollout.STEP_TIME_KEYS`` less p95): the mean, which older boards hold, p50 and p99.
STEP_KEYS = ("mean_step_time_s", "p50_step_time_s", "p99_step_time_s")


def read_episodes(folder: pathlib.Path) -> dict[tuple[str, str, str], list[dict]]:
    """``episodes.csv`` of an evaluation, grouped by (env id, sim, policy), ordered by reference."""
    groups: dict[tuple[str, str, str], list[dict]] = {}
    with (folder / "episodes.csv").open() as f:
        for row in csv.DictReader(f):
            groups.setdefault((row["env_id"], row["sim"], row["policy"]), []).append(row)
    for rows in groups.values():
        rows.sort(key=lambda r: int(r["reference"]))
    return groups


def reference_metrics(rows: list[dict]) -> list[dict]:
    """Each reference's episode metrics (``EPISODE_KEYS``, success as 0 or 1) from an evaluation's episode rows."""
    return [{k: float(r[k] == "True") if k == "success" else float(r[k]) for k in EPISODE_KEYS} for r in rows]


def reference_tags(rows: list[dict]) -> list[dict]:
    """Each reference's difficulty from an evaluation's episode rows: hard, feasible, max speed ratio."""
    return [{"hard": r["hard"] == "True", "feasible": r["feasible"] == "True",
             "max_speed_ratio": float(r["max_speed_ratio"])} for r in rows]  # fmt: skip


def pool_seeds(per_seed: list[list[dict]]) -> tuple[list[dict], list[dict]]:
    """Each reference's metrics averaged over the seeds (success: the fraction of seeds), and its tags.

    Raises:
        ValueError: The seeds' episodes are not on the same references in the same order.
    """
    n = len(per_seed[0])
    for rows in per_seed:  # the same references, in the same order, for every seed
        if [r["reference"] for r in rows] != [r["reference"] for r in per_seed[0]]:
            raise ValueError("pooling seeds: their episodes are not on the same references")
    pooled = [{k: float(np.mean([reference_metrics([s[i]])[0][k] for s in per_seed])) for k in EPISODE_KEYS}
              for i in range(n)]  # fmt: skip
    return pooled, reference_tags(per_seed[0])


def step_times(record: dict) -> dict:
    """A row's step times (``STEP_KEYS``) from an evaluation record: its mean, p50 and p99 over the steps."""
    return {k: record[k] for k in STEP_KEYS}


def table_row(label: str, kind: str, metrics: list[dict], tags: list[dict], step: dict | None, **extra) -> dict:
    """A table row: statistics over all references, the hard ones, their two parts, and the step times.

    Args:
        label: The row's policy label.
        kind: ``classical``, ``learned``, ``student`` (``-pooled``), ``ceiling`` or ``submitted``.
        metrics: Each reference's episode metrics (``reference_metrics``).
        tags: Each reference's difficulty (``reference_tags``), for ``subset_statistics``.
        step: The step times (``step_times``), or None where none was measured.
        **extra: More fields of the row.
    """
    times = dict.fromkeys(STEP_KEYS) if step is None else step
    return {"policy": label, "kind": kind, **subset_statistics(metrics, tags), **times, **extra}


def wins(agent: list[dict], controllers: list[list[dict]]) -> dict:
    """On how many references the agent's RMS position error is below every controller's: overall and hard.

    Raises:
        ValueError: The agent and the controllers were scored on different references.
    """
    for rows in controllers:
        if [r["reference"] for r in rows] != [r["reference"] for r in agent]:
            raise ValueError("leaderboard: the agent and the controllers were scored on different references")
    best = np.min([[float(r["rms_position_error_m"]) for r in rows] for rows in controllers], axis=0)
    below = np.array([float(r["rms_position_error_m"]) for r in agent]) < best
    hard = np.array([r["hard"] == "True" for r in agent])
    return {"all": int(below.sum()), "n": len(agent), "hard": int(below[hard].sum()), "n_hard": int(hard.sum())}


def table_key(row: dict) -> tuple[str, str, str]:
    """The (track, task, backend) table a row stands in."""
    return track_name(row), row["env_id"], row["sim"]


def median(row: dict) -> float:
    """A row's median RMS position error over all its references [m]."""
    return row["all"]["rms_position_error_m"]["median"]


def median_ci(row: dict) -> list[float]:
    """The 95 % interval of a row's median RMS position error [m] (the median twice where it has none)."""
    return row["all"]["rms_position_error_m"]["median_ci"] or [median(row)] * 2


def mean(row: dict) -> float:
    """A row's mean RMS position error over all its references [m]."""
    return row["all"]["rms_position_error_m"]["mean"]


def mm_text(x: float) -> str:
    """A length in mm as the tables print it: three significant digits."""
    return f"{x:.3g}"


def rms_cell(entry: dict | None, stat: str) -> str:
    """``value [low, high]`` in mm of an RMS statistic (``suite_statistics`` entry), or ``-``."""
    return ci_cell(entry, stat, 1e3, mm_text)
