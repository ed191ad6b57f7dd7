"""Is a batched MuJoCo vector env worth it? ``mujoco.rollout``'s threaded stepping beside the native kinematic env.

Run: ``python benchmarks/bench_mujoco_batch.py [--n-envs N] [--periods P]``. One control period is 0.04 s: 8 physics
steps of 5 ms (the backend's defaults), UR3, velocity servos, the commands held over the period. Rows:

* the single MuJoCo env (``gym.make``, random actions, resets included);
* Gymnasium's subprocess vector env of MuJoCo envs, one per CPU (what a vector env of this backend is today);
* the raw engine, one ``MjData``, ``mj_step(nstep=8)`` per period (no env around it: its ceiling);
* ``mujoco.rollout`` over N envs, one call per period (the state in, the next state out: what a batched vector
  env would call each step), with 1 and 2 threads;
* the native kinematic vector env at N (``gym.make_vec``, random actions, autoresets).

Prints a table of env-steps/s and writes ``benchmarks/results/mujoco_batch.json``. The question it answers: a
batched MuJoCo vector env's physics alone is bounded by the rollout row, to compare with the kinematic row (which
includes the whole env).
"""

import argparse
import json
import os
import pathlib
import time

import gymnasium as gym
import mujoco  # noqa: E402, I001
import numpy as np
from mujoco import rollout  # noqa: E402

import ur3_gym  # noqa: F401  (registers the envs)
from ur3_gym.sim.mujoco import MujocoSim  # before mujoco: the headless OpenGL choice


def _best(fn, repeats: int = 3) -> float:
    """The shortest of ``repeats`` timings of ``fn()`` [s]."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def single_env(periods: int) -> float:
    env = gym.make("UR3LineTracking-v0", sim="mujoco")
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(periods)]

    def run():
        env.reset(seed=0)
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()

    seconds = _best(run)
    env.close()
    return periods / seconds


def subprocess_envs(n_envs: int, periods: int) -> float:
    venv = gym.make_vec("UR3LineTracking-v0", num_envs=n_envs, vectorization_mode="async", sim="mujoco")
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (periods, n_envs, 6)).astype(np.float32)

    def run():
        venv.reset(seed=0)
        for action in actions:
            venv.step(action)

    seconds = _best(run)
    venv.close()
    return n_envs * periods / seconds


def raw_engine(periods: int) -> float:
    sim = MujocoSim()
    sim.reset(np.array([0.0, -1.2, 1.2, -1.5, -1.5, 0.0]))
    rng = np.random.default_rng(0)
    commands = rng.uniform(-0.5, 0.5, (periods, 6))

    def run():
        for command in commands:
            sim.set_joint_velocities(command)
            sim.step()

    seconds = _best(run)
    sim.close()
    return periods / seconds


def batched_rollout(n_envs: int, periods: int, threads: int) -> float:
    sim = MujocoSim()
    sim.reset(np.array([0.0, -1.2, 1.2, -1.5, -1.5, 0.0]))
    model, spec = sim.model, mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, sim.data, state, spec)
    states = np.tile(state, (n_envs, 1))
    datas = [mujoco.MjData(model) for _ in range(threads)]
    rng = np.random.default_rng(0)
    controls = rng.uniform(-0.5, 0.5, (periods, n_envs, 1, model.nu))
    substeps = sim.substeps

    def run():
        current = states
        with rollout.Rollout(nthread=threads) as pool:
            for control in controls:
                out, _ = pool.rollout(model, datas, current, control, nstep=substeps)
                current = out[:, -1, :]

    seconds = _best(run)
    sim.close()
    return n_envs * periods / seconds


def native_kinematic(n_envs: int, periods: int) -> float:
    venv = gym.make_vec("UR3LineTracking-v0", num_envs=n_envs, vectorization_mode="vector_entry_point",
                        sim="kinematic")
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (periods, n_envs, 6)).astype(np.float32)

    def run():
        venv.reset(seed=0)
        for action in actions:
            venv.step(action)

    seconds = _best(run)
    venv.close()
    return n_envs * periods / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-envs", type=int, default=256)
    parser.add_argument("--periods", type=int, default=200)
    args = parser.parse_args()
    n, periods = args.n_envs, args.periods
    rows = [
        ("MuJoCo single env (gym.make)", 1, single_env(20 * periods)),
        ("MuJoCo subprocess vector env", os.cpu_count(), subprocess_envs(os.cpu_count(), 10 * periods)),
        ("MuJoCo raw engine, mj_step x 8", 1, raw_engine(20 * periods)),
        *[(f"mujoco.rollout, {t} thread{'s' if t > 1 else ''}", n, batched_rollout(n, periods, t)) for t in (1, 2)],
        ("native kinematic vector env", n, native_kinematic(n, periods)),
    ]
    print(f"{os.cpu_count()} CPUs; one step = one 0.04 s control period")
    print(f"{'path':<34} {'envs':>6} {'env-steps/s':>13} {'x single MuJoCo env':>20}")
    single = rows[0][2]
    for label, envs, sps in rows:
        print(f"{label:<34} {envs:>6} {sps:13.0f} {sps / single:20.2f}")
    out = pathlib.Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    records = [{"path": label, "n_envs": envs, "env_steps_per_s": sps, "cpus": os.cpu_count()}
               for label, envs, sps in rows]
    (out / "mujoco_batch.json").write_text(json.dumps(records, indent=2))


if __name__ == "__main__":
    main()
