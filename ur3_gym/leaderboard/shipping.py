"""The shipped models: the seed of each agent kind that its entries chose, copied out of its run to be scored again.

A scoring copies the validation-chosen seed's best model of each (task, agent kind) into its suite's and track's
models folder as its own file (``ship_runs``, ``copy_models``), marks which run each file is, and keeps what the
agent's card needs of each run (its ``command.txt`` and its validation curve, ``keep_run_files``); without the run
folders (a fresh clone) these files are what can be scored again (``shipped_runs``), zero-shot on another backend,
re-timed, or on another suite.
"""

from __future__ import annotations

import pathlib
import re
import shutil

from ur3_gym.leaderboard.board import NEAR_FOLDER, BoardPaths
from ur3_gym.leaderboard.entries import TEST_SUITE
from ur3_gym.leaderboard.runs import selection_score, short_kind
from ur3_gym.leaderboard.tracks import get_track
from ur3_gym.names import portable_path
from ur3_gym.records import RunFolder

__all__ = ["CURVES", "NEAR_FOLDER", "NEAR_SELECTION", "copy_models", "keep_run_files", "model_name", "models_folder",
           "ship_runs", "shipped_runs", "suite_models"]  # fmt: skip

CURVES = "curves"  # the board's folder of the shipped runs' validation curves: curves/<track>/<run>.csv
# The suite the near-singular agents (gated residuals, students of the singularities) are chosen on: their runs
# are the near-singular suite's, their models under models/NEAR_FOLDER.
NEAR_SELECTION = "near-singular-validation"


def models_folder(models: pathlib.Path, track: str) -> pathlib.Path:
    """Where a track's shipped models live under ``models``: ``leaderboard/`` and the track's ``folder``."""
    return models / "leaderboard" / get_track(track).folder


def suite_models(models: pathlib.Path, track: str, suite: str = TEST_SUITE) -> pathlib.Path:
    """Where a suite's shipped models of a track live: the test suite's ``models_folder``, else ``near_singular/``."""
    return models_folder(models, track) if suite == TEST_SUITE else models / NEAR_FOLDER / get_track(track).name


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
    # The runs chosen on the near-singular validation suite are that suite's (``near_singular.near_singular_agents``).
    for run in [r for r in stored.get("runs", []) if r.get("validation_suite") != NEAR_SELECTION]:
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


def ship_runs(runs: list[dict], paths: BoardPaths, suite: str = TEST_SUITE) -> None:
    """Ship the chosen seed's model of each (track, task, kind) of ``runs`` as its own file; keep their run files.

    Each kind's file replaces its earlier copy only (``copy_models(only=True)``): every other shipped file stays.
    The shipped run gets ``"model"`` (the copy, which is then what the board scores), every run ``"shipped"`` and
    what ``keep_run_files`` keeps.

    Args:
        runs: ``runs.finished_runs`` (each with its ``path``), of any tracks.
        paths: The board's folder (the curves go under it) and the shipped models' folder.
        suite: The suite whose models folder takes them (``suite_models``).
    """
    for track in dict.fromkeys(r["track"] for r in runs):
        mine = [r for r in runs if r["track"] == track]
        folder = suite_models(paths.models, track, suite)
        copy_models(mine, folder, only=True)
        for r in mine:
            if r["shipped"]:
                r["model"] = portable_path(folder / model_name(r["env_id"], r["kind"]))
        keep_run_files(mine, paths.out)


def keep_run_files(runs: list[dict], out: pathlib.Path) -> None:
    """What an agent's card needs of each run, kept beside the board: its command and its validation curve.

    Each run with a ``path`` gets ``"command"`` (the first line of its ``command.txt``: the run's start;
    ``"resumes"`` the others; the interpreter's path is ``python``, no machine's folder) and ``"curve"``: its
    ``eval/curve.csv`` copied to ``out/curves/<track>/<run>.csv``, named relative to ``out``.
    """
    for run in [r for r in runs if r.get("path")]:
        folder = RunFolder(run["path"])
        if folder.command_path.is_file():
            first, *resumes = [_portable_command(line) for line in folder.command_path.read_text().splitlines()
                               if line.strip()] or [""]  # fmt: skip
            run["command"] = first
            if resumes:
                run["resumes"] = resumes
        if folder.curve_path.is_file():
            target = out / CURVES / run["track"] / f"{run['run']}.csv"
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(folder.curve_path, target)
            run["curve"] = target.relative_to(out).as_posix()


def _portable_command(line: str) -> str:
    """A recorded command line with its interpreter's path (``/.../.venv/bin/python``) as ``python``."""
    head, _, rest = line.strip().partition(" ")
    return f"python {rest}" if pathlib.PurePath(head).name.startswith("python") else line.strip()
