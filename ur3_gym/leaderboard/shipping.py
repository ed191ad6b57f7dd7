"""The shipped models: the seed of each agent kind that its rows chose, copied out of its run to be scored again.

A scoring copies the validation-chosen seed's best model of each (task, agent kind) into its track's models
folder (``copy_models``), and marks which run each file is; without the run folders (a fresh clone) these files
are what can be scored again (``shipped_runs``), zero-shot on another backend, re-timed, or on another suite.
"""

from __future__ import annotations

import pathlib
import re
import shutil

from ur3_gym.leaderboard.runs import selection_score, short_kind
from ur3_gym.leaderboard.tracks import get_track
from ur3_gym.names import portable_path

__all__ = ["copy_models", "model_name", "models_folder", "shipped_runs"]


def models_folder(models: pathlib.Path, track: str) -> pathlib.Path:
    """Where a track's shipped models live under ``models``: ``leaderboard/`` and the track's ``folder``."""
    return models / "leaderboard" / get_track(track).folder


def model_name(env_id: str, kind: str) -> str:
    """The file name a (task, agent kind)'s shipped model takes (``short_kind``, made safe for a path)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", f"{env_id}_{short_kind(kind)}") + ".zip"


def shipped_runs(stored: dict, models: pathlib.Path, tracks, env_ids) -> list[dict]:
    """The runs whose models ``copy_models`` shipped under ``models``, from a stored ``leaderboard.json``.

    One run of each (track, task, agent kind), the seed ``copy_models`` chose (``runs.selection_score``), with
    ``"model"`` its shipped zip.

    Args:
        stored: The stored board (its ``runs``).
        models: The shipped models' folder.
        tracks: The tracks' names to read.
        env_ids: The tasks to read, or None for every one.
    """
    runs = []
    groups: dict[tuple, list[dict]] = {}
    for run in stored.get("runs", []):
        if run["track"] in tracks and (env_ids is None or run["env_id"] in env_ids):
            groups.setdefault((run["track"], run["env_id"], run["kind"]), []).append(run)
    # A board written before runs were marked "shipped": copy_models chose on the validation median then.
    legacy = not any("shipped" in r for r in stored.get("runs", []))

    def choice(r):
        return r["validation_median_rms_position_error_m"] if legacy else selection_score(r)

    for (track, env_id, kind), group in groups.items():
        file = models_folder(models, track) / model_name(env_id, kind)
        if file.is_file():
            shipped = [r for r in group if r.get("shipped")]
            chosen = shipped[0] if shipped else min(group, key=choice)
            runs.append({**chosen, "model": portable_path(file)})
    return runs


def copy_models(runs: list[dict], models: pathlib.Path, only: bool = False) -> None:
    """The validation-chosen seed's best model of each (task, agent kind) into ``models`` (replacing its zips).

    Each run of ``runs`` gets ``"shipped"``: whether its model is the file (``shipped_runs`` reads it back).

    Args:
        runs: The runs of one track.
        models: The track's models folder (``models_folder``).
        only: Replace these kinds' files only, and leave every other zip of ``models`` (``scoring.add_agents``);
            by default the folder's zips are replaced by the runs' (a full scoring of the track).

    Raises:
        ValueError: Two agent kinds of a task with the same file name (``short_kind`` drops the base's arguments).
    """
    names = {}  # file name -> (task, agent kind)
    for key in dict.fromkeys((r["env_id"], r["kind"]) for r in runs):
        name = model_name(*key)
        if names.setdefault(name, key) != key:
            raise ValueError(f"agent kinds {names[name][1]!r} and {key[1]!r} would both be saved as {name}")
    models.mkdir(parents=True, exist_ok=True)
    for stale in [] if only else models.glob("*.zip"):
        stale.unlink()
    for name, key in names.items():
        group = [r for r in runs if (r["env_id"], r["kind"]) == key]
        chosen = min(group, key=selection_score)  # the seed of the kind's chosen row (scoring.agent_rows)
        shutil.copy(pathlib.Path(chosen["path"]) / "best_model.zip", models / name)
        for r in group:  # which run's model the file is, for shipped_runs to read back
            r["shipped"] = r is chosen
