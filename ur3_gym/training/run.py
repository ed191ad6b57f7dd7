"""``train``: one SB3 training run into a run folder that never lies about what it holds.

``train(config)`` plans the run from its ``TrainConfig`` (``ur3_gym.training.plan``: every input checked before a
folder is touched), then carries the ``RunPlan`` out: the envs, the model, the callbacks, the run folder's files.
"""

from __future__ import annotations

import math
import pathlib
import shlex
import shutil
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFrequencyUnit
from stable_baselines3.common.vec_env import VecNormalize

from ur3_gym.names import resolved_env_kwargs
from ur3_gym.policies.algorithms import activation_class, algorithm_class
from ur3_gym.policies.io import IO_ATTRIBUTE, PolicyIO, RewardSpec, TrainedPolicy
from ur3_gym.policies.residual import RESIDUAL_ATTRIBUTE, ResidualPolicy, ResidualSpec, make_base
from ur3_gym.policies.specs import TRAINED_ON_ATTRIBUTE, env_conditions
from ur3_gym.records import RunFolder, checkpoint_steps
from ur3_gym.sim import backend_of
from ur3_gym.suites import SUITE_SIZES
from ur3_gym.threads import set_torch_threads
from ur3_gym.training.callbacks import (
    FixedReferenceEval,
    LogStdCap,
    PrunedCheckpoints,
    TrackingMetrics,
    ValidationSuiteEval,
    save_model,
)
from ur3_gym.training.config import DEFAULT_KEEP_CHECKPOINTS, RUN_KEYS, RunSettings
from ur3_gym.training.features import TrackingFeatures
from ur3_gym.training.plan import (
    DEFAULT_CONFIG,
    RunPlan,
    TrainConfig,
    draw_seed,
    fresh_plan,
    latest_checkpoint,
    read_run_config,
    resume_plan,
    run_budget,
    run_folder_for_resume,
    saved_timesteps,
)
from ur3_gym.training.schedules import parse_schedules
from ur3_gym.training.vec import TrainingWrappers, make_training_vec_env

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

def _policy_kwargs(raw: dict | None, io: PolicyIO | None = None) -> dict:
    kwargs = dict(raw or {})
    if "activation_fn" in kwargs:
        kwargs["activation_fn"] = activation_class(kwargs["activation_fn"])  # names checked by load_config
    if io is None or not io.transforms:  # features and memory are scaled already (io.feature_vector): SB3's flatten
        kwargs.setdefault("features_extractor_class", TrackingFeatures)
    return kwargs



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
    if not RunFolder(out).is_run():
        raise ValueError(f"--overwrite: {str(out)!r} is not a run folder (no {RunFolder.CONFIG}, no "
                         f"{RunFolder.STATUS}); kept it")  # fmt: skip
    shutil.rmtree(out)


def write_status(run_dir: pathlib.Path, state: str, started: float, model=None, error: str | None = None,
                  resumed_from: dict | None = None, budget: int | None = None) -> None:  # fmt: skip
    """``RunFolder.write_status`` of the session that started at ``started`` (``time.time()``), at ``model``'s steps.

    Without a model (none built yet) the steps are the session's start: ``resumed_from``'s, else 0.
    """
    timesteps = int(model.num_timesteps) if model is not None else (resumed_from or {}).get("timesteps", 0)
    RunFolder(run_dir).write_status(state, timesteps=timesteps, wall_time_s=time.time() - started, error=error,
                                    resumed_from=resumed_from, budget=budget)  # fmt: skip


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
    s = RunSettings.from_hyperparameters(hp)
    kwargs = parse_schedules({k: v for k, v in hp.items() if k not in RUN_KEYS})
    kwargs["policy_kwargs"] = _policy_kwargs(kwargs.get("policy_kwargs"), io)
    if residual is not None and s.residual_log_std_init is not None:  # a residual's smaller start std
        kwargs["policy_kwargs"]["log_std_init"] = s.residual_log_std_init
    if algo in ("sac", "td3") and s.action_noise_std:
        kwargs["action_noise"] = NormalActionNoise(np.zeros(6), s.action_noise_std * np.ones(6))
    return algo_cls(s.policy, vec_env, seed=seed, device="cpu", tensorboard_log=str(run_dir / "tb"), verbose=0,
                    **kwargs)  # fmt: skip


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


def train(config: TrainConfig) -> pathlib.Path:
    """Run ``config``: train a new run into its folder ``config.out``, or continue a run (``config.resume``).

    Every input is checked before the folder is created or touched (``plan.fresh_plan``, ``plan.resume_plan``), so
    a bad one leaves no folder and changes no run. From then on ``status.json`` says what the folder holds:
    ``state`` is running, finished, interrupted (Ctrl-C: the model is saved, then KeyboardInterrupt propagates)
    or failed (with the ``error``).

    A resumed run continues as it was configured (``TrainConfig``: every field given besides ``resume`` must agree
    with the run's ``config.yaml``, ValueError naming the flag otherwise). Without ``timesteps`` it trains what is
    left of the run's budget; ``timesteps`` N extends the run by N steps beyond its model's. ``config.yaml`` is
    never rewritten once the run has started: the new total budget goes into ``status.json`` (``budget``, read by
    ``run_budget``) and the command line is appended to ``command.txt``.

    Training settings (run keys, all off by default; ``config.RunSettings``, ``ur3_gym.policies.io``):
    ``action_scale``, ``log_std_max`` (PPO: a cap on the exploration log-std before every rollout, a number or
    ``[start, end]`` moved linearly with the progress), ``training_reward``, ``normalize_reward`` (SB3's
    ``VecNormalize(norm_obs=False, norm_reward=True)``, its statistics saved as ``vecnormalize.pkl`` and with
    the checkpoints), ``features``, ``preview_steps`` (the env option, into ``env_kwargs``), ``selection``,
    ``residual_log_std_init``, ``residual_gate`` and ``residual_gate_floor``. What changes what the model
    observes or outputs is saved in the model (``policies.io.IO_ATTRIBUTE``), so ``evaluate.py`` scores it with
    no flag; the env's own reward and spaces never change.

    Model selection: with ``randomize=True`` the best model is chosen on the validation suite
    (``ValidationSuiteEval``: the first ``validation_size`` references, a run key, default 100 for the
    kinematic backend and 20 for PyBullet, of the suite ``validation_suite``, a run key: ``validation``, the
    default, or ``near-singular-validation``), never on a test suite; otherwise on the fixed reference.

    Args:
        config: The run's settings.

    Returns:
        Path of ``final_model.zip``.

    Raises:
        TypeError: ``config`` is not a ``TrainConfig``.
        ValueError: A bad input (algorithm, env id or kwarg, config, budget, folder, resume source, a setting
            that would change a resumed run).
        KeyboardInterrupt: Ctrl-C, after the model is saved.
    """
    if not isinstance(config, TrainConfig):
        raise TypeError(f"train: expected a TrainConfig (train(TrainConfig(algo, env_id, out, ...))), got "
                        f"{type(config).__name__}")  # fmt: skip
    plan = resume_plan(config) if config.resume else fresh_plan(config)
    run_dir, resume_from, budget = plan.run_dir, plan.resume_from, plan.budget
    set_torch_threads()
    _check_env_builds(plan.env_id, plan.env_kwargs)
    if resume_from is None:
        prepare_run_dir(run_dir, config.overwrite)

    run_dir.mkdir(parents=True, exist_ok=True)
    started = time.time()
    resumed = {"model": str(resume_from), "timesteps": plan.start} if resume_from is not None else None
    write_status(run_dir, "running", started, resumed_from=resumed, budget=budget)
    if resume_from is not None:
        print(f"resuming {run_dir} from {resume_from} at {plan.start} steps, to {budget}", flush=True)
    built: dict = {}  # the model, once built: its timesteps go into status.json whatever happens
    try:
        folder = RunFolder(run_dir)
        if resume_from is None:
            folder.write_config(plan.resolved())
        # A resume leaves config.yaml byte for byte; a new budget is in status.json, and command.txt gets this
        # command after the run's first one.
        folder.append_command(config.command or shlex.join([sys.executable, *sys.argv]))
        _learn(plan, config.progress_bar, built)
    except KeyboardInterrupt:
        write_status(run_dir, "interrupted", started, built.get("model"), "interrupted (Ctrl-C / SIGINT)", resumed,
                      budget)  # fmt: skip
        raise
    except BaseException as err:
        write_status(run_dir, "failed", started, built.get("model"), f"{type(err).__name__}: {err}", resumed, budget)
        raise
    write_status(run_dir, "finished", started, built["model"], resumed_from=resumed, budget=budget)
    return RunFolder(run_dir).final_model


def _acting_policy(io: PolicyIO, spec: ResidualSpec | None, base=None):
    """Turns the model into the policy that acts on the env's observations, as ``evaluate.py`` will build it."""

    def policy(model):
        acting = TrainedPolicy(model, io) if io.wraps else model
        return ResidualPolicy(acting, base, spec.scale, spec) if spec is not None else acting

    return policy


def _selection(plan: RunPlan):
    """The model-selection callback and the envs it owns: the validation suite with randomize=True, else fixed."""
    env_id, spec, io, s = plan.env_id, plan.spec, plan.io, plan.settings
    # The suite's references are passed at every reset: the training distribution is not the selection's.
    env_kwargs = {**plan.env_kwargs, "reference_distribution": "task"}
    eval_env = gym.make(env_id, **{**env_kwargs, "randomize": False})
    owned = [eval_env]
    base = make_base(spec, eval_env.unwrapped.robot, eval_env.unwrapped.dt) if spec is not None else None
    policy = _acting_policy(io, spec, base) if (spec is not None or io.wraps) else None
    if not env_kwargs.get("randomize"):
        return FixedReferenceEval(eval_env, plan.run_dir, s.eval_freq, policy), owned
    batched = backend_of(env_kwargs).batched
    name = s.validation_suite
    size = s.validation_size if s.validation_size is not None else min(SUITE_SIZES[name], 100 if batched else 20)
    vector_env = None
    if batched:  # every validation reference at once, one batched predict per step
        # randomize=True only preallocates a reference slot per env (every reset passes the suite's
        # references): growing the slots one reset at a time fails in env.core.TableBank.ensure beyond 2 envs.
        vector_env = gym.make_vec(env_id, num_envs=size, vectorization_mode="vector_entry_point",
                                  **{**env_kwargs, "randomize": True})  # fmt: skip
        owned.append(vector_env)
    evaluator = ValidationSuiteEval(eval_env, plan.run_dir, s.eval_freq, size, policy, vector_env, s.selection, name)
    return evaluator, owned


def _vecnormalize_file(resume_from: pathlib.Path) -> pathlib.Path:
    """The return-normalisation statistics saved with the model ``resume_from`` (a checkpoint or a run's model)."""
    # CheckpointCallback's names: ppo_1000_steps.zip beside ppo_vecnormalize_1000_steps.pkl
    if resume_from.parent.name == "checkpoints":
        prefix, steps = resume_from.stem.rsplit("_", 2)[0], checkpoint_steps(resume_from)
        return resume_from.parent / f"{prefix}_vecnormalize_{steps}_steps.pkl"
    return RunFolder(resume_from.parent).vecnormalize


def _normalized(vec_env, hp: dict, resume_from: pathlib.Path | None):
    """``vec_env`` under ``VecNormalize(norm_obs=False, norm_reward=True)`` (statistics of the resumed run if saved)."""
    if resume_from is not None and _vecnormalize_file(resume_from).is_file():
        return VecNormalize.load(str(_vecnormalize_file(resume_from)), vec_env)
    if resume_from is not None:
        print(f"resume: no {_vecnormalize_file(resume_from).name} beside {resume_from}: the return statistics "
              "start again", file=sys.stderr, flush=True)  # fmt: skip
    gamma = float(hp.get("gamma", 0.99))  # an SB3 argument, not a run key: 0.99 is SB3's PPO, SAC and TD3 default
    return VecNormalize(vec_env, norm_obs=False, norm_reward=True, gamma=gamma)


def _learn(plan: RunPlan, progress_bar: bool, built: dict) -> None:
    """Build the envs and the model (into ``built["model"]``), learn, save; Ctrl-C saves, then propagates."""
    algo, env_id, env_kwargs, s, spec, io = plan.algo, plan.env_id, plan.env_kwargs, plan.settings, plan.spec, plan.io
    run_dir, resume_from, n_envs = plan.run_dir, plan.resume_from, plan.n_envs
    reward = RewardSpec.from_config(s.training_reward) if s.training_reward else None
    wrappers = TrainingWrappers(s.reward_scale, spec, io, reward)
    vec_env = make_training_vec_env(env_id, n_envs, plan.seed, env_kwargs, plan.vec, wrappers)
    owned = [vec_env]
    if s.normalize_reward:
        vec_env = owned[0] = _normalized(vec_env, plan.hp, resume_from)
    try:
        evaluator, eval_envs = _selection(plan)
        owned += eval_envs
        model = built["model"] = _make_model(algo, plan.hp, vec_env, plan.seed, run_dir, resume_from, io, spec)
        setattr(model, IO_ATTRIBUTE, io.as_dict())  # saved with every model: evaluate.py builds what it observes
        # And what it was trained on, so that a copy scored elsewhere (another robot, backend, realism) says so.
        setattr(model, TRAINED_ON_ATTRIBUTE, env_conditions(resolved_env_kwargs(env_id, env_kwargs)))
        if spec is not None:  # saved with every checkpoint and model: evaluate.py finds the base there
            setattr(model, RESIDUAL_ATTRIBUTE, spec.as_dict())
            if resume_from is None:
                zero_action_head(model)
        folder = RunFolder(run_dir)
        checkpoint = PrunedCheckpoints(save_freq=max(1, s.checkpoint_freq // n_envs), save_path=folder.checkpoints_path,
                                       name_prefix=algo, keep=s.keep_checkpoints,
                                       save_vecnormalize=s.normalize_reward)  # fmt: skip
        end, why = planned_timesteps(model, plan.budget)
        if why:  # say so before the run, not only in status.json after it
            print(f"timesteps: {plan.budget} rounds up to {end} ({algo.upper()} collects {why})", flush=True)
        interrupted = False
        try:
            callbacks = [TrackingMetrics(), evaluator, checkpoint]
            if s.log_std_max is not None:
                callbacks.insert(0, LogStdCap(s.log_std_max))
            # SB3 counts a resumed model's budget on top of the steps it holds: ask for what is left.
            model.learn(total_timesteps=plan.budget - int(model.num_timesteps), callback=CallbackList(callbacks),
                        progress_bar=progress_bar, reset_num_timesteps=resume_from is None,
                        tb_log_name=algo)  # fmt: skip
        except KeyboardInterrupt:
            interrupted = True
            print("\ninterrupted: saving the model", file=sys.stderr, flush=True)
        save_model(model, folder.final_model)
        if s.normalize_reward:
            vec_env.save(str(folder.vecnormalize))
        if not folder.best_model.exists():
            evaluator.evaluate()  # a run shorter than eval_freq still gets a best model and a curve point
        if interrupted:
            raise KeyboardInterrupt
    finally:
        for env in owned:
            env.close()
