"""Adding to the stored board one agent at a time: a learner kind by its run folders, a submission by its file.

``add_agents`` scores the agent kinds of some runs on a suite's stored tables (the test suite, or the
near-singular one) and ``add_submission`` turns a stored ``submission.json``'s rows into entries, nothing scored
again. Either replaces the entries of its own keys only (``entries.merge_entries``) and leaves every other entry
as stored, byte for byte; a kind's model is shipped as its own file (``shipping.ship_runs``), touching no other.
"""

from __future__ import annotations

import pathlib
import sys

import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate, versions
from ur3_gym.leaderboard.board import BoardPaths, read_board, table_folder, write_board
from ur3_gym.leaderboard.entries import (
    ENTRIES_KEY,
    TEST_SUITE,
    entries_of,
    make_entry,
    merge_entries,
    model_info,
    spec_file,
    table_of,
)
from ur3_gym.leaderboard.rows import read_episodes, step_times
from ur3_gym.leaderboard.runs import agent_spec, plot_labels
from ur3_gym.leaderboard.scoring import agent_rows, run_entries
from ur3_gym.leaderboard.shipping import model_name, ship_runs
from ur3_gym.leaderboard.submissions import read_submission
from ur3_gym.leaderboard.timing import RETIME_SIZE, retime
from ur3_gym.leaderboard.tracks import MAIN_SIM, get_track, track_name
from ur3_gym.names import portable_path

__all__ = ["ENTRIES", "add_agents", "add_submission"]

ENTRIES = "entries"  # a table's folder of added agents' evaluations, one subfolder an agent kind (add_agents)


def _stored(paths: BoardPaths, what: str) -> dict:
    if not paths.board_file.is_file():
        raise SystemExit(f"error: {what}: no stored leaderboard at {paths.board_file} (run leaderboard.py first)")
    return read_board(paths.out)


def _controllers(entries: list[dict], table: tuple, what: str) -> list[dict]:
    """The stored controllers' entries of a table; SystemExit where the board has none to add to."""
    classical = [e for e in entries if table_of(e) == table and e["kind"] == "classical"]
    if not classical:
        track, env_id, sim, suite = table
        raise SystemExit(f"error: {what}: the stored board has no {track}-track {suite} table of {env_id} on {sim} "
                         "to add to (score it first: python baselines/leaderboard.py, --near-singular)")  # fmt: skip
    return classical


def add_agents(runs: list[dict], paths: BoardPaths, suite: str = TEST_SUITE, progress: bool = True) -> dict:
    """Score the agent kinds of ``runs`` into the stored board: their entries added or replaced, every other kept.

    The chosen seed's model of each kind is shipped first, as its own file only (``shipping.ship_runs``: into the
    suite's models folder, with the runs' commands and curves), and scored as that file. Each kind is evaluated
    alone, on its table's suite (its stored controllers' size, seeds and options, the main backend), into
    ``<table folder>/entries/<kind>/``; its reference-by-reference wins are counted against the controllers'
    stored episodes. The stored entries of the same key are replaced, every other entry (controllers, other
    agents, submissions, the ceiling) stays as stored, byte for byte; its runs replace the stored runs of its
    (track, task, kind), and on the test suite its step times are measured as ``timing.retime`` measures every
    entry.

    Args:
        runs: ``finished_runs`` to add (any tracks and tasks that the stored board has tables of the suite for).
        paths: The board's folder (``leaderboard.json``) and the shipped models' folder.
        suite: The suite whose tables take them: ``test`` or ``near-singular-test`` (the agents chosen on the
            near-singular validation suite).
        progress: Print each evaluation's progress.

    Returns:
        The updated board (also written to ``paths.board_file``).

    Raises:
        SystemExit: No stored board, or no stored table of the suite on the main backend for a run's track and task.
    """
    data = _stored(paths, "--add")
    stored, new = entries_of(data), []
    for track, env_id in dict.fromkeys((r["track"], r["env_id"]) for r in runs):
        classical = _controllers(stored, (track, env_id, MAIN_SIM, suite), "--add")
        the_track, folder = get_track(track), table_folder(paths.out, track, MAIN_SIM, env_id, suite)
        controllers = read_episodes(folder)
        specs = [e["spec"] for e in classical]
        k = classical[0].get("suite_size")
        mine = [r for r in runs if (r["track"], r["env_id"]) == (track, env_id)]
        ship_runs(mine, paths, suite)
        for kind in dict.fromkeys(r["kind"] for r in mine):
            group = [r for r in mine if r["kind"] == kind]
            agent_specs = [agent_spec(r) for r in group]  # the chosen seed's: its shipped file
            entry = folder / ENTRIES / model_name(env_id, kind).removesuffix(".zip")
            print(f"adding {kind} to the {track}-track {suite} table of {env_id} ({len(group)} runs)", file=sys.stderr)
            records = evaluate(EvaluationConfig([env_id], agent_specs, sims=(MAIN_SIM,), suites=(suite,),
                                                suite_size=k, seed=the_track.test_seed,
                                                env_kwargs=dict(the_track.env_kwargs), out=entry, plots=True,
                                                progress=progress, labels=plot_labels(group)))  # fmt: skip
            step = {r["policy"]: step_times(r) for r in records}  # until retime below measures them as the others
            episodes = {**controllers, **read_episodes(entry)}
            base = {"env_id": env_id, "sim": MAIN_SIM, "track": track}
            rows = agent_rows(kind, list(zip(group, agent_specs, strict=True)), episodes, env_id, MAIN_SIM, specs,
                              step, k)  # fmt: skip
            new += run_entries([{**base, **row} for row in rows], group, suite, versions())
            data["runs"] = [r for r in data.get("runs", []) if (track_name(r), r["env_id"], r["kind"]) != (
                track, env_id, kind)]  # fmt: skip
            data["runs"] += [{field: v for field, v in r.items() if field != "path"} for r in group]
    if suite == TEST_SUITE:  # the step times as --retime measures every entry (its size, one process, one at a time)
        retime({ENTRIES_KEY: new}, paths.models, (data.get("step_time") or {}).get("references", RETIME_SIZE))
    data[ENTRIES_KEY] = merge_entries(stored, new, order=ur3_gym.ENV_IDS)
    write_board(paths.out, data)
    print(f"wrote {paths.board_file} ({len(new)} entries added or replaced)", file=sys.stderr)
    return data


def add_submission(path: pathlib.Path, paths: BoardPaths) -> dict:
    """A stored ``submission.json``'s rows as entries of the board (source ``submission``); nothing is scored again.

    Each row becomes an entry of its table (the test suite, its track, task and backend) with the submission's
    name as its agent, the file as its ``submission``, the model file its spec names (with its sha256) and the
    versions it was scored with; the stored entries of the same keys (an earlier add of the same name) are
    replaced, every other entry stays as stored.

    Args:
        path: The ``submission.json`` (``leaderboard.py --submit``'s).
        paths: The board's folder.

    Returns:
        The updated board (also written to ``paths.board_file``).

    Raises:
        ValueError: ``path`` is no submission, a re-score of one (``--check``'s), or scored on other references
            than its table's entries.
        SystemExit: No stored board, or no stored table for one of its rows.
    """
    submission = read_submission(path)
    if submission.get("check_of"):
        raise ValueError(f"--add-submission {path}: a re-score of {submission['check_of']} (--check), not a "
                         "submission; add the submission itself")  # fmt: skip
    data = _stored(paths, "--add-submission")
    stored = entries_of(data)
    file = spec_file(submission["spec"])
    extra = {"submission": portable_path(path), **({"model": model_info(file)} if file else {}),
             "versions": submission.get("versions")}  # fmt: skip
    new = []
    for row in submission["rows"]:
        table = (row["track"], row["env_id"], row["sim"], TEST_SUITE)
        classical = _controllers(stored, table, "--add-submission")
        if row.get("suite_size") != classical[0].get("suite_size"):
            raise ValueError(f"--add-submission {path}: its {row['env_id']} {row['track']}-track row scored the first "
                             f"{row.get('suite_size')} references, the board's table {classical[0].get('suite_size')}"
                             " (None: all); submit it on the table's references")  # fmt: skip
        new.append(make_entry(row, TEST_SUITE, "submission", submission["name"], **extra))
    data[ENTRIES_KEY] = merge_entries(stored, new, order=ur3_gym.ENV_IDS)
    write_board(paths.out, data)
    print(f"wrote {paths.board_file} ({len(new)} entries of {submission['name']} added or replaced)", file=sys.stderr)
    return data
