"""The test-suite leaderboard: classical controllers, learned agents and imitation students on held-out references.

Usage: ``python baselines/leaderboard.py [--sweep FOLDER ...] [--track ideal realistic] [--sim kinematic pybullet]
[--env ID ...]``; ``--add --sweep FOLDER [--suite near-singular-test]`` adds one agent kind by its run folders,
``--add-submission FILE`` a stored submission, ``--render`` regenerates every rendering of the stored board
(RESULTS.md's leaderboard, engines, near-singular and submissions sections and the README's headline table),
``--replot`` only draws the stored evaluations' plots again.

1. Reads the run folders under each ``--sweep`` folder (``baselines/leaderboard_runs.sh``'s PPO runs,
   ``baselines/imitation_runs.sh``'s students, a ``baselines/sweep.py`` sweep): every finished run's
   ``best_model.zip``, chosen on the validation suite during training, is a learned agent; runs are grouped
   into agent kinds (algorithm and residual base, or student and expert). A run's track is its realism: the
   *ideal* track (none) or the *realistic* one (``realism="typical"``).
2. Ships the chosen seed's model of each agent kind and task as its own file to ``baselines/models/leaderboard/``
   (the realistic track's to ``baselines/models/leaderboard/realistic/``), with each run's command and validation
   curve (``baselines/results/leaderboard/curves/``).
3. For every track, task and backend, evaluates the track's controllers (``Track.classical``) and every learned
   agent on the test suite (``evaluate.py --suite test``: 100 references a task; ``--size`` / ``--pybullet-size``
   K take the first K) into ``baselines/results/leaderboard/<sim>/`` (the realistic track:
   ``.../leaderboard/realistic/kinematic/``; summary.json, episodes.csv, results.md and the per-reference plots
   of ``evaluate``). The agents were trained on the kinematic backend; on PyBullet they run zero-shot. The
   realistic track's test episodes are reset with seeds ``REALISTIC.test_seed + i``: their realism draws are
   fixed and apart from training's and validation's. The kinematic suites run as one batch of the native vector
   env, the PyBullet ones in ``--workers`` processes (the records of the per-episode path, which ``--no-batch
   --workers 1`` gives); with ``--ray`` or ``RAY_ADDRESS`` set, each (task, backend, policy) is a Ray remote
   function instead (``ur3_gym.leaderboard.scoring.ray_map``), on a local Ray or the cluster of
   ``RAY_ADDRESS``, as ``sweep.py`` trains.
4. Writes the entries into ``baselines/results/leaderboard/leaderboard.json`` (``ur3_gym.leaderboard.entries``):
   per track, task and backend one entry per controller, and per agent kind an entry for the seed chosen on the
   validation suite and, with several seeds, one of the seeds pooled (each reference's metrics averaged over the
   seeds, then the suite statistics over the references, so the intervals resample references, the unit the
   suite draws), each with the near-singular and infeasible subsets, its runs, its model file and the versions it
   was scored with; the entries of the agents scored replace their own, every other entry stays. And the runs
   with their budgets and wall times.
5. Renders the board (``--render``'s work): RESULTS.md's leaderboard, with the goals of the protocol, the
   precision goal and the student goal under each table, computed from every entry of the table, and its
   engines, near-singular and submissions sections, and the README's headline table.

The work is the package's (``ur3_gym.leaderboard``, its command line ``ur3_gym.leaderboard.cli``); this script
gives it this repository's folders: ``baselines/results/leaderboard``, ``baselines/models``, RESULTS.md, README.md.
"""

from __future__ import annotations

import pathlib
import sys

from ur3_gym.leaderboard import BoardPaths, cli

HERE = pathlib.Path(__file__).resolve().parent
OUT = HERE / "results" / "leaderboard"
MODELS = HERE / "models"
SWEEPS = ("runs/leaderboard/ideal", "runs/leaderboard/realistic", "runs/imitation")  # the run scripts' folders


def build_parser():
    """The command line of ``leaderboard.py`` (``ur3_gym.leaderboard.cli``), with this repository's sweeps."""
    return cli.build_parser(SWEEPS)


def main(argv: list[str] | None = None, out: pathlib.Path = OUT, models: pathlib.Path = MODELS) -> int:
    """Command-line entry point (``out``, ``models``: where the results and model copies go).

    The RESULTS.md whose sections the board rewrites, and the README whose headline table it rewrites, are this
    repository's for the board's own folder; else ``out / "RESULTS.md"`` and no README.
    """
    ours = out == OUT
    results_md = HERE / "RESULTS.md" if ours else out / "RESULTS.md"
    return cli.main(BoardPaths(out, models, results_md, HERE.parent / "README.md" if ours else None), argv, SWEEPS)


if __name__ == "__main__":
    sys.exit(main())
