"""Compute time of one control step of each built-in controller (the policy alone, no simulation).

Run: ``python benchmarks/bench_controllers.py``. The observations are those of the benchmark circle,
recorded once with the analytic IK; every controller is timed on the same observations.
Prints a table and writes ``benchmarks/results/controllers.json``.
Claim checked: clik-transpose is cheaper per step than clik-pinv.
"""

import json
import pathlib
import time

import gymnasium as gym
import numpy as np

import ur3_gym  # noqa: F401
from ur3_gym.evaluation import DEFAULT_POLICIES, make_policy, parse_policy_spec


def main() -> None:
    env = gym.make("UR3CircleTracking-v0", sim="kinematic")
    recorder = make_policy(parse_policy_spec("analytic-ik"), env)
    obs, _ = env.reset(seed=0)
    observations, done = [obs], False
    while not done:
        obs, _, terminated, truncated, _ = env.step(recorder.predict(obs)[0])
        observations.append(obs)
        done = terminated or truncated
    rows = []
    for text in DEFAULT_POLICIES:
        policy = make_policy(parse_policy_spec(text), env)
        times = []
        for _ in range(5):
            for o in observations:
                tic = time.perf_counter()
                policy.predict(o)
                times.append(time.perf_counter() - tic)
        t = np.array(times) * 1e6
        rows.append((text, float(np.median(t)), float(t.mean()), float(np.percentile(t, 95))))
    env.close()
    print(f"{'controller':<32} {'median [us]':>12} {'mean [us]':>10} {'p95 [us]':>10}")
    for text, med, mean, p95 in rows:
        print(f"{text:<32} {med:12.1f} {mean:10.1f} {p95:10.1f}")
    out = pathlib.Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    records = [{"controller": c, "median_us": m, "mean_us": a, "p95_us": p} for c, m, a, p in rows]
    (out / "controllers.json").write_text(json.dumps(records, indent=2))


if __name__ == "__main__":
    main()
