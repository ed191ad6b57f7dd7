"""The break-even map: where a learner overtakes the best classical controller as the arm gets less ideal.

Run: ``python baselines/breakeven.py [--size K] [--env ID ...]`` (``--replot``: the plot and the section again).

For each task, the best classical controller and the best learner of the leaderboard's realistic track (the
lowest test median of ``baselines/results/leaderboard/leaderboard.json``, the learner's shipped model) are
scored on the test suite of the kinematic backend (the realistic track's test seeds) while one term of the
``typical`` preset moves and the rest stays:

* the calibration error's scale: ``dh_error_std`` times 0, 0.5, 1, 2, 4;
* the command latency: ``action_delay`` of 0, 8, 16, 35 ms (the jitter stays the preset's 8 ms; 35 ms is the
  command-to-motion lag measured with servoj on a UR10e and a CB3 UR5, ``docs/design.md``'s realism table).

Each point once with the preset's external pose sensor and once without it (``pose_sensor_noise=None``:
encoders only, as most UR cells run; the calibration error is then unobservable to every policy). A
controller that models the command delay (the delay-compensated CLIK, the MPC) is told each point's mean
latency (``delay = action_delay + jitter / 2``), as an engineer would set it; the MPC keeps its speed-loop lag
(the preset's, which no point moves) and gets the env's preview of its horizon (``evaluate`` builds each
policy's env with the options it declares). The learner is the model trained on the preset. Writes
``baselines/results/breakeven/breakeven.json``, ``breakeven.csv`` and ``breakeven.png``, and the section of
``baselines/RESULTS.md`` between the BREAKEVEN markers. The map is ``ur3_gym.leaderboard.breakeven``'s; this
script gives it this repository's board, shipped models and results folder.
"""

from __future__ import annotations

import json
import pathlib

import ur3_gym
from ur3_gym.cliutil import ArgumentParser, ListAction, positive_int
from ur3_gym.leaderboard import read_board
from ur3_gym.leaderboard.breakeven import breakeven, write
from ur3_gym.threads import set_torch_threads

HERE = pathlib.Path(__file__).resolve().parent
OUT = HERE / "results" / "breakeven"
BOARD = HERE / "results" / "leaderboard"
MODELS = HERE / "models"


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = ArgumentParser(prog="breakeven.py", description=__doc__.splitlines()[0])
    parser.add_argument("--env", action=ListAction, nargs="+", default=list(ur3_gym.ENV_IDS), metavar="ID",
                        choices=ur3_gym.ENV_IDS, help="tasks (default all)")  # fmt: skip
    parser.add_argument("--size", type=positive_int, default=None, help="test references a point (default all 100)")
    parser.add_argument("--out", type=pathlib.Path, default=OUT, help=f"results folder (default {OUT})")
    parser.add_argument("--replot", action="store_true",
                        help="only draw the plot and write the RESULTS.md section again, from breakeven.json")
    args = parser.parse_args(argv)
    results_md = HERE / "RESULTS.md" if args.out == OUT else args.out / "RESULTS.md"
    if args.replot:
        write(json.loads((args.out / "breakeven.json").read_text()), args.out, results_md)
        return 0
    set_torch_threads()
    write(breakeven(read_board(BOARD), MODELS, args.env, args.size), args.out, results_md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
