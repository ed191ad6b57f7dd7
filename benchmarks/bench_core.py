"""The tracking core's step cost: single env and native vector env, wall-clock and (optionally) instructions.

Run: ``python benchmarks/bench_core.py [--callgrind] [--tree PATH ...]``.

* Wall-clock: kinematic single env (``unwrapped``, zero actions, resets included) in steps/s and the native
  vector env at N = 1024 on the fixed reference in env-steps/s, best of several repeats. On a machine shared
  with other work these figures move by 2x from one run to the next.
* ``--callgrind``: CPU instructions per step counted by valgrind's callgrind (a run of n steps minus a run of
  none), which do not depend on what else the machine is doing: the way to compare two versions on a busy
  machine. Needs ``valgrind`` (Debian's package).
* ``--tree PATH``: also measure another checkout of the project (e.g. ``git worktree add ../old REV``), each
  in its own subprocess with that tree first on ``PYTHONPATH``, so two versions are compared in one run.

Targets (the tracking core): single env >= 15,000 steps/s, vector env >= 900,000 env-steps/s at N = 1024.
Prints a table and writes ``benchmarks/results/core.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys

from ur3_gym.cliutil import ListAction

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent

_SINGLE = """
import sys, time, numpy as np, gymnasium as gym, ur3_gym
env = gym.make("UR3LineTracking-v0", sim="kinematic").unwrapped
env.reset(seed=0)
a = np.zeros(6, dtype=np.float32)
n, repeats = int(sys.argv[1]), int(sys.argv[2])
best = 0.0
for _ in range(repeats):
    start = time.perf_counter()
    for _ in range(n):
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    best = max(best, n / max(time.perf_counter() - start, 1e-9))
print(best)
"""

_VECTOR = """
import sys, time, numpy as np, gymnasium as gym, ur3_gym
venv = gym.make_vec("UR3LineTracking-v0", 1024, vectorization_mode="vector_entry_point", sim="kinematic")
venv.reset(seed=0)
a = np.zeros((1024, 6), dtype=np.float32)
n, repeats = int(sys.argv[1]), int(sys.argv[2])
best = 0.0
for _ in range(repeats):
    start = time.perf_counter()
    for _ in range(n):
        venv.step(a)
    best = max(best, n * 1024 / max(time.perf_counter() - start, 1e-9))
print(best)
"""


def _run(tree: pathlib.Path, code: str, steps: int, repeats: int, callgrind: bool = False) -> str:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, "-c", code, str(steps), str(repeats)]
    if callgrind:
        cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", *cmd]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    if callgrind:
        return re.search(r"Collected : (\d+)", proc.stderr).group(1)
    return proc.stdout.strip().splitlines()[-1]


def measure(tree: pathlib.Path, callgrind: bool) -> dict:
    """Wall-clock rates (and instructions per step) of the single and the vector env of ``tree``."""
    row = {
        "tree": str(tree),
        "single_steps_per_s": float(_run(tree, _SINGLE, 5000, 5)),
        "vector_env_steps_per_s": float(_run(tree, _VECTOR, 60, 5)),
    }
    if callgrind:
        for name, code, n in (("single", _SINGLE, 2000), ("vector", _VECTOR, 40)):
            base = int(_run(tree, code, 0, 1, callgrind=True))
            total = int(_run(tree, code, n, 1, callgrind=True))
            row[f"{name}_instructions_per_step"] = (total - base) / n
    return row


def main() -> None:
    """Measure and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--callgrind", action="store_true", help="also count instructions per step (valgrind)")
    parser.add_argument("--tree", action=ListAction, nargs="*", default=[], type=pathlib.Path,
                        help="other checkouts to compare")
    args = parser.parse_args()
    if args.callgrind and shutil.which("valgrind") is None:
        parser.error("--callgrind: valgrind is not installed (apt install valgrind)")
    rows = [measure(tree.resolve(), args.callgrind) for tree in [ROOT, *args.tree]]
    print(f"{'tree':<40} {'single steps/s':>15} {'vector env-steps/s':>19} {'single instr/step':>18} "
          f"{'vector instr/step':>18}")
    for r in rows:
        si = r.get("single_instructions_per_step")
        vi = r.get("vector_instructions_per_step")
        print(f"{r['tree'][-40:]:<40} {r['single_steps_per_s']:15,.0f} {r['vector_env_steps_per_s']:19,.0f} "
              f"{'-' if si is None else f'{si:,.0f}':>18} {'-' if vi is None else f'{vi:,.0f}':>18}")
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / "core.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(f"wrote {out / 'core.json'}")


if __name__ == "__main__":
    main()
