"""``train``: one SB3 training run into a run folder that never lies about what it holds."""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import pathlib
import shlex
import shutil
import sys
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3
import torch
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFrequencyUnit
from stable_baselines3.common.vec_env import VecNormalize

import ur3_gym
from ur3_gym.names import check_env_id, check_env_kwargs, resolved_env_kwargs
from ur3_gym.policies.algorithms import (
    activation_class,
    algorithm_class,
    check_algorithm,
    read_model_data,
    saved_algorithm,
    saved_attribute,
    saved_residual,
)
from ur3_gym.policies.io import IO_ATTRIBUTE, PolicyIO, RewardSpec, TrainedPolicy
from ur3_gym.policies.residual import RESIDUAL_ATTRIBUTE, ResidualPolicy, ResidualSpec, make_base
from ur3_gym.policies.specs import TRAINED_ON_ATTRIBUTE, env_conditions
from ur3_gym.sim import backend_of
from ur3_gym.suites import SUITE_SIZES
from ur3_gym.threads import set_torch_threads
from ur3_gym.training.callbacks import (
    FixedReferenceEval,
    LogStdCap,
    PrunedCheckpoints,
    TrackingMetrics,
    ValidationSuiteEval,
    checkpoint_steps,
    save_model,
)
from ur3_gym.training.config import RUN_KEYS, apply_overrides, load_config
from ur3_gym.training.features import TrackingFeatures
from ur3_gym.training.schedules import parse_schedules
from ur3_gym.training.vec import check_vec, default_vec, make_training_vec_env

__all__ = [
    "DEFAULT_CONFIG",
    "DEFAULT_KEEP_CHECKPOINTS",
    "draw_seed",
    "latest_checkpoint",
    "planned_timesteps",
    "TrainConfig",
    "read_run_config",
    "run_budget",
    "run_folder_for_resume",
    "saved_timesteps",
    "train",
]

DEFAULT_CONFIG = pathlib.Path(__file__).resolve().parent.parent / "configs" / "hyperparams.yaml"
# What marks a folder as a run folder (safe to replace with overwrite=True).
_RUN_MARKERS = ("config.yaml", "status.json")
# Checkpoints kept when the config has no keep_checkpoints: enough to step back a few saves, not the 61 files
# of a 3 M-step run (best_model.zip and final_model.zip live beside checkpoints/ and are never pruned).
DEFAULT_KEEP_CHECKPOINTS = 5
# What config.yaml must hold for --resume to continue the run as it was configured.
_RUN_SETTINGS = ("algo", "env_id", "env_kwargs", "seed", "timesteps", "n_envs", "hyperparameters")


def draw_seed() -> int:
    """A fresh seed in [0, 2**31) from the OS entropy."""
    return int(np.random.SeedSequence().generate_state(1)[0] % (2**31))


def _policy_kwargs(raw: dict | None, io: PolicyIO | None = None) -> dict:
    kwargs = dict(raw or {})
    if "activation_fn" in kwargs:
        kwargs["activation_fn"] = activation_class(kwargs["activation_fn"])  # names checked by load_config
    if io is None or not io.transforms:  # features and memory are scaled already (io.feature_vector): SB3's flatten
        kwargs.setdefault("features_extractor_class", TrackingFeatures)
    return kwargs


def saved_timesteps(path: str | pathlib.Path) -> int:
    """The step count (``num_timesteps``) that SB3 saved in the model file ``path``.

    Raises:
        ValueError: The file is not a stable-baselines3 model.
    """
    return int(read_model_data(pathlib.Path(path)).get("num_timesteps", 0))


def latest_checkpoint(path: str | pathlib.Path) -> pathlib.Path:
    """The model to resume from: ``path`` itself (a .zip), or the newest model of the run folder ``path``.

    In a run folder, the newest is the checkpoint with the most steps, or ``final_model.zip`` when it holds
    more steps (an interrupted run saves it after its last checkpoint; a run killed outright leaves its
    checkpoints newer than the final model of an earlier session). The steps are read from the files.

    Raises:
        ValueError: No such file or folder, or no model in the folder.
    """
    path = pathlib.Path(path)
    if path.is_file():
        return path
    if not path.is_dir():
        raise ValueError(f"--resume {str(path)!r}: no such run folder or checkpoint")
    checkpoints = sorted((path / "checkpoints").glob("*_steps.zip"), key=checkpoint_steps)
    final = path / "final_model.zip"
    if final.is_file() and (not checkpoints or saved_timesteps(final) > saved_timesteps(checkpoints[-1])):
        return final
    if not checkpoints:
        raise ValueError(f"--resume: no checkpoint in {path} (expected checkpoints/*_steps.zip or final_model.zip)")
    return checkpoints[-1]


def run_folder_for_resume(resume: str | pathlib.Path) -> pathlib.Path:
    """The run folder that ``resume`` (a run folder, or a model file in one) belongs to."""
    path = pathlib.Path(resume)
    if path.is_dir():
        return path
    return path.parent.parent if path.parent.name == "checkpoints" else path.parent


def prepare_run_dir(out: pathlib.Path, overwrite: bool) -> None:
    """Refuse to mix two runs in one folder: ``out`` must be new or empty, or an earlier run to replace."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r}: exists and is not a folder")
    if not out.is_dir() or not any(out.iterdir()):
        return
    if not overwrite:
        raise ValueError(
            f"--out {str(out)!r}: already holds files (an earlier run?); pass --resume {out} to continue that run, "
            "--overwrite to replace it, or another --out"
        )
    if not any((out / marker).is_file() for marker in _RUN_MARKERS):
        raise ValueError(f"--overwrite: {str(out)!r} is not a run folder (no config.yaml, no status.json); kept it")
    shutil.rmtree(out)


def write_status(run_dir: pathlib.Path, state: str, started: float, model=None, error: str | None = None,
                  resumed_from: dict | None = None, budget: int | None = None) -> None:  # fmt: skip
    status = {
        "state": state,  # running, finished, interrupted or failed
        "finished": state == "finished",
        "interrupted": state == "interrupted",
        "error": error,
        "timesteps": int(model.num_timesteps) if model is not None else (resumed_from or {}).get("timesteps", 0),
        # The run's total budget now: config.yaml's timesteps, plus what each resume's --timesteps added
        # (config.yaml is the run's start and is never rewritten).
        "budget": None if budget is None else int(budget),
        "resumed_from": resumed_from,  # this session's start: {"model": path, "timesteps": n}, or None
        "wall_time_s": round(time.time() - started, 1),
        "updated": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }
    (run_dir / "status.json").write_text(json.dumps(status, indent=2) + "\n")


def _check_env_builds(env_id: str, env_kwargs: dict) -> None:
    """Build one env in this process (and close it), so a bad value fails here, in one clear line.

    In SubprocVecEnv workers the same ValueError would surface as a broken pipe, after the run folder exists.
    """
    backend_of(env_kwargs).prepare()  # this process's first env: its backend prepared before anything else runs
    gym.make(env_id, **env_kwargs).close()


def zero_action_head(model) -> None:
    """Zero the last layer of the actor's mean: the agent's deterministic action is 0 for every observation.

    A residual agent then starts as its base controller exactly (Silver et al. 2018 initialise the residual
    this way), and learning only has to find what the base misses; SB3's own initialisation leaves a mean of
    up to ~1e-2, a drift that the base's feedback has to fight from the first step.
    """
    policy = model.policy
    if hasattr(policy, "action_net"):  # PPO, A2C: the Gaussian's mean
        layers = [policy.action_net]
    else:  # SAC: actor.mu; TD3: actor.mu = Sequential(..., Linear, Tanh), and its target copy
        mu = policy.actor.mu
        layers = [mu if isinstance(mu, torch.nn.Linear) else [m for m in mu if isinstance(m, torch.nn.Linear)][-1]]
    with torch.no_grad():
        for layer in layers:
            layer.weight.zero_()
            layer.bias.zero_()
    if getattr(policy, "actor_target", None) is not None:
        policy.actor_target.load_state_dict(policy.actor.state_dict())


def _make_model(algo: str, hp: dict, vec_env, seed: int, run_dir: pathlib.Path, resume_from: pathlib.Path | None,
                io: PolicyIO | None = None, residual: ResidualSpec | None = None):  # fmt: skip
    algo_cls = algorithm_class(algo)
    if resume_from is not None:
        return algo_cls.load(resume_from, env=vec_env, device="cpu", tensorboard_log=str(run_dir / "tb"))
    kwargs = parse_schedules({k: v for k, v in hp.items() if k not in RUN_KEYS})
    kwargs["policy_kwargs"] = _policy_kwargs(kwargs.get("policy_kwargs"), io)
    if residual is not None and hp.get("residual_log_std_init") is not None:  # a residual's smaller start std
        kwargs["policy_kwargs"]["log_std_init"] = float(hp["residual_log_std_init"])
    if algo in ("sac", "td3") and hp.get("action_noise_std"):
        kwargs["action_noise"] = NormalActionNoise(np.zeros(6), float(hp["action_noise_std"]) * np.ones(6))
    return algo_cls(hp.get("policy", "MlpPolicy"), vec_env, seed=seed, device="cpu",
                    tensorboard_log=str(run_dir / "tb"), verbose=0, **kwargs)  # fmt: skip


def planned_timesteps(model: BaseAlgorithm, budget: int) -> tuple[int, str]:
    """Where ``model.learn`` up to ``budget`` steps in all really stops, from ``model.num_timesteps``, and why.

    SB3 checks the budget only between two collections: PPO collects whole rollouts of ``n_steps`` steps of
    every env, SAC and TD3 ``train_freq`` steps of every env (with a ``train_freq`` counted in episodes the
    end cannot be known in advance: the budget is returned).

    Returns:
        The step count at the end, and the collection that rounds it ("" when nothing rounds).
    """
    start = int(model.num_timesteps)
    if isinstance(model, OnPolicyAlgorithm):
        chunk = model.n_steps * model.n_envs
        why = f"whole rollouts of n_steps {model.n_steps} x n_envs {model.n_envs} = {chunk} steps"
    elif isinstance(model, OffPolicyAlgorithm) and model.train_freq.unit == TrainFrequencyUnit.STEP:
        chunk = model.train_freq.frequency * model.n_envs
        why = f"train_freq {model.train_freq.frequency} x n_envs {model.n_envs} = {chunk} steps between updates"
    else:
        return budget, ""
    end = start + math.ceil(max(budget - start, 0) / chunk) * chunk
    return end, why if end != budget else ""


def run_budget(run_dir: str | pathlib.Path, cfg: dict | None = None) -> int:
    """The total step budget of the run in ``run_dir``: ``status.json``'s, else its ``config.yaml``'s timesteps.

    A resume with ``--timesteps N`` extends the budget in ``status.json``; ``config.yaml`` keeps the budget the run
    started with.
    """
    try:
        budget = json.loads((pathlib.Path(run_dir) / "status.json").read_text()).get("budget")
    except (OSError, ValueError):
        budget = None
    if budget is not None:
        return int(budget)
    return int((cfg if cfg is not None else read_run_config(run_dir))["timesteps"])


def read_run_config(run_dir: str | pathlib.Path) -> dict:
    """The settings of the run in ``run_dir``: its ``config.yaml`` (what ``train`` resolved when it started).

    Raises:
        ValueError: No config.yaml (not a train.py run folder), or one without the settings of a run.
    """
    path = pathlib.Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise ValueError(
            f"--resume: {str(run_dir)!r} is not a train.py run folder (no config.yaml); --resume continues a run "
            "as it was configured, from its run folder or a checkpoint in it"
        )
    try:
        cfg = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ValueError(f"--resume: {path} is not valid YAML: {err}") from None
    missing = [key for key in _RUN_SETTINGS if not isinstance(cfg, dict) or key not in cfg]
    if missing:
        raise ValueError(f"--resume: {path} lacks {missing}: not the config of a train.py run")
    return cfg


def _differs(flag: str, value, run_dir: pathlib.Path, what: str) -> ValueError:
    return ValueError(
        f"{flag} {value}: the run in {run_dir} was trained with {what}; --resume continues a run as it was "
        "configured, so leave the flag out (only --timesteps N may be added: N more steps)"
    )


def _key_value(key: str, value) -> str:
    """``key=value`` as ``--env-kwargs`` takes it (a tuple as ``480,360``)."""
    return f"{key}={','.join(map(str, value)) if isinstance(value, (list, tuple)) else value}"


def _check_env_kwargs_agree(given: dict, env_id: str, cfg: dict, run_dir: pathlib.Path) -> None:
    """Every given env kwarg must be the run's value (the env's default where the run did not set it)."""
    check_env_kwargs(env_id, given)
    run = resolved_env_kwargs(env_id, cfg["env_kwargs"] or {})
    for key, value in given.items():
        value = list(value) if isinstance(value, tuple) else value
        if value != run.get(key):
            if key == "sim":
                raise _differs("--sim", value, run_dir, f"the {run.get(key)} backend")
            raise _differs("--env-kwargs", _key_value(key, value), run_dir, _key_value(key, run.get(key)))


def _check_config_agrees(config, cfg: dict, run_dir: pathlib.Path) -> None:
    """The hyperparameters that ``config`` gives the run's algorithm, env and vectorisation must be the run's."""
    hp = apply_overrides(load_config(config, cfg["env_id"], cfg["algo"], cfg.get("vec"), cfg.get("variant")),
                         cfg.get("overrides"), cfg["algo"])  # fmt: skip
    run_hp = cfg["hyperparameters"]
    for key in sorted(set(hp) | set(run_hp)):
        if hp.get(key) != run_hp.get(key):
            raise ValueError(
                f"--config {config}: gives {cfg['algo']} on {cfg['env_id']} {key}={hp.get(key)!r}, the run in "
                f"{run_dir} was trained with {key}={run_hp.get(key)!r}; --resume continues the run with its own "
                "hyperparameters (config.yaml), so leave --config out"
            )


def _check_given(given: dict, cfg: dict, run_dir: pathlib.Path) -> None:
    """Refuse every given setting (None: not given) that is not the run's, naming its flag."""
    for key, flag, name in (("algo", "--algo", "algorithm"), ("env_id", "--env", "env"), ("seed", "--seed", "seed"),
                            ("n_envs", "--n-envs", "n_envs"), ("vec", "--vec", "vec")):  # fmt: skip
        if given.get(key) is not None and given[key] != cfg.get(key):
            raise _differs(flag, given[key], run_dir, f"{name} {cfg.get(key)}")
    if given.get("env_kwargs") is not None:
        _check_env_kwargs_agree(dict(given["env_kwargs"]), cfg["env_id"], cfg, run_dir)
    run_spec = ResidualSpec.from_dict(cfg["residual"]) if cfg.get("residual") else None
    scale = given.get("residual_scale")
    if given.get("residual") is not None:
        asked = ResidualSpec(given["residual"], scale if scale is not None else run_spec.scale if run_spec else 0.1)
        if asked != run_spec:
            what = f"residual {run_spec.base} x{run_spec.scale}" if run_spec else "no residual"
            raise _differs("--residual", given["residual"], run_dir, what)
    elif scale is not None and (run_spec is None or scale != run_spec.scale):
        what = f"residual scale {run_spec.scale}" if run_spec else "no residual"
        raise _differs("--residual-scale", scale, run_dir, what)
    if given.get("config") is not None:
        _check_config_agrees(given["config"], cfg, run_dir)
    if given.get("variant") is not None and given["variant"] != cfg.get("variant"):
        raise _differs("--variant", given["variant"], run_dir, f"variant {cfg.get('variant')}")
    if given.get("overrides") and given["overrides"] != cfg.get("overrides"):
        raise _differs("--hp", given["overrides"], run_dir, f"overrides {cfg.get('overrides')}")


def _resume_source(resume, cfg: dict, run_dir: pathlib.Path) -> tuple[pathlib.Path, int]:
    """The model to continue from and its step count; it must be the run's, and the run's newest."""
    resume_from = latest_checkpoint(resume)
    saved = saved_algorithm(resume_from)
    if saved is not None and saved != cfg["algo"]:
        raise ValueError(f"--resume {str(resume)!r}: {resume_from} was saved by {saved.upper()}, "
                         f"not by the run's {cfg['algo'].upper()}")  # fmt: skip
    data = saved_residual(resume_from)
    if data != cfg.get("residual"):
        raise ValueError(f"--resume {str(resume)!r}: {resume_from} holds residual {data}, the run's config.yaml "
                         f"{cfg.get('residual')}")  # fmt: skip
    start = saved_timesteps(resume_from)
    try:
        newest = latest_checkpoint(run_dir)
    except ValueError:  # a model file in a run folder that holds no checkpoint nor final model
        newest = resume_from
    if saved_timesteps(newest) > start:
        # The run went on past this model: continuing from it would put two continuations in one folder
        # (the later checkpoints, curve rows and best model of the other).
        raise ValueError(
            f"--resume {str(resume)!r}: the run went on to {saved_timesteps(newest)} steps ({newest}) after this "
            f"model's {start}; resume the run folder {run_dir} to continue from its newest model, or copy the folder "
            "and delete the later models in the copy to branch from this one"
        )
    return resume_from, start


def _resume_plan(resume, out, overwrite: bool, timesteps: int | None, given: dict) -> dict:
    """The settings of a resumed run: the run's own (config.yaml), every given one checked against them.

    Args:
        resume: The run folder, or a model file in it.
        out: The folder asked for (must be the run folder) or None.
        overwrite: Asked to replace the folder (refused: it holds the run being resumed).
        timesteps: Steps to train beyond the model's, or None (what is left of the run's budget).
        given: The other settings asked for, None where not given (algo, env_id, env_kwargs, seed, n_envs,
            vec, residual, residual_scale, config).

    Raises:
        ValueError: A setting that would change the run, or nothing left to train.
    """
    if not pathlib.Path(resume).exists():
        raise ValueError(f"--resume {str(resume)!r}: no such run folder or checkpoint")
    run_dir = run_folder_for_resume(resume)
    cfg = read_run_config(run_dir)
    if overwrite:
        raise ValueError(f"--overwrite: not with --resume (it would delete the run in {run_dir} being resumed)")
    if out is not None and pathlib.Path(out).resolve() != run_dir.resolve():
        raise ValueError(
            f"--out {str(out)!r}: --resume continues the run in its own folder {run_dir}; leave --out out (to "
            "branch a run, copy its folder and resume the copy)"
        )
    _check_given(given, cfg, run_dir)
    resume_from, start = _resume_source(resume, cfg, run_dir)
    # --timesteps N trains N steps in every case: a new run's budget, or N more steps of a resumed one. Without
    # it, the run's budget: status.json's (which earlier resumes may have extended), else config.yaml's.
    budget = start + int(timesteps) if timesteps is not None else run_budget(run_dir, cfg)
    if budget <= start:
        raise ValueError(
            f"--resume {str(resume)!r}: the run is at its budget ({start} of {budget} steps); pass --timesteps N "
            "to train N more steps"
        )
    # config.yaml holds tuples (render_size) as lists; gym.make gets them back as the CLI parses them.
    env_kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in (cfg["env_kwargs"] or {}).items()}
    vec = cfg.get("vec") or default_vec(env_kwargs, int(cfg["n_envs"]))  # runs from before --vec: the old default
    spec = ResidualSpec.from_dict(cfg["residual"]) if cfg.get("residual") else None
    io = _resolve_io(cfg["env_id"], env_kwargs, cfg["hyperparameters"], resume_from)
    return {"cfg": cfg, "run_dir": run_dir, "resume_from": resume_from, "start": start, "budget": budget,
            "algo": cfg["algo"], "env_id": cfg["env_id"], "env_kwargs": env_kwargs, "seed": int(cfg["seed"]),
            "n_envs": int(cfg["n_envs"]), "vec": vec, "hp": cfg["hyperparameters"], "spec": spec, "io": io,
            "variant": cfg.get("variant"), "overrides": cfg.get("overrides")}  # fmt: skip


def _with_preview_steps(env_kwargs: dict, hp: dict) -> dict:
    """``env_kwargs`` with the config's ``preview_steps`` (the env option); ValueError when both give another."""
    if "preview_steps" not in hp:
        return env_kwargs
    asked = int(hp["preview_steps"])
    if "preview_steps" in env_kwargs and int(env_kwargs["preview_steps"]) != asked:
        given = env_kwargs["preview_steps"]
        raise ValueError(f"preview_steps: the config says {asked}, --env-kwargs preview_steps={given}")
    return {**env_kwargs, "preview_steps": asked} if asked or "preview_steps" in env_kwargs else env_kwargs


def _resolve_io(env_id: str, env_kwargs: dict, hp: dict, resume_from: pathlib.Path | None) -> PolicyIO:
    """What the model observes and outputs (``PolicyIO``); on resume it must be what the model was trained with."""
    resolved = resolved_env_kwargs(env_id, env_kwargs)
    io = PolicyIO(int(resolved.get("preview_steps", 0)), tuple(hp.get("features") or ()), hp.get("action_scale"),
                  1.0 / float(resolved["control_freq"]), int(hp.get("history", 1)),
                  int(hp.get("command_history", 0)))  # fmt: skip
    if resume_from is not None:
        data = saved_attribute(resume_from, IO_ATTRIBUTE)
        saved = PolicyIO.from_dict(data) if data is not None else PolicyIO(control_period=io.control_period)
        if saved != io:
            raise ValueError(f"--resume: {resume_from} was trained with {saved.as_dict()}, its run's config gives "
                             f"{io.as_dict()} (what the model observes and outputs)")  # fmt: skip
    return io


def _fresh_plan(algo, env_id, out, timesteps, seed, n_envs, env_kwargs, config, vec, residual, residual_scale,
                variant=None, overrides=None):  # fmt: skip
    """The settings of a new run: the arguments, the config's hyperparameters (its variant, the overrides)."""
    if algo is None or env_id is None or out is None:
        raise ValueError("train: a new run needs algo, env_id and out (only a resumed run reads them from its folder)")
    check_algorithm(algo)
    check_env_id(env_id)
    env_kwargs = dict(env_kwargs or {})
    check_env_kwargs(env_id, env_kwargs)
    seed = 0 if seed is None else int(seed)
    if seed < 0:
        seed = draw_seed()
        print(f"seed: drew {seed}", flush=True)
    check_vec(vec, env_kwargs)
    if vec is None and backend_of(env_kwargs).vector_mode == "native":
        vec = "native"
    hp = apply_overrides(load_config(DEFAULT_CONFIG if config is None else config, env_id, algo, vec, variant),
                         overrides, algo)  # fmt: skip
    env_kwargs = _with_preview_steps(env_kwargs, hp)
    check_env_kwargs(env_id, env_kwargs)
    if hp.get("log_std_max") is not None and algo != "ppo":
        raise ValueError(f"log_std_max: a cap on PPO's state-independent std; {algo.upper()} has none")
    budget = int(timesteps if timesteps is not None else hp.get("n_timesteps", 100_000))
    n_envs = int(n_envs if n_envs is not None else hp.get("n_envs", 1))
    for name, value in (("timesteps", budget), ("n_envs", n_envs)):
        if value < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {value}")
    # residual_scale without residual is ignored here (sweeps pass one for every trial); the CLI refuses it.
    spec = None
    if residual:
        spec = ResidualSpec(residual, 0.1 if residual_scale is None else residual_scale, hp.get("residual_gate"),
                            hp.get("residual_gate_floor", 0.0))  # fmt: skip
        # The base is built once here so that a bad or stateful one is refused before the run folder exists.
        make_base(spec, env_kwargs.get("robot", "ur3"), 1.0 / float(env_kwargs.get("control_freq", 25.0)))
    return {"cfg": None, "run_dir": pathlib.Path(out), "resume_from": None, "start": 0, "budget": budget,
            "algo": algo, "env_id": env_id, "env_kwargs": env_kwargs, "seed": seed, "n_envs": n_envs,
            "vec": vec or default_vec(env_kwargs, n_envs), "hp": hp, "spec": spec,
            "io": _resolve_io(env_id, env_kwargs, hp, None), "variant": variant,
            "overrides": overrides or None}  # fmt: skip


@dataclass(frozen=True)
class TrainConfig:
    """A training run's settings as one object: ``train``'s arguments (documented there), built by ``train.py``.

    ``train(config)`` runs it; every field is checked where the run is planned, before any folder is touched
    (a new run's settings against SB3's signatures, a resumed run's against its ``config.yaml``). ``config`` is
    the hyperparameter YAML (``--config``).
    """

    algo: str | None = None
    env_id: str | None = None
    out: str | pathlib.Path | None = None
    timesteps: int | None = None
    seed: int | None = None
    n_envs: int | None = None
    env_kwargs: dict | None = None
    config: str | pathlib.Path | None = None
    resume: str | pathlib.Path | None = None
    progress_bar: bool = True
    command: str | None = None
    overwrite: bool = False
    vec: str | None = None
    residual: str | None = None
    residual_scale: float | None = None
    variant: str | None = None
    overrides: dict | None = None


def train(
    algo: str | None = None,
    env_id: str | None = None,
    out: str | pathlib.Path | None = None,
    timesteps: int | None = None,
    seed: int | None = None,
    n_envs: int | None = None,
    env_kwargs: dict | None = None,
    config: str | pathlib.Path | None = None,
    resume: str | pathlib.Path | None = None,
    progress_bar: bool = True,
    command: str | None = None,
    overwrite: bool = False,
    vec: str | None = None,
    residual: str | None = None,
    residual_scale: float | None = None,
    variant: str | None = None,
    overrides: dict | None = None,
) -> pathlib.Path:
    """Train ``algo`` on ``env_id`` into the run folder ``out``, or continue a run (``resume``); the final model.

    ``train(config)`` takes a ``TrainConfig`` instead (then no other argument); the keyword form is the same run.

    Every input is checked before the folder is created or touched, so a bad one leaves no folder and
    changes no run. From then on ``status.json`` says what the folder holds: ``state`` is running, finished,
    interrupted (Ctrl-C: the model is saved, then KeyboardInterrupt propagates) or failed (with the ``error``).

    A resumed run continues as it was configured: its env, env kwargs, seed, vectorisation, number of envs,
    hyperparameters and residual are read from its ``config.yaml``, and every argument given besides
    ``resume`` must agree with them (ValueError naming the flag otherwise; ``out``, if given, must be the run
    folder). Without ``timesteps`` it trains what is left of the run's budget; ``timesteps`` N extends the run
    by N steps beyond its model's. ``config.yaml`` is never rewritten once the run has started: the new total budget
    goes into ``status.json`` (``budget``, read by ``run_budget``) and the command line is appended to
    ``command.txt``.

    Args:
        algo: "ppo", "sac" or "td3" (required for a new run).
        env_id: Registered environment id (required for a new run).
        out: Run folder: new or empty, or an earlier run folder to replace (``overwrite``). On resume: the
            run folder (default).
        timesteps: Steps to train (>= 1): a new run's budget, default the config's ``n_timesteps``; on resume,
            steps beyond the model's, default what is left of the run's budget. SB3 stops at the end of a
            collection: the step count it rounds up to is printed when it differs (``planned_timesteps``).
        seed: Seed of the model, the environments and the evaluation (default 0); negative draws one (printed).
        n_envs: Parallel environments (>= 1); default the config's ``n_envs`` or 1.
        env_kwargs: ``gym.make`` keyword arguments for training and evaluation.
        config: Hyperparameter YAML (default ``DEFAULT_CONFIG``). Its run keys include ``checkpoint_freq``
            and ``keep_checkpoints`` (default ``DEFAULT_KEEP_CHECKPOINTS``: older checkpoints are deleted;
            ``best_model.zip`` and ``final_model.zip`` are always kept).
        resume: Run folder to continue from its newest model, or a model file in it that is the newest
            (an older one is refused: the run went on past it).
        progress_bar: Show SB3's progress bar.
        command: The command line to record (default ``sys.argv``).
        overwrite: Replace an earlier run in ``out`` (not with ``resume``).
        vec: How the environments are vectorised (``make_training_vec_env``); None: ``default_vec`` (native
            for the kinematic backend, subprocess envs for PyBullet). "native" applies the config's
            ``native`` (large-batch) overrides.
        residual: Train a residual agent on this built-in controller spec (``ur3_gym.policies.residual``): the env
            receives ``clip(base + residual_scale * action, -1, 1)``. Saved in the model and config.yaml.
        residual_scale: Factor of the agent's action in a residual agent (> 0, default 0.1).
        variant: A named override set of the config entry (``variants``; ``config.load_config``).
        overrides: Hyperparameters over the config's (``train.py --hp``; ``config.parse_overrides``). On
            resume, ``variant`` and ``overrides`` must be the run's (config.yaml keeps both).

    Training settings (run keys, all off by default; ``ur3_gym.policies.io``): ``action_scale``,
    ``log_std_max`` (PPO: a cap on the exploration log-std before every rollout, a number or ``[start, end]``
    moved linearly with the progress), ``training_reward``, ``normalize_reward`` (SB3's
    ``VecNormalize(norm_obs=False, norm_reward=True)``, its statistics saved as ``vecnormalize.pkl`` and with
    the checkpoints), ``features``, ``preview_steps`` (the env option, into ``env_kwargs``), ``selection``,
    ``residual_log_std_init``, ``residual_gate`` and ``residual_gate_floor``. What changes what the model
    observes or outputs is saved in the model (``policies.io.IO_ATTRIBUTE``), so ``evaluate.py`` scores it with
    no flag; the env's own reward and spaces never change.

    Model selection: with ``randomize=True`` the best model is chosen on the validation suite
    (``ValidationSuiteEval``: the first ``validation_size`` references, a run key, default 100 for the
    kinematic backend and 20 for PyBullet, of the suite ``validation_suite``, a run key: ``validation``, the
    default, or ``near-singular-validation``), never on a test suite; otherwise on the fixed reference.

    Returns:
        Path of ``final_model.zip``.

    Raises:
        ValueError: A bad input (algorithm, env id or kwarg, config, budget, folder, resume source, a setting
            that would change a resumed run).
        KeyboardInterrupt: Ctrl-C, after the model is saved.
    """
    if isinstance(algo, TrainConfig):
        given = {k: v for k, v in locals().items() if k not in ("algo", "given")}
        extra = sorted(k for k, v in given.items() if v != getattr(TrainConfig(), k))
        if extra:
            raise TypeError(f"train(config): the config holds every setting; got {extra} beside it")
        return train(**{f.name: getattr(algo, f.name) for f in dataclasses.fields(TrainConfig)})
    if resume:
        given = {"algo": algo, "env_id": env_id, "env_kwargs": env_kwargs, "seed": seed, "n_envs": n_envs,
                 "vec": vec, "residual": residual, "residual_scale": residual_scale, "config": config,
                 "variant": variant, "overrides": overrides}  # fmt: skip
        plan = _resume_plan(resume, out, overwrite, timesteps, given)
    else:
        plan = _fresh_plan(algo, env_id, out, timesteps, seed, n_envs, env_kwargs, config, vec, residual,
                           residual_scale, variant, overrides)  # fmt: skip
    algo, env_id, env_kwargs, seed, vec = plan["algo"], plan["env_id"], plan["env_kwargs"], plan["seed"], plan["vec"]
    run_dir, resume_from, start, budget, spec = (plan[k] for k in ("run_dir", "resume_from", "start", "budget", "spec"))
    set_torch_threads()
    _check_env_builds(env_id, env_kwargs)
    if resume_from is None:
        prepare_run_dir(run_dir, overwrite)

    run_dir.mkdir(parents=True, exist_ok=True)
    started = time.time()
    resumed = {"model": str(resume_from), "timesteps": start} if resume_from is not None else None
    write_status(run_dir, "running", started, resumed_from=resumed, budget=budget)
    if resume_from is not None:
        print(f"resuming {run_dir} from {resume_from} at {start} steps, to {budget}", flush=True)
    built: dict = {}  # the model, once built: its timesteps go into status.json whatever happens
    try:
        command = (command or shlex.join([sys.executable, *sys.argv])) + "\n"
        if resume_from is None:
            (run_dir / "config.yaml").write_text(yaml.safe_dump(_resolved(plan), sort_keys=False))
            (run_dir / "command.txt").write_text(command)
        else:  # config.yaml stays byte for byte; a new budget is in status.json and this command
            with (run_dir / "command.txt").open("a") as f:  # the run's first command, then each resume
                f.write(command)
        _learn(algo, env_id, env_kwargs, plan["hp"], seed, budget, plan["n_envs"], vec, run_dir, resume_from,
               progress_bar, built, spec, plan["io"])  # fmt: skip
    except KeyboardInterrupt:
        write_status(run_dir, "interrupted", started, built.get("model"), "interrupted (Ctrl-C / SIGINT)", resumed,
                      budget)  # fmt: skip
        raise
    except BaseException as err:
        write_status(run_dir, "failed", started, built.get("model"), f"{type(err).__name__}: {err}", resumed, budget)
        raise
    write_status(run_dir, "finished", started, built["model"], resumed_from=resumed, budget=budget)
    return run_dir / "final_model.zip"


def _resolved(plan: dict) -> dict:
    """The ``config.yaml`` of a new run: everything ``--resume`` needs to continue it as configured."""
    env_kwargs, spec = plan["env_kwargs"], plan["spec"]
    return {
        "algo": plan["algo"],
        "env_id": plan["env_id"],
        "env_kwargs": {k: list(v) if isinstance(v, tuple) else v for k, v in env_kwargs.items()},
        "seed": plan["seed"],
        "timesteps": plan["budget"],
        "n_envs": plan["n_envs"],
        "vec": plan["vec"],
        "hyperparameters": plan["hp"],
        "residual": spec.as_dict() if spec else None,
        "variant": plan["variant"],
        "overrides": plan["overrides"],
        "policy_io": plan["io"].as_dict(),
        "model_selection": "validation" if env_kwargs.get("randomize") else "fixed",
        "versions": {
            "ur3_gym": ur3_gym.__version__,
            "stable_baselines3": sb3.__version__,
            "gymnasium": gym.__version__,
            "torch": str(torch.__version__),
            "torch_threads": torch.get_num_threads(),
        },
    }


def _acting_policy(io: PolicyIO, spec: ResidualSpec | None, base=None):
    """Turns the model into the policy that acts on the env's observations, as ``evaluate.py`` will build it."""

    def policy(model):
        acting = TrainedPolicy(model, io) if io.wraps else model
        return ResidualPolicy(acting, base, spec.scale, spec) if spec is not None else acting

    return policy


def _selection(env_id: str, env_kwargs: dict, hp: dict, run_dir: pathlib.Path, spec: ResidualSpec | None,
               io: PolicyIO | None = None):  # fmt: skip
    """The model-selection callback and the envs it owns: the validation suite with randomize=True, else fixed."""
    io = io or PolicyIO()
    # The suite's references are passed at every reset: the training distribution is not the selection's.
    env_kwargs = {**env_kwargs, "reference_distribution": "task"}
    eval_env = gym.make(env_id, **{**env_kwargs, "randomize": False})
    owned = [eval_env]
    base = make_base(spec, eval_env.unwrapped.robot, eval_env.unwrapped.dt) if spec is not None else None
    policy = _acting_policy(io, spec, base) if (spec is not None or io.wraps) else None
    freq = int(hp.get("eval_freq", 10_000))
    if not env_kwargs.get("randomize"):
        return FixedReferenceEval(eval_env, run_dir, freq, policy), owned
    batched = backend_of(env_kwargs).batched
    name = hp.get("validation_suite", "validation")
    size = int(hp.get("validation_size", min(SUITE_SIZES[name], 100 if batched else 20)))
    vector_env = None
    if batched:  # every validation reference at once, one batched predict per step
        # randomize=True only preallocates a reference slot per env (every reset passes the suite's
        # references): growing the slots one reset at a time fails in env.core.TableBank.ensure beyond 2 envs.
        vector_env = gym.make_vec(env_id, num_envs=size, vectorization_mode="vector_entry_point",
                                  **{**env_kwargs, "randomize": True})  # fmt: skip
        owned.append(vector_env)
    selection = hp.get("selection", "median")
    return ValidationSuiteEval(eval_env, run_dir, freq, size, policy, vector_env, selection, name), owned


def _vecnormalize_file(resume_from: pathlib.Path) -> pathlib.Path:
    """The return-normalisation statistics saved with the model ``resume_from`` (a checkpoint or a run's model)."""
    # CheckpointCallback's names: ppo_1000_steps.zip beside ppo_vecnormalize_1000_steps.pkl
    if resume_from.parent.name == "checkpoints":
        prefix, steps = resume_from.stem.rsplit("_", 2)[0], checkpoint_steps(resume_from)
        return resume_from.parent / f"{prefix}_vecnormalize_{steps}_steps.pkl"
    return resume_from.parent / "vecnormalize.pkl"


def _normalized(vec_env, hp: dict, resume_from: pathlib.Path | None):
    """``vec_env`` under ``VecNormalize(norm_obs=False, norm_reward=True)`` (statistics of the resumed run if saved)."""
    if resume_from is not None and _vecnormalize_file(resume_from).is_file():
        return VecNormalize.load(str(_vecnormalize_file(resume_from)), vec_env)
    if resume_from is not None:
        print(f"resume: no {_vecnormalize_file(resume_from).name} beside {resume_from}: the return statistics "
              "start again", file=sys.stderr, flush=True)  # fmt: skip
    return VecNormalize(vec_env, norm_obs=False, norm_reward=True, gamma=float(hp.get("gamma", 0.99)))


def _learn(algo, env_id, env_kwargs, hp, seed, budget, n_envs, vec, run_dir, resume_from, progress_bar, built, spec,
           io=None):  # fmt: skip
    """Build the envs and the model (into ``built["model"]``), learn, save; Ctrl-C saves, then propagates."""
    io = io or PolicyIO()
    reward_scale = float(hp.get("reward_scale", 1.0))
    reward = RewardSpec.from_config(hp["training_reward"]) if hp.get("training_reward") else None
    vec_env = make_training_vec_env(env_id, n_envs, seed, env_kwargs, vec=vec, reward_scale=reward_scale,
                                    residual=spec, io=io, reward=reward)  # fmt: skip
    owned = [vec_env]
    normalize = bool(hp.get("normalize_reward", False))
    if normalize:
        vec_env = owned[0] = _normalized(vec_env, hp, resume_from)
    try:
        evaluator, eval_envs = _selection(env_id, env_kwargs, hp, run_dir, spec, io)
        owned += eval_envs
        model = built["model"] = _make_model(algo, hp, vec_env, seed, run_dir, resume_from, io, spec)
        setattr(model, IO_ATTRIBUTE, io.as_dict())  # saved with every model: evaluate.py builds what it observes
        # And what it was trained on, so that a copy scored elsewhere (another robot, backend, realism) says so.
        setattr(model, TRAINED_ON_ATTRIBUTE, env_conditions(resolved_env_kwargs(env_id, env_kwargs)))
        if spec is not None:  # saved with every checkpoint and model: evaluate.py finds the base there
            setattr(model, RESIDUAL_ATTRIBUTE, spec.as_dict())
            if resume_from is None:
                zero_action_head(model)
        checkpoint = PrunedCheckpoints(save_freq=max(1, int(hp.get("checkpoint_freq", 50_000)) // n_envs),
                                       save_path=run_dir / "checkpoints", name_prefix=algo,
                                       keep=int(hp.get("keep_checkpoints", DEFAULT_KEEP_CHECKPOINTS)),
                                       save_vecnormalize=normalize)  # fmt: skip
        end, why = planned_timesteps(model, budget)
        if why:  # say so before the run, not only in status.json after it
            print(f"timesteps: {budget} rounds up to {end} ({algo.upper()} collects {why})", flush=True)
        interrupted = False
        try:
            callbacks = [TrackingMetrics(), evaluator, checkpoint]
            if hp.get("log_std_max") is not None:
                callbacks.insert(0, LogStdCap(hp["log_std_max"]))
            # SB3 counts a resumed model's budget on top of the steps it holds: ask for what is left.
            model.learn(total_timesteps=budget - int(model.num_timesteps), callback=CallbackList(callbacks),
                        progress_bar=progress_bar, reset_num_timesteps=resume_from is None,
                        tb_log_name=algo)  # fmt: skip
        except KeyboardInterrupt:
            interrupted = True
            print("\ninterrupted: saving the model", file=sys.stderr, flush=True)
        save_model(model, run_dir / "final_model.zip")
        if normalize:
            vec_env.save(str(run_dir / "vecnormalize.pkl"))
        if not (run_dir / "best_model.zip").exists():
            evaluator.evaluate()  # a run shorter than eval_freq still gets a best model and a curve point
        if interrupted:
            raise KeyboardInterrupt
    finally:
        for env in owned:
            env.close()
