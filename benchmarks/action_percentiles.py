"""The classical controller's action sizes on random references: what a policy-output scale per joint should cover.

Run: ``python benchmarks/action_percentiles.py [--references 200] [--controller SPEC]``. For each task, the
adaptive DLS (default ``clik-adaptive-dls:gain=10,damping=0.05,eps=0.05``) tracks ``--references`` random
references of the task's training distribution (``randomize=True``, env i reset with seed ``SEED + i``, far
from the seeds training runs use) in the native vector env, and the percentiles of |action| (normalised joint
speeds, what the env receives) are taken per joint over every step of every episode. Writes
``baselines/results/action_percentiles.json``; the figures are copied, with this command, into the
``action_scale`` comments of ``ur3_gym/configs/hyperparams.yaml`` and ``baselines/leaderboard.yaml``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import gymnasium as gym
import numpy as np

import ur3_gym
from ur3_gym import controllers

OUT = pathlib.Path(__file__).resolve().parent.parent / "baselines" / "results" / "action_percentiles.json"
PERCENTILES = (50, 90, 99, 99.9, 100)
# Far above any training seed (runs use seeds 0, 1, 2, ...), so the measured references are none of training's.
SEED = 10_000_000


def measure(env_id: str, spec: str, references: int) -> dict:
    """Percentiles of |action| per joint of ``spec`` on ``references`` random references of ``env_id``."""
    venv = gym.make_vec(env_id, num_envs=references, vectorization_mode="vector_entry_point", sim="kinematic",
                        randomize=True)  # fmt: skip
    policy = controllers.make(spec, venv)
    obs, _ = venv.reset(seed=SEED)
    actions, active = [], np.ones(references, dtype=bool)
    while active.any():
        action = policy.predict(obs)[0]
        actions.append(np.abs(action[active]))
        obs, _, terminated, truncated, _ = venv.step(action)
        active &= ~(terminated | truncated)  # NEXT_STEP autoreset: an ended env's next step is a reset
    venv.close()
    a = np.concatenate(actions)
    return {
        "steps": int(len(a)),
        "percentiles": {str(p): np.percentile(a, p, axis=0).round(5).tolist() for p in PERCENTILES},
        "saturated_fraction": float(np.mean(a >= 1.0 - 1e-6)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--references", type=int, default=200)
    parser.add_argument("--controller", default="clik-adaptive-dls:gain=10,damping=0.05,eps=0.05")
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    args = parser.parse_args()
    result = {"controller": args.controller, "references": args.references, "seed": SEED, "tasks": {}}
    for env_id in ur3_gym.ENV_IDS:
        tic = time.perf_counter()
        result["tasks"][env_id] = row = measure(env_id, args.controller, args.references)
        print(f"{env_id}: {row['steps']} steps in {time.perf_counter() - tic:.1f} s", flush=True)
        for p, values in row["percentiles"].items():
            print(f"  p{p:<5} |a| per joint: {' '.join(f'{v:.4f}' for v in values)}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
