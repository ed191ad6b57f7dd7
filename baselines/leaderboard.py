"""The test-suite leaderboard: classical controllers, learned agents and imitation students on held-out references.

Usage: ``python baselines/leaderboard.py [--sweep FOLDER ...] [--track ideal realistic] [--sim kinematic pybullet]
[--env ID ...]``; ``python baselines/leaderboard.py --replot`` only draws the stored evaluations' plots again.

1. Reads the run folders under each ``--sweep`` folder (``baselines/leaderboard_runs.sh``'s PPO runs,
   ``baselines/imitation_runs.sh``'s students, a ``baselines/sweep.py`` sweep): every finished run's
   ``best_model.zip``, chosen on the validation suite during training, is a learned agent; runs are grouped
   into agent kinds (algorithm and residual base, or student and expert). A run's track is its realism: the
   *ideal* track (none) or the *realistic* one (``realism="typical"``).
2. For every track, task and backend, evaluates the track's controllers (``Track.classical``) and every learned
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
3. Writes ``baselines/results/leaderboard/leaderboard.json``: per track, task and backend one row per
   controller, and per agent kind a row for the seed chosen on the validation suite and, with several seeds, a
   row of the seeds pooled (each reference's metrics averaged over the seeds, then the suite statistics over the
   references, so the intervals resample references, the unit the suite draws); the near-singular and
   infeasible subsets likewise; and the runs with their budgets and wall times. ``baselines/results.py`` renders
   it at the top of RESULTS.md, with the goals of the protocol, the precision goal and the student goal under
   each table.
4. Copies the chosen seed's model of each agent kind and task to ``baselines/models/leaderboard/`` (the
   realistic track's to ``baselines/models/leaderboard/realistic/``).

The work is the package's (``ur3_gym.leaderboard``, its command line ``ur3_gym.leaderboard.cli``); this script
gives it this repository's folders: ``baselines/results/leaderboard``, ``baselines/models``, RESULTS.md.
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

    The RESULTS.md whose sections the board rewrites is this repository's beside the script for the board's own
    folder, else ``out / "RESULTS.md"``.
    """
    results_md = HERE / "RESULTS.md" if out == OUT else out / "RESULTS.md"
    return cli.main(BoardPaths(out, models, results_md), argv, SWEEPS)


if __name__ == "__main__":
    sys.exit(main())
