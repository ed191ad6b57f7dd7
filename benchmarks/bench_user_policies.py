"""A user's batched policy against the built-in controller it wraps, on a 100-reference test suite.

The user policy is the pseudo-inverse CLIK's batched law called as a plain function (``batched(fn)``), so both
rows compute the same actions and what differs is the cost of the user-policy path (the action checks, the
call): the goal is at most 1.5x the built-in's time. Also an unbatched callable (row by row) and a torch module,
for scale. Prints a table and writes ``benchmarks/results/user_policies.json``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import gymnasium as gym

import ur3_gym
from ur3_gym import controllers
from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.policies.user import batched

ROOT = pathlib.Path(__file__).resolve().parent.parent


def main() -> None:  # noqa: D103
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="UR3CircleTracking-v0")
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    env = gym.make(args.env, sim="kinematic")
    ctrl = controllers.make("clik-pinv:gain=10", env)
    env.close()
    policies = {
        "built-in clik-pinv:gain=10": "clik-pinv:gain=10",
        "user, batched(fn)": ("user-batched", batched(lambda obs: ctrl.predict(obs)[0])),
        "user, unbatched fn": ("user-rows", lambda obs: ctrl.predict(obs)[0]),
    }
    rows, medians = [], {}
    for name, policy in policies.items():
        times = []
        for _ in range(args.repeats):
            tic = time.perf_counter()
            record = evaluate(EvaluationConfig([args.env], [policy], sims=("kinematic",), suites=("test",),
                                               suite_size=args.size, out=None, progress=False))[0]  # fmt: skip
            times.append(time.perf_counter() - tic)
        medians[name] = record["statistics"]["rms_position_error_m"]["median"]
        rows.append({"policy": name, "best_s": min(times), "median_rms_m": medians[name]})
    base = rows[0]["best_s"]
    print(f"| policy ({args.size} test references, {args.env}) | best of {args.repeats} [s] | x built-in "
          "| median RMS [m] |")
    print("|---|---|---|---|")
    for r in rows:
        r["ratio"] = r["best_s"] / base
        print(f"| {r['policy']} | {r['best_s']:.2f} | {r['ratio']:.2f} | {r['median_rms_m']:.6g} |")
    goal = rows[1]["ratio"] <= 1.5
    print(f"goal (batched user policy <= 1.5x the built-in): {'met' if goal else 'missed'} ({rows[1]['ratio']:.2f}x)")
    out = ROOT / "benchmarks" / "results" / "user_policies.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"env": args.env, "size": args.size, "rows": rows, "version": ur3_gym.__version__},
                              indent=2) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
