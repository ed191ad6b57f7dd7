"""Training sweeps as Ray Tune trials: the grid algo x task x backend x residual x seed, one run folder per trial.

The design behind it: ``docs/design.md``, section ``ur3_gym.training.sweep``.
"""

from __future__ import annotations

import ctypes
import itertools
import json
import os
import pathlib
import re
import signal
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass

from ur3_gym.names import check_env_id, check_env_kwargs
from ur3_gym.policies.algorithms import check_algorithm
from ur3_gym.policies.residual import ResidualSpec
from ur3_gym.records import RunFolder
from ur3_gym.sim import backend
from ur3_gym.threads import TORCH_THREADS_VARIABLE

__all__ = ["SweepGrid", "Trial", "grid", "run_trial", "sweep", "trial_summary"]

_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", TORCH_THREADS_VARIABLE)


@dataclass(frozen=True)
class Trial:
    """One training run of a sweep.

    Attributes:
        algo: SB3 algorithm.
        env_id: Env id.
        sim: Backend.
        residual: Base controller spec of a residual agent, or None for a pure agent.
        residual_scale: Factor of the residual agent's action.
        seed: Seed.
        out: Run folder (absolute: Ray runs trials in folders of its own).
        timesteps: Budget, or None for the config's.
        config: Hyperparameter YAML (absolute).
        env_kwargs: Further ``gym.make`` arguments (e.g. ``randomize=True``).
        variant: A named override set of the config (``TrainConfig(variant=...)``), or None.
    """

    algo: str
    env_id: str
    sim: str
    residual: str | None
    residual_scale: float
    seed: int
    out: str
    timesteps: int | None
    config: str
    env_kwargs: dict
    variant: str | None = None

    @property
    def name(self) -> str:
        """The run folder's name."""
        return pathlib.Path(self.out).name


def _residual_slug(residual: str | None, scale: float) -> str:
    if residual is None:
        return "pure"
    return "res-" + re.sub(r"[^A-Za-z0-9.]+", "-", residual).strip("-") + f"-x{scale:g}"


@dataclass(frozen=True)
class SweepGrid:
    """A sweep's axes (algorithm x task x backend x residual x seed) and the settings every trial shares.

    Attributes:
        algos: Algorithms.
        env_ids: Env ids.
        sims: Backends.
        residuals: Base specs; None (or "none") for pure agents.
        seeds: Seeds.
        timesteps: Budget per run; None for the config's.
        config: Hyperparameter YAML; None for the default.
        env_kwargs: Further ``gym.make`` arguments of every run.
        residual_scale: Factor of the residual agents' action.
        variant: A named override set of the config's entries (``variants``) for every trial; its name is part
            of the run folders' names (``..._vNAME_sSEED``).
    """

    algos: Sequence[str]
    env_ids: Sequence[str]
    sims: Sequence[str]
    residuals: Sequence[str | None] = (None,)
    seeds: Sequence[int] = (0,)
    timesteps: int | None = None
    config: str | None = None
    env_kwargs: dict | None = None
    residual_scale: float = 0.1
    variant: str | None = None


def grid(axes: SweepGrid, out) -> list[Trial]:
    """Every combination of the grid, checked before anything runs.

    Args:
        axes: The grid's axes and shared settings.
        out: Sweep folder; trial runs go to ``OUT/NAME``.

    Returns:
        The trials, in grid order.

    Raises:
        ValueError: Unknown algorithm, env id, backend, env kwarg, residual spec or variant; a repeated trial.
    """
    from ur3_gym.training.config import load_config
    from ur3_gym.training.run import DEFAULT_CONFIG

    algos, env_ids, sims, seeds, variant = axes.algos, axes.env_ids, axes.sims, axes.seeds, axes.variant
    residual_scale, timesteps = axes.residual_scale, axes.timesteps
    env_kwargs = dict(axes.env_kwargs or {})
    if "sim" in env_kwargs:
        raise ValueError("--env-kwargs sim=...: give the backends with --sim")
    for algo in algos:
        check_algorithm(algo)
    for env_id in env_ids:
        check_env_id(env_id)
    check_env_kwargs(list(env_ids), env_kwargs)
    for sim in sims:
        backend(sim)  # a registered backend, or the error that lists them
    bases = [None if r in (None, "none") else r for r in axes.residuals]
    for base in filter(None, bases):
        ResidualSpec(base, residual_scale)
    root = pathlib.Path(out).resolve()
    config = str(pathlib.Path(axes.config or DEFAULT_CONFIG).resolve())
    if variant is not None:  # every entry has it, before anything runs
        for algo, env_id, sim in itertools.product(algos, env_ids, sims):
            load_config(config, env_id, algo, "native" if backend(sim).vector_mode == "native" else None, variant)
    tag = "" if variant is None else "_v" + re.sub(r"[^A-Za-z0-9.-]+", "-", variant)
    trials = []
    for algo, env_id, sim, base, seed in itertools.product(algos, env_ids, sims, bases, seeds):
        name = f"{algo}_{env_id}_{sim}_{_residual_slug(base, residual_scale)}{tag}_s{seed}"
        trials.append(Trial(algo, env_id, sim, base, float(residual_scale), int(seed), str(root / name), timesteps,
                            config, env_kwargs, variant))  # fmt: skip
    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        raise ValueError("sweep: the grid repeats a trial (a value given twice)")
    return trials


def _finished(run: pathlib.Path) -> bool:
    try:
        return RunFolder(run).status.get("state") == "finished"
    except (OSError, ValueError):  # no status.json yet, or one being written
        return False


def trial_summary(trial: Trial) -> dict:
    """The trial's run folder, state and best model-selection figures of its curve.

    ``best_selection_rms_position_error_m``: the lowest median RMS position error; ``best_selection_score``: the
    lowest selection score (the median, or the mean / hard mean a run selects on; the median for curves written
    before the score column).
    """
    run = RunFolder(trial.out)
    state = "missing"
    if run.status_path.is_file():
        state = run.status.get("state", "unknown")
    best = score = None
    if run.curve_path.is_file():
        rows = run.read_curve()
        best = min((float(r["rms_position_error_m"]) for r in rows), default=None)
        score = min((float(r.get("score") or r["rms_position_error_m"]) for r in rows), default=None)
    return {**asdict(trial), "name": trial.name, "state": state, "best_selection_rms_position_error_m": best,
            "best_selection_score": score}  # fmt: skip


def _write_summary(path: pathlib.Path, address: str | None, summaries: list[dict]) -> None:
    """``sweep.json``: these trials' summaries, after those of earlier sweeps into the folder that they do not redo."""
    names = {s["name"] for s in summaries}
    earlier = json.loads(path.read_text())["trials"] if path.is_file() else []
    trials = [s for s in earlier if s["name"] not in names] + summaries
    path.write_text(json.dumps({"ray_address": address, "trials": trials}, indent=2) + "\n")


def _die_with_parent(parent: int) -> None:
    """Linux: SIGINT (train saves, marks the run interrupted, exits) when the Ray worker ``parent`` dies."""
    if not sys.platform.startswith("linux"):
        return
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # Ray's threads block it; the mask is inherited
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGINT) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG)")
    if os.getppid() != parent:  # the worker died before the signal was armed
        raise SystemExit(f"sweep trial: its Ray worker (pid {parent}) is gone")


def _train_trial(trial: dict, parent: int) -> None:
    """One trial's training run (in a child process of the Ray worker ``parent``: see ``run_trial``)."""
    _die_with_parent(parent)
    from ur3_gym.training.run import TrainConfig, train

    trial = Trial(**trial)
    run = pathlib.Path(trial.out)
    train(TrainConfig(trial.algo, trial.env_id, run, timesteps=trial.timesteps, seed=trial.seed,
                      env_kwargs={"sim": trial.sim, **trial.env_kwargs}, config=trial.config, progress_bar=False,
                      overwrite=run.exists(), residual=trial.residual, residual_scale=trial.residual_scale,
                      variant=trial.variant, command=f"sweep trial {trial.name}"))  # fmt: skip


def run_trial(config: dict) -> None:
    """The Ray Tune trainable: one training run (``config["trial"]``, a ``Trial`` as a dict); reports its summary.

    ``config["threads"]`` (default 1) sets the run's torch threads. The run goes into a child process: in the
    Ray worker itself, training shares the interpreter with Ray's threads, whose main thread then burns a core
    of its own while it waits (two trials on two cores ran at 55 % of the speed of one plain process each).
    A finished run is skipped; an unfinished one is replaced.

    Raises:
        RuntimeError: The training process failed (its run folder's ``status.json`` says why, or the worker's
            log when it failed before the run started).
    """
    import multiprocessing

    trial = Trial(**config["trial"])
    # Torch threads = the cores Ray reserved for the trial (not every core of the node).
    os.environ[TORCH_THREADS_VARIABLE] = str(config.get("threads", 1))
    if not _finished(pathlib.Path(trial.out)):
        child = multiprocessing.get_context("spawn").Process(target=_train_trial, args=(asdict(trial), os.getpid()))
        child.start()
        child.join()
        if child.exitcode != 0:
            raise RuntimeError(f"trial {trial.name}: training exited with status {child.exitcode} (the run folder's "
                               "status.json, or the Ray worker's log if the run never started, says why)")
    summary = trial_summary(trial)
    score = summary["best_selection_score"]
    from ray import tune

    tune.report({"finished": summary["state"] == "finished", **({} if score is None else {"rms": score})})


def _ray():
    try:
        import ray
        from ray import tune
    except ImportError as err:
        raise ImportError('sweeps need Ray Tune: pip install "ur3-gym[sweep]"') from err
    return ray, tune


def sweep(trials: list[Trial], out, cpus_per_trial: float = 1.0, num_cpus: int | None = None) -> list[dict]:
    """Run ``trials`` as Ray Tune trials; write ``OUT/sweep.json``; return each trial's summary.

    Args:
        trials: From ``grid``.
        out: Sweep folder (Ray Tune's own records go to ``OUT/_ray``).
        cpus_per_trial: Cores reserved per trial (Ray runs as many trials at once as the cores allow).
        num_cpus: Cores of the local Ray instance (default all); ignored on a cluster (``RAY_ADDRESS``).

    Returns:
        ``trial_summary`` of every trial, in grid order.

    Raises:
        ImportError: Ray Tune is not installed.
        RuntimeError: Some trials failed (their run folders say why); the summary is written first.
    """
    ray, tune = _ray()
    root = pathlib.Path(out).resolve()
    root.mkdir(parents=True, exist_ok=True)
    address = os.environ.get("RAY_ADDRESS")
    threads = max(1, int(cpus_per_trial))
    # Every thread pool of a trial (OpenMP under torch, BLAS under numpy) sized to its cores: left at their
    # defaults, each trial spins a thread per core of the node and two trials on two cores run at half speed.
    runtime_env = {"env_vars": {name: str(threads) for name in _THREAD_VARIABLES}}
    if not ray.is_initialized():
        if address:
            ray.init(address=address, runtime_env=runtime_env)
        else:  # local: no dashboard, quiet; a sweep is an ordinary process on this machine
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False, runtime_env=runtime_env)
    tuner = tune.Tuner(
        tune.with_resources(run_trial, {"cpu": cpus_per_trial}),
        param_space={"trial": tune.grid_search([asdict(t) for t in trials]), "threads": threads},
        run_config=tune.RunConfig(name="sweep", storage_path=str(root / "_ray"), verbose=0),
    )
    results = tuner.fit()
    summaries = [trial_summary(t) for t in trials]
    _write_summary(root / "sweep.json", address, summaries)
    failed = [s["name"] for s in summaries if s["state"] != "finished"]
    if results.errors or failed:
        raise RuntimeError(f"sweep: {len(failed)} of {len(trials)} trial(s) did not finish: {failed[:5]}")
    return summaries
