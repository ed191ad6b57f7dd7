"""Ablation of the precision training settings: the leaderboard's large-batch PPO with each change added in turn.

Run: ``python baselines/ablation.py [--reference random|fixed] [--timesteps 500000] [--seeds 0]
[--env UR3LineTracking-v0 UR3CircleTracking-v0]`` (``--render`` only redraws the figure and the Markdown from the
stored JSON). Every run is ``train.py``'s ``train()`` with ``baselines/leaderboard.yaml``'s PPO (native vector
env, kinematic backend) plus the overrides of the ladder's steps up to and including its step
(``ur3_gym.leaderboard.ablation``: the steps, the references, the runs and their files). Runs go to ``--runs``
(default ``runs/ablation``; a finished run of the same budget is kept, so rerunning completes an ablation); the
results to ``baselines/results/ablation/``: ``ablation_<reference>[_<name>].json``, ``.png`` and ``.md`` (the
section ``baselines/results.py`` puts into RESULTS.md). The run folders are stored relative to where the script
ran (the repository root).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

from ur3_gym.cliutil import ListAction, portable_path
from ur3_gym.leaderboard.ablation import LADDERS, REFERENCES, AblationConfig, run_ablation, write

HERE = pathlib.Path(__file__).resolve().parent
CONFIG = HERE / "leaderboard.yaml"
OUT = HERE / "results" / "ablation"


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser (its defaults are ``AblationConfig``'s)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", choices=sorted(REFERENCES), default=AblationConfig.reference,
                        help="random references and the validation suite (default), or the fixed one")  # fmt: skip
    parser.add_argument("--ladder", choices=sorted(LADDERS), default=AblationConfig.ladder,
                        help="steps: the cumulative ladder STEPS (default); single: the SINGLES")  # fmt: skip
    parser.add_argument("--name", default=None, help="suffix of the result files (ablation_REFERENCE_NAME.*)")
    parser.add_argument("--env", action=ListAction, nargs="+", default=list(AblationConfig.env_ids))
    parser.add_argument("--timesteps", type=int, default=AblationConfig.timesteps)
    parser.add_argument("--eval-every", type=int, default=AblationConfig.eval_every)
    parser.add_argument("--seeds", type=int, action=ListAction, nargs="+", default=list(AblationConfig.seeds))
    parser.add_argument("--steps", type=int, action=ListAction, nargs="+", default=None,
                        help="only these step indices (default all)")
    parser.add_argument("--runs", type=pathlib.Path, default=pathlib.Path("runs/ablation"))
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    parser.add_argument("--render", action="store_true", help="redraw the PNG and the Markdown from the stored JSON")
    return parser


def main(argv=None) -> int:
    """Command-line entry point; the exit status."""
    # One torch thread: on a shared machine (here 2 cores, several jobs) two threads spin against each other
    # and PPO's update runs ~10x slower (measured: 40 k steps in 60 s with 2 threads, 6 s with 1).
    os.environ.setdefault("UR3_GYM_TORCH_THREADS", "1")
    parser = build_parser()
    args = parser.parse_args(argv)
    stem = f"ablation_{args.reference}" + (f"_{args.name}" if args.name else "")
    if args.render:
        write({**json.loads((args.out / f"{stem}.json").read_text()), "stem": stem}, args.out)
        return 0
    try:
        config = AblationConfig(CONFIG, args.runs, tuple(args.env), tuple(args.seeds), args.timesteps,
                                args.eval_every, None if args.steps is None else tuple(args.steps), args.reference,
                                args.ladder, command="baselines/ablation.py")  # fmt: skip
    except ValueError as err:  # a step index out of the ladder (--reference and --ladder have their choices)
        parser.error(f"--{err}")
    results = run_ablation(config)
    # A file that the repository keeps names no machine's folders: the runs relative to where this ran.
    results["runs"] = [{**r, "run": portable_path(r["run"])} for r in results["runs"]]
    write({**results, "stem": stem}, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
