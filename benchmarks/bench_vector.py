"""Batched stepping, side by side in one run: the native vector env, the single env, Gymnasium's SyncVectorEnv.

Run: ``python benchmarks/bench_vector.py [--quick] [--skip-ppo]``. Kinematic backend, ``UR3LineTracking-v0``,
best of 3 repeats, the native env's first episodes staggered (resets at a steady rate). Actions: Gaussian,
std 0.135 (the initial exploration of the PPO config, log_std -2), with the fixed reference and with
``randomize=True`` (a random reference drawn at every reset); a last row uses uniform actions in [-1, 1], whose
joint-limit terminations make every env reset often (the worst case for randomised resets). Prints tables and
writes ``benchmarks/results/vector.json``. Sections:

* env steps/s: native vector env at N = 1, 64, 1024, 4096; the single env (``gym.make``); ``SyncVectorEnv`` of
  N single envs. Targets (issue #10): >= 500,000 env-steps/s at N = 1024 and >= 20x the single env.
* reset: the cost of one randomised reset (draw, workspace check, tabulation, start IK) in the native env.
* memory: bytes per env at N = 4096 (state, reference tables), from the arrays' sizes.
* SB3 PPO learn steps/s end to end (one torch thread): the native env with the large-batch config, DummyVecEnv
  with the same n_envs and config, and DummyVecEnv with today's default config. Targets: >= 40,000 steps/s and
  >= 8x today's default in the same run.
* PyBullet: the share of a step spent in ``stepSimulation``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import gymnasium as gym
import numpy as np

import ur3_gym  # noqa: F401

ENV_ID = "UR3LineTracking-v0"
KW = {"sim": "kinematic", "randomize": True}


def _actions(rng: np.random.Generator, shape: tuple, uniform: bool = False) -> np.ndarray:
    if uniform:
        return rng.uniform(-1, 1, shape).astype(np.float32)
    return np.clip(rng.normal(0.0, 0.135, shape), -1, 1).astype(np.float32)


def _best(fn, repeats: int = 3) -> float:
    return max(fn() for _ in range(repeats))


def native_steps_per_s(n_envs: int, steps: int, randomize: bool = True, uniform: bool = False) -> float:
    kwargs = {**KW, "randomize": randomize}
    venv = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", **kwargs)
    rng = np.random.default_rng(0)
    # Staggered first episodes: the envs reset at a steady rate (N / episode length per step), as in training,
    # instead of all at once after one episode.
    venv.reset(seed=0, options={"first_episode_steps": rng.integers(1, venv.unwrapped.episode_steps + 1)})
    actions = _actions(rng, (16, n_envs, 6), uniform)
    for a in actions[:4]:  # warm-up
        venv.step(a)

    def run():
        start = time.perf_counter()
        for k in range(steps):
            venv.step(actions[k % 16])
        return steps * n_envs / (time.perf_counter() - start)

    out = _best(run)
    venv.close()
    return out


def single_steps_per_s(steps: int, randomize: bool = True, uniform: bool = False) -> float:
    env = gym.make(ENV_ID, **{**KW, "randomize": randomize})
    env.reset(seed=0)
    actions = _actions(np.random.default_rng(0), (steps, 6), uniform)

    def run():
        start = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return steps / (time.perf_counter() - start)

    out = _best(run)
    env.close()
    return out


def sync_steps_per_s(n_envs: int, steps: int) -> float:
    venv = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="sync", **KW)
    venv.reset(seed=0)
    actions = _actions(np.random.default_rng(0), (steps, n_envs, 6))

    def run():
        start = time.perf_counter()
        for a in actions:
            venv.step(a)
        return steps * n_envs / (time.perf_counter() - start)

    out = _best(run)
    venv.close()
    return out


def reset_cost_us(n: int = 200) -> float:
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **KW).unwrapped
    venv.reset(seed=0)
    start = time.perf_counter()
    for i in range(n):
        venv._reset_env(i)
    cost = (time.perf_counter() - start) / n * 1e6
    venv.close()
    return cost


def memory_per_env(n_envs: int = 4096) -> dict:
    venv = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", **KW).unwrapped
    venv.reset(seed=0)
    core = venv.core
    arrays = (core.q, core.qd, core.k, core.n_steps, core.limit, core.slot, core.on_track_so_far, core.bias,
              venv._needs_reset, venv._ended)
    state = sum(a.nbytes for a in arrays)
    tables = venv.table_bytes
    venv.close()
    return {"n_envs": n_envs, "state_bytes_per_env": state / n_envs, "table_bytes_per_env": tables / n_envs}


def ppo_steps_per_s(vec: str, n_envs: int, hp: dict, iterations: int, threads: int = 1) -> float:
    """PPO learn steps/s with a config as train.py builds it (policy, features, reward scale), no callbacks."""
    import tempfile

    import torch

    from ur3_gym.training.run import _make_model
    from ur3_gym.training.vec import make_training_vec_env

    torch.set_num_threads(threads)
    env = make_training_vec_env(ENV_ID, n_envs, 0, KW, vec=vec, reward_scale=float(hp.get("reward_scale", 1.0)))
    with tempfile.TemporaryDirectory() as tmp:
        model = _make_model("ppo", hp, env, 0, pathlib.Path(tmp), None)
        batch = n_envs * hp["n_steps"]
        model.learn(batch)  # warm-up: first resets, torch's lazy initialisation
        start = time.perf_counter()
        model.learn(batch * iterations, reset_num_timesteps=False)
        out = batch * iterations / (time.perf_counter() - start)
    env.close()
    return out


def pybullet_physics_share(steps: int = 2000) -> dict:
    env = gym.make(ENV_ID, sim="pybullet").unwrapped
    env.reset(seed=0)
    world = env.sim.world
    physics = [0.0]
    step = world.step

    def timed(substeps):
        start = time.perf_counter()
        step(substeps)
        physics[0] += time.perf_counter() - start

    world.step = timed
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (steps, 6)).astype(np.float32)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    total = time.perf_counter() - start
    env.close()
    return {"us_per_step": total / steps * 1e6, "physics_us_per_step": physics[0] / steps * 1e6,
            "physics_share": physics[0] / total}


def ppo_configs() -> tuple[dict, dict]:
    """The default PPO entry of ``ur3_gym/configs/hyperparams.yaml`` and its large-batch ``native`` version."""
    from ur3_gym.training.config import load_config
    from ur3_gym.training.run import DEFAULT_CONFIG

    return load_config(DEFAULT_CONFIG, ENV_ID, "ppo"), load_config(DEFAULT_CONFIG, ENV_ID, "ppo", vec="native")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (a smoke run, noisy figures)")
    parser.add_argument("--skip-ppo", action="store_true")
    parser.add_argument("--native", nargs="*", default=[], metavar="KEY=VALUE",
                        help="override the large-batch config, e.g. n_envs=1024 batch_size=4096 n_epochs=5")
    args = parser.parse_args()
    scale = 0.1 if args.quick else 1.0
    results: dict = {"env_steps_per_s": [], "device": "CPU"}
    rows = results["env_steps_per_s"]
    for randomize in (False, True):
        ref = "random" if randomize else "fixed"
        single = single_steps_per_s(int(20000 * scale) or 100, randomize)
        rows.append({"env": "single (gym.make)", "reference": ref, "n_envs": 1, "steps_per_s": single})
        for n in (1, 64, 1024, 4096):
            steps = max(10, int(scale * max(200, min(5000, 400000 // n))))
            sps = native_steps_per_s(n, steps, randomize)
            rows.append({"env": "native", "reference": ref, "n_envs": n, "steps_per_s": sps})
        for n in (64, 1024):
            steps = max(5, int(scale * max(20, 40000 // n)))
            sps = sync_steps_per_s(n, steps) if randomize else None
            if sps is not None:
                rows.append({"env": "SyncVectorEnv", "reference": ref, "n_envs": n, "steps_per_s": sps})
        for row in rows:
            row.setdefault("x_single", row["steps_per_s"] / single)
    single = single_steps_per_s(int(20000 * scale) or 100, True, uniform=True)
    rows.append({"env": "single, uniform actions", "reference": "random", "n_envs": 1, "steps_per_s": single,
                 "x_single": 1.0})
    sps = native_steps_per_s(1024, max(10, int(scale * 400)), True, uniform=True)
    rows.append({"env": "native, uniform actions", "reference": "random", "n_envs": 1024, "steps_per_s": sps,
                 "x_single": sps / single})
    print(f"{'env':<24} {'reference':<9} {'N':>6} {'env-steps/s':>14} {'x single':>9}")
    for row in rows:
        print(f"{row['env']:<24} {row['reference']:<9} {row['n_envs']:>6} {row['steps_per_s']:14,.0f} "
              f"{row['x_single']:9.1f}")
    results["reset_us"] = reset_cost_us()
    results["memory"] = memory_per_env()
    print(f"randomised reset: {results['reset_us']:.0f} us per env")
    m = results["memory"]
    print(f"memory at N = {m['n_envs']}: state {m['state_bytes_per_env']:.0f} B/env, "
          f"reference tables {m['table_bytes_per_env']:,.0f} B/env")
    if not args.skip_ppo:
        iters = 2 if args.quick else 6
        today, large = ppo_configs()
        import yaml

        for item in args.native:
            key, _, value = item.partition("=")
            large[key] = yaml.safe_load(value)
        rows = [
            ("native, large-batch config", "native", large, iters, 1),
            ("native, large-batch config, 2 threads", "native", large, iters, 2),
            ("DummyVecEnv, large-batch config", "dummy", large, 1, 1),
            ("DummyVecEnv, today's default config", "dummy", today, max(1, iters // 2), 1),
        ]
        results["ppo_steps_per_s"] = []
        print(f"\n{'PPO learn (train.py configs)':<40} {'n_envs':>6} {'n_steps':>7} {'epochs':>6} {'steps/s':>10}")
        for name, vec, hp, it, threads in rows:
            sps = ppo_steps_per_s(vec, hp["n_envs"], hp, it, threads)
            keys = ("n_envs", "n_steps", "batch_size", "n_epochs", "learning_rate")
            results["ppo_steps_per_s"].append({"setup": name, **{k: hp[k] for k in keys}, "steps_per_s": sps})
            print(f"{name:<40} {hp['n_envs']:>6} {hp['n_steps']:>7} {hp['n_epochs']:>6} {sps:10,.0f}")
        base = results["ppo_steps_per_s"][-1]["steps_per_s"]
        print(f"native large-batch / today's default: {results['ppo_steps_per_s'][0]['steps_per_s'] / base:.1f}x")
    results["pybullet"] = pybullet_physics_share(int(2000 * scale) or 100)
    pb = results["pybullet"]
    print(f"\nPyBullet step: {pb['us_per_step']:.0f} us, stepSimulation {pb['physics_us_per_step']:.0f} us "
          f"({pb['physics_share']:.0%})")
    out = pathlib.Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "vector.json").write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
