"""Compute time of the MPC's step, for one env and per env of a batch, against a UR's RTDE control periods.

Run: ``python benchmarks/bench_mpc.py [--sizes 1 10 100] [--steps 200]``. Each controller acts on the realistic
track's envs (``realism="typical"``, the preview its horizon needs, the test suite's first N references, the
kinematic backend's native vector env, N envs at once); every call of its batched law (``Controller.actions``
on the N observations, then ``executed``) is timed over ``--steps`` control steps, the env's own step left out.
Per env is the call's time over N: what one env costs when N are controlled by one process. The first call
(the solver's setup and first factorisation) is shown apart and left out of the percentiles. Prints a table and
writes ``benchmarks/results/mpc.json``.
Claims checked: one env's p99 within the CB3's 8 ms period, and how it stands against the e-Series' 2 ms.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import gymnasium as gym
import numpy as np

import ur3_gym  # noqa: F401
from ur3_gym import controllers, suites
from ur3_gym.leaderboard import REALISTIC
from ur3_gym.leaderboard.goals import RTDE_PERIOD_S  # a UR's control periods, which the board reads the MPC against
from ur3_gym.threads import set_torch_threads

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = "UR3CircleTracking-v0"
CONTROLLERS = ("mpc", "mpc:estimator=kalman", "clik-dls:gain=10,damping=0.05")
TEST_SEED = REALISTIC.test_seed  # the realistic track's test seeds


def time_controller(spec: str, n: int, steps: int) -> np.ndarray:
    """The seconds of each of ``steps`` batched calls of ``spec``'s law on ``n`` realistic envs."""
    options = {**REALISTIC.env_kwargs, **controllers.required_env_options(spec)}
    venv = gym.make_vec(ENV, num_envs=n, vectorization_mode="vector_entry_point", sim="kinematic",
                        autoreset_mode="SameStep", **options)  # fmt: skip
    policy = controllers.make(spec, venv)
    poses = suites.suite(ENV, "test", n).poses
    obs, _ = venv.reset(seed=TEST_SEED, options={"reference": list(poses)})
    start = np.ones(n, dtype=bool)
    times = np.empty(steps)
    for i in range(steps):
        tic = time.perf_counter()
        actions = policy.actions(obs, start)
        policy.executed(actions)
        times[i] = time.perf_counter() - tic
        obs, _, terminated, truncated, _ = venv.step(actions)
        start = terminated | truncated
    venv.close()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100],
                        help="batch sizes, at most the test suite's 100 references (default 1 10 100)")
    parser.add_argument("--steps", type=int, default=200, help="control steps timed per batch (default 200)")
    args = parser.parse_args()
    threads = set_torch_threads()
    rows = []
    print(f"{'controller':<34} {'N':>4} {'call p50 [us]':>14} {'call p99 [us]':>14} {'per env p50 [us]':>17} "
          f"{'per env p99 [us]':>17} {'max [us]':>12} {'first [us]':>12}")  # fmt: skip
    for spec in CONTROLLERS:
        for n in args.sizes:
            t = time_controller(spec, n, args.steps)
            first, rest = float(t[0]), t[1:]
            p50, p99 = float(np.percentile(rest, 50)), float(np.percentile(rest, 99))
            row = {"controller": spec, "n_envs": n, "first_call_s": first, "call_p50_s": p50, "call_p99_s": p99,
                   "call_max_s": float(rest.max()), "per_env_p50_s": p50 / n, "per_env_p99_s": p99 / n,
                   "steps": args.steps}  # fmt: skip
            rows.append(row)
            print(f"{spec:<34} {n:>4} {p50 * 1e6:14.0f} {p99 * 1e6:14.0f} {p50 / n * 1e6:17.1f} {p99 / n * 1e6:17.1f} "
                  f"{rest.max() * 1e6:12.0f} {first * 1e6:12.0f}", flush=True)  # fmt: skip
    for spec in CONTROLLERS[:2]:
        (one,) = [r for r in rows if r["controller"] == spec and r["n_envs"] == 1] or [None]
        if one is None:
            continue
        verdicts = ", ".join(f"{one['call_p99_s'] / period:.2g} of the {name}'s {period * 1e3:g} ms"
                             for name, period in RTDE_PERIOD_S.items())  # fmt: skip
        print(f"{spec}: one env's p99 {one['call_p99_s'] * 1e3:.2f} ms: {verdicts}")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(exist_ok=True)
    (out / "mpc.json").write_text(json.dumps({"env_id": ENV, "torch_threads": threads, "rtde_period_s": RTDE_PERIOD_S,
                                              "rows": rows}, indent=2) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
