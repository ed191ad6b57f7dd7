"""How long the held-out suites and the near-singular training references take to build.

Run: ``python benchmarks/bench_suites.py [--draws 16]``. Per task: the seconds to tabulate each suite from an empty
cache (``ur3_gym.suites.suite``: validation and test of 100 references, the near-singular ones of 50) and the
seconds a near-singular training reference costs (``reference_distribution="near-singular"``: ``--draws``
references drawn as one batch by ``ur3_gym.tasks.difficulty.draw_near_singular``, env i from seed i). Prints a
Markdown table and writes ``benchmarks/results/suites.json``. The suites are cached per process, so a run of the
evaluation or of a training pays each once; a near-singular training reference is paid at every reset.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import numpy as np

import ur3_gym
from ur3_gym import suites
from ur3_gym.env.core import episode_steps
from ur3_gym.robots import UR3_SPEC
from ur3_gym.tasks import TASKS
from ur3_gym.tasks.difficulty import draw_near_singular

OUT = pathlib.Path(__file__).resolve().parent / "results" / "suites.json"


def main(argv: list[str] | None = None) -> None:
    """Print the build time of every suite and of a near-singular training reference, per task."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=16, help="near-singular training references drawn a task")
    args = parser.parse_args(argv)
    names = [n for n in suites.SUITES if n != "fixed"]
    print("| task | " + " | ".join(f"{n} [s]" for n in names) + " | near-singular training reference [s] |")
    print("|---|" + "---|" * (len(names) + 1))
    result = {}
    for env_id in ur3_gym.ENV_IDS:
        cells = []
        for name in names:
            suites._suite.cache_clear()
            tic = time.perf_counter()
            suites.suite(env_id, name)
            cells.append(f"{time.perf_counter() - tic:.2f}")
        task = next(t for t in TASKS.values() if t.env_id == env_id)
        duration = task.duration_for(UR3_SPEC)
        t = np.arange(episode_steps(duration, 25.0) + 1) / 25.0
        tic = time.perf_counter()
        rngs = [np.random.default_rng(i) for i in range(args.draws)]
        draw_near_singular(task, rngs, UR3_SPEC, duration, "quintic", t)
        cells.append(f"{(time.perf_counter() - tic) / args.draws:.3f}")
        print(f"| {env_id} | " + " | ".join(cells) + " |", flush=True)
        result[env_id] = {"suite_build_s": dict(zip(names, map(float, cells[:-1]), strict=True)),
                          "near_singular_training_reference_s": float(cells[-1])}  # fmt: skip
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"draws": args.draws, "tasks": result}, indent=2) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
