"""The adaptation ablation: students with memory without, with the adaptation target, and given the true arm.

``baselines/adaptation_ablation.py`` runs it. Each run folder (``train.py --algo dagger --frame-stack 2
--command-history 2``, with ``--adaptation-weight W`` or ``--privileged-inputs`` or neither) is scored on the
held-out suites as the realistic track scores its students (the model chosen on validation, ``best_model.zip``;
the test episodes reset with the track's test seeds), and its trunk is read for the episode's hidden parameters
on held-out episodes: the adaptation head's estimate where it has one, a linear probe of the trunk's features
(fitted on other episodes) for every student that reads the observations only.
"""

from __future__ import annotations

import json
import pathlib

import gymnasium as gym
import numpy as np
import torch

from ur3_gym.imitation.adaptation import linear_probe, r2_by_group
from ur3_gym.imitation.learners import LabelCollector
from ur3_gym.imitation.teachers import make_expert
from ur3_gym.leaderboard.tracks import REALISTIC
from ur3_gym.records import RunFolder

__all__ = ["PROBE_SEEDS", "parameter_r2", "policy_spec", "run_name", "score_suite", "variant_of", "variant_runs"]

# The seeds of the probe's episodes: its fit's envs and the held-out envs, apart from training's (env i of a run
# of seed s: s * n_envs + i), validation's (0 .. 99) and the test suite's (the track's test seed + i).
PROBE_SEEDS = (200_000, 300_000)
_PROBE_STEPS = 400  # an episode of the line (the others' are longer: the probe reads their first 400 steps)


def variant_of(config: dict) -> str:
    """A run's arm of the ablation, from its config.yaml: the adaptation weight, the true arm given, or neither."""
    imitation = config["imitation"]
    if imitation.get("privileged_inputs"):
        return "true parameters given"
    weight = float(imitation.get("adaptation_weight", 0.0))
    return f"adaptation target, weight {weight:g}" if weight > 0 else "no adaptation target"


def variant_runs(folder: pathlib.Path) -> list[dict]:
    """The finished runs under ``folder`` (one level of task folders, then the runs), each with its arm and seed."""
    runs = []
    for path in sorted(pathlib.Path(folder).glob("*/*/config.yaml")):
        run = RunFolder(path.parent)
        if not run.status_path.is_file() or run.status.get("state") != "finished":
            continue
        config = run.config
        runs.append({"path": path.parent, "env_id": config["env_id"], "seed": int(config["seed"]),
                     "variant": variant_of(config), "env_kwargs": config["env_kwargs"],
                     "weight": float(config["imitation"].get("adaptation_weight", 0.0))})  # fmt: skip
    return runs


def run_name(run: dict) -> str:
    """A run's name in the results: its task and its folder's name (``ENV/NAME``)."""
    return f"{run['env_id']}/{run['path'].name}"


def policy_spec(run: dict) -> str:
    """The evaluation's spec of a run's chosen model: a student given the truth reads it from its env."""
    model = run["path"] / "best_model.zip"
    if run["variant"] == "true parameters given":
        return f"python:ur3_gym.imitation.adaptation:informed_student:model={model}"
    return f"dagger:{model}"


def score_suite(run: dict, suite: str, out: pathlib.Path, size: int | None = None) -> dict:
    """Score a run's chosen model on a held-out suite of its task (``baselines/evaluate.py``, kinematic backend).

    The validation episodes are reset with seeds 0 .. 99 (the model selection's), the test episodes with the
    realistic track's test seed + i. Returns the median RMS position error [m], its 95 % interval and the success
    rate. ``size``: the suite's first references only (a quick look; default all).
    """
    from ur3_gym.evaluation import main as evaluate

    seed = REALISTIC.test_seed if suite == "test" else 0
    folder = out / run["env_id"] / run["path"].name / suite
    argv = ["--env", run["env_id"], "--sim", "kinematic", "--policy", policy_spec(run), "--suite", suite,
            "--seed", str(seed), "--env-kwargs", "realism=typical", "--out", str(folder), "--overwrite",
            "--no-plots", *(["--suite-size", str(size)] if size else [])]  # fmt: skip
    if not (folder / "summary.json").exists() and evaluate(argv) != 0:
        raise RuntimeError(f"evaluate.py {' '.join(argv)} failed")
    record = json.loads((folder / "summary.json").read_text())["records"][0]
    stats = record["statistics"]["rms_position_error_m"]
    return {"median_m": stats["median"], "median_ci_m": stats["median_ci"], "success_rate": record["success_rate"],
            "references": record["statistics"]["n"]}  # fmt: skip


def _episodes(env_id: str, env_kwargs: dict, seed: int, envs: int) -> tuple[np.ndarray, np.ndarray]:
    """Inputs (2 frames, 2 commands) and hidden parameters of the privileged teacher's own episodes, ``envs``."""
    kwargs = {k: v for k, v in env_kwargs.items() if k != "randomize"}
    venv = gym.make_vec(env_id, num_envs=envs, vectorization_mode="vector_entry_point",
                        autoreset_mode="SameStep", randomize=True, **kwargs)  # fmt: skip
    try:
        collector = LabelCollector(venv, make_expert("privileged-clik:horizon=2", venv), frame_stack=2,
                                   command_history=2, seed=seed, parameters="target")  # fmt: skip
        X, _, _ = collector.collect(_PROBE_STEPS)
        return X, collector.hidden
    finally:
        venv.close()


def _trunk(model, X: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The trunk's features of ``X`` and the adaptation head's estimate (None without a head)."""
    with torch.no_grad():
        x = torch.as_tensor(X)
        latent = torch.cat([model.trunk(x[i : i + 65536]) for i in range(0, len(x), 65536)])
        head = getattr(model.policy, "hidden_head", None)
        return latent.numpy(), None if head is None else head(latent).numpy()


def parameter_r2(runs: list[dict], envs: int = 256) -> dict[str, dict]:
    """R² per parameter group on held-out episodes of each run that reads the observations only.

    ``{run_name(run): {"head": r2 or None, "probe": r2}}``: the adaptation head's estimate (None without one) and a
    ridge probe of the trunk's last hidden layer fitted on as many other episodes (``PROBE_SEEDS``; its penalty
    chosen on held-out episodes of those), each
    ``ur3_gym.imitation.adaptation.r2_by_group`` over every step of ``envs`` held-out episodes.
    """
    from ur3_gym.policies.students import DAgger

    data: dict = {}
    out = {}
    for run in runs:
        if run["variant"] == "true parameters given":
            continue
        key = (run["env_id"], json.dumps(run["env_kwargs"], sort_keys=True))
        if key not in data:
            data[key] = [_episodes(run["env_id"], run["env_kwargs"], s, envs) for s in PROBE_SEEDS]
        (X_fit, H_fit), (X_test, H_test) = data[key]
        model = DAgger.load(str(run["path"] / "best_model.zip"), device="cpu")
        F_fit, _ = _trunk(model, X_fit)
        F_test, estimate = _trunk(model, X_test)
        out[run_name(run)] = {
            "head": None if estimate is None else r2_by_group(estimate, H_test),
            "probe": r2_by_group(linear_probe((F_fit, H_fit), F_test, np.arange(len(F_fit)) % envs), H_test),
        }
    return out
