"""Train stable-baselines3 agents on the tracking tasks, reproducibly, into a self-contained run folder.

A run folder holds:

* ``config.yaml``: the resolved hyperparameters, env id and keyword arguments, seed and budget;
* ``command.txt``: the exact command line;
* ``tb/``: TensorBoard logs, with the tracking errors (``tracking/*``, ``eval/*``) beside the reward;
* ``eval/curve.csv``: periodic evaluation on the fixed reference (timesteps, RMS errors, return);
* ``checkpoints/``: periodic checkpoints; ``best_model.zip`` (lowest evaluation RMS position error) and
  ``final_model.zip``; ``status.json`` says whether the run finished or was interrupted.

Ctrl-C (SIGINT) stops the training, saves ``final_model.zip`` and leaves the folder usable; ``--resume``
continues from a checkpoint (the replay buffer of SAC/TD3 is not kept: it restarts empty).

Hyperparameters come from a YAML file keyed by env id, with a ``default`` entry, each mapping an algorithm to
its keyword arguments (``configs/hyperparams.yaml``); they are read with ``yaml.safe_load`` and names such as
``activation_fn: tanh`` are looked up in a table, never evaluated.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import os
import pathlib
import shlex
import sys
import time

import gymnasium as gym
import numpy as np
import yaml

import ur3_gym
from ur3_gym.evaluation import check_env_id, did_you_mean, episode_metrics, parse_env_kwargs, run_episode
from ur3_gym.observation import OBS_LAYOUT

__all__ = ["ALGORITHMS", "TrackingFeatures", "load_config", "train", "main", "build_parser"]

ALGORITHMS = ("ppo", "sac", "td3")
DEFAULT_CONFIG = pathlib.Path(__file__).resolve().parent / "configs" / "hyperparams.yaml"
# Keys of a config entry that are not SB3 constructor arguments.
_RUN_KEYS = ("n_timesteps", "n_envs", "policy", "reward_scale", "action_noise_std", "eval_freq", "checkpoint_freq")

# Fixed observation scales: each field divided by a typical magnitude, so that millimetre errors and radian
# joints reach the network at similar sizes. Fixed (not running statistics) so a saved model is self-contained.
_OBS_SCALES = {
    "q": np.pi,
    "qd": np.pi,
    "position": 0.5,
    "quaternion": 1.0,
    "desired_position": 0.5,
    "desired_quaternion": 1.0,
    "desired_linear_velocity": 0.1,
    "desired_angular_velocity": 0.5,
    "position_error": 0.01,
    "orientation_error": 0.01,
    "phase": 1.0,
}


try:
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
except ImportError as err:  # pragma: no cover - depends on the install
    raise ImportError('training needs stable-baselines3 and torch: pip install "ur3-gym[train]"') from err


class TrackingFeatures(BaseFeaturesExtractor):
    """Divides each observation field by its typical magnitude (``_OBS_SCALES``).

    Args:
        observation_space: The environments' observation space.
    """

    def __init__(self, observation_space: gym.spaces.Box) -> None:
        super().__init__(observation_space, features_dim=int(np.prod(observation_space.shape)))
        scale = np.ones(observation_space.shape[0], dtype=np.float32)
        for name, (start, stop) in OBS_LAYOUT.items():
            scale[start:stop] = 1.0 / _OBS_SCALES[name]
        self.register_buffer("scale", torch.as_tensor(scale))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Scaled observations."""
        return observations * self.scale


def _deep_merge(base: dict, override: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in (override or {}).items():
        out[key] = _deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_config(path: str | pathlib.Path, env_id: str, algo: str) -> dict:
    """Hyperparameters of ``algo`` on ``env_id``: the file's ``default`` entry overridden by the env's.

    Args:
        path: YAML file.
        env_id: Environment id.
        algo: Algorithm name.

    Returns:
        The resolved hyperparameters.
    """
    data = yaml.safe_load(pathlib.Path(path).read_text()) or {}
    if not isinstance(data, dict) or "default" not in data:
        raise ValueError(f"config {path}: expected a mapping with a 'default' entry, got keys {list(data)}")
    unknown = [k for k in data if k != "default" and k not in gym.registry]
    if unknown:
        raise ValueError(f"config {path}: unknown env ids {unknown}.{did_you_mean(unknown[0], ur3_gym.ENV_IDS)}")
    return _deep_merge((data["default"] or {}).get(algo, {}), (data.get(env_id) or {}).get(algo, {}))


def _policy_kwargs(raw: dict | None):
    activations = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU, "gelu": torch.nn.GELU}
    kwargs = dict(raw or {})
    if "activation_fn" in kwargs:
        name = kwargs["activation_fn"]
        if name not in activations:
            raise ValueError(f"activation_fn: expected one of {sorted(activations)}, got {name!r}")
        kwargs["activation_fn"] = activations[name]
    kwargs.setdefault("features_extractor_class", TrackingFeatures)
    return kwargs


def _callbacks(eval_env, run_dir: pathlib.Path, eval_freq: int, checkpoint_freq: int, n_envs: int, algo: str):
    class TrackingMetrics(BaseCallback):
        """Logs the tracking errors of the training episodes beside the reward."""

        def __init__(self):
            super().__init__()
            self._pos, self._ori = [], []

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                self._pos.append(info["position_error"])
                self._ori.append(info["orientation_error"])
            if len(self._pos) >= 1000:
                self._flush()
            return True

        def _flush(self):
            if self._pos:
                self.logger.record("tracking/position_error_m", float(np.mean(self._pos)))
                self.logger.record("tracking/orientation_error_rad", float(np.mean(self._ori)))
                self._pos, self._ori = [], []

        def _on_rollout_end(self) -> None:
            self._flush()

    class FixedReferenceEval(BaseCallback):
        """Evaluates on the fixed reference every ``eval_freq`` steps; keeps the best model by RMS error."""

        def __init__(self):
            super().__init__()
            self.best = np.inf
            self.next_eval = 0
            self.curve = run_dir / "eval" / "curve.csv"
            self.curve.parent.mkdir(parents=True, exist_ok=True)
            if not self.curve.exists():
                self.curve.write_text("timesteps,rms_position_error_m,rms_orientation_error_rad,return,steps\n")
            else:  # resumed run: keep the best so far
                rows = list(csv.DictReader(self.curve.open()))
                if rows:
                    self.best = min(float(r["rms_position_error_m"]) for r in rows)

        def _on_training_start(self) -> None:
            self.next_eval = self.num_timesteps + eval_freq

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_eval:
                self.next_eval += eval_freq
                self.evaluate()
            return True

        def evaluate(self):
            m = episode_metrics(run_episode(eval_env, self.model, seed=0), eval_env)
            rms_p, rms_o, ret = m["rms_position_error_m"], m["rms_orientation_error_rad"], m["return"]
            self.logger.record("eval/rms_position_error_m", rms_p)
            self.logger.record("eval/rms_orientation_error_rad", rms_o)
            self.logger.record("eval/return", ret)
            self.logger.dump(self.num_timesteps)
            with self.curve.open("a") as f:
                f.write(f"{self.num_timesteps},{rms_p:.9g},{rms_o:.9g},{ret:.9g},{m['steps']}\n")
            if rms_p < self.best:
                self.best = rms_p
                self.model.save(run_dir / "best_model.zip")

    checkpoint = CheckpointCallback(
        save_freq=max(1, checkpoint_freq // n_envs), save_path=str(run_dir / "checkpoints"), name_prefix=algo
    )
    evaluator = FixedReferenceEval()
    return CallbackList([TrackingMetrics(), evaluator, checkpoint]), evaluator


def _latest_checkpoint(path: pathlib.Path) -> pathlib.Path:
    if path.is_file():
        return path
    candidates = sorted((path / "checkpoints").glob("*_steps.zip"), key=lambda p: int(p.stem.rsplit("_", 2)[-2])) or [
        p for p in (path / "final_model.zip",) if p.is_file()
    ]
    if not candidates:
        raise ValueError(f"--resume: no checkpoint in {path} (expected checkpoints/*_steps.zip or final_model.zip)")
    return candidates[-1]


def train(
    algo: str,
    env_id: str,
    out: str | pathlib.Path,
    timesteps: int | None = None,
    seed: int = 0,
    n_envs: int | None = None,
    env_kwargs: dict | None = None,
    config: str | pathlib.Path = DEFAULT_CONFIG,
    resume: str | pathlib.Path | None = None,
    progress_bar: bool = True,
    command: str | None = None,
) -> pathlib.Path:
    """Train ``algo`` on ``env_id`` into the run folder ``out``; return the path of the final model.

    Args:
        algo: "ppo", "sac" or "td3".
        env_id: Registered environment id.
        out: Run folder (created).
        timesteps: Training budget; default the config's ``n_timesteps``.
        seed: Seed of the model, the environments and the evaluation; negative draws one (printed).
        n_envs: Parallel environments (DummyVecEnv); default the config's ``n_envs`` or 1.
        env_kwargs: ``gym.make`` keyword arguments for training and evaluation.
        config: Hyperparameter YAML.
        resume: Checkpoint file or run folder to continue from.
        progress_bar: Show SB3's progress bar.
        command: The command line to record (default ``sys.argv``).

    Returns:
        Path of ``final_model.zip``.
    """
    if algo not in ALGORITHMS:
        raise ValueError(f"algo {algo!r}: expected one of {list(ALGORITHMS)}.{did_you_mean(algo, ALGORITHMS)}")
    check_env_id(env_id)
    # One thread per process: small networks gain nothing from more, and parallel runs on a small machine
    # slow each other down badly when every process spins up all the cores.
    torch.set_num_threads(int(hp_threads) if (hp_threads := os.environ.get("UR3_GYM_TORCH_THREADS")) else 1)
    if seed < 0:
        seed = int(np.random.SeedSequence().generate_state(1)[0] % (2**31))
        print(f"seed: drew {seed}", flush=True)
    hp = load_config(config, env_id, algo)
    budget = int(timesteps if timesteps is not None else hp.get("n_timesteps", 100_000))
    n_envs = int(n_envs if n_envs is not None else hp.get("n_envs", 1))
    reward_scale = float(hp.get("reward_scale", 1.0))
    eval_freq = int(hp.get("eval_freq", 10_000))
    checkpoint_freq = int(hp.get("checkpoint_freq", 50_000))
    env_kwargs = dict(env_kwargs or {})
    run_dir = pathlib.Path(out)
    run_dir.mkdir(parents=True, exist_ok=True)

    resolved = {
        "algo": algo,
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "seed": seed,
        "timesteps": budget,
        "n_envs": n_envs,
        "hyperparameters": hp,
        "resume": str(resume) if resume else None,
        "versions": {"ur3_gym": ur3_gym.__version__, "stable_baselines3": sb3.__version__},
    }
    (run_dir / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
    (run_dir / "command.txt").write_text((command or shlex.join([sys.executable, *sys.argv])) + "\n")

    def wrap(env):
        return gym.wrappers.TransformReward(env, lambda r: reward_scale * r) if reward_scale != 1.0 else env

    vec_env = make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs, wrapper_class=wrap)
    eval_env = gym.make(env_id, **{**env_kwargs, "randomize": False})
    algo_cls = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]
    if resume:
        path = _latest_checkpoint(pathlib.Path(resume))
        print(f"resuming from {path}", flush=True)
        model = algo_cls.load(path, env=vec_env, device="cpu", tensorboard_log=str(run_dir / "tb"))
        reset_timesteps = False
    else:
        kwargs = {k: v for k, v in hp.items() if k not in _RUN_KEYS}
        kwargs["policy_kwargs"] = _policy_kwargs(kwargs.get("policy_kwargs"))
        if algo in ("sac", "td3") and hp.get("action_noise_std"):
            kwargs["action_noise"] = NormalActionNoise(np.zeros(6), float(hp["action_noise_std"]) * np.ones(6))
        model = algo_cls(
            hp.get("policy", "MlpPolicy"), vec_env, seed=seed, device="cpu", tensorboard_log=str(run_dir / "tb"),
            verbose=0, **kwargs,
        )  # fmt: skip
        reset_timesteps = True
    callbacks, evaluator = _callbacks(eval_env, run_dir, eval_freq, checkpoint_freq, n_envs, algo)
    status = {"finished": False, "interrupted": False}
    started = time.time()
    try:
        model.learn(
            total_timesteps=budget,
            callback=callbacks,
            progress_bar=progress_bar,
            reset_num_timesteps=reset_timesteps,
            tb_log_name=algo,
        )
        status["finished"] = True
    except KeyboardInterrupt:
        status["interrupted"] = True
        print("\ninterrupted: saving the model", flush=True)
    final = run_dir / "final_model.zip"
    model.save(final)
    if not (run_dir / "best_model.zip").exists():
        evaluator.evaluate()  # a run shorter than eval_freq still gets a best model and a curve point
    status.update(timesteps=int(model.num_timesteps), wall_time_s=round(time.time() - started, 1))
    (run_dir / "status.json").write_text(json.dumps(status, indent=2))
    vec_env.close()
    eval_env.close()
    return final


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of ``train.py`` and ``ur3-gym-train``."""
    p = argparse.ArgumentParser(prog="train.py", description="Train an SB3 agent on a ur3_gym tracking task.")
    p.add_argument("--algo", default="ppo", help=f"one of {list(ALGORITHMS)} (default ppo)")
    p.add_argument("--env", default="UR3LineTracking-v0", help=f"one of {list(ur3_gym.ENV_IDS)}")
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE", help="gym.make arguments")
    p.add_argument("--timesteps", type=int, default=None, help="training budget (default: the config's)")
    p.add_argument("--seed", type=int, default=0, help="seed; negative draws one and prints it")
    p.add_argument("--n-envs", type=int, default=None, help="parallel environments (default: the config's)")
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help="hyperparameter YAML keyed by env id")
    p.add_argument("--out", default=None, help="run folder (default runs/ALGO_ENV_sSEED)")
    p.add_argument("--resume", default=None, help="checkpoint .zip or run folder to continue from")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point.

    Args:
        argv: Arguments (default ``sys.argv[1:]``).

    Returns:
        The exit status.
    """
    args = build_parser().parse_args(argv)
    out = args.out or f"runs/{args.algo}_{args.env}_s{args.seed}"
    try:
        final = train(
            algo=args.algo,
            env_id=args.env,
            out=out,
            timesteps=args.timesteps,
            seed=args.seed,
            n_envs=args.n_envs,
            env_kwargs=parse_env_kwargs(args.env_kwargs),
            config=args.config,
            resume=args.resume,
            progress_bar=not args.no_progress,
            command=shlex.join([sys.executable, *(sys.argv if argv is None else ["train.py", *argv])]),
        )
    except (ValueError, ImportError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"saved {final}; evaluate with: python baselines/evaluate.py --policy {args.algo}:{final}")
    return 0
