"""The test-suite leaderboard: classical controllers, learned agents and imitation students on held-out references.

The command line of ``baselines/leaderboard.py``, which passes its repository's folders (``BoardPaths``: the
board's results, the shipped models, RESULTS.md, the README) and its default sweeps; every command is a call of
the package, and every command that changes the stored board renders it again (``publish.render_all``).
"""

from __future__ import annotations

import json
import pathlib
import sys

import ur3_gym
from ur3_gym.cliutil import SIMS, ArgumentParser, ListAction, positive_int
from ur3_gym.evaluation.parallel import default_workers
from ur3_gym.leaderboard.adding import add_agents, add_submission
from ur3_gym.leaderboard.board import BoardPaths, read_board, write_board
from ur3_gym.leaderboard.ceiling import score_ceiling
from ur3_gym.leaderboard.entries import ENTRIES_KEY, NEAR_SUITE, SUITES, TEST_SUITE, entries_of, merge_entries
from ur3_gym.leaderboard.near_singular import near_singular_agents, score_near_singular
from ur3_gym.leaderboard.publish import render_all
from ur3_gym.leaderboard.runs import finished_runs
from ur3_gym.leaderboard.scoring import SuiteSettings, replot, score_board
from ur3_gym.leaderboard.shipping import NEAR_SELECTION, ship_runs, shipped_runs
from ur3_gym.leaderboard.submissions import (
    CHECKS,
    SUBMISSION_FILE,
    SUBMISSIONS,
    SubmissionScope,
    check,
    check_submission_folder,
    find_submissions,
    placement,
    read_submission,
    submit,
)
from ur3_gym.leaderboard.timing import RETIME_SIZE, retime
from ur3_gym.leaderboard.tracks import TRACKS
from ur3_gym.threads import set_torch_threads

__all__ = ["build_parser", "main"]


def build_parser(sweeps=()) -> ArgumentParser:
    """The command line of ``leaderboard.py``; ``sweeps``: the default ``--sweep`` folders."""
    parser = ArgumentParser(prog="leaderboard.py", description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", action=ListAction, nargs="+", default=list(sweeps), metavar="FOLDER",
                        help="folders of the runs, RL agents and students alike (default: "
                             f"{' '.join(sweeps)})")  # fmt: skip
    parser.add_argument("--track", action=ListAction, nargs="+", default=list(TRACKS), choices=list(TRACKS),
                        help="tracks to score (default both); a run's track is its realism, and a track without "
                             "runs is left out")  # fmt: skip
    parser.add_argument("--sim", action=ListAction, nargs="+", default=["kinematic", "pybullet"], choices=SIMS,
                        help="backends of the ideal track (default kinematic pybullet)")
    parser.add_argument("--pybullet-size", type=int, default=None,
                        help="test references on the backends where each env steps by itself, PyBullet and MuJoCo "
                             "(default all: about 2 min a task here with PyBullet)")
    parser.add_argument("--size", type=int, default=None, help="test references, kinematic backend (default all)")
    parser.add_argument("--env", action=ListAction, nargs="+", default=None, metavar="ID",
                        help="score these tasks only (default every task); stored rows of (task, backend) pairs "
                             "not scored stay")  # fmt: skip
    parser.add_argument("--workers", type=positive_int, default=None, metavar="N",
                        help=f"processes for the PyBullet episodes (default the cores, {default_workers()} here)")
    parser.add_argument("--no-batch", action="store_true",
                        help="kinematic suites episode by episode, not as one batch (the same rows, slower)")
    parser.add_argument("--ray", action="store_true",
                        help="each (task, backend, policy) as a Ray remote function: on the cluster of RAY_ADDRESS "
                             "(also without --ray when it is set), else on a local Ray")  # fmt: skip
    parser.add_argument("--submit", metavar="SPEC", default=None,
                        help="score this policy spec (any of evaluate.py's: python:, onnx:, torchscript:, a "
                             "plugin's, a model zip) on the test suites with the published rows' protocol; needs "
                             "--name")  # fmt: skip
    parser.add_argument("--name", default=None, help="the submission's name (--submit)")
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help=f"the submission's folder (default {SUBMISSIONS}/NAME); --check: where to re-score "
                             f"(default {CHECKS}/NAME, outside the submission's folder)")  # fmt: skip
    parser.add_argument("--overwrite", action="store_true",
                        help="--submit: replace a submission already in its folder (the whole folder); without it "
                             "a second --submit of a name is refused")  # fmt: skip
    parser.add_argument("--check", type=pathlib.Path, default=None, metavar="FILE",
                        help="re-score a submission.json and say whether it reproduces (exit 1 if not)")
    parser.add_argument("--submissions", type=pathlib.Path, default=None, metavar="FOLDER",
                        help="report every submission.json under FOLDER placed among the published rows (no scoring)")
    parser.add_argument("--add", action="store_true",
                        help="score the agent kinds of the runs in --sweep into the stored leaderboard.json: their "
                             "entries added or replaced, every other entry kept as stored, their models shipped as "
                             "their own files (kinematic backend, the --suite tables; --track, --env filter the "
                             "runs)")  # fmt: skip
    parser.add_argument("--suite", choices=SUITES, default=TEST_SUITE,
                        help=f"--add: the suite whose tables take the agents (default {TEST_SUITE}; {NEAR_SUITE}: the "
                             f"agents chosen on {NEAR_SELECTION}, shipped under models/near_singular/)")  # fmt: skip
    parser.add_argument("--add-submission", type=pathlib.Path, default=None, metavar="FILE",
                        help="enter a stored submission.json (--submit's) on the board: its rows become entries of "
                             "its name, nothing scored again, every other entry kept as stored")  # fmt: skip
    parser.add_argument("--render", action="store_true",
                        help="regenerate from the stored leaderboard.json every section of RESULTS.md that it "
                             "renders (leaderboard, engines, near-singular, submissions) and the README's headline "
                             "table; nothing is scored (the site reads the same files at its build)")  # fmt: skip
    parser.add_argument("--ceiling", action="store_true",
                        help="score the ceiling rows (the privileged teacher, reading the truth) of the tracks that "
                             "have one into the stored leaderboard.json; nothing else is rescored")  # fmt: skip
    parser.add_argument("--near-singular", action="store_true",
                        help=f"score the controllers and the shipped models on the {NEAR_SUITE} suite (both tracks, "
                             "kinematic backend) into the stored leaderboard.json's entries of that suite; --size: "
                             "its first K references")  # fmt: skip
    parser.add_argument("--replot", action="store_true",
                        help="only draw the plots of the stored evaluations in OUT again, from their files (with "
                             "the agents' short labels); no run is needed")  # fmt: skip
    parser.add_argument("--retime", action="store_true",
                        help="measure the step time of every stored row again (its controller or shipped model on "
                             f"its task, track and backend, the first --size test references, default "
                             f"{RETIME_SIZE}); nothing else of a row changes")  # fmt: skip
    return parser


def _check_command(parser, args) -> int:
    """``--check FILE``: re-score a submission elsewhere and say whether it reproduces (exit status 1 if not)."""
    if not args.check.is_file():
        parser.error(f"--check {args.check}: no such file")
    try:
        folder = args.out or CHECKS / read_submission(args.check)["name"]
        ok, worst = check(args.check, folder)
    except (ValueError, FileExistsError) as err:
        parser.error(str(err))
    print(f"{args.check}: {'reproduces' if ok else 'does NOT reproduce'} (largest relative difference of the "
          f"median, IQM and mean RMS errors: {worst:.2g}; re-scored into {folder})")  # fmt: skip
    return 0 if ok else 1


def _submission_command(parser, args, board: pathlib.Path) -> int:
    """``--submit SPEC --name NAME`` or ``--check FILE``: score, write, print the placement; nothing else runs."""
    if args.submit is not None and args.check is not None:
        parser.error("--submit and --check: give one")
    if args.check is not None:
        return _check_command(parser, args)
    if not args.name:
        parser.error("--submit: needs --name NAME")
    for env_id in args.env or ():
        if env_id not in ur3_gym.ENV_IDS:
            parser.error(f"--env {env_id}: expected one of {list(ur3_gym.ENV_IDS)}")
    try:
        from ur3_gym.policies.specs import parse_policy_spec

        parse_policy_spec(args.submit)  # a bad spec: one line, before anything runs
    except ValueError as err:
        parser.error(str(err))
    out = args.out or SUBMISSIONS / args.name
    try:
        check_submission_folder(out, args.overwrite)  # refused before anything is scored
    except FileExistsError as err:
        parser.error(f"--submit --name {args.name}: {err}")
    scope = SubmissionScope(tuple(args.track), None if args.env is None else tuple(args.env), args.size)
    submission = submit(args.submit, args.name, out, scope, overwrite=args.overwrite)
    print("\n".join(placement(submission, board)))
    print(f"wrote {out / SUBMISSION_FILE}")
    return 0


def _submissions_command(parser, folder: pathlib.Path, board: pathlib.Path) -> int:
    """``--submissions FOLDER``: every submission.json under it placed among the published rows (re-scores not)."""
    files, skipped = find_submissions(folder)
    if not files:
        parser.error(f"--submissions {folder}: no {SUBMISSION_FILE} under it"
                     + (f" other than {len(skipped)} re-score(s) of --check" if skipped else ""))  # fmt: skip
    if skipped:
        print(f"left out {len(skipped)} re-score(s) of --check: {', '.join(map(str, skipped))}\n")
    for file in files:
        submission = json.loads(file.read_text())
        print(f"## {submission['name']} ({submission['spec']}; {file})\n")
        print("\n".join(placement(submission, board)))
    return 0


def _stored_board(paths: BoardPaths, missing: str) -> dict:
    """The stored board, or SystemExit with ``missing`` (``{stored}``: its path) where there is none."""
    if not paths.board_file.is_file():
        raise SystemExit(missing.format(stored=paths.board_file))
    return read_board(paths.out)


def _rendered(paths: BoardPaths) -> None:
    """Every rendering of the stored board written again (``publish.render_all``), and said so."""
    print(f"rendered {', '.join(map(str, render_all(paths)))}")


def _stored_command(args, paths: BoardPaths) -> int:
    """``--replot``, ``--retime`` or ``--render``: from the stored files alone."""
    if args.replot:
        for path in replot(paths.out):
            print(f"wrote {path}")
        return 0
    if args.render:
        _stored_board(paths, "error: --render: no stored leaderboard at {stored} (run leaderboard.py first)")
        _rendered(paths)
        return 0
    data = _stored_board(paths, "error: --retime: no stored leaderboard at {stored} (run leaderboard.py first)")
    kept = retime(data, paths.models, args.size or RETIME_SIZE)
    if kept:
        print(f"kept the stored step times of {len(kept)} entries without a shipped model: {kept[:4]}",
              file=sys.stderr)  # fmt: skip
    print(f"wrote {write_board(paths.out, data)}")
    _rendered(paths)
    return 0


def _ceiling_command(args, paths: BoardPaths) -> int:
    """``--ceiling``: the ceiling rows scored into the stored leaderboard.json (its entries stay)."""
    data = _stored_board(paths, "error: --ceiling adds rows to a stored leaderboard; {stored} is missing")
    data["ceiling"] = score_ceiling(paths.out, args.size)
    # Its step times are not --retime's any more: the step note says what they are only after another --retime.
    dropped = data.pop("step_time", None) is not None
    stored = write_board(paths.out, data)
    print(f"wrote the ceiling rows into {stored}"
          + (" (leaderboard.py --retime measures every entry's step time alike again)" if dropped else ""))
    _rendered(paths)
    return 0


def _near_singular_command(args, paths: BoardPaths) -> int:
    """``--near-singular``: the shipped models and the controllers on ``NEAR_SUITE``, into the board's entries."""
    stored = _stored_board(paths, "error: --near-singular scores the models of a stored leaderboard; {stored} is "
                                  "missing")  # fmt: skip
    runs = shipped_runs(stored, paths.models, args.track, args.env)
    chosen_near = [r for r in finished_runs(*map(pathlib.Path, args.sweep))
                   if r["validation_suite"] == NEAR_SELECTION and r["track"] in args.track]  # fmt: skip
    if chosen_near:  # runs of the sweeps chosen near singularities: shipped, their records the board's
        ship_runs(chosen_near, paths, NEAR_SUITE)
        keys = {(r["track"], r["env_id"], r["kind"]) for r in chosen_near}
        stored["runs"] = [r for r in stored.get("runs", []) if (r["track"], r["env_id"], r["kind"]) not in keys]
        stored["runs"] += [{k: v for k, v in r.items() if k != "path"} for r in chosen_near]
    runs += [r for r in near_singular_agents(stored, paths.models)
             if r["track"] in args.track and (args.env is None or r["env_id"] in args.env)]  # fmt: skip
    entries = score_near_singular(runs, paths.out, args.size)
    # One seed of each kind scored again: the stored pooled entries of an agent added with its seeds stay.
    stored[ENTRIES_KEY] = merge_entries(entries_of(stored), entries, by_kind=True, order=ur3_gym.ENV_IDS)
    print(f"wrote {write_board(paths.out, stored)} ({len(entries)} {NEAR_SUITE} entries)")
    _rendered(paths)
    return 0


def _add_command(args, paths: BoardPaths, runs: list[dict]) -> int:
    """``--add``: the agent kinds of ``runs`` into the stored board's ``--suite`` tables, then rendered."""
    if not runs:
        raise SystemExit(f"error: --add: no finished runs of tracks {args.track} in {', '.join(args.sweep)}")
    add_agents(runs, paths, args.suite)
    _rendered(paths)
    return 0


def _score_command(args, paths: BoardPaths) -> int:
    """The board scored: the finished runs of ``--sweep`` (``--add``: into the stored board), or the shipped models."""
    sweeps = [pathlib.Path(p) for p in args.sweep]
    runs = [r for r in finished_runs(*sweeps) if args.env is None or r["env_id"] in args.env]
    runs = [r for r in runs if r["track"] in args.track]
    if args.add:
        return _add_command(args, paths, runs)
    runs = [r for r in runs if r["validation_suite"] != NEAR_SELECTION]  # the near-singular suite's: --near-singular
    shipped = not runs and paths.board_file.is_file()
    if shipped:
        runs = shipped_runs(read_board(paths.out), paths.models, args.track, args.env)
        print(f"no finished runs in {', '.join(map(str, sweeps))}: scoring the {len(runs)} shipped models of "
              f"{paths.models / 'leaderboard'} (one seed of each agent kind; the pooled entries stored stay)",
              file=sys.stderr)  # fmt: skip
    if not runs:
        raise SystemExit(f"error: no finished runs of tracks {args.track}"
                         + (f" and tasks {args.env}" if args.env else "") + f" in {', '.join(map(str, sweeps))} "
                         "(bash baselines/leaderboard_runs.sh, bash baselines/imitation_runs.sh)")  # fmt: skip
    settings = SuiteSettings(sims=tuple(args.sim), size=args.size, pybullet_size=args.pybullet_size,
                             batch=not args.no_batch, workers=args.workers, ray=args.ray)  # fmt: skip
    score_board(runs, paths, settings, sweeps, shipped)
    _rendered(paths)
    return 0


def main(paths: BoardPaths, argv: list[str] | None = None, sweeps=()) -> int:
    """Command-line entry point: ``paths`` the board's folders, ``sweeps`` the default ``--sweep`` folders.

    Args:
        paths: The board's folder, the shipped models' folder and the RESULTS.md it writes sections of.
        argv: The arguments (default ``sys.argv[1:]``).
        sweeps: The default ``--sweep`` folders.

    Returns:
        The exit status: 0, or 1 where ``--check`` finds that a submission does not reproduce.
    """
    parser = build_parser(sweeps)
    args = parser.parse_args(argv)
    # One thread unless UR3_GYM_TORCH_THREADS says otherwise: the agents act on one observation at a time, where
    # more threads only add contention (and inflate the step times the leaderboard reports).
    set_torch_threads()
    if args.submit is not None or args.check is not None:
        return _submission_command(parser, args, paths.out)
    if args.submissions is not None:
        return _submissions_command(parser, args.submissions, paths.out)
    if args.replot or args.retime or args.render:  # from the stored files alone
        return _stored_command(args, paths)
    if args.add_submission is not None:
        _stored_board(paths, "error: --add-submission adds to a stored leaderboard; {stored} is missing")
        try:
            add_submission(args.add_submission, paths)
        except (ValueError, OSError) as err:
            parser.error(str(err))
        _rendered(paths)
        return 0
    if args.near_singular:
        return _near_singular_command(args, paths)
    if args.ceiling:
        return _ceiling_command(args, paths)
    return _score_command(args, paths)
