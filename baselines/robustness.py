"""How the classical controllers degrade under each imperfection of a real arm (``ur3_gym.realism``).

Usage: ``python baselines/robustness.py [--envs ID ...] [--size 100] [--out baselines/results/robustness]``
(``--add SPEC ...``: score only those controllers and merge them into the stored ``robustness.json``;
``--replot``: the CSV, the plots and the RESULTS.md section again from it).

The study (its controllers, conditions and seeds, its files) is ``ur3_gym.leaderboard.robustness``; this script
is its command line for the repository: with the default ``--out`` the section goes into ``baselines/RESULTS.md``,
with another into ``RESULTS.md`` beside the files. ``baselines/results.py`` renders the same section into
RESULTS.md from the JSON.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import ur3_gym
from ur3_gym import controllers, suites
from ur3_gym.cliutil import ListAction
from ur3_gym.leaderboard.robustness import merge, run, write

HERE = pathlib.Path(__file__).resolve().parent
OUT = HERE / "results" / "robustness"


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", action=ListAction, nargs="+", default=list(ur3_gym.ENV_IDS),
                        choices=list(ur3_gym.ENV_IDS))
    parser.add_argument("--size", type=int, default=suites.SUITE_SIZE, help="references a task (a prefix of the suite)")
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    parser.add_argument("--add", nargs="+", metavar="SPEC",
                        help="score only these controllers and merge them into the stored robustness.json "
                             "(same size and seed; a controller already there is scored again)")  # fmt: skip
    parser.add_argument("--replot", action="store_true",
                        help="only write the CSV, the plots and the RESULTS.md section again, from robustness.json")
    return parser


def main(argv=None) -> int:
    """Run the study (or add controllers to it, or draw it again) and write its files."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not 2 <= args.size <= suites.SUITE_SIZE:
        parser.error(f"--size: expected 2..{suites.SUITE_SIZE}, got {args.size}")
    if args.add and args.replot:
        parser.error("--add and --replot: choose one")
    results_md = HERE / "RESULTS.md" if args.out == OUT else args.out / "RESULTS.md"
    stored_path = args.out / "robustness.json"
    if (args.add or args.replot) and not stored_path.is_file():
        parser.error(f"--{'add' if args.add else 'replot'}: no {stored_path} (run the whole study first)")
    if args.replot:
        write(json.loads(stored_path.read_text()), args.out, results_md, json_too=False)
        return 0
    if args.add:
        for spec in args.add:
            try:
                controllers.parse_controller_spec(spec)
            except ValueError as err:
                parser.error(f"--add: {err}")
        stored = json.loads(stored_path.read_text())
        if stored["size"] != args.size:  # before the run, not after
            parser.error(f"--add: the stored study has --size {stored['size']}, got {args.size}")
        start = time.perf_counter()
        new = run(args.envs, args.size, specs=args.add)
        # Read again: a run for another task, side by side with this one, may have merged its rows meanwhile.
        try:
            data = merge(json.loads(stored_path.read_text()), new)
        except ValueError as err:  # a stored study of another seed or suite
            parser.error(f"--add: {err}")
        print(f"scored {', '.join(args.add)} in {time.perf_counter() - start:.0f} s", flush=True)
    else:
        data = run(args.envs, args.size)
    write(data, args.out, results_md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
