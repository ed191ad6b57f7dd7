"""Submissions: any policy spec scored with the published rows' protocol, placed among them, and re-scored.

``submit`` scores a spec on the test suites as the board scores its rows (the test suite of each task on the
main backend, episode i reset with the track's ``test_seed + i``, the track's env options, the same statistics
and subsets) into its own folder, ``submissions/NAME`` by default, and leaves the published results as they are;
``placement`` ranks its rows among the published ones; ``check`` re-scores a submission elsewhere and says
whether it reproduces; ``find_submissions`` lists the submissions of a folder, its re-scores left out.
"""

from __future__ import annotations

import json
import pathlib
import shutil
from dataclasses import dataclass

import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate, versions
from ur3_gym.evaluation.reports import rate_cell
from ur3_gym.leaderboard.board import BOARD_FILE
from ur3_gym.leaderboard.entries import TEST_SUITE, suite_entries
from ur3_gym.leaderboard.rows import (
    median,
    read_episodes,
    reference_metrics,
    reference_tags,
    rms_cell,
    step_times,
    table_key,
    table_row,
)
from ur3_gym.leaderboard.tracks import MAIN_SIM, TRACKS, get_track

__all__ = ["CHECKS", "SUBMISSION_FILE", "SUBMISSIONS", "SubmissionScope", "check", "check_submission_folder",
           "find_submissions", "placement", "read_submission", "submit"]  # fmt: skip

SUBMISSION_FILE = "submission.json"
SUBMISSIONS = pathlib.Path("submissions")  # where ``submit`` writes by default: ``submissions/NAME``
CHECKS = pathlib.Path("checks")  # where ``check`` re-scores by default: beside ``submissions/``, never inside it
_REPRODUCE_RTOL = 1e-9  # a re-score on the same machine and builds is bit for bit; another build moves the last bits


@dataclass(frozen=True)
class SubmissionScope:
    """What a submission is scored on.

    Attributes:
        tracks: The tracks' names (default every registered track, ``tracks.TRACKS``).
        env_ids: The tasks (default every task, ``ur3_gym.ENV_IDS``).
        size: The first K test references (default all, as the published rows).
    """

    tracks: tuple[str, ...] | None = None
    env_ids: tuple[str, ...] | None = None
    size: int | None = None


def check_submission_folder(out: pathlib.Path, overwrite: bool) -> None:
    """Check that ``out`` may take a submission: refuse one already there unless ``overwrite``.

    Only a folder a submission wrote may be replaced (its ``submission.json``, or nothing but track folders: an
    interrupted submission), and only once the new one is scored (``submit``); any other non-empty folder is
    refused, ``overwrite`` or not, so that a mistyped ``--out`` never deletes unrelated files.

    Raises:
        FileExistsError: ``out`` holds a submission and ``overwrite`` is false, or holds files no submission wrote.
    """
    if not out.is_dir() or not any(out.iterdir()):
        return
    entries = {p.name for p in out.iterdir()}
    if not (SUBMISSION_FILE in entries or entries <= set(TRACKS)):
        names = ", ".join(sorted(entries)[:3]) + (", ..." if len(entries) > 3 else "")
        raise FileExistsError(f"{out} holds files no submission wrote ({names}); expected a new folder or a "
                              "submission's: give another --out")  # fmt: skip
    if not overwrite:
        raise FileExistsError(f"{out} already holds a submission; expected a new name or --overwrite (which "
                              "replaces the whole folder)")  # fmt: skip


def submit(spec: str, name: str, out: pathlib.Path | None = None, scope: SubmissionScope | None = None,
           progress: bool = True, overwrite: bool = False, check_of: str | None = None) -> dict:  # fmt: skip
    """Score a policy spec on the test suites with the published rows' protocol; write ``out/submission.json``.

    Args:
        spec: Any policy spec of ``evaluate.py`` (``python:``, ``onnx:``, a plugin's, a model zip, ...).
        name: The submission's name (its rows' label).
        out: The submission's folder (default ``submissions/NAME``): ``submission.json`` and each evaluation.
        scope: The tracks, tasks and test references (default ``SubmissionScope()``: all of them).
        progress: Print each evaluation's progress.
        overwrite: Replace a submission already in ``out`` (the whole folder, so nothing stale stays); without
            it one there is refused.
        check_of: The submission file this one re-scores (``check``): recorded as ``check_of``, and
            ``find_submissions`` leaves such a re-score out.

    Returns:
        The submission: name, spec, tracks, versions, suite versions, seeds, suite size and its rows.

    Raises:
        FileExistsError: ``out`` already holds a submission and ``overwrite`` is false (see
            ``check_submission_folder``).
    """
    out = pathlib.Path(out) if out is not None else SUBMISSIONS / name
    check_submission_folder(out, overwrite)
    # Scored beside ``out`` and moved in place at the end: a re-score that fails leaves the old submission whole.
    staging = out.parent / f".{out.name}.scoring"
    shutil.rmtree(staging, ignore_errors=True)
    try:
        submission = _score_submission(spec, name, scope or SubmissionScope(), staging, progress)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if check_of is not None:
        submission["check_of"] = check_of
    (staging / SUBMISSION_FILE).write_text(json.dumps(submission, indent=2) + "\n")
    if out.exists():
        shutil.rmtree(out)
    staging.rename(out)
    return submission


def _score_submission(spec: str, name: str, scope: SubmissionScope, out: pathlib.Path, progress: bool) -> dict:
    """``submit``'s scoring into ``out``: the submission's dict (its rows), the files of each evaluation."""
    from ur3_gym.suites import SUITE_VERSION

    rows = []
    tracks = list(scope.tracks if scope.tracks is not None else TRACKS)
    env_ids = list(scope.env_ids or ur3_gym.ENV_IDS)
    for track in tracks:
        the_track = get_track(track)
        for env_id in env_ids:
            folder = out / track / env_id
            records = evaluate(EvaluationConfig([env_id], [spec], sims=(MAIN_SIM,), suites=("test",),
                                                suite_size=scope.size, seed=the_track.test_seed,
                                                env_kwargs=dict(the_track.env_kwargs), out=folder, plots=False,
                                                progress=progress, overwrite=True))  # fmt: skip
            eps = read_episodes(folder)[(env_id, MAIN_SIM, records[0]["policy"])]
            rows.append({"env_id": env_id, "sim": MAIN_SIM, "track": track,
                         **table_row(name, "submitted", reference_metrics(eps), reference_tags(eps),
                                     step_times(records[0]), suite_size=scope.size, spec=spec)})  # fmt: skip
    return {"name": name, "spec": spec, "tracks": tracks, "env_ids": env_ids, "versions": versions(),
            "suite_versions": {e: SUITE_VERSION.get(e) for e in env_ids},
            "seeds": {t: get_track(t).test_seed for t in tracks}, "suite_size": scope.size,
            "rows": rows}  # fmt: skip


def placement(submission: dict, board: pathlib.Path) -> list[str]:
    """Markdown tables: each submitted row among the published entries of its track and task, by median RMS.

    Args:
        submission: The submission (``submit``'s, or a ``submission.json``).
        board: The published board's folder (its ``leaderboard.json``'s test-suite entries, the submission's own
            left out; none there: no published entries).
    """
    stored = board / BOARD_FILE
    published = suite_entries(json.loads(stored.read_text()), TEST_SUITE) if stored.is_file() else []
    # Its own entries, where it was added to the board (--add-submission), stand there once: as itself.
    published = [e for e in published if (e["source"], e["agent"]) != ("submission", submission["name"])]
    lines = []
    for row in submission["rows"]:
        where = table_key(row)
        peers = [r for r in published if table_key(r) == where]
        ranked = sorted([*peers, row], key=median)
        k = row.get("suite_size")
        refs = f"its first {k} references; the published rows: all" if k else "all references"
        lines += [f"### {row['env_id']}, {row['track']} track ({row['sim']}, test suite, {refs})", "",
                  "| rank | policy | kind | median RMS pos [mm] (95 % CI) | success |",
                  "|---|---|---|---|---|"]  # fmt: skip
        for rank, r in enumerate(ranked, 1):
            mark = "**" if r is row else ""
            cell = rms_cell(r["all"]["rms_position_error_m"], "median")
            lines.append(f"| {rank} | {mark}{r['policy']}{mark} | {r['kind']} | {cell} | "
                         f"{rate_cell(r['all']['success_rate'])} |")  # fmt: skip
        lines.append("")
    return lines


def _json_or_none(path: pathlib.Path) -> dict:
    """A JSON file's object, or an empty dict where it is no JSON object."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def read_submission(path: pathlib.Path) -> dict:
    """A ``submission.json`` (name, spec, tracks, env ids, suite size, rows); else a one-line ValueError saying why."""
    try:
        data = json.loads(pathlib.Path(path).read_text())
    except ValueError as err:
        raise ValueError(f"--check {path}: expected a submission.json of leaderboard.py --submit, got no JSON "
                         f"({err})") from None
    need = ("name", "spec", "tracks", "env_ids", "suite_size", "rows")
    missing = [key for key in need if not isinstance(data, dict) or key not in data]
    if missing:
        raise ValueError(f"--check {path}: expected a submission.json of leaderboard.py --submit with {list(need)}, "
                         f"got one without {missing}")  # fmt: skip
    return data


def check(path: pathlib.Path, out: pathlib.Path | None = None, progress: bool = False) -> tuple[bool, float]:
    """Re-score the submission in ``path`` into ``out``: whether its rows reproduce, and the largest difference.

    The re-score is a submission of its own, marked ``check_of`` (``find_submissions`` leaves it out), in a
    folder outside the submission's, so that a report of ``submissions/`` ranks each submission once; a re-score
    already in ``out`` is replaced.

    Args:
        path: The ``submission.json`` to re-score.
        out: Where the re-score goes (default ``checks/NAME``, NAME the submission's name); not inside the
            submission's folder.
        progress: Print each evaluation's progress.

    Returns:
        Whether the rows reproduce, and the largest relative difference of their median, IQM and mean RMS errors.

    Raises:
        ValueError: ``path`` is no submission.json; ``out`` is the submission's folder or inside it, or holds
            another submission (only this submission's earlier re-score is replaced).
    """
    path = pathlib.Path(path)
    stored = read_submission(path)
    out = pathlib.Path(out) if out is not None else CHECKS / stored["name"]
    home = path.parent.resolve()
    if out.resolve() == home or home in out.resolve().parents:
        raise ValueError(f"--check {path}: the re-score would go into the submission's folder ({out}); expected "
                         f"a folder outside {path.parent} (default {CHECKS / stored['name']})")  # fmt: skip
    there = out / SUBMISSION_FILE
    if there.is_file() and _json_or_none(there).get("check_of") != str(path):  # another submission, or its check
        raise ValueError(f"--check {path}: {out} holds another submission ({there}), which a re-score would "
                         "replace; expected a new folder or this submission's earlier re-score")  # fmt: skip
    scope = SubmissionScope(tuple(stored["tracks"]), tuple(stored["env_ids"]), stored["suite_size"])
    again = submit(stored["spec"], stored["name"], out, scope, progress, overwrite=True, check_of=str(path))
    return _reproduces(stored["rows"], again["rows"])


def _reproduces(stored: list[dict], again: list[dict]) -> tuple[bool, float]:
    """Whether the re-scored rows are the stored ones (to ``_REPRODUCE_RTOL``), and the largest difference."""
    worst = 0.0
    for a, b in zip(stored, again, strict=True):
        for subset in ("all", "hard", "near_singular", "infeasible"):
            x, y = a[subset], b[subset]
            if (x["rms_position_error_m"] is None) != (y["rms_position_error_m"] is None):
                return False, float("inf")
            if x["rms_position_error_m"] is None:
                continue
            for stat in ("median", "iqm", "mean"):
                u, v = x["rms_position_error_m"][stat], y["rms_position_error_m"][stat]
                worst = max(worst, abs(u - v) / max(abs(u), 1e-300))
            if x["success_rate"]["value"] != y["success_rate"]["value"]:
                return False, float("inf")
    return worst <= _REPRODUCE_RTOL, worst


def find_submissions(folder: pathlib.Path) -> tuple[list[pathlib.Path], list[pathlib.Path]]:
    """The submission files under ``folder``, and those left out: re-scores of ``check`` and nested files.

    A file marked ``check_of`` is a re-score, and a ``submission.json`` inside another submission's folder (the
    ``check/`` folder older versions of ``--check`` wrote there) is one too: counting either would rank a
    submission twice.
    """
    files = sorted(pathlib.Path(folder).rglob(SUBMISSION_FILE))
    homes = {f.parent for f in files}
    kept, skipped = [], []
    for file in files:
        nested = any(parent in homes for parent in file.parent.parents)
        (skipped if nested or "check_of" in json.loads(file.read_text()) else kept).append(file)
    return kept, skipped
