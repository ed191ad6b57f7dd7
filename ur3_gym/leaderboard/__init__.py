"""The test-suite leaderboard: classical controllers, learned agents and imitation students on held-out references.

The package that ``baselines/leaderboard.py`` (its command line, ``ur3_gym.leaderboard.cli``) and the other
scripts of ``baselines/`` run; it names no folder of the repository (``board.BoardPaths``). Its modules, from
the ground up:

* ``tracks``: the registry of tracks (ideal, realistic): each track's env options, test seeds, controllers,
  folders, ceiling row and goals, so that nothing else compares a track's name;
* ``board``: where a board lives, and its ``leaderboard.json``;
* ``runs``: the finished runs of the sweep folders, their agent kinds and tracks (``read_run_config``: the one
  reader of a run's ``config.yaml``); ``shipping``: the shipped models of the chosen seeds;
* ``rows``: a table's rows from an evaluation's episodes; ``timing``: every row's step time, measured alike;
* ``scoring``: a track's controllers and agents on the test suite, merged into the stored board;
  ``ceiling``: each track's reference that reads the truth;
* ``goals`` and ``rendering``: the goals under the tables and the RESULTS.md section;
* ``engines`` (the ideal track across backends), ``near_singular`` (the near-singular test suite),
  ``submissions`` (any policy spec scored with the board's protocol);
* the studies: ``breakeven`` (where a learner overtakes the best controller as the arm gets less ideal),
  ``results`` (the fixed-reference tables of RESULTS.md), ``robustness`` (the controllers under each realism
  term), ``ablation`` (the precision training settings);
* ``cli``: the command line of ``baselines/leaderboard.py`` (the only module here that imports
  ``ur3_gym.cliutil``).

The names below are the ones a script or a user needs (none a module's name: ``goals.goals`` is the
protocol's goals); each module documents the rest.
"""

from ur3_gym.leaderboard.board import BoardPaths, read_board, write_board
from ur3_gym.leaderboard.ceiling import score_ceiling
from ur3_gym.leaderboard.engines import engine_comparison, render_engines, write_engines
from ur3_gym.leaderboard.goals import precision_goals, student_goals, tasks_met, time_to_accuracy
from ur3_gym.leaderboard.near_singular import (
    near_singular_agents,
    render_near_singular,
    score_near_singular,
    ship_near_singular_agents,
    write_near_singular,
)
from ur3_gym.leaderboard.rendering import render
from ur3_gym.leaderboard.runs import agent_kind, finished_runs, plot_labels, read_run_config, short_kind
from ur3_gym.leaderboard.scoring import SuiteSettings, add_agents, replot, score, score_board
from ur3_gym.leaderboard.shipping import copy_models, shipped_runs
from ur3_gym.leaderboard.submissions import SubmissionScope, check, placement, submit
from ur3_gym.leaderboard.timing import retime
from ur3_gym.leaderboard.tracks import IDEAL, MAIN_SIM, REALISTIC, TRACKS, Track, TrackGoals, register_track

__all__ = [
    "IDEAL",
    "MAIN_SIM",
    "REALISTIC",
    "TRACKS",
    "BoardPaths",
    "SubmissionScope",
    "SuiteSettings",
    "Track",
    "TrackGoals",
    "add_agents",
    "agent_kind",
    "check",
    "copy_models",
    "engine_comparison",
    "finished_runs",
    "near_singular_agents",
    "placement",
    "plot_labels",
    "precision_goals",
    "read_board",
    "read_run_config",
    "register_track",
    "render",
    "render_engines",
    "render_near_singular",
    "replot",
    "retime",
    "score",
    "score_board",
    "score_ceiling",
    "score_near_singular",
    "ship_near_singular_agents",
    "shipped_runs",
    "short_kind",
    "student_goals",
    "submit",
    "tasks_met",
    "time_to_accuracy",
    "write_board",
    "write_engines",
    "write_near_singular",
]
