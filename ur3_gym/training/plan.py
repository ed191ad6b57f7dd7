"""What a training run will do, planned before any folder is touched: ``TrainConfig`` in, ``RunPlan`` out.

A new run's plan comes from its config and the hyperparameter file (``fresh_plan``); a resumed run's from its
run folder's ``config.yaml``, every setting given beside ``resume`` checked against it (``resume_plan``).
``ur3_gym.training.run.train`` then carries the plan out.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3
import torch

import ur3_gym
from ur3_gym.names import check_env_id, check_env_kwargs, resolved_env_kwargs
from ur3_gym.policies.algorithms import (
    check_algorithm,
    read_model_data,
    saved_algorithm,
    saved_attribute,
    saved_residual,
)
from ur3_gym.policies.io import IO_ATTRIBUTE, PolicyIO
from ur3_gym.policies.residual import ResidualSpec, make_base
from ur3_gym.records import RunFolder
from ur3_gym.sim import backend_of
from ur3_gym.training.config import RunSettings, apply_overrides, load_config
from ur3_gym.training.vec import check_vec, default_vec

__all__ = [
    "DEFAULT_CONFIG",
    "DEFAULT_RESIDUAL_SCALE",
    "DEFAULT_SEED",
    "RunPlan",
    "TrainConfig",
    "draw_seed",
    "fresh_plan",
    "latest_checkpoint",
    "read_run_config",
    "resume_plan",
    "run_budget",
    "run_folder_for_resume",
    "saved_timesteps",
]

DEFAULT_CONFIG = pathlib.Path(__file__).resolve().parent.parent / "configs" / "hyperparams.yaml"
# A new run's seed and a residual agent's scale when the config leaves them out (None there: on resume, the run's).
DEFAULT_SEED = 0
DEFAULT_RESIDUAL_SCALE = 0.1
# What config.yaml must hold for --resume to continue the run as it was configured.
_RUN_SETTINGS = ("algo", "env_id", "env_kwargs", "seed", "timesteps", "n_envs", "hyperparameters")


@dataclass(frozen=True)
class TrainConfig:
    """A training run's settings as one object: what ``train(config)`` runs, built by ``train.py`` from its flags.

    Every field is checked where the run is planned, before any folder is touched (a new run's settings against
    SB3's signatures, a resumed run's against its ``config.yaml``). A resumed run continues as it was configured:
    its env, env kwargs, seed, vectorisation, number of envs, hyperparameters and residual are read from its
    ``config.yaml``, and every field given besides ``resume`` (not None) must agree with them.

    Attributes:
        algo: "ppo", "sac" or "td3" (required for a new run).
        env_id: Registered environment id (required for a new run).
        out: Run folder: new or empty, or an earlier run folder to replace (``overwrite``). On resume: the
            run folder (default).
        timesteps: Steps to train (>= 1): a new run's budget, default the config's ``n_timesteps``; on resume,
            steps beyond the model's, default what is left of the run's budget. SB3 stops at the end of a
            collection: the step count it rounds up to is printed when it differs (``run.planned_timesteps``).
        seed: Seed of the model, the environments and the evaluation (None: ``DEFAULT_SEED``, 0, for a new run);
            negative draws one (printed).
        n_envs: Parallel environments (>= 1); default the config's ``n_envs`` (``RunSettings.n_envs``).
        env_kwargs: ``gym.make`` keyword arguments for training and evaluation.
        config: Hyperparameter YAML (default ``DEFAULT_CONFIG``). Its run keys (``config.RunSettings``) include
            ``checkpoint_freq`` and ``keep_checkpoints`` (older checkpoints are deleted; ``best_model.zip`` and
            ``final_model.zip`` are always kept).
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
        residual_scale: Factor of the agent's action in a residual agent (> 0; None: ``DEFAULT_RESIDUAL_SCALE``,
            0.1).
        variant: A named override set of the config entry (``variants``; ``config.load_config``).
        overrides: Hyperparameters over the config's (``train.py --hp``; ``config.parse_overrides``). On
            resume, ``variant`` and ``overrides`` must be the run's (config.yaml keeps both).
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


@dataclass(frozen=True)
class RunPlan:
    """A run resolved from its ``TrainConfig``: every setting ``train`` needs, each checked.

    Attributes:
        algo: The algorithm.
        env_id: The task.
        env_kwargs: ``gym.make``'s arguments (the config's ``preview_steps`` in them).
        seed: The seed (drawn already where the config asked for a negative one).
        n_envs: Parallel environments.
        vec: How the environments are vectorised.
        hp: The hyperparameters, as ``config.yaml`` stores them: SB3's arguments and the run keys.
        settings: The run keys of ``hp``, typed.
        spec: The residual's base and scale, or None for a pure agent.
        io: What the model observes and outputs.
        run_dir: The run folder.
        budget: The step count to stop at.
        resume_from: The model a resumed run continues from; None for a new run.
        start: The step count the run starts at (the model's on resume).
        variant: The config's variant, or None.
        overrides: The hyperparameters over the config's, or None.
    """

    algo: str
    env_id: str
    env_kwargs: dict
    seed: int
    n_envs: int
    vec: str
    hp: dict
    settings: RunSettings
    spec: ResidualSpec | None
    io: PolicyIO
    run_dir: pathlib.Path
    budget: int
    resume_from: pathlib.Path | None = None
    start: int = 0
    variant: str | None = None
    overrides: dict | None = None

    def resolved(self) -> dict:
        """The ``config.yaml`` of a new run: everything ``--resume`` needs to continue it as configured."""
        return {
            "algo": self.algo,
            "env_id": self.env_id,
            "env_kwargs": {k: list(v) if isinstance(v, tuple) else v for k, v in self.env_kwargs.items()},
            "seed": self.seed,
            "timesteps": self.budget,
            "n_envs": self.n_envs,
            "vec": self.vec,
            "hyperparameters": self.hp,
            "residual": self.spec.as_dict() if self.spec else None,
            "variant": self.variant,
            "overrides": self.overrides,
            "policy_io": self.io.as_dict(),
            "model_selection": "validation" if self.env_kwargs.get("randomize") else "fixed",
            "versions": {
                "ur3_gym": ur3_gym.__version__,
                "stable_baselines3": sb3.__version__,
                "gymnasium": gym.__version__,
                "torch": str(torch.__version__),
                "torch_threads": torch.get_num_threads(),
            },
        }


def draw_seed() -> int:
    """A fresh seed in [0, 2**31) from the OS entropy."""
    return int(np.random.SeedSequence().generate_state(1)[0] % (2**31))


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
    folder = RunFolder(path)
    checkpoints, final = folder.checkpoints, folder.final_model
    if final.is_file() and (not checkpoints or saved_timesteps(final) > saved_timesteps(checkpoints[-1])):
        return final
    if not checkpoints:
        raise ValueError(f"--resume: no checkpoint in {path} (expected checkpoints/*_steps.zip or final_model.zip)")
    return checkpoints[-1]


def run_folder_for_resume(resume: str | pathlib.Path) -> pathlib.Path:
    """The run folder that ``resume`` (a run folder, or a model file in one) belongs to."""
    path = pathlib.Path(resume)
    return path if path.is_dir() else RunFolder.of_model(path).path


def run_budget(run_dir: str | pathlib.Path, cfg: dict | None = None) -> int:
    """The total step budget of the run in ``run_dir`` (``RunFolder.budget``); ``cfg``: its config if read already.

    A resume with ``--timesteps N`` extends the budget in ``status.json``; ``config.yaml`` keeps the budget the run
    started with.
    """
    folder = RunFolder(run_dir)
    if cfg is None:
        return folder.budget
    budget = folder.status_budget
    return int(cfg["timesteps"]) if budget is None else budget


def read_run_config(run_dir: str | pathlib.Path) -> dict:
    """The settings of the RL run in ``run_dir`` that ``--resume`` continues: its ``config.yaml`` (``RunFolder``).

    Raises:
        ValueError: No config.yaml (not a train.py run folder), one that does not parse, or one without the settings
            of an RL run (a student's run is not resumed).
    """
    folder = RunFolder(run_dir)
    try:
        cfg = folder.config
    except ValueError as err:
        raise ValueError(f"--resume: {err}; --resume continues a run as it was configured, from its run folder or "
                         "a checkpoint in it") from None  # fmt: skip
    missing = [key for key in _RUN_SETTINGS if key not in cfg]
    if missing:
        raise ValueError(f"--resume: {folder.config_path} lacks {missing}: not the config of a train.py run")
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


def _check_given(c: TrainConfig, cfg: dict, run_dir: pathlib.Path) -> None:
    """Refuse every setting given beside ``resume`` (None: not given) that is not the run's, naming its flag."""
    for key, flag, name in (("algo", "--algo", "algorithm"), ("env_id", "--env", "env"), ("seed", "--seed", "seed"),
                            ("n_envs", "--n-envs", "n_envs"), ("vec", "--vec", "vec")):  # fmt: skip
        if getattr(c, key) is not None and getattr(c, key) != cfg.get(key):
            raise _differs(flag, getattr(c, key), run_dir, f"{name} {cfg.get(key)}")
    if c.env_kwargs is not None:
        _check_env_kwargs_agree(dict(c.env_kwargs), cfg["env_id"], cfg, run_dir)
    run_spec = ResidualSpec.from_dict(cfg["residual"]) if cfg.get("residual") else None
    scale = c.residual_scale
    if c.residual is not None:
        default = run_spec.scale if run_spec else DEFAULT_RESIDUAL_SCALE
        asked = ResidualSpec(c.residual, scale if scale is not None else default)
        if asked != run_spec:
            what = f"residual {run_spec.base} x{run_spec.scale}" if run_spec else "no residual"
            raise _differs("--residual", c.residual, run_dir, what)
    elif scale is not None and (run_spec is None or scale != run_spec.scale):
        what = f"residual scale {run_spec.scale}" if run_spec else "no residual"
        raise _differs("--residual-scale", scale, run_dir, what)
    if c.config is not None:
        _check_config_agrees(c.config, cfg, run_dir)
    if c.variant is not None and c.variant != cfg.get("variant"):
        raise _differs("--variant", c.variant, run_dir, f"variant {cfg.get('variant')}")
    if c.overrides and c.overrides != cfg.get("overrides"):
        raise _differs("--hp", c.overrides, run_dir, f"overrides {cfg.get('overrides')}")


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



def resume_plan(c: TrainConfig) -> RunPlan:
    """The plan of a resumed run (``c.resume``): the run's own settings (config.yaml), every given one checked.

    ``c.out``, if given, must be the run folder; ``c.timesteps`` are steps beyond the model's (None: what is left
    of the run's budget).

    Raises:
        ValueError: A setting that would change the run, or nothing left to train.
    """
    resume = c.resume
    if not pathlib.Path(resume).exists():
        raise ValueError(f"--resume {str(resume)!r}: no such run folder or checkpoint")
    run_dir = run_folder_for_resume(resume)
    cfg = read_run_config(run_dir)
    if c.overwrite:
        raise ValueError(f"--overwrite: not with --resume (it would delete the run in {run_dir} being resumed)")
    if c.out is not None and pathlib.Path(c.out).resolve() != run_dir.resolve():
        raise ValueError(
            f"--out {str(c.out)!r}: --resume continues the run in its own folder {run_dir}; leave --out out (to "
            "branch a run, copy its folder and resume the copy)"
        )
    _check_given(c, cfg, run_dir)
    resume_from, start = _resume_source(resume, cfg, run_dir)
    # --timesteps N trains N steps in every case: a new run's budget, or N more steps of a resumed one. Without
    # it, the run's budget: status.json's (which earlier resumes may have extended), else config.yaml's.
    budget = start + int(c.timesteps) if c.timesteps is not None else run_budget(run_dir, cfg)
    if budget <= start:
        raise ValueError(
            f"--resume {str(resume)!r}: the run is at its budget ({start} of {budget} steps); pass --timesteps N "
            "to train N more steps"
        )
    # config.yaml holds tuples (render_size) as lists; gym.make gets them back as the CLI parses them.
    env_kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in (cfg["env_kwargs"] or {}).items()}
    vec = cfg.get("vec") or default_vec(env_kwargs, int(cfg["n_envs"]))  # runs from before --vec: the old default
    spec = ResidualSpec.from_dict(cfg["residual"]) if cfg.get("residual") else None
    hp = cfg["hyperparameters"]
    settings = RunSettings.from_hyperparameters(hp, f"{RunFolder(run_dir).config_path}: hyperparameters")
    io = _resolve_io(cfg["env_id"], env_kwargs, settings, resume_from)
    return RunPlan(cfg["algo"], cfg["env_id"], env_kwargs, int(cfg["seed"]), int(cfg["n_envs"]), vec, hp, settings,
                   spec, io, run_dir, budget, resume_from, start, cfg.get("variant"), cfg.get("overrides"))  # fmt: skip


def _with_preview_steps(env_kwargs: dict, asked: int | None) -> dict:
    """``env_kwargs`` with the config's ``preview_steps`` (the env option); ValueError when both give another."""
    if asked is None:  # the config does not set it
        return env_kwargs
    if "preview_steps" in env_kwargs and int(env_kwargs["preview_steps"]) != asked:
        given = env_kwargs["preview_steps"]
        raise ValueError(f"preview_steps: the config says {asked}, --env-kwargs preview_steps={given}")
    return {**env_kwargs, "preview_steps": asked} if asked or "preview_steps" in env_kwargs else env_kwargs


def _resolve_io(env_id: str, env_kwargs: dict, s: RunSettings, resume_from: pathlib.Path | None) -> PolicyIO:
    """What the model observes and outputs (``PolicyIO``); on resume it must be what the model was trained with."""
    resolved = resolved_env_kwargs(env_id, env_kwargs)
    io = PolicyIO(int(resolved.get("preview_steps", 0)), s.features, s.action_scale,
                  1.0 / float(resolved["control_freq"]), s.history, s.command_history)  # fmt: skip
    if resume_from is not None:
        data = saved_attribute(resume_from, IO_ATTRIBUTE)
        saved = PolicyIO.from_dict(data) if data is not None else PolicyIO(control_period=io.control_period)
        if saved != io:
            raise ValueError(f"--resume: {resume_from} was trained with {saved.as_dict()}, its run's config gives "
                             f"{io.as_dict()} (what the model observes and outputs)")  # fmt: skip
    return io


def fresh_plan(c: TrainConfig) -> RunPlan:
    """The plan of a new run: the config's settings and the hyperparameter file's (its variant, the overrides).

    Raises:
        ValueError: A bad algorithm, env id or kwarg, hyperparameter, budget, vectorisation or residual.
    """
    algo, env_id, vec = c.algo, c.env_id, c.vec
    if algo is None or env_id is None or c.out is None:
        raise ValueError("train: a new run needs algo, env_id and out (only a resumed run reads them from its folder)")
    check_algorithm(algo)
    check_env_id(env_id)
    env_kwargs = dict(c.env_kwargs or {})
    check_env_kwargs(env_id, env_kwargs)
    seed = DEFAULT_SEED if c.seed is None else int(c.seed)
    if seed < 0:
        seed = draw_seed()
        print(f"seed: drew {seed}", flush=True)
    check_vec(vec, env_kwargs)
    if vec is None and backend_of(env_kwargs).vector_mode == "native":
        vec = "native"
    hp = apply_overrides(load_config(DEFAULT_CONFIG if c.config is None else c.config, env_id, algo, vec, c.variant),
                         c.overrides, algo)  # fmt: skip
    s = RunSettings.from_hyperparameters(hp)
    env_kwargs = _with_preview_steps(env_kwargs, s.preview_steps)
    check_env_kwargs(env_id, env_kwargs)
    if s.log_std_max is not None and algo != "ppo":
        raise ValueError(f"log_std_max: a cap on PPO's state-independent std; {algo.upper()} has none")
    budget = int(c.timesteps if c.timesteps is not None else s.n_timesteps)
    n_envs = int(c.n_envs if c.n_envs is not None else s.n_envs)
    for name, value in (("timesteps", budget), ("n_envs", n_envs)):
        if value < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {value}")
    # residual_scale without residual is ignored here (sweeps pass one for every trial); the CLI refuses it.
    spec = None
    if c.residual:
        scale = DEFAULT_RESIDUAL_SCALE if c.residual_scale is None else c.residual_scale
        spec = ResidualSpec(c.residual, scale, s.residual_gate, s.residual_gate_floor)
        # The base is built once here so that a bad or stateful one is refused before the run folder exists.
        resolved = resolved_env_kwargs(env_id, env_kwargs)  # the env's defaults where the config sets none
        make_base(spec, resolved["robot"], 1.0 / float(resolved["control_freq"]))
    return RunPlan(algo, env_id, env_kwargs, seed, n_envs, vec or default_vec(env_kwargs, n_envs), hp, s, spec,
                   _resolve_io(env_id, env_kwargs, s, None), pathlib.Path(c.out), budget, variant=c.variant,
                   overrides=c.overrides or None)  # fmt: skip
