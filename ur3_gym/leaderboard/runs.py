"""The finished runs the leaderboard scores: their records, agent kinds and tracks, read from their run folders.

RL agents come from ``train.py`` / ``sweep.py``, students from ``train.py --algo bc|dagger``; every finished run
with a ``best_model.zip`` chosen on the validation suite is a learned agent. Runs are grouped into agent kinds
(algorithm and residual base, or student and expert); a run's track is its realism
(``ur3_gym.leaderboard.tracks``). ``read_run_config`` is the one place a run's ``config.yaml`` is read.
"""

from __future__ import annotations

import pathlib
import sys

from ur3_gym.leaderboard.tracks import MAIN_SIM, track_of_realism
from ur3_gym.names import portable_path
from ur3_gym.records import RunFolder

__all__ = ["ACCURACY_M", "agent_kind", "agent_spec", "finished_runs", "model_file", "plot_labels",
           "read_run_config", "residual_base", "selection_score", "short_kind", "student_kind",
           "track_of"]  # fmt: skip

# The time-to-accuracy goal's accuracy: a run's wall-clock to its first validation median at or below it.
ACCURACY_M = 1e-3


def read_run_config(run: pathlib.Path) -> dict:
    """A run folder's ``config.yaml`` (what ``train.py`` recorded of the run) as a dict (``RunFolder.config``)."""
    return RunFolder(run).config


def agent_kind(cfg: dict) -> str:
    """``ppo pure`` or ``ppo residual on BASE xSCALE``: what a run trained, from its ``config.yaml``.

    Agents trained on PyBullet get `` (pybullet-trained)``: they are another kind than the kinematic ones.
    """
    residual = cfg.get("residual")
    if residual:
        kind = f"{cfg['algo']} residual on {residual['base']} x{residual['scale']:g}"
        if residual.get("gate") is not None:  # the singularity gate (policies.residual.gate_factors)
            kind += f", gate {residual['gate']:g}"
    else:
        kind = f"{cfg['algo']} pure"
    sim = cfg["env_kwargs"].get("sim", "pybullet")
    return kind if sim == MAIN_SIM else f"{kind} ({sim}-trained)"


def short_kind(kind: str) -> str:
    """An agent kind without the base's arguments (``ppo residual on clik-adaptive-dls x0.1``), for tables."""
    if " on " not in kind:
        return kind
    head, base = kind.split(" on ", 1)
    spec, _, scale = base.partition(" ")
    return f"{head} on {spec.split(':')[0]} {scale}"


def residual_base(kind: str) -> str | None:
    """The base controller's spec of a residual kind (``ppo residual on SPEC xSCALE``), else None."""
    if " residual on " not in kind:
        return None
    return kind.split(" residual on ", 1)[1].split(", gate ", 1)[0].rsplit(" x", 1)[0]


def student_kind(cfg: dict) -> str:
    """``dagger of privileged-clik:horizon=1`` (``, 4 frames``, ``, 2 commands``): what an imitation run trained."""
    source = cfg.get("expert") or f"dataset {cfg.get('dataset')}"
    frames = cfg["imitation"]["frame_stack"]
    commands = cfg["imitation"].get("command_history", 0)
    return (f"{cfg['algo']} of {source}" + (f", {frames} frames" if frames > 1 else "")
            + (f", {commands} commands" if commands else ""))  # fmt: skip


def track_of(cfg: dict) -> str:
    """The track of a run from its ``config.yaml``: its realism's (``tracks.track_of_realism``)."""
    return track_of_realism(cfg["env_kwargs"].get("realism"))


def finished_runs(*sweeps: pathlib.Path) -> list[dict]:
    """The finished runs with a best model in the sweep folders: RL agents and imitation students.

    Each with its config, kind, track, validation choice and wall time. A run's best model is the first
    evaluation of the lowest selection score (its curve's ``score``: the validation median, or the mean for
    ``selection: mean``; the median where an older curve has no score).
    """
    runs = []
    for sweep in sweeps:
        for status_file in sorted(pathlib.Path(sweep).glob(f"*/{RunFolder.STATUS}")):
            run = _finished_run(RunFolder(status_file.parent))
            if run is not None:
                runs.append(run)
    return runs


def _finished_run(folder: RunFolder) -> dict | None:
    run = folder.path
    status = folder.status
    if status.get("state") != "finished" or not folder.best_model.is_file():
        print(f"skipping {run.name}: {status.get('state')}", file=sys.stderr)
        return None
    cfg = folder.config
    if cfg.get("model_selection") != "validation":  # trained on the fixed reference: not this protocol's agent
        print(f"skipping {run.name}: model selection {cfg.get('model_selection')!r}, not 'validation'",
              file=sys.stderr)  # fmt: skip
        return None
    curve = folder.read_curve()
    key = "score" if "score" in curve[0] else "rms_position_error_m"
    # The first row of the lowest score, as the selection callback kept it (strictly lower replaces).
    best = min(curve, key=lambda r: float(r[key]))
    # Wall-clock from the start to the first validation median <= ACCURACY_M (None: never).
    reached = next((r for r in curve if float(r["rms_position_error_m"]) <= ACCURACY_M and r.get("wall_s")), None)
    student = "imitation" in cfg
    return {
        "run": run.name, "path": portable_path(run), "env_id": cfg["env_id"], "algo": cfg["algo"],
        "kind": student_kind(cfg) if student else agent_kind(cfg), "student": student, "track": track_of(cfg),
        "seed": cfg["seed"], "expert": cfg.get("expert"), "variant": cfg.get("variant"),
        "timesteps": status["timesteps"], "wall_time_s": status["wall_time_s"],
        "validation_median_rms_position_error_m": float(best["rms_position_error_m"]),
        "validation_score": float(best[key]),
        "selection": (cfg.get("hyperparameters") or {}).get("selection", "median") if key == "score" else "median",
        "selected_at_timesteps": int(best["timesteps"]),
        "validation_suite": (cfg.get("imitation") or cfg.get("hyperparameters") or {}).get("validation_suite",
                                                                                            "validation"),
        "wall_s_to_1mm": None if reached is None else float(reached["wall_s"]),
    }  # fmt: skip


def selection_score(run: dict) -> float:
    """The score a kind's seeds are chosen on: the validation score of its selection (the median, or the mean).

    One rule for the chosen row (``scoring.agent_rows``), the shipped file (``shipping.copy_models``) and what it
    is read back as (``shipping.shipped_runs``); a run stored before the score was recorded is chosen on its
    validation median.
    """
    return run.get("validation_score", run["validation_median_rms_position_error_m"])


def model_file(run: dict) -> pathlib.Path:
    """The model a run's agent is scored with: its shipped copy (``shipping.shipped_runs``) or its best model."""
    return pathlib.Path(run["model"]) if "model" in run else pathlib.Path(run["path"]) / "best_model.zip"


def agent_spec(run: dict) -> str:
    """The policy spec a run's agent is scored with: its algorithm and its model file (``model_file``)."""
    return f"{run['algo']}:{model_file(run)}"


def plot_labels(runs: list[dict]) -> dict[str, str]:
    """How the plots name a task's agents: algorithm, kind and seed (``PPO residual s1``), not the run's path.

    Where two runs would share a name (residual agents on two bases, a PyBullet-trained kind beside a kinematic
    one), the kind's short form (``short_kind``) tells them apart, and the run's folder if that is not enough.

    Args:
        runs: ``finished_runs`` of one task.

    Returns:
        {policy spec of the run's best model: label}.
    """

    def first(r):
        word = "residual" if " residual " in f"{r['kind']} " else "pure"
        return f"{r['algo'].upper()} {word} s{r['seed']}"

    def second(r):
        return f"{r['algo'].upper()} {short_kind(r['kind']).split(' ', 1)[1]} s{r['seed']}"

    labels = {agent_spec(r): first(r) for r in runs}
    for fallback in (second, lambda r: f"{second(r)} ({r['run']})"):
        taken = list(labels.values())
        labels = {agent_spec(r): fallback(r) if taken.count(labels[agent_spec(r)]) > 1 else labels[agent_spec(r)]
                  for r in runs}  # fmt: skip
    return labels
