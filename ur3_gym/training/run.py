"""``train``: one SB3 training run into a run folder that never lies about what it holds."""

from __future__ import annotations

import datetime
import json
import os
import pathlib
import shlex
import shutil
import sys
import time

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3
import torch
import yaml
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecNormalize

import ur3_gym
from ur3_gym.algorithms import algorithm_class, check_algorithm, saved_algorithm, saved_attribute, saved_residual
from ur3_gym.names import check_env_id, check_env_kwargs, resolved_env_kwargs
from ur3_gym.quiet import import_pybullet_quietly
from ur3_gym.residual import RESIDUAL_ATTRIBUTE, ResidualPolicy, ResidualSpec, make_base
from ur3_gym.training.callbacks import FixedReferenceEval, LogStdCap, TrackingMetrics, ValidationSuiteEval
from ur3_gym.training.config import RUN_KEYS, apply_overrides, load_config
from ur3_gym.training.features import TrackingFeatures
from ur3_gym.training.schedules import parse_schedules
from ur3_gym.training.transforms import IO_ATTRIBUTE, PolicyIO, RewardSpec, TrainedPolicy
from ur3_gym.training.vec import check_vec, default_vec, make_training_vec_env

__all__ = ["DEFAULT_CONFIG", "draw_seed", "latest_checkpoint", "run_folder_for_resume", "train"]

DEFAULT_CONFIG = pathlib.Path(__file__).resolve().parent.parent / "configs" / "hyperparams.yaml"
_ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU, "gelu": torch.nn.GELU}
# What marks a folder as a run folder (safe to replace with overwrite=True).
_RUN_MARKERS = ("config.yaml", "status.json")


def draw_seed() -> int:
    """A fresh seed in [0, 2**31) from the OS entropy."""
    return int(np.random.SeedSequence().generate_state(1)[0] % (2**31))


def _policy_kwargs(raw: dict | None, io: PolicyIO | None = None) -> dict:
    kwargs = dict(raw or {})
    if "activation_fn" in kwargs:
        kwargs["activation_fn"] = _ACTIVATIONS[kwargs["activation_fn"]]  # names checked by load_config
    if io is None or not io.features:  # the features are scaled already (transforms.feature_vector): SB3's flatten
        kwargs.setdefault("features_extractor_class", TrackingFeatures)
    return kwargs


def _checkpoint_steps(path: pathlib.Path) -> int:
    return int(path.stem.rsplit("_", 2)[-2])


def latest_checkpoint(path: str | pathlib.Path) -> pathlib.Path:
    """The model to resume from: ``path`` itself (a .zip), or the newest model of the run folder ``path``.

    In a run folder, the newest is the checkpoint with the most steps, or ``final_model.zip`` when the run
    got further (``status.json``'s timesteps: an interrupted run saves it after its last checkpoint).

    Raises:
        ValueError: No such file or folder, or no model in the folder.
    """
    path = pathlib.Path(path)
    if path.is_file():
        return path
    if not path.is_dir():
        raise ValueError(f"--resume {str(path)!r}: no such run folder or checkpoint")
    checkpoints = sorted((path / "checkpoints").glob("*_steps.zip"), key=_checkpoint_steps)
    final = path / "final_model.zip"
    if final.is_file():
        status = json.loads((path / "status.json").read_text()) if (path / "status.json").is_file() else {}
        if not checkpoints or status.get("timesteps", 0) > _checkpoint_steps(checkpoints[-1]):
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


def _prepare_run_dir(out: pathlib.Path, resume: pathlib.Path | None, overwrite: bool) -> None:
    """Refuse to mix two runs in one folder: ``out`` must be new or empty, or the run being resumed."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r}: exists and is not a folder")
    if not out.is_dir() or not any(out.iterdir()):
        return
    if resume is not None and out.resolve() == run_folder_for_resume(resume).resolve():
        return
    if not overwrite:
        raise ValueError(
            f"--out {str(out)!r}: already holds files (an earlier run?); pass --resume {out} to continue that run, "
            "--overwrite to replace it, or another --out"
        )
    if not any((out / marker).is_file() for marker in _RUN_MARKERS):
        raise ValueError(f"--overwrite: {str(out)!r} is not a run folder (no config.yaml, no status.json); kept it")
    shutil.rmtree(out)


def _write_status(run_dir: pathlib.Path, state: str, started: float, model=None, error: str | None = None) -> None:
    status = {
        "state": state,  # running, finished, interrupted or failed
        "finished": state == "finished",
        "interrupted": state == "interrupted",
        "error": error,
        "timesteps": int(model.num_timesteps) if model is not None else 0,
        "wall_time_s": round(time.time() - started, 1),
        "updated": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }
    (run_dir / "status.json").write_text(json.dumps(status, indent=2) + "\n")


def _check_env_builds(env_id: str, env_kwargs: dict) -> None:
    """Build one env in this process (and close it), so a bad value fails here, in one clear line.

    In SubprocVecEnv workers the same ValueError would surface as a broken pipe, after the run folder exists.
    """
    import_pybullet_quietly()
    gym.make(env_id, **env_kwargs).close()


def torch_threads(vec: str) -> int:
    """Torch threads of a run: ``UR3_GYM_TORCH_THREADS`` if set, else every core with the native vector env, else 1.

    The native env steps all envs in this process between two updates, so the update (3/4 of the time of PPO's
    large-batch config) may use every core; subprocess envs need the cores for themselves, and parallel runs
    (a sweep sets the variable to its cores per trial) slow each other down badly when each spins up all cores.
    """
    asked = os.environ.get("UR3_GYM_TORCH_THREADS")
    if asked:
        if not asked.isdigit() or int(asked) < 1:
            raise ValueError(f"UR3_GYM_TORCH_THREADS: expected an integer >= 1, got {asked!r}")
        return int(asked)
    if vec != "native":
        return 1
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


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
        print(f"resuming from {resume_from}", flush=True)
        return algo_cls.load(resume_from, env=vec_env, device="cpu", tensorboard_log=str(run_dir / "tb"))
    kwargs = parse_schedules({k: v for k, v in hp.items() if k not in RUN_KEYS})
    kwargs["policy_kwargs"] = _policy_kwargs(kwargs.get("policy_kwargs"), io)
    if residual is not None and hp.get("residual_log_std_init") is not None:  # a residual's smaller start std
        kwargs["policy_kwargs"]["log_std_init"] = float(hp["residual_log_std_init"])
    if algo in ("sac", "td3") and hp.get("action_noise_std"):
        kwargs["action_noise"] = NormalActionNoise(np.zeros(6), float(hp["action_noise_std"]) * np.ones(6))
    return algo_cls(hp.get("policy", "MlpPolicy"), vec_env, seed=seed, device="cpu",
                    tensorboard_log=str(run_dir / "tb"), verbose=0, **kwargs)  # fmt: skip


def _resolve_resume(resume, algo: str) -> pathlib.Path | None:
    if not resume:
        return None
    path = latest_checkpoint(resume)
    saved = saved_algorithm(path)
    if saved is not None and saved != algo:
        raise ValueError(f"--resume {str(resume)!r}: {path} was saved by {saved.upper()}, not {algo.upper()}")
    return path


def _resolve_residual(residual, residual_scale, resume_from: pathlib.Path | None, hp: dict | None = None
                      ) -> ResidualSpec | None:  # fmt: skip
    """The residual spec of the run: the one asked for, or on resume the one saved in the model (must agree)."""
    hp = hp or {}
    asked = None
    if residual:
        asked = ResidualSpec(residual, residual_scale, hp.get("residual_gate"), hp.get("residual_gate_floor", 0.0))
    if resume_from is None:
        return asked
    data = saved_residual(resume_from)
    saved = ResidualSpec.from_dict(data) if data is not None else None
    if asked is not None and asked != saved:
        raise ValueError(
            f"--residual {residual} --residual-scale {residual_scale}: {resume_from} was trained with "
            f"{saved.as_dict() if saved else 'no residual'}; resume without --residual to keep it"
        )
    return saved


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
                  1.0 / float(resolved["control_freq"]))  # fmt: skip
    if resume_from is not None:
        data = saved_attribute(resume_from, IO_ATTRIBUTE)
        saved = PolicyIO.from_dict(data) if data is not None else PolicyIO(control_period=io.control_period)
        if saved != io:
            raise ValueError(f"--resume: {resume_from} was trained with {saved.as_dict()}, the config now gives "
                             f"{io.as_dict()} (features, action_scale, preview_steps must stay)")  # fmt: skip
    return io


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
    overwrite: bool = False,
    vec: str | None = None,
    residual: str | None = None,
    residual_scale: float = 0.1,
    variant: str | None = None,
    overrides: dict | None = None,
) -> pathlib.Path:
    """Train ``algo`` on ``env_id`` into the run folder ``out``; return the path of the final model.

    Every input is checked before the folder is created, so a bad one leaves no folder. From then on
    ``status.json`` says what the folder holds: ``state`` is running, finished, interrupted (Ctrl-C: the
    model is saved, then KeyboardInterrupt propagates) or failed (with the ``error``).

    Args:
        algo: "ppo", "sac" or "td3".
        env_id: Registered environment id.
        out: Run folder: new or empty, or the run being resumed (``resume``), or an earlier run folder to
            replace (``overwrite``).
        timesteps: Training budget (>= 1); default the config's ``n_timesteps``.
        seed: Seed of the model, the environments and the evaluation; negative draws one (printed).
        n_envs: Parallel environments (>= 1); default the config's ``n_envs`` or 1.
        env_kwargs: ``gym.make`` keyword arguments for training and evaluation.
        config: Hyperparameter YAML.
        resume: Checkpoint file or run folder to continue from.
        progress_bar: Show SB3's progress bar.
        command: The command line to record (default ``sys.argv``).
        overwrite: Replace an earlier run in ``out``.
        vec: How the environments are vectorised (``make_training_vec_env``); None: ``default_vec`` (native
            for the kinematic backend, subprocess envs for PyBullet). "native" applies the config's
            ``native`` (large-batch) overrides.
        residual: Train a residual agent on this built-in controller spec (``ur3_gym.residual``): the env
            receives ``clip(base + residual_scale * action, -1, 1)``. Saved in the model (and config.yaml);
            a resumed run keeps the saved one.
        residual_scale: Factor of the agent's action in a residual agent (> 0).
        variant: A named override set of the config entry (``variants``; ``config.load_config``).
        overrides: Hyperparameters over the config's (``train.py --hp``; ``config.parse_overrides``).

    Training settings (run keys, all off by default; ``ur3_gym.training.transforms``): ``action_scale``,
    ``log_std_max`` (PPO: a cap on the exploration std, applied before every rollout), ``training_reward``,
    ``normalize_reward`` (SB3's ``VecNormalize(norm_obs=False, norm_reward=True)``, its statistics saved as
    ``vecnormalize.pkl`` and with the checkpoints), ``features``, ``preview_steps`` (the env option, into
    ``env_kwargs``), ``selection``, ``residual_log_std_init``, ``residual_gate`` and ``residual_gate_floor``. What
    changes what the model observes or outputs is saved in the model (``transforms.IO_ATTRIBUTE``), so
    ``evaluate.py`` scores it with no flag; the env's own reward and spaces never change.

    Model selection: with ``randomize=True`` the best model is chosen on the validation suite
    (``ValidationSuiteEval``: the first ``validation_size`` references, a run key, default 100 for the
    kinematic backend and 20 for PyBullet), never on the test suite; otherwise on the fixed reference.

    Returns:
        Path of ``final_model.zip``.

    Raises:
        ValueError: A bad input (algorithm, env id or kwarg, config, budget, folder, resume source).
        KeyboardInterrupt: Ctrl-C, after the model is saved.
    """
    check_algorithm(algo)
    check_env_id(env_id)
    env_kwargs = dict(env_kwargs or {})
    check_env_kwargs(env_id, env_kwargs)
    if seed < 0:
        seed = draw_seed()
        print(f"seed: drew {seed}", flush=True)
    check_vec(vec, env_kwargs)
    if vec is None and env_kwargs.get("sim", "pybullet") == "kinematic":
        vec = "native"
    hp = apply_overrides(load_config(config, env_id, algo, vec, variant), overrides, algo)
    env_kwargs = _with_preview_steps(env_kwargs, hp)
    check_env_kwargs(env_id, env_kwargs)
    if hp.get("log_std_max") is not None and algo != "ppo":
        raise ValueError(f"log_std_max: a cap on PPO's state-independent std; {algo.upper()} has none")
    budget = int(timesteps if timesteps is not None else hp.get("n_timesteps", 100_000))
    n_envs = int(n_envs if n_envs is not None else hp.get("n_envs", 1))
    for name, value in (("timesteps", budget), ("n_envs", n_envs)):
        if value < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {value}")
    vec = vec or default_vec(env_kwargs, n_envs)
    torch.set_num_threads(torch_threads(vec))
    _check_env_builds(env_id, env_kwargs)
    resume_from = _resolve_resume(resume, algo)
    spec = _resolve_residual(residual, residual_scale, resume_from, hp)
    io = _resolve_io(env_id, env_kwargs, hp, resume_from)
    run_dir = pathlib.Path(out)
    _prepare_run_dir(run_dir, pathlib.Path(resume) if resume else None, overwrite)

    run_dir.mkdir(parents=True, exist_ok=True)
    started = time.time()
    _write_status(run_dir, "running", started)
    resolved = {
        "algo": algo,
        "env_id": env_id,
        "env_kwargs": {k: list(v) if isinstance(v, tuple) else v for k, v in env_kwargs.items()},
        "seed": seed,
        "timesteps": budget,
        "n_envs": n_envs,
        "vec": vec,
        "hyperparameters": hp,
        "residual": spec.as_dict() if spec else None,
        "variant": variant,
        "overrides": overrides or None,
        "policy_io": io.as_dict(),
        "model_selection": "validation" if env_kwargs.get("randomize") else "fixed",
        "resume": str(resume_from) if resume_from else None,
        "versions": {
            "ur3_gym": ur3_gym.__version__,
            "stable_baselines3": sb3.__version__,
            "gymnasium": gym.__version__,
            "torch": str(torch.__version__),
        },
    }
    built: dict = {}  # the model, once built: its timesteps go into status.json whatever happens
    try:
        (run_dir / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
        (run_dir / "command.txt").write_text((command or shlex.join([sys.executable, *sys.argv])) + "\n")
        _learn(algo, env_id, env_kwargs, hp, seed, budget, n_envs, vec, run_dir, resume_from, progress_bar, built,
               spec, io)  # fmt: skip
    except KeyboardInterrupt:
        _write_status(run_dir, "interrupted", started, built.get("model"), "interrupted (Ctrl-C / SIGINT)")
        raise
    except BaseException as err:
        _write_status(run_dir, "failed", started, built.get("model"), f"{type(err).__name__}: {err}")
        raise
    _write_status(run_dir, "finished", started, built["model"])
    return run_dir / "final_model.zip"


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
    eval_env = gym.make(env_id, **{**env_kwargs, "randomize": False})
    owned = [eval_env]
    base = make_base(spec, eval_env.unwrapped.robot, eval_env.unwrapped.dt) if spec is not None else None
    policy = _acting_policy(io, spec, base) if (spec is not None or io.wraps) else None
    freq = int(hp.get("eval_freq", 10_000))
    if not env_kwargs.get("randomize"):
        return FixedReferenceEval(eval_env, run_dir, freq, policy), owned
    kinematic = env_kwargs.get("sim", "pybullet") == "kinematic"
    size = int(hp.get("validation_size", 100 if kinematic else 20))
    vector_env = None
    if kinematic:  # every validation reference at once, one batched predict per step
        # randomize=True only preallocates a reference slot per env (every reset passes the suite's
        # references): growing the slots one reset at a time fails in vector._TableBank.ensure beyond 2 envs.
        vector_env = gym.make_vec(env_id, num_envs=size, vectorization_mode="vector_entry_point",
                                  **{**env_kwargs, "randomize": True})  # fmt: skip
        owned.append(vector_env)
    selection = hp.get("selection", "median")
    return ValidationSuiteEval(eval_env, run_dir, freq, size, policy, vector_env, selection), owned


def _vecnormalize_file(resume_from: pathlib.Path) -> pathlib.Path:
    """The return-normalisation statistics saved with the model ``resume_from`` (a checkpoint or a run's model)."""
    # CheckpointCallback's names: ppo_1000_steps.zip beside ppo_vecnormalize_1000_steps.pkl
    if resume_from.parent.name == "checkpoints":
        prefix, steps = resume_from.stem.rsplit("_", 2)[0], _checkpoint_steps(resume_from)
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
        if spec is not None:  # saved with every checkpoint and model: evaluate.py finds the base there
            setattr(model, RESIDUAL_ATTRIBUTE, spec.as_dict())
            if resume_from is None:
                zero_action_head(model)
        checkpoint = CheckpointCallback(save_freq=max(1, int(hp.get("checkpoint_freq", 50_000)) // n_envs),
                                        save_path=str(run_dir / "checkpoints"), name_prefix=algo,
                                        save_vecnormalize=normalize)  # fmt: skip
        interrupted = False
        try:
            callbacks = [TrackingMetrics(), evaluator, checkpoint]
            if hp.get("log_std_max") is not None:
                callbacks.insert(0, LogStdCap(hp["log_std_max"]))
            model.learn(total_timesteps=budget, callback=CallbackList(callbacks), progress_bar=progress_bar,
                        reset_num_timesteps=resume_from is None, tb_log_name=algo)  # fmt: skip
        except KeyboardInterrupt:
            interrupted = True
            print("\ninterrupted: saving the model", file=sys.stderr, flush=True)
        model.save(run_dir / "final_model.zip")
        if normalize:
            vec_env.save(str(run_dir / "vecnormalize.pkl"))
        if not (run_dir / "best_model.zip").exists():
            evaluator.evaluate()  # a run shorter than eval_freq still gets a best model and a curve point
        if interrupted:
            raise KeyboardInterrupt
    finally:
        for env in owned:
            env.close()
