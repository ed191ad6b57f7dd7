"""Batched stepping, side by side in one run: the native vector env, the single env, Gymnasium's SyncVectorEnv.

Run: ``python benchmarks/bench_vector.py [--quick] [--skip-ppo] [--only resets] [--baseline DIR]``. Kinematic
backend, ``UR3LineTracking-v0``, best of 3 repeats, the native env's first episodes staggered (resets at a steady
rate). Actions: Gaussian, std 0.135 (the initial exploration of the PPO config, log_std -2), with the fixed
reference and with ``randomize=True`` (a random reference drawn at every reset); a last row uses uniform actions
in [-1, 1], whose joint-limit terminations make every env reset often (the worst case for randomised resets).
Prints tables and writes ``benchmarks/results/vector.json``. Sections:

* env steps/s: native vector env at N = 1, 64, 1024, 4096; the single env (``gym.make``); ``SyncVectorEnv`` of
  N single envs. Targets: >= 500,000 env-steps/s at N = 1024 and >= 20x the single env.
* random references: every task at N = 1024 in steady state (staggered first episodes, autoresets),
  the fixed reference, random references at the task's default duration and random references of 2 s (a reset
  every 50 steps), measured in turns (each repeat runs every configuration once, so that the machine's load
  drifts alike over all of them; best of ``--repeats``, the spread of the repeats printed as the noise). Each
  random row gives its rate against the fixed reference's (the median over the turns of the ratio within a
  turn), the resets per step, the time spent resetting per step and per reset, and the rest of the step
  against the fixed reference's whole step; each row also has the rate in CPU time (the process's, which a
  shared machine's other work inflates much less than the wall clock). Target: random at the default
  durations >= half the fixed rate. ``--baseline DIR`` runs the same measurement on another checkout (``git
  worktree add DIR <commit>``) in the same turns: the old path against the new.
* reset: what a batched reset costs per env for batches of 1 to 256 envs (``TrackingCore.reset_envs``).
* memory: bytes per env at N = 4096 (state, reference tables), from the arrays' sizes; the process's resident
  memory per env (the slope over N = 1024, 4096, 8192 envs stepped with random references: tables, state,
  references, generators, a step's arrays), its peak, and the N that fits in 24 GB.
* SB3 PPO learn steps/s end to end (one torch thread): the native env with the large-batch config, DummyVecEnv
  with the same n_envs and config, and DummyVecEnv with today's default config. Targets: >= 40,000 steps/s and
  >= 8x today's default in the same run.
* PyBullet: the share of a step spent in ``stepSimulation``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np

import ur3_gym
from ur3_gym.cliutil import ListAction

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


RESET_CONFIGS = {"fixed": (False, None), "random": (True, None), "random, 2 s": (True, 2.0)}


def _steady_vec(env_id: str, n_envs: int, randomize: bool, duration: float | None):
    """A native vector env in steady state: staggered first episodes, warmed up; and its actions."""
    kwargs = {**KW, "randomize": randomize, **({} if duration is None else {"duration": duration})}
    venv = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", **kwargs)
    rng = np.random.default_rng(0)
    venv.reset(seed=0, options={"first_episode_steps": rng.integers(1, venv.unwrapped.episode_steps + 1)})
    actions = _actions(rng, (16, n_envs, 6))
    for a in actions[:8]:  # warm-up: the first resets of the staggered episodes, numpy's caches
        venv.step(a)
    return venv, actions


def _timed_steps(venv, actions, steps: int) -> dict:
    """Run ``steps`` steps: env-steps/s, resets per step and the seconds spent in the core's batched resets."""
    core = venv.unwrapped.core
    name = "reset_envs" if hasattr(core, "reset_envs") else "reset_env"  # before batching: one env at a time
    reset, spent = getattr(core, name), [0.0]

    def timed(*args, **kwargs):
        start = time.perf_counter()
        reset(*args, **kwargs)
        spent[0] += time.perf_counter() - start

    setattr(core, name, timed)  # an instance attribute: this env's resets only, removed below
    resets = 0
    try:
        start, cpu = time.perf_counter(), time.process_time()
        for k in range(steps):
            _, _, terminated, truncated, _ = venv.step(actions[k % len(actions)])
            resets += int(np.count_nonzero(terminated | truncated))
        elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    finally:
        delattr(core, name)
    n = venv.num_envs
    # CPU time beside wall time: on a shared machine the process waits for a core, which the wall clock counts.
    return {"steps_per_s": steps * n / elapsed, "cpu_steps_per_s": steps * n / cpu, "resets_per_step": resets / steps,
            "reset_s_per_step": spent[0] / steps, "s_per_step": elapsed / steps}


def reset_round(n_envs: int, steps: int, env_ids=None) -> dict:
    """One turn of the random-reference section: every task and configuration of ``RESET_CONFIGS`` once."""
    out = {}
    for env_id in env_ids or ur3_gym.ENV_IDS:
        for name, (randomize, duration) in RESET_CONFIGS.items():
            venv, actions = _steady_vec(env_id, n_envs, randomize, duration)
            out[f"{env_id}|{name}"] = _timed_steps(venv, actions, steps)
            venv.close()
    return out


def _round_in(checkout: str, n_envs: int, steps: int) -> dict:
    """``reset_round`` in a fresh interpreter on the package of ``checkout`` (this file's functions)."""
    code = (f"import json, sys; sys.path.insert(0, {str(pathlib.Path(__file__).parent)!r}); import bench_vector; "
            f"out = bench_vector.reset_round({n_envs}, {steps}); out['package'] = bench_vector.ur3_gym.__file__; "
            f"print(json.dumps(out))")
    root = str(pathlib.Path(checkout).resolve())
    # Run in the checkout: "python -c" puts the working directory first on sys.path.
    done = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": root}, cwd=root,
                          capture_output=True, text=True, check=True)
    out = json.loads(done.stdout.strip().splitlines()[-1])
    if not out.pop("package").startswith(root):
        raise RuntimeError(f"the round for {checkout} imported another ur3_gym")
    return out


def random_reference_rates(n_envs: int, steps: int, repeats: int, baseline: str | None) -> dict:
    """The random-reference section: the best of ``repeats`` turns per checkout, and each row's spread.

    Each turn runs every configuration of every checkout once, each in a fresh interpreter, so that the old
    and the new path (and the fixed and the random reference) meet the same load.
    """
    checkouts = {"new": str(pathlib.Path(__file__).resolve().parent.parent)}
    if baseline:
        checkouts["old"] = baseline
    turns: dict = {name: [] for name in checkouts}
    for _ in range(repeats):
        for name, checkout in checkouts.items():
            turns[name].append(_round_in(checkout, n_envs, steps))
    table = {}
    for name, rounds in turns.items():
        for key in rounds[0]:
            rates = [r[key]["steps_per_s"] for r in rounds]
            best = max(rounds, key=lambda r, key=key: r[key]["steps_per_s"])[key]
            cpu = [r[key]["cpu_steps_per_s"] for r in rounds]
            table[f"{name}|{key}"] = {**best, "spread": (max(rates) - min(rates)) / max(rates), "rates": rates,
                                      "cpu_steps_per_s": max(cpu), "cpu_spread": (max(cpu) - min(cpu)) / max(cpu)}
    for name, rounds in turns.items():
        for env_id in ur3_gym.ENV_IDS:
            fixed = table[f"{name}|{env_id}|fixed"]
            for config in RESET_CONFIGS:
                row = table[f"{name}|{env_id}|{config}"]
                # Against the fixed reference of the same turn (the same load, seconds apart): the median of turns.
                for clock in ("steps_per_s", "cpu_steps_per_s"):
                    ratios = [r[f"{env_id}|{config}"][clock] / r[f"{env_id}|fixed"][clock] for r in rounds]
                    row[f"{clock}_x_fixed_turns"] = ratios
                row["x_fixed"] = float(np.median(row["steps_per_s_x_fixed_turns"]))
                row["cpu_x_fixed"] = float(np.median(row["cpu_steps_per_s_x_fixed_turns"]))
                resets = row["resets_per_step"]
                row["reset_us"] = row["reset_s_per_step"] / resets * 1e6 if resets else None
                # What the rest of the step costs beside the fixed reference's (reading every env's own table).
                row["rest_over_fixed"] = (row["s_per_step"] - row["reset_s_per_step"]) / fixed["s_per_step"]
    return table


def print_reset_table(table: dict) -> None:
    # x fixed: the median over the turns of the ratio to the fixed reference of the same turn.
    print(f"\n{'random references, N = 1024':<38} {'env-steps/s':>11} {'x fixed':>7} {'spread':>6} {'CPU':>11} "
          f"{'x fixed':>7} {'spread':>6} {'resets':>6} {'reset ms':>8} {'us per':>7} {'rest':>5}")
    print(f"{'(checkout | task | reference)':<38} {'(wall)':>11} {'':>7} {'':>6} {'env-steps/s':>11} {'':>7} "
          f"{'':>6} {'/step':>6} {'/step':>8} {'reset':>7} {'x fix':>5}")
    for key, row in table.items():
        us = "" if row["reset_us"] is None else f"{row['reset_us']:7.0f}"
        print(f"{key.replace('Tracking-v0', ''):<38} {row['steps_per_s']:11,.0f} {row['x_fixed']:7.2f} "
              f"{row['spread']:6.0%} {row['cpu_steps_per_s']:11,.0f} {row['cpu_x_fixed']:7.2f} "
              f"{row['cpu_spread']:6.0%} {row['resets_per_step']:6.2f} {row['reset_s_per_step'] * 1e3:8.2f} "
              f"{us:>7} {row['rest_over_fixed']:5.2f}")


def reset_cost_us(batches=(1, 4, 16, 64, 256), repeats: int = 3) -> dict:
    """Microseconds per env of ``TrackingCore.reset_envs`` on batches of random-reference envs, per task."""
    out = {}
    for env_id in ur3_gym.ENV_IDS:
        venv = gym.make_vec(env_id, num_envs=max(batches), vectorization_mode="vector_entry_point", **KW).unwrapped
        venv.reset(seed=0)
        rngs = [venv._rng(i) for i in range(max(batches))]
        out[env_id] = {}
        for b in batches:
            best = float("inf")
            for _ in range(repeats):
                start = time.perf_counter()
                venv.core.reset_envs(np.arange(b), rngs[:b])
                best = min(best, (time.perf_counter() - start) / b * 1e6)
            out[env_id][b] = best
        venv.close()
    return out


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


def resident_bytes(n_envs: int, steps: int = 200) -> dict:
    """Resident memory of a fresh interpreter stepping ``n_envs`` random-reference envs: after, and at the peak."""
    code = (f"import os, sys; sys.path.insert(0, {str(pathlib.Path(__file__).parent)!r}); "
            f"import bench_vector; v, a = bench_vector._steady_vec(bench_vector.ENV_ID, {n_envs}, True, None); "
            f"exec('for k in range({steps}): v.step(a[k % 16])'); "  # a loop: keep no step's arrays
            "now = int(open('/proc/self/statm').read().split()[1]) * os.sysconf('SC_PAGE_SIZE'); "
            # VmHWM, this process's own peak: ru_maxrss would keep the parent's, from before the exec.
            "hwm = [line for line in open('/proc/self/status') if line.startswith('VmHWM')][0]; "
            "print(now, int(hwm.split()[1]) * 1024)")
    root = str(pathlib.Path(__file__).resolve().parent.parent)
    done = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": root}, cwd=root,
                          capture_output=True, text=True, check=True)
    now, peak = map(int, done.stdout.strip().splitlines()[-1].split())
    return {"resident": now, "peak": peak}


def memory_capacity(sizes=(1024, 4096, 8192), budget: float = 24e9) -> dict:
    """Resident bytes per env (least-squares slope over ``sizes``) and the N whose peak fits ``budget`` bytes.

    The slope is that of the memory held after stepping (tables, state, references, generators, a step's
    arrays); the peak (the first reset's temporaries, in chunks of a fixed size) adds a fixed amount on top.
    """
    rows = {n: resident_bytes(n) for n in sizes}
    n = np.array(sizes, dtype=float)
    per_env, base = np.polyfit(n, [rows[k]["resident"] for k in sizes], 1)
    extra = max(rows[k]["peak"] - rows[k]["resident"] for k in sizes)  # the largest transient seen
    return {"bytes": rows, "resident_bytes_per_env": per_env, "base_bytes": base, "peak_extra_bytes": extra,
            "budget_bytes": budget, "n_envs_in_budget": int((budget - base - extra) / per_env)}


def ppo_steps_per_s(vec: str, n_envs: int, hp: dict, iterations: int, threads: int = 1) -> float:
    """PPO learn steps/s with a config as train.py builds it (policy, features, reward scale), no callbacks."""
    import tempfile

    import torch

    from ur3_gym.training.config import RunSettings
    from ur3_gym.training.run import _make_model
    from ur3_gym.training.vec import make_training_vec_env

    torch.set_num_threads(threads)
    reward_scale = RunSettings.from_hyperparameters(hp).reward_scale
    env = make_training_vec_env(ENV_ID, n_envs, 0, KW, vec=vec, reward_scale=reward_scale)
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


def env_step_rows(scale: float) -> list:
    """The env steps/s section: native at several N, the single env, SyncVectorEnv, uniform actions."""
    rows = []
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
    return rows


def reset_sections(results: dict, args, scale: float) -> None:
    """The random-reference, reset-cost and memory sections."""
    table = random_reference_rates(1024, max(20, int(300 * scale)), args.repeats, args.baseline)
    results["random_references"] = table
    print_reset_table(table)
    results["reset_us_per_env"] = reset_cost_us()
    print("\nbatched reset, us per env (TrackingCore.reset_envs of B random-reference envs):")
    for env_id, by_batch in results["reset_us_per_env"].items():
        print(f"  {env_id:<28} " + "  ".join(f"B={b}: {us:,.0f}" for b, us in by_batch.items()))
    results["memory"] = memory_per_env()
    m = results["memory"]
    print(f"memory at N = {m['n_envs']}: state {m['state_bytes_per_env']:.0f} B/env, "
          f"reference tables {m['table_bytes_per_env']:,.0f} B/env")
    if not args.quick:
        results["memory_capacity"] = cap = memory_capacity()
        print(f"resident memory: {cap['resident_bytes_per_env'] / 1e3:,.1f} kB/env (N = 1024 to 8192), "
              f"{cap['base_bytes'] / 1e6:,.0f} MB base, peak {cap['peak_extra_bytes'] / 1e6:,.0f} MB above: "
              f"{cap['n_envs_in_budget']:,} envs in 24 GB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (a smoke run, noisy figures)")
    parser.add_argument("--skip-ppo", action="store_true")
    parser.add_argument("--only", choices=("all", "resets"), default="all",
                        help="resets: the random-reference, reset and memory sections only")
    parser.add_argument("--repeats", type=int, default=5, help="turns of the random-reference section")
    parser.add_argument("--baseline", metavar="DIR", help="another checkout to measure in the same turns")
    parser.add_argument("--native", action=ListAction, nargs="*", default=[], metavar="KEY=VALUE",
                        help="override the large-batch config, e.g. n_envs=1024 batch_size=4096 n_epochs=5")
    args = parser.parse_args()
    scale = 0.1 if args.quick else 1.0
    results: dict = {"device": "CPU", "load_average": os.getloadavg()}
    if args.only == "all":
        results["env_steps_per_s"] = env_step_rows(scale)
    reset_sections(results, args, scale)
    if args.only == "all" and not args.skip_ppo:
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
    if args.only == "all":
        results["pybullet"] = pybullet_physics_share(int(2000 * scale) or 100)
        pb = results["pybullet"]
        print(f"\nPyBullet step: {pb['us_per_step']:.0f} us, stepSimulation {pb['physics_us_per_step']:.0f} us "
              f"({pb['physics_share']:.0%})")
    out = pathlib.Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    name = "vector.json" if args.only == "all" else "vector_resets.json"
    (out / name).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
