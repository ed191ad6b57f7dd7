"""Environment steps per second, every registered backend, beside panda-gym's PandaReach-v3 in the same run.

Run: ``python benchmarks/bench_envs.py [--steps N]``. Random actions, resets included, best of 3 repeats,
control period 0.04 s (panda-gym's). panda-gym is optional (``pip install panda-gym``); without it its row is skipped.
Prints a table (each row also against the PyBullet backend's row of the same task and api) and writes
``benchmarks/results/envs.json``. Targets: PyBullet backend >= 3x PandaReach-v3; kinematic backend >= 20,000
steps/s in one env; MuJoCo backend >= 2x the PyBullet backend.
"""

import argparse
import json
import pathlib
import time

import gymnasium as gym
import numpy as np

import ur3_gym


def _steps_per_second(env, steps: int, repeats: int = 3) -> float:
    # Best of a few repeats: the least disturbed by whatever else the machine is doing.
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    best = 0.0
    for _ in range(repeats):
        env.reset(seed=0)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        best = max(best, steps / (time.perf_counter() - start))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10000)
    args = parser.parse_args()
    rows = []
    try:
        import panda_gym  # noqa: F401

        env = gym.make("PandaReach-v3")
        rows.append(("PandaReach-v3", "pybullet (panda-gym)", "gym.make", _steps_per_second(env, args.steps)))
        env.close()
    except ImportError:
        print("panda-gym not installed: PandaReach-v3 row skipped (pip install panda-gym)")
    for env_id in ur3_gym.ENV_IDS:
        for sim in ur3_gym.sim.SIMS:
            env = gym.make(env_id, sim=sim)
            rows.append((env_id, sim, "gym.make", _steps_per_second(env, args.steps)))
            rows.append((env_id, sim, "unwrapped", _steps_per_second(env.unwrapped, args.steps)))
            env.close()
    panda = next((r[3] for r in rows if r[0] == "PandaReach-v3"), None)
    # Each row against the default backend's (PyBullet's, the engine the v0 ids were released with).
    reference = ur3_gym.sim.DEFAULT_BACKEND
    bullet = {(e, a): v for e, s, a, v in rows if s == reference}
    print(f"{'env':<26} {'backend':<22} {'api':<10} {'steps/s':>10} {'x PandaReach':>13} {'x ' + reference:>11}")
    records = []
    for env_id, sim, api, sps in rows:
        ratio = f"{sps / panda:.2f}" if panda else "-"
        base = bullet.get((env_id, api))
        print(f"{env_id:<26} {sim:<22} {api:<10} {sps:10.0f} {ratio:>13} {sps / base if base else float('nan'):11.2f}")
        records.append({"env_id": env_id, "backend": sim, "api": api, "steps_per_s": sps,
                        f"x_{reference}": sps / base if base else None})
    out = pathlib.Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "envs.json").write_text(json.dumps(records, indent=2))


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
