"""Learning per step: PPO with the large-batch config on the native vector env against today's default config.

Run: ``python benchmarks/learning_per_step.py [--timesteps N] [--seeds 0 1 2] [--task UR3LineTracking-v0]``;
``--variants --timesteps 600000`` trains the faster variants of the large-batch config (``VARIANTS``) instead.
Both configs come from ``ur3_gym/configs/hyperparams.yaml`` (``default.ppo`` and its ``native`` override), train
on the fixed reference (kinematic backend), and are evaluated deterministically on it every ``--eval-every``
steps (RMS position error of one episode). Writes ``learning_<task>.csv`` (one row per
evaluation) and ``learning_<task>.png`` (both curves against timesteps, one line per seed) into
``baselines/results/`` (``--out``), where ``baselines/results.py`` puts them in RESULTS.md; prints the final and
best errors and the wall time of each run.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import time

import gymnasium as gym
import numpy as np
import yaml

import ur3_gym  # noqa: F401
from ur3_gym.cliutil import ListAction
from ur3_gym.threads import set_torch_threads

OUT = pathlib.Path(__file__).resolve().parent.parent / "baselines" / "results"
CONFIG = pathlib.Path(ur3_gym.__file__).parent / "configs" / "hyperparams.yaml"


def load_configs(override: dict | None = None) -> dict[str, dict]:
    """The two PPO configs: today's default and the large-batch one (its ``native`` override applied)."""
    ppo = dict(yaml.safe_load(CONFIG.read_text())["default"]["ppo"])
    native = override if override is not None else ppo.pop("native")
    if "policy_kwargs" in native:
        native = {**native, "policy_kwargs": {**ppo.get("policy_kwargs", {}), **native["policy_kwargs"]}}
    ppo.pop("native", None)
    return {"default (DummyVecEnv)": ppo, "large-batch (native)": {**ppo, **native}}


# Variants of the large-batch config (overrides of its ``native`` block) tried for trade-off between
# PPO learn steps/s and learning per step: fewer epochs and larger minibatches are faster, smaller networks too.
VARIANTS = {
    "5 epochs": {"n_epochs": 5},
    "5 epochs, lr 1e-3": {"n_epochs": 5, "learning_rate": 1e-3},
    "4 epochs, batch 4096, lr 1e-3": {"n_epochs": 4, "batch_size": 4096, "learning_rate": 1e-3},
    "4 epochs, batch 1024": {"n_epochs": 4, "batch_size": 1024},
    "64x64 networks": {"policy_kwargs": {"net_arch": {"pi": [64, 64], "vf": [64, 64]}}},
}


def rms_on_fixed_reference(model, env_id: str) -> tuple[float, bool]:
    """RMS position error [m] of one deterministic episode on the fixed reference, and whether it terminated."""
    env = gym.make(env_id, sim="kinematic")
    obs, _ = env.reset(seed=0)
    errors, done = [], False
    while not done:
        obs, _, terminated, truncated, info = env.step(model.predict(obs, deterministic=True)[0])
        errors.append(info["position_error"])
        done = terminated or truncated
    env.close()
    return float(np.sqrt(np.mean(np.square(errors)))), bool(terminated)


def train_one(name: str, hyper: dict, env_id: str, seed: int, timesteps: int, eval_every: int) -> list[dict]:
    import tempfile

    from stable_baselines3.common.callbacks import BaseCallback

    from ur3_gym.training.config import RunSettings
    from ur3_gym.training.run import _make_model
    from ur3_gym.training.vec import make_training_vec_env

    set_torch_threads()
    vec = "native" if "native" in name else "dummy"
    env = make_training_vec_env(env_id, hyper["n_envs"], seed, {"sim": "kinematic"}, vec=vec,
                                reward_scale=RunSettings.from_hyperparameters(hyper).reward_scale)  # fmt: skip
    tmp = tempfile.TemporaryDirectory()  # the model's TensorBoard folder, not kept
    model = _make_model("ppo", hyper, env, seed, pathlib.Path(tmp.name), None)  # as train.py builds it
    rows: list[dict] = []
    start = time.perf_counter()

    class Eval(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next = eval_every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self.next += eval_every
                rms, terminated = rms_on_fixed_reference(self.model, env_id)
                rows.append(
                    {
                        "config": name,
                        "seed": seed,
                        "timesteps": self.num_timesteps,
                        "wall_s": round(time.perf_counter() - start, 2),
                        "rms_position_error_m": rms,
                        "terminated": terminated,
                    }
                )
                flag = " (terminated: joint limit)" if terminated else ""
                print(f"{name:<24} seed {seed} {self.num_timesteps:>9} steps  rms {rms:.2e} m{flag}", flush=True)
            return True

    model.learn(timesteps, callback=Eval())
    env.close()
    tmp.cleanup()
    return rows


def plot(rows: list[dict], path: pathlib.Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for name in dict.fromkeys(r["config"] for r in rows):
        mine = [r for r in rows if r["config"] == name]
        for seed in dict.fromkeys(r["seed"] for r in mine):
            run = [r for r in mine if r["seed"] == seed]
            label = f"{name}, seed {seed}"
            line = ax.plot([r["timesteps"] for r in run], [r["rms_position_error_m"] * 1e3 for r in run], label=label)
            bad = [r for r in run if r["terminated"]]  # the episode ended on a joint limit: a failed evaluation
            ax.plot([r["timesteps"] for r in bad], [r["rms_position_error_m"] * 1e3 for r in bad], "x",
                    color=line[0].get_color())
    ax.set(xlabel="training timesteps", ylabel="RMS position error, fixed reference [mm]", yscale="log", title=title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, title="x: episode ended on a joint limit", title_fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="UR3LineTracking-v0")
    parser.add_argument("--timesteps", type=int, default=1_200_000)
    parser.add_argument("--eval-every", type=int, default=100_000)
    parser.add_argument("--seeds", type=int, action=ListAction, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    parser.add_argument("--variants", action="store_true",
                        help="train the large-batch variants of VARIANTS instead (into learning_variants_<task>.csv)")
    args = parser.parse_args()
    rows: list[dict] = []
    configs = load_configs()
    if args.variants:
        large = configs["large-batch (native)"]
        configs = {}
        for name, override in VARIANTS.items():
            kwargs = {**large.get("policy_kwargs", {}), **override.get("policy_kwargs", {})}
            configs[f"large-batch (native), {name}"] = {**large, **override, "policy_kwargs": kwargs}
    for name, hyper in configs.items():
        for seed in args.seeds:
            rows += train_one(name, hyper, args.task, seed, args.timesteps, args.eval_every)
    args.out.mkdir(parents=True, exist_ok=True)
    stem = f"learning_variants_{args.task}" if args.variants else f"learning_{args.task}"
    with (args.out / f"{stem}.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, args.out / f"{stem}.png", f"PPO on {args.task}, kinematic, fixed reference")
    for name in dict.fromkeys(r["config"] for r in rows):
        mine = [r for r in rows if r["config"] == name]
        for seed in dict.fromkeys(r["seed"] for r in mine):
            run = [r for r in mine if r["seed"] == seed]
            best = min(run, key=lambda r: (r["terminated"], r["rms_position_error_m"]))
            last = run[-1]
            print(f"{name:<24} seed {seed}: final {last['rms_position_error_m'] * 1e3:.3f} mm"
                  f"{' (terminated)' if last['terminated'] else ''}, best {best['rms_position_error_m'] * 1e3:.3f} mm "
                  f"at {best['timesteps']:,}, failed evaluations {sum(r['terminated'] for r in run)}/{len(run)}, "
                  f"wall {last['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
