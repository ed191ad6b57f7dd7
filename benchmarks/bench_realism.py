"""What the realistic track costs per step: each env with and without ``realism="typical"``, in one run.

Run: ``python benchmarks/bench_realism.py [--quick] [--repeats R]``. Kinematic backend, ``UR3LineTracking-v0``
with its fixed reference; actions Gaussian with std 0.135 (the PPO config's initial exploration, as
``bench_vector.py``), resets included. Rows: the single env (``gym.make``, its wrappers included) and the native
vector env at N = 16 and N = 1024 (first episodes staggered: resets at a steady rate), each ideal and typical.
The ideal and the typical env of a row are measured in turns (each repeat runs both, so that the machine's load
drifts alike over them); each rate is the best of the repeats, the ratio typical / ideal the median over the
turns of the ratio within a turn. Prints a table and writes ``benchmarks/results/realism.json``.

Targets: the single env with ``typical`` >= 0.5x the same env without it, N = 1024 >= 0.6x.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import gymnasium as gym
import numpy as np

import ur3_gym  # noqa: F401 (registers the ids)

ENV_ID = "UR3LineTracking-v0"
REALISMS = ("ideal", "typical")
TARGETS = {"single": 0.5, 1024: 0.6}  # typical / ideal


def _actions(rng: np.random.Generator, shape: tuple) -> np.ndarray:
    return np.clip(rng.normal(0.0, 0.135, shape), -1, 1).astype(np.float32)


def _single(realism: str, steps: int):
    """A timed run of the single env: a function returning steps/s (the env is built once)."""
    env = gym.make(ENV_ID, sim="kinematic", realism=realism)
    env.reset(seed=0)
    actions = _actions(np.random.default_rng(0), (steps, 6))
    for a in actions[:20]:  # warm-up
        env.step(a)

    def run() -> float:
        env.reset(seed=0)
        start = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return steps / (time.perf_counter() - start)

    return run, env


def _vector(realism: str, n_envs: int, steps: int):
    """A timed run of the native vector env: a function returning env-steps/s."""
    venv = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", sim="kinematic",
                        realism=realism)
    rng = np.random.default_rng(0)
    venv.reset(seed=0, options={"first_episode_steps": rng.integers(1, venv.unwrapped.episode_steps + 1)})
    actions = _actions(rng, (16, n_envs, 6))
    for a in actions[:4]:  # warm-up
        venv.step(a)

    def run() -> float:
        start = time.perf_counter()
        for k in range(steps):
            venv.step(actions[k % 16])
        return steps * n_envs / (time.perf_counter() - start)

    return run, venv


def measure(row, steps: int, repeats: int) -> dict:
    """Both realisms of one row (``"single"`` or N), in turns: best rates and the median ratio of the turns."""
    runs = {}
    for realism in REALISMS:
        runs[realism] = _single(realism, steps) if row == "single" else _vector(realism, row, steps)
    rates = {realism: [] for realism in REALISMS}
    for _ in range(repeats):
        for realism in REALISMS:
            rates[realism].append(runs[realism][0]())
    for _, env in runs.values():
        env.close()
    ratios = [t / i for t, i in zip(rates["typical"], rates["ideal"], strict=True)]
    return {"row": row, "ideal": max(rates["ideal"]), "typical": max(rates["typical"]),
            "ratio": float(np.median(ratios)), "ratios": ratios, "rates": rates, "target": TARGETS.get(row)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a tenth of the steps (a smoke run)")
    parser.add_argument("--repeats", type=int, default=5, help="turns of every row (the ratio: their median)")
    args = parser.parse_args()
    scale = 0.1 if args.quick else 1.0
    plan = (("single", 8000), (16, 3000), (1024, 400))  # 0.2 to 2 s a run on a 2-core machine
    results = [measure(row, max(10, int(steps * scale)), args.repeats) for row, steps in plan]
    print(f"{'env (UR3LineTracking-v0, kinematic)':<36} {'ideal':>10} {'typical':>10} {'typical/ideal':>13} "
          f"{'target':>7}")
    for r in results:
        name = "single env (gym.make), steps/s" if r["row"] == "single" else f"vector N = {r['row']}, env-steps/s"
        target = "" if r["target"] is None else f">= {r['target']}"
        print(f"{name:<36} {r['ideal']:10,.0f} {r['typical']:10,.0f} {r['ratio']:13.2f} {target:>7}")
    out = pathlib.Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "realism.json").write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
