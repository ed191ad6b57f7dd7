"""The test-suite leaderboard: classical controllers, learned agents and imitation students on held-out references.

Usage: ``python baselines/leaderboard.py [--sweep FOLDER ...] [--track ideal realistic] [--sim kinematic pybullet]
[--env ID ...]``; ``python baselines/leaderboard.py --replot`` only draws the stored evaluations' plots again.

1. Reads the run folders under each ``--sweep`` folder (``baselines/leaderboard_runs.sh``'s PPO runs,
   ``baselines/imitation_runs.sh``'s students, a ``baselines/sweep.py`` sweep): every finished run's
   ``best_model.zip``, chosen on the validation suite during training, is a learned agent; runs are grouped
   into agent kinds (algorithm and residual base, or student and expert). A run's track is its realism: the
   *ideal* track (none) or the *realistic* one (``realism="typical"``).
2. For every track, task and backend, evaluates the built-in controllers (``CLASSICAL_OF``) and every learned
   agent on the test suite (``evaluate.py --suite test``: 100 references a task; ``--size`` / ``--pybullet-size``
   K take the first K) into ``baselines/results/leaderboard/<sim>/`` (the realistic track:
   ``.../leaderboard/realistic/kinematic/``; summary.json, episodes.csv, results.md and the per-reference plots
   of ``evaluate``). The agents were trained on the kinematic backend; on PyBullet they run zero-shot. The
   realistic track's test episodes are reset with seeds ``TEST_SEED["realistic"] + i``: their realism draws are
   fixed and apart from training's and validation's. The kinematic suites run as one batch of the native vector
   env, the PyBullet ones in ``--workers`` processes (the records of the per-episode path, which ``--no-batch
   --workers 1`` gives); with ``--ray`` or ``RAY_ADDRESS`` set, each (task, backend, policy) is a Ray remote
   function instead (``ray_map``), on a local Ray or the cluster of ``RAY_ADDRESS``, as ``sweep.py`` trains.
3. Writes ``baselines/results/leaderboard/leaderboard.json``: per track, task and backend one row per
   controller, and per agent kind a row for the seed chosen on the validation suite and, with several seeds, a
   row of the seeds pooled (each reference's metrics averaged over the seeds, then the suite statistics over the
   references, so the intervals resample references, the unit the suite draws); the near-singular and
   infeasible subsets likewise; and the runs with their budgets and wall times. ``baselines/results.py`` renders
   it at the top of RESULTS.md, with the goals of the protocol, the precision goal and the student goal under
   each table.
4. Copies the chosen seed's model of each agent kind and task to ``baselines/models/leaderboard/`` (the
   realistic track's to ``baselines/models/leaderboard/realistic/``).
"""

from __future__ import annotations

import csv
import json
import os
import pathlib
import re
import shutil
import sys

import numpy as np
import yaml

import ur3_gym
from ur3_gym.cliutil import SIMS, ArgumentParser, ListAction, portable_path, positive_int
from ur3_gym.evaluation import EvaluationConfig, evaluate, versions
from ur3_gym.evaluation.parallel import default_workers
from ur3_gym.evaluation.reports import ci_cell, rate_cell, replot_report, step_cell, write_generated_section
from ur3_gym.evaluation.stats import subset_statistics
from ur3_gym.realism import PRESETS
from ur3_gym.sim import BATCHED_BACKEND, backend
from ur3_gym.suites import NEAR_SINGULAR_DEG
from ur3_gym.threads import set_torch_threads, torch_threads

HERE = pathlib.Path(__file__).resolve().parent
OUT = HERE / "results" / "leaderboard"
# The controllers of the nominal model, scored on both tracks.
NOMINAL = (
    "analytic-ik",
    "clik-pinv:gain=10",
    "clik-transpose:gain=10",
    "clik-dls:gain=10,damping=0.05",
    "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05",
)
# The MPC of the ideal arm: its defaults model the typical arm's command delay and speed-loop lag, which the ideal
# arm has not (with them it trails clik-pinv there), so the ideal track scores it told there are none.
IDEAL_MPC = "mpc:delay=0,lag=0"
CLASSICAL = (*NOMINAL, IDEAL_MPC)  # the ideal track's controllers
ANCHOR = "clik-dls:gain=10,damping=0.05"  # goal 1 of the protocol compares the best agent with this one
EPISODE_KEYS = ("rms_position_error_m", "rms_orientation_error_rad", "max_position_error_m", "success")
# Tracks: "ideal" (the arm is the controllers' model) and "realistic" (realism="typical": a new calibration draw,
# delay, jitter, lag and noise each episode). A run's track is its realism (``track_of``). The realistic test
# episodes are reset with seeds TEST_SEED + i (their realism draws), apart from training's (env i of a run of
# seed s: s * n_envs + i, below 10^4 here) and validation's (0 .. 99); the realistic track runs on the
# kinematic backend (the agents were trained there, and its realism terms are the exact ones).
TRACKS = ("ideal", "realistic")
# The board's main backend: every track is scored on it and the goals are read there (the batched one: every
# test reference of every task in minutes); the ideal track adds the others.
MAIN_SIM = BATCHED_BACKEND
TRACK_KWARGS = {"ideal": {}, "realistic": {"realism": "typical"}}
TEST_SEED = {"ideal": 0, "realistic": 1_000_000}
TYPICAL_DELAY = PRESETS["typical"].action_delay + 0.5 * PRESETS["typical"].action_delay_jitter  # its mean
DELAY_COMPENSATED = f"clik-delay-compensated:gain=10,damping=0.05,eps=0.05,delay={TYPICAL_DELAY:g}"
# The realistic track's model-based controllers, each with and without the Kalman filter of the measurements, so
# that the gain of the filter and that of the MPC's look-ahead show apart: the delay-compensated CLIK (the delay,
# no preview), then the MPC with its defaults (the preset's delay and lag, the preview of its horizon).
DELAY_COMPENSATED_KALMAN = f"{DELAY_COMPENSATED},estimator=kalman"
REALISTIC_MPC = ("mpc", "mpc:estimator=kalman")
CLASSICAL_OF = {"ideal": CLASSICAL,
                "realistic": (*NOMINAL, DELAY_COMPENSATED, DELAY_COMPENSATED_KALMAN, *REALISTIC_MPC)}  # fmt: skip
# A row's step times [s] (``rollout.STEP_TIME_KEYS`` less p95): the mean, which older boards hold, p50 and p99.
STEP_KEYS = ("mean_step_time_s", "p50_step_time_s", "p99_step_time_s")
# A UR's RTDE control period, which the MPC's step is read against: 125 Hz on the CB3 series, 500 Hz on e-Series.
RTDE_PERIOD_S = {"CB3": 8e-3, "e-Series": 2e-3}
SWEEPS = ("runs/leaderboard/ideal", "runs/leaderboard/realistic", "runs/imitation")  # the run scripts' folders
# The precision goals: the best pure agent's median RMS [m] on the ideal track (and its success at least
# SUCCESS_SHARE of the best controller's); time to accuracy on the line (first validation median <= 1 mm).
PURE_GOAL_M = {"UR3LineTracking-v0": 1e-3, "UR3CircleTracking-v0": 1e-3, "UR3FigureEightTracking-v0": 5e-3}
SUCCESS_SHARE = 0.8
ACCURACY_M, ACCURACY_GOAL_S = 1e-3, 10 * 60
# The student goals: the DAgger student's median RMS [m] on the ideal track, trained within STUDENT_TIME_GOAL_S.
DAGGER_GOAL_M = {"UR3LineTracking-v0": 1e-4, "UR3CircleTracking-v0": 1e-4, "UR3FigureEightTracking-v0": 1e-3}
STUDENT_TIME_GOAL_S = 15 * 60
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def ray_map(fn, tasks: list) -> list:
    """``[fn(task) for task in tasks]`` as Ray remote functions of one core each, the results in order.

    On the cluster of ``RAY_ADDRESS`` when it is set (every node needs ur3_gym and the model files at the same
    paths, e.g. on a shared file system), else on a local Ray instance (started here if none is running).

    Raises:
        ImportError: Ray is not installed.
    """
    try:
        import ray
    except ImportError as err:
        raise ImportError('scoring on Ray needs Ray: pip install "ur3-gym[sweep]"') from err
    if not ray.is_initialized():
        # One thread for each pool of a task (torch's, BLAS's): a task has one core, as a sweep trial has its own.
        runtime_env = {"env_vars": {name: "1" for name in _THREAD_VARIABLES}}
        address = os.environ.get("RAY_ADDRESS")
        if address:
            ray.init(address=address, runtime_env=runtime_env)
        else:
            ray.init(include_dashboard=False, log_to_driver=False, runtime_env=runtime_env)
    remote = ray.remote(num_cpus=1)(fn)
    return ray.get([remote.remote(task) for task in tasks])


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


def plot_labels(runs: list[dict]) -> dict[str, str]:
    """How the plots name a task's agents: algorithm, kind and seed (``PPO residual s1``), not the run's path.

    Where two runs would share a name (residual agents on two bases, a PyBullet-trained kind beside a kinematic
    one), the kind's short form (``short_kind``) tells them apart, and the run's folder if that is not enough.

    Args:
        runs: ``finished_runs`` of one task.

    Returns:
        {policy spec of the run's best model: label}.
    """

    def spec(r):
        return f"{r['algo']}:{model_file(r)}"

    def first(r):
        word = "residual" if " residual " in f"{r['kind']} " else "pure"
        return f"{r['algo'].upper()} {word} s{r['seed']}"

    def second(r):
        return f"{r['algo'].upper()} {short_kind(r['kind']).split(' ', 1)[1]} s{r['seed']}"

    labels = {spec(r): first(r) for r in runs}
    for fallback in (second, lambda r: f"{second(r)} ({r['run']})"):
        taken = list(labels.values())
        labels = {spec(r): fallback(r) if taken.count(labels[spec(r)]) > 1 else labels[spec(r)] for r in runs}
    return labels


def track_of(cfg: dict) -> str:
    """``ideal`` or ``realistic`` (``realism="typical"``) from a run's ``config.yaml``; other realism: its own name."""
    realism = cfg["env_kwargs"].get("realism")
    if realism in (None, "ideal"):
        return "ideal"
    return "realistic" if realism == "typical" else str(realism)


def student_kind(cfg: dict) -> str:
    """``dagger of privileged-clik:horizon=1`` (``, 4 frames``, ``, 2 commands``): what an imitation run trained."""
    source = cfg.get("expert") or f"dataset {cfg.get('dataset')}"
    frames = cfg["imitation"]["frame_stack"]
    commands = cfg["imitation"].get("command_history", 0)
    return (f"{cfg['algo']} of {source}" + (f", {frames} frames" if frames > 1 else "")
            + (f", {commands} commands" if commands else ""))  # fmt: skip


def finished_runs(*sweeps: pathlib.Path) -> list[dict]:
    """The finished runs with a best model in the sweep folders: RL agents and imitation students.

    RL agents come from ``train.py`` / ``sweep.py``, students from ``train.py --algo bc|dagger``; each with its
    config, kind, track, validation choice and wall time.

    A run's best model is the first evaluation of the lowest selection score (its curve's ``score``: the
    validation median, or the mean for ``selection: mean``; the median where an older curve has no score).
    """
    runs = []
    for sweep in sweeps:
        for status_file in sorted(pathlib.Path(sweep).glob("*/status.json")):
            run = _finished_run(status_file)
            if run is not None:
                runs.append(run)
    return runs


def _finished_run(status_file: pathlib.Path) -> dict | None:
    run = status_file.parent
    status = json.loads(status_file.read_text())
    if status.get("state") != "finished" or not (run / "best_model.zip").is_file():
        print(f"skipping {run.name}: {status.get('state')}", file=sys.stderr)
        return None
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    if cfg.get("model_selection") != "validation":  # trained on the fixed reference: not this protocol's agent
        print(f"skipping {run.name}: model selection {cfg.get('model_selection')!r}, not 'validation'",
              file=sys.stderr)  # fmt: skip
        return None
    with (run / "eval" / "curve.csv").open() as f:
        curve = list(csv.DictReader(f))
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


def models_folder(models: pathlib.Path, track: str) -> pathlib.Path:
    """Where a track's shipped models live under ``models``: ``leaderboard/`` for the ideal one, else its subfolder."""
    return models / "leaderboard" / ("" if track == "ideal" else track)


def model_name(env_id: str, kind: str) -> str:
    """The file name a (task, agent kind)'s shipped model takes (``short_kind``, made safe for a path)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", f"{env_id}_{short_kind(kind)}") + ".zip"


def model_file(run: dict) -> pathlib.Path:
    """The model a run's agent is scored with: its shipped copy (``shipped_runs``) or its run's best model."""
    return pathlib.Path(run["model"]) if "model" in run else pathlib.Path(run["path"]) / "best_model.zip"


def shipped_runs(stored: dict, models: pathlib.Path, tracks, env_ids) -> list[dict]:
    """The runs whose models ``copy_models`` shipped under ``models``, from a stored ``leaderboard.json``.

    Without the run folders (a fresh clone), these are what can be scored again, zero-shot on another backend:
    one run of each (track, task, agent kind), the seed ``copy_models`` chose (``_selection_score``), with
    ``"model"`` its shipped zip.
    """
    runs = []
    groups: dict[tuple, list[dict]] = {}
    for run in stored.get("runs", []):
        if run["track"] in tracks and (env_ids is None or run["env_id"] in env_ids):
            groups.setdefault((run["track"], run["env_id"], run["kind"]), []).append(run)
    # A board written before runs were marked "shipped": copy_models chose on the validation median then.
    legacy = not any("shipped" in r for r in stored.get("runs", []))

    def choice(r):
        return r["validation_median_rms_position_error_m"] if legacy else _selection_score(r)

    for (track, env_id, kind), group in groups.items():
        name = model_name(env_id, kind)
        file = models_folder(models, track) / name
        if file.is_file():
            shipped = [r for r in group if r.get("shipped")]
            chosen = shipped[0] if shipped else min(group, key=choice)
            runs.append({**chosen, "model": portable_path(file)})
    return runs


def _selection_score(run: dict) -> float:
    """The score a kind's seeds are chosen on: the validation score of its selection (the median, or the mean).

    One rule for the chosen row (``_agent_rows``), the shipped file (``copy_models``) and what it is read back as
    (``shipped_runs``); a run stored before the score was recorded is chosen on its validation median.
    """
    return run.get("validation_score", run["validation_median_rms_position_error_m"])


def _episodes(folder: pathlib.Path) -> dict[tuple[str, str, str], list[dict]]:
    """episodes.csv of an evaluation, grouped by (env id, sim, policy), ordered by reference."""
    groups: dict[tuple[str, str, str], list[dict]] = {}
    with (folder / "episodes.csv").open() as f:
        for row in csv.DictReader(f):
            groups.setdefault((row["env_id"], row["sim"], row["policy"]), []).append(row)
    for rows in groups.values():
        rows.sort(key=lambda r: int(r["reference"]))
    return groups


def _metrics(rows: list[dict]) -> list[dict]:
    return [{k: float(r[k] == "True") if k == "success" else float(r[k]) for k in EPISODE_KEYS} for r in rows]


def _tags(rows: list[dict]) -> list[dict]:
    """Each reference's difficulty from an evaluation's episode rows: hard, feasible, max speed ratio."""
    return [{"hard": r["hard"] == "True", "feasible": r["feasible"] == "True",
             "max_speed_ratio": float(r["max_speed_ratio"])} for r in rows]  # fmt: skip


def _pooled(per_seed: list[list[dict]]) -> tuple[list[dict], list[dict]]:
    """Each reference's metrics averaged over the seeds (success: the fraction of seeds), and its tags."""
    n = len(per_seed[0])
    for rows in per_seed:  # the same references, in the same order, for every seed
        if [r["reference"] for r in rows] != [r["reference"] for r in per_seed[0]]:
            raise ValueError("pooling seeds: their episodes are not on the same references")
    pooled = [{k: float(np.mean([_metrics([s[i]])[0][k] for s in per_seed])) for k in EPISODE_KEYS} for i in range(n)]
    return pooled, _tags(per_seed[0])


def _step_times(record: dict) -> dict:
    """A row's step times (``STEP_KEYS``) from an evaluation record: its mean, p50 and p99 over the steps."""
    return {k: record[k] for k in STEP_KEYS}


def _row(label: str, kind: str, metrics: list[dict], tags: list[dict], step: dict | None, **extra) -> dict:
    """A table row: statistics over all references, the hard ones, their two parts, and the step times.

    Args:
        label: The row's policy label.
        kind: ``classical``, ``learned``, ``student`` (``-pooled``), ``ceiling`` or ``submitted``.
        metrics: Each reference's episode metrics (``EPISODE_KEYS``).
        tags: Each reference's difficulty (``_tags``), for ``subset_statistics``.
        step: The step times (``_step_times``), or None where none was measured.
        **extra: More fields of the row.
    """
    times = dict.fromkeys(STEP_KEYS) if step is None else step
    return {"policy": label, "kind": kind, **subset_statistics(metrics, tags), **times, **extra}


def _wins(agent: list[dict], controllers: list[list[dict]]) -> dict:
    """On how many references the agent's RMS position error is below every controller's: overall and hard."""
    for rows in controllers:
        if [r["reference"] for r in rows] != [r["reference"] for r in agent]:
            raise ValueError("leaderboard: the agent and the controllers were scored on different references")
    best = np.min([[float(r["rms_position_error_m"]) for r in rows] for rows in controllers], axis=0)
    below = np.array([float(r["rms_position_error_m"]) for r in agent]) < best
    hard = np.array([r["hard"] == "True" for r in agent])
    return {"all": int(below.sum()), "n": len(agent), "hard": int(below[hard].sum()), "n_hard": int(hard.sum())}


def score(runs: list[dict], sims: list[str], pybullet_size: int | None, out: pathlib.Path, size: int | None = None,
          progress: bool = True, batch: bool = True, workers: int | None = None, ray: bool = False,
          track: str = "ideal") -> list[dict]:  # fmt: skip
    """Evaluate controllers and agents on the test suite; the leaderboard's rows, per task and backend.

    Args:
        runs: ``finished_runs`` of this track.
        sims: Backends.
        pybullet_size: Test references with PyBullet (the first K; default all).
        out: Folder of the evaluations (``OUT/<sim>/<env id>/``; another track's under ``OUT/<track>/``).
        size: Test references with the kinematic backend (default all).
        progress: Print each evaluation's progress.
        batch: Kinematic suites as one batch of the native vector env (False: episode by episode).
        workers: Processes for the PyBullet episodes (default the cores).
        ray: Each (task, backend, policy) as a Ray remote function (``ray_map``), also when ``RAY_ADDRESS``
            is set.
        track: ``ideal`` or ``realistic`` (``TRACK_KWARGS``, ``TEST_SEED``, ``CLASSICAL_OF``).
    """
    map_tasks = ray_map if ray or os.environ.get("RAY_ADDRESS") else None
    rows = []
    env_ids = [env_id for env_id in ur3_gym.ENV_IDS if any(r["env_id"] == env_id for r in runs)]
    specs = list(CLASSICAL_OF[track])
    for sim in sims:
        folder = out / sim if track == "ideal" else out / track / sim
        # One evaluation per task: each task has its own agents.
        for env_id in env_ids:
            mine = [r for r in runs if r["env_id"] == env_id]
            agent_specs = [f"{r['algo']}:{model_file(r)}" for r in mine]
            k = size if backend(sim).batched else pybullet_size  # a subset where each env steps by itself
            print(f"test suite: {env_id} ({track} track, {sim}), {len(specs)} controllers and {len(mine)} agents",
                  file=sys.stderr)  # fmt: skip
            records = evaluate(EvaluationConfig([env_id], specs + agent_specs, sims=(sim,), suites=("test",),
                                                suite_size=k, seed=TEST_SEED[track], env_kwargs=TRACK_KWARGS[track],
                                                out=folder / env_id, plots=True, progress=progress,
                                                labels=plot_labels(mine), batch=batch, workers=workers,
                                                map_tasks=map_tasks))  # fmt: skip
            step = {r["policy"]: _step_times(r) for r in records}
            episodes = _episodes(folder / env_id)
            base = {"env_id": env_id, "sim": sim, "track": track}
            for spec in specs:
                eps = episodes[(env_id, sim, spec)]
                rows.append({**base, **_row(spec, "classical", _metrics(eps), _tags(eps), step[spec], suite_size=k,
                                             spec=spec)})
            for kind in dict.fromkeys(r["kind"] for r in mine):
                group = [(r, s) for r, s in zip(mine, agent_specs, strict=True) if r["kind"] == kind]
                rows += [{**base, **row} for row in _agent_rows(kind, group, episodes, env_id, sim, specs, step, k)]
    return rows


def _place_pooled(rows: list[dict]) -> list[dict]:
    """The rows with each pooled row right after its kind's chosen row of the same table, where there is one.

    A rescore of the shipped models keeps the stored pooled rows, which would otherwise stand before the new rows.
    """
    def table(r):
        return *_table_key(r), r.get("agent")

    placed = [r for r in rows if not r["kind"].endswith("-pooled")]
    for row in [r for r in rows if r["kind"].endswith("-pooled")]:
        chosen = row["kind"].removesuffix("-pooled")
        at = next((i for i, r in enumerate(placed) if r["kind"] == chosen and table(r) == table(row)), None)
        if at is None:  # no chosen row of its kind: after the last row of its table, or at the end
            at = max((i for i, r in enumerate(placed) if table(r)[:3] == table(row)[:3]), default=len(placed) - 1)
        placed.insert(at + 1, row)
    return placed


def _agent_rows(kind, group, episodes, env_id, sim, specs, step, k) -> list[dict]:
    """An agent kind's rows: its seed chosen on validation and, with several seeds, the seeds pooled."""
    chosen, chosen_spec = min(group, key=lambda g: _selection_score(g[0]))
    student = chosen.get("student", False)
    eps = episodes[(env_id, sim, chosen_spec)]
    at_zero = "" if student or chosen["selected_at_timesteps"] else ", at step 0: the untrained model"
    info = {"agent": kind, "algo": chosen["algo"], "expert": chosen.get("expert"), "suite_size": k}
    rows = [_row(
        f"{short_kind(kind)}, seed {chosen['seed']} (chosen on validation{at_zero})",
        "student" if student else "learned", _metrics(eps), _tags(eps), step[chosen_spec], **info,
        seeds=[chosen["seed"]], run=chosen["run"], spec=chosen_spec,
        selected_at_timesteps=chosen["selected_at_timesteps"],
        validation_median_rms_position_error_m=chosen["validation_median_rms_position_error_m"],
        wall_time_s=chosen["wall_time_s"], wins=_wins(eps, [episodes[(env_id, sim, c)] for c in specs]))]  # fmt: skip
    if len(group) < 2:  # one seed: the pooled row would repeat the chosen one
        return rows
    pooled, tags = _pooled([episodes[(env_id, sim, s)] for _, s in group])
    zero = 0 if student else sum(r["selected_at_timesteps"] == 0 for r, _ in group)
    if zero == len(group):
        untrained = ", all at step 0: the untrained model"
    else:
        untrained = f", {zero} of them at step 0" if zero else ""
    rows.append(_row(
        f"{short_kind(kind)}, {len(group)} seeds pooled{untrained}", "student-pooled" if student else "learned-pooled",
        pooled, tags, {k: float(np.mean([step[s][k] for _, s in group])) for k in STEP_KEYS}, **info,
        seeds=sorted(r["seed"] for r, _ in group),
        wall_time_s=max(r["wall_time_s"] for r, _ in group)))  # fmt: skip
    return rows


def _mm(x: float) -> str:
    return f"{x:.3g}"


def _cell(entry: dict | None, stat: str) -> str:
    """``value [low, high]`` in mm of an RMS statistic (``suite_statistics`` entry), or ``-``."""
    return ci_cell(entry, stat, 1e3, _mm)


def _table(rows: list[dict]) -> str:
    lines = [
        "| policy | median RMS pos [mm] | IQM RMS pos [mm] | success | near-singular: n | near-singular: success "
        "| near-singular: mean RMS pos [mm] | infeasible: n | infeasible: mean RMS pos [mm] "
        "| infeasible: median max pos [mm] | step p50 / p99 [us] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        a = r["all"]
        near, inf = r.get("near_singular", r["hard"]), r.get("infeasible")
        step = step_cell(r)
        inf_cells = "- | - | -"
        if inf is not None:
            inf_cells = (f"{inf['n']} | {_cell(inf['rms_position_error_m'], 'mean')} | "
                         f"{_cell(inf['max_position_error_m'], 'median')}")  # fmt: skip
        lines.append(
            f"| {r['policy']} | {_cell(a['rms_position_error_m'], 'median')} "
            f"| {_cell(a['rms_position_error_m'], 'iqm')} "
            f"| {rate_cell(a['success_rate'])} | {near['n']} | {rate_cell(near['success_rate'])} "
            f"| {_cell(near['rms_position_error_m'], 'mean')} | {inf_cells} | {step} |"
        )
    return "\n".join(lines)


def _median(row: dict) -> float:
    return row["all"]["rms_position_error_m"]["median"]


def _ci(row: dict) -> list[float]:
    return row["all"]["rms_position_error_m"]["median_ci"] or [_median(row)] * 2


def _mean(row: dict) -> float:
    return row["all"]["rms_position_error_m"]["mean"]


def goals(rows: list[dict], anchor: str = ANCHOR) -> list[str]:
    """The protocol's three goals, checked on one task and backend's rows: a line each, with the numbers."""
    classical = {r["policy"]: r for r in rows if r["kind"] == "classical"}
    chosen = [r for r in rows if r["kind"] in ("learned", "student")]
    # A model chosen at step 0 is the untrained one: for a residual agent its base controller, exactly (the
    # zeroed head): learning never beat it on validation. It is no learned agent for the goals.
    learned = [r for r in chosen if r.get("selected_at_timesteps", 1) > 0]
    base_only = [r["policy"] for r in chosen if r.get("selected_at_timesteps", 1) == 0]
    note = [f"chosen at step 0 (learning never beat the untrained model on validation): {', '.join(base_only)}"]
    if not learned or anchor not in classical or "analytic-ik" not in classical:
        return [*note[: bool(base_only)], "no learned agent that improved on its start, or no anchor, on this task"]
    best = min(learned, key=lambda r: r["validation_median_rms_position_error_m"])
    b, dls, ik = best["all"], classical[anchor]["all"], classical["analytic-ik"]["all"]
    med = b["rms_position_error_m"]["median"]
    ok1 = med <= dls["rms_position_error_m"]["median"] and b["success_rate"]["value"] >= 0.95
    top = max(classical.values(), key=lambda r: r["all"]["success_rate"]["value"])
    lines = [
        *note[: bool(base_only)],
        f"best learned agent (lowest validation median among those chosen after step 0): {best['policy']}",
        f"goal 1 (median RMS <= {anchor}'s, success >= 95 %): {'met' if ok1 else 'not met'}: median "
        f"{_cell(b['rms_position_error_m'], 'median')} mm against {_cell(dls['rms_position_error_m'], 'median')} mm, "
        f"success {rate_cell(b['success_rate'])} (the most of any controller: {top['policy']}'s "
        f"{top['all']['success_rate']['value']:.0%})",
    ]
    part = "near_singular" if "near_singular" in best else "hard"
    name = "near-singular" if part == "near_singular" else "hard"
    hard = [r for r in classical.values() if r[part]["n"]]
    if best[part]["n"] and hard:
        top_rate = max(r[part]["success_rate"]["value"] for r in hard)
        low = min(hard, key=lambda r: r[part]["rms_position_error_m"]["mean"])
        bh = best[part]
        ok2 = bh["success_rate"]["value"] >= top_rate and (
            bh["rms_position_error_m"]["mean"] < low[part]["rms_position_error_m"]["mean"])  # fmt: skip
        lines.append(
            f"goal 2 ({name} references: success >= every controller's, mean RMS < every controller's): "
            f"{'met' if ok2 else 'not met'}: success {rate_cell(bh['success_rate'])} against at best {top_rate:.0%}, "
            f"mean RMS {_cell(bh['rms_position_error_m'], 'mean')} mm against {low['policy']}'s "
            f"{_cell(low[part]['rms_position_error_m'], 'mean')} mm"
        )
    else:
        lines.append(f"goal 2: no {name} references in this suite")
    ik_med = ik["rms_position_error_m"]["median"]
    ratio = f"{med / ik_med:.3g} times" if ik_med > 0 else "infinitely many times"
    lines.append(
        f"goal 3 (where learning cannot win): the analytic IK's median RMS is {ik_med * 1e3:.2g} mm; the best "
        f"agent's is {ratio} that"
    )
    return lines


def _possessive(name: str) -> str:
    return f"{name}'" if name.endswith("s") else f"{name}'s"


def rtde_line(rows: list[dict]) -> str | None:
    """The MPC rows' one-step p99 against a UR's RTDE control periods (``RTDE_PERIOD_S``), or None without one."""
    mpc = [r for r in rows if r["kind"] == "classical" and r.get("spec", r["policy"]).split(":")[0] == "mpc"
           and r.get("p99_step_time_s") is not None]  # fmt: skip
    if not mpc:
        return None
    parts = []
    for r in mpc:
        p99 = r["p99_step_time_s"]
        within = [name for name, period in RTDE_PERIOD_S.items() if p99 <= period]
        verdict = ("within both" if len(within) == len(RTDE_PERIOD_S)
                   else f"within {_possessive(within[0])} only" if within else "over both")  # fmt: skip
        shares = ", ".join(f"{p99 / period:.0%} of {_possessive(name)}" for name, period in RTDE_PERIOD_S.items())
        parts.append(f"`{r['policy']}` p99 {p99 * 1e3:.2g} ms ({verdict}: {shares})")
    periods = ", ".join(f"{period * 1e3:g} ms on {name}" for name, period in RTDE_PERIOD_S.items())
    return f"One MPC step for one env against a UR's RTDE control period ({periods}): " + "; ".join(parts)


def _residual_base(kind: str) -> str | None:
    """The base controller's spec of a residual kind (``ppo residual on SPEC xSCALE``), else None."""
    if " residual on " not in kind:
        return None
    return kind.split(" residual on ", 1)[1].split(", gate ", 1)[0].rsplit(" x", 1)[0]


def _apart_below(agent: dict, classical: list[dict]) -> tuple[bool, bool]:
    """Whether the agent's median is below every controller's, and its 95 % interval below all of theirs."""
    below = all(_median(agent) < _median(c) for c in classical)
    return below, below and all(_ci(agent)[1] < _ci(c)[0] for c in classical)


def _beats_line(label: str, agent: dict, classical: list[dict]) -> str:
    below, apart = _apart_below(agent, classical)
    best = min(classical, key=_median)
    gap = ""
    if not below:
        gap = f" (gap: {_median(agent) / _median(best):.3g} x its median)"
    elif not apart:
        gap = (f" (the intervals overlap: the agent's up to {_ci(agent)[1] * 1e3:.3g} mm, {best['policy']}'s from "
               f"{_ci(best)[0] * 1e3:.3g} mm)")  # fmt: skip
    return (f"{label}: {'met' if apart else 'not met'}: {agent['policy']}: median "
            f"{_cell(agent['all']['rms_position_error_m'], 'median')} mm against the best controller's "
            f"({best['policy']}) {_cell(best['all']['rms_position_error_m'], 'median')} mm{gap}")  # fmt: skip


def precision_goals(rows: list[dict], track: str, env_id: str) -> list[str]:
    """The precision goals on one (track, task) table, a line each.

    The best pure agent's accuracy (ideal track), every residual over its base, and on the realistic track the
    best learned agent below every controller.
    """
    classical = [r for r in rows if r["kind"] == "classical"]
    by_spec = {r["policy"]: r for r in classical}
    chosen = [r for r in rows if r["kind"] == "learned"]
    lines = []
    pure = [r for r in chosen if _residual_base(r["agent"]) is None and r["selected_at_timesteps"] > 0]
    if track == "ideal" and pure and env_id in PURE_GOAL_M:
        best = min(pure, key=lambda r: r["validation_median_rms_position_error_m"])
        top = max(r["all"]["success_rate"]["value"] for r in classical)
        goal, success = PURE_GOAL_M[env_id], best["all"]["success_rate"]["value"]
        ok = _median(best) <= goal and success >= SUCCESS_SHARE * top
        gaps = [f"median {_median(best) / goal:.3g} x the goal"] if _median(best) > goal else []
        if success < SUCCESS_SHARE * top:
            gaps.append(f"success {success:.0%} < {SUCCESS_SHARE:.0%} of {top:.0%}")
        lines.append(f"goal (best pure agent: median RMS <= {goal * 1e3:g} mm, success >= {SUCCESS_SHARE:.0%} of the "
                     f"best controller's): {'met' if ok else 'not met'}: {best['policy']}: median "
                     f"{_cell(best['all']['rms_position_error_m'], 'median')} mm, success {success:.0%} (best "
                     f"controller {top:.0%})" + (f" (gap: {'; '.join(gaps)})" if gaps else ""))  # fmt: skip
    for r in [r for r in chosen if _residual_base(r["agent"])]:
        base = by_spec.get(_residual_base(r["agent"]))
        after = r["selected_at_timesteps"] > 0
        lower = base is not None and _mean(r) < _mean(base)
        against = "its base is not on this table" if base is None else (
            f"test mean RMS {_mean(r) * 1e3:.3g} mm against its base's {_mean(base) * 1e3:.3g} mm")
        lines.append(f"goal (residual chosen after step 0, test mean RMS below its base's): "
                     f"{'met' if after and lower else 'not met'}: {r['policy']}: chosen at step "
                     f"{r['selected_at_timesteps']:,}, {against}")  # fmt: skip
    if track == "realistic":
        learned = [r for r in rows if r["kind"] in ("learned", "student") and r.get("selected_at_timesteps", 1) > 0]
        if learned and classical:
            best = min(learned, key=lambda r: r["validation_median_rms_position_error_m"])
            lines.append(_beats_line("goal (best learned agent below every controller's median, 95 % intervals "
                                     "apart)", best, classical))  # fmt: skip
    return lines


def student_goals(rows: list[dict], track: str, env_id: str) -> list[str]:
    """The student goals on one (track, task) table, a line each.

    The DAgger student's accuracy and training time (ideal track), a student of the privileged teacher below
    every controller (realistic track).
    """
    classical = [r for r in rows if r["kind"] == "classical"]
    students = [r for r in rows if r["kind"] == "student"]
    if track == "ideal":
        lines = []
        goal = DAGGER_GOAL_M.get(env_id)
        for r in [s for s in students if s["algo"] == "dagger" and goal is not None]:
            med, wall = _median(r), r["wall_time_s"]
            gaps = [f"median {med / goal:.3g} x the goal"] if med > goal else []
            if wall > STUDENT_TIME_GOAL_S:
                gaps.append(f"{wall / 60:.1f} min to train, over the {STUDENT_TIME_GOAL_S // 60}")
            lines.append(f"goal (DAgger median RMS <= {goal * 1e3:g} mm, trained in <= {STUDENT_TIME_GOAL_S // 60} "
                         f"min): {'not met' if gaps else 'met'}: {r['policy']}: median "
                         f"{_cell(r['all']['rms_position_error_m'], 'median')} mm, trained in {wall / 60:.1f} min"
                         + (f" (gap: {'; '.join(gaps)})" if gaps else ""))  # fmt: skip
        return lines
    teacher = [s for s in students if (s.get("expert") or "").startswith("privileged")]
    lines = [] if not classical else [
        _beats_line("goal (a student of the privileged teacher below every controller's median, 95 % intervals "
                    "apart)", r, classical) for r in teacher]  # fmt: skip
    by_spec = {r.get("spec", r["policy"]): r for r in classical}
    for r in [s for s in students if s.get("expert") in by_spec]:  # a controller's student: the deployable copy
        lines.append(copy_goal(r, by_spec[r["expert"]]))
    return lines


COPY_ACCURACY = 1.3  # a controller's student: its median at most this times its teacher's ...
COPY_SPEED = 0.1  # ... at this fraction of the teacher's step time (p50) or less


def copy_goal(student: dict, teacher: dict) -> str:
    """The goal line of a controller's student (the MPC's): as accurate within a factor, at a fraction of its step."""
    ratio = _median(student) / _median(teacher)
    fast = None
    if student.get("p50_step_time_s") and teacher.get("p50_step_time_s"):
        fast = student["p50_step_time_s"] / teacher["p50_step_time_s"]
    ok = ratio <= COPY_ACCURACY and fast is not None and fast <= COPY_SPEED
    step = ("no step times" if fast is None else
            f"step p50 {student['p50_step_time_s'] * 1e6:.0f} us against {teacher['p50_step_time_s'] * 1e6:.0f} us "
            f"({fast:.2g}x)")  # fmt: skip
    return (f"goal (a student of {teacher['policy']}: median <= {COPY_ACCURACY:g}x its teacher's at <= "
            f"{COPY_SPEED:g}x its step time): {'met' if ok else 'not met'}: {student['policy']}: median "
            f"{_cell(student['all']['rms_position_error_m'], 'median')} mm against "
            f"{_cell(teacher['all']['rms_position_error_m'], 'median')} mm ({ratio:.3g}x), {step}")


def tasks_met(rows: list[dict], goal_fn, track: str = "realistic") -> tuple[int, int]:
    """On how many tasks of a track (kinematic backend) one of ``goal_fn``'s lines is met, of how many scored."""
    tasks = dict.fromkeys(r["env_id"] for r in rows if r.get("track", "ideal") == track and r["sim"] == MAIN_SIM)
    met = 0
    for env_id in tasks:
        mine = [r for r in rows if (r.get("track", "ideal"), r["env_id"], r["sim"]) == (track, env_id, MAIN_SIM)]
        lines = [line for line in goal_fn(mine, track, env_id) if "below every controller" in line]
        met += any(": met: " in line for line in lines)
    return met, len(tasks)


def time_to_accuracy(runs: list[dict]) -> str | None:
    """The time-to-accuracy goal's line: the fastest pure ideal-track line run to a validation median <= 1 mm."""
    # A residual agent starts at its base's accuracy: the goal is about a pure agent's learning.
    line = [r for r in runs if r["env_id"] == "UR3LineTracking-v0" and r.get("track", "ideal") == "ideal"
            and not r.get("student") and _residual_base(r.get("kind", "")) is None and "wall_s_to_1mm" in r]
    if not line:
        return None
    reached = [r for r in line if r["wall_s_to_1mm"] is not None]
    if not reached:
        best = min(line, key=lambda r: r["validation_median_rms_position_error_m"])
        return (f"goal (time to accuracy: wall-clock to the first validation median <= {ACCURACY_M * 1e3:g} mm on the "
                f"line, <= {ACCURACY_GOAL_S // 60} min): not met: no line run got there (best validation median "
                f"{best['validation_median_rms_position_error_m'] * 1e3:.3g} mm, {best['run']}, after "
                f"{best['wall_time_s'] / 60:.1f} min of training)")  # fmt: skip
    fast = min(reached, key=lambda r: r["wall_s_to_1mm"])
    ok = fast["wall_s_to_1mm"] <= ACCURACY_GOAL_S
    return (f"goal (time to accuracy: wall-clock to the first validation median <= {ACCURACY_M * 1e3:g} mm on the "
            f"line, <= {ACCURACY_GOAL_S // 60} min): {'met' if ok else 'not met'}: {fast['run']} "
            f"({fast.get('variant') or 'no variant'}) in {fast['wall_s_to_1mm'] / 60:.1f} min; "
            f"{len(reached)} of {len(line)} line runs got there")  # fmt: skip


def _wins_lines(rows: list[dict]) -> list[str]:
    """Reference by reference: where each chosen agent beats every controller, near singularities and elsewhere."""
    lines = []
    for r in rows:
        w = r.get("wins")
        if w is None:
            continue
        n_easy, easy = w["n"] - w["n_hard"], w["all"] - w["hard"]
        lines.append(f"reference by reference, {r['policy']} has a lower RMS position error than every controller "
                     f"on {w['all']} of {w['n']} references: {w['hard']} of the {w['n_hard']} hard ones, {easy} of "
                     f"the {n_easy} others")  # fmt: skip
    return lines


def _track(r: dict) -> str:
    return r.get("track", "ideal")  # rows and runs of a leaderboard from before the tracks: the ideal one


def _table_key(row: dict) -> tuple[str, str, str]:
    """The (track, task, backend) table a row stands in."""
    return _track(row), row["env_id"], row["sim"]


def render(data: dict) -> list[str]:
    """The leaderboard section of RESULTS.md (Markdown lines) from ``leaderboard.json``."""
    rows = data["rows"]
    runs = data["runs"]
    budgets = []
    for algo in sorted({r["algo"] for r in runs}):
        mine = [r for r in runs if r["algo"] == algo]
        unit = "labels" if mine[0].get("student") else "steps"
        steps = ", ".join(f"{b:,}" for b in sorted({r["timesteps"] for r in mine}))
        budgets.append(f"{algo.upper()}: {len(mine)} run{'s' * (len(mine) > 1)} of {steps} {unit}")
    out = [
        "## Test-suite leaderboard (held-out references)\n",
        "Every controller and every learned agent on the **test suite** (`ur3_gym.suites`: 100 references a task "
        "that training, `randomize=True`, and model selection, the validation suite, never draw; each table scores "
        "its first *n*). Agents: "
        f"{'/'.join(sorted({r['algo'].upper() for r in runs}))}, `randomize=True`, the best model of each run "
        f"chosen on the validation suite ({'; '.join(budgets)}: `baselines/leaderboard.yaml`, "
        "`baselines/leaderboard_runs.sh`, `baselines/imitation_runs.sh`). A row *chosen on validation* is one "
        "trained model (the seed with the best validation score: the median, or the mean for the residual agents "
        "of `selection: mean`); a *pooled* row averages each reference's metrics over the seeds. Brackets: 95 % "
        "bootstrap intervals over the references (for a pooled row with its seeds held fixed: they do not cover "
        "the spread between seeds). *Near-singular*: within 3 deg of the wrist or elbow singularity with an exact "
        "joint path that is feasible (reachable, within the speed limits), where a better controller can succeed; "
        "*infeasible*: over the speed limits or not exactly reachable, where success is impossible and only the "
        "degradation (mean RMS, max error) compares. " + _step_note(data.get("step_time")) + " With PyBullet "
        "the agents run zero-shot (trained on the kinematic backend). Students (BC, DAgger: "
        "`ur3_gym.imitation.learners`) "
        "count their expert's labels where the RL agents count steps. Regenerate: `python baselines/leaderboard.py`, "
        "then `python baselines/results.py`.\n",
    ]
    for track in TRACKS:
        mine_track = [r for r in rows if _track(r) == track]
        if not mine_track:
            continue
        if track == "realistic":
            out.append(
                "### Realistic track\n\n"
                "Agents trained under `realism=\"typical\"` (a new calibration draw each episode, the command delay "
                "and its jitter, the speed loop's lag, joint noise; `ur3_gym.realism`), scored on the test suite "
                f"with fixed seeded realism draws (test episode i reset with seed {TEST_SEED['realistic']:,} + i) "
                "that training and validation never see, beside the classical controllers (which know only the "
                f"nominal model), the delay-compensated CLIK told the preset's mean delay ({TYPICAL_DELAY:g} s) and "
                "the MPC over the previewed reference (`mpc`: its defaults model the preset's delay and speed-loop "
                "lag), each also with the Kalman filter of the joint and pose measurements (`estimator=kalman`), so "
                "that the filter's gain and the look-ahead's show apart. Kinematic backend.\n"
            )
        for sim in sorted(SIMS, key=lambda name: name != MAIN_SIM):  # the main backend's tables first
            for env_id in dict.fromkeys(r["env_id"] for r in mine_track if r["sim"] == sim):
                mine = [r for r in mine_track if (r["env_id"], r["sim"]) == (env_id, sim)]
                root = "results/leaderboard" + ("" if track == "ideal" else f"/{track}")
                plots = f"{root}/{sim}/{env_id}/plots/{env_id}_{sim}_test"
                n = mine[0]["all"]["n"]
                extra = []
                ceiling = [c for c in data.get("ceiling", []) if (c["env_id"], c["sim"], c["track"]) ==
                           (env_id, sim, track)]  # fmt: skip
                if sim == MAIN_SIM:
                    extra = precision_goals(mine, track, env_id) + student_goals(mine, track, env_id)
                    extra += [ceiling_line(mine, c) for c in ceiling]
                    if track == "realistic":
                        extra += [line for line in [rtde_line(mine)] if line]
                    if track == "ideal" and env_id == "UR3LineTracking-v0":
                        extra += [line for line in [time_to_accuracy(runs)] if line]
                out += [
                    f"### {env_id}, {track} track, {sim} backend (n = {n} test references)\n",
                    _table(mine + ceiling),
                    "",
                    *[f"- {line}" for line in (goals(mine, data.get("anchor", ANCHOR)) if track == "ideal" else [])],
                    *[f"- {line}" for line in extra],
                    *[f"- {line}" for line in _wins_lines(mine)],
                    "",
                    f"Per-episode errors: [distribution]({plots}_distribution.png), "
                    f"[reference by reference against the best controller]({plots}_per_reference.png).\n",
                ]
        if track == "realistic":
            for what, fn in (("the best learned agent", precision_goals), ("a student of the privileged teacher",
                                                                           student_goals)):  # fmt: skip
                met, n = tasks_met(rows, fn)
                out.append(f"Realistic-track goal ({what} below every controller's median with the 95 % intervals "
                           f"apart, on at least 2 of the 3 tasks): met on {met} of {n} tasks: "
                           f"**{'met' if met >= 2 else 'not met'}**.\n")  # fmt: skip
    out += [
        "### The runs (what was tried)\n",
        "| run | task | track | agent | seed | timesteps (labels) | wall [min] | validation median RMS [mm] "
        "| chosen at step | wall to 1 mm [min] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        to_mm = r.get("wall_s_to_1mm")
        out.append(
            f"| {r['run']} | {r['env_id']} | {_track(r)} | {r['kind']} | {r['seed']} | {r['timesteps']:,} | "
            f"{r['wall_time_s'] / 60:.1f} | {r['validation_median_rms_position_error_m'] * 1e3:.3g} | "
            f"{r['selected_at_timesteps']:,} | {'-' if to_mm is None else f'{to_mm / 60:.1f}'} |"
        )
    out.append("")
    return out


def copy_models(runs: list[dict], models: pathlib.Path, only: bool = False) -> None:
    """The validation-chosen seed's best model of each (task, agent kind) into ``models`` (replacing its zips).

    Args:
        runs: The runs of one track.
        models: The track's models folder (``models_folder``).
        only: Replace these kinds' files only, and leave every other zip of ``models`` (``add_agents``); by
            default the folder's zips are replaced by the runs' (a full scoring of the track).

    Each run of ``runs`` gets ``"shipped"``: whether its model is the file (``shipped_runs`` reads it back).

    Raises:
        ValueError: Two agent kinds of a task with the same file name (``short_kind`` drops the base's arguments).
    """
    names = {}  # file name -> (task, agent kind)
    for key in dict.fromkeys((r["env_id"], r["kind"]) for r in runs):
        name = model_name(*key)
        if names.setdefault(name, key) != key:
            raise ValueError(f"agent kinds {names[name][1]!r} and {key[1]!r} would both be saved as {name}")
    models.mkdir(parents=True, exist_ok=True)
    for stale in [] if only else models.glob("*.zip"):
        stale.unlink()
    for name, key in names.items():
        group = [r for r in runs if (r["env_id"], r["kind"]) == key]
        chosen = min(group, key=_selection_score)  # the seed of the kind's chosen row (_agent_rows)
        shutil.copy(pathlib.Path(chosen["path"]) / "best_model.zip", models / name)
        for r in group:  # which run's model the file is, for shipped_runs to read back
            r["shipped"] = r is chosen


ENTRIES = "entries"  # a task's folder of added agents' evaluations, one subfolder an agent kind (add_agents)


def add_agents(runs: list[dict], out: pathlib.Path = OUT, models: pathlib.Path = HERE / "models",
               progress: bool = True) -> dict:  # fmt: skip
    """Score the agent kinds of ``runs`` into the stored board: their rows added or replaced, every other row kept.

    Each kind is evaluated alone, on its table's test suite (its stored controllers' size, seeds and options,
    the main backend), into ``<task folder>/entries/<kind>/``; its reference-by-reference wins are counted
    against the controllers' stored episodes. The rows of the same kind on that table are replaced, the others
    (controllers, other agents, pooled rows of other kinds, the ceiling) stay as stored, byte for byte; its
    chosen seed's model is shipped as its own file only (``copy_models(only=True)``), its runs replace the
    stored runs of its kind, and its step times are measured as ``retime`` measures every row.

    Args:
        runs: ``finished_runs`` to add (any tracks and tasks that the stored board has tables for).
        out: The board's folder (``leaderboard.json``).
        models: The shipped models' folder.
        progress: Print each evaluation's progress.

    Returns:
        The updated board (also written to ``out / "leaderboard.json"``).

    Raises:
        SystemExit: No stored board, or no stored table of the main backend for a run's track and task.
    """
    stored = out / "leaderboard.json"
    if not stored.is_file():
        raise SystemExit(f"error: --add: no stored leaderboard at {stored} (run leaderboard.py first)")
    data = json.loads(stored.read_text())
    rows, new_rows = data["rows"], []
    for track, env_id in dict.fromkeys((r["track"], r["env_id"]) for r in runs):
        key = (track, env_id, MAIN_SIM)
        classical = [r for r in rows if _table_key(r) == key and r["kind"] == "classical"]
        if not classical:
            raise SystemExit(f"error: --add: the stored board has no {track}-track table of {env_id} on {MAIN_SIM} "
                             "to add to (score the track first: python baselines/leaderboard.py)")  # fmt: skip
        folder = (out / MAIN_SIM if track == "ideal" else out / track / MAIN_SIM) / env_id
        controllers = _episodes(folder)
        specs = [r.get("spec", r["policy"]) for r in classical]
        k = classical[0].get("suite_size")
        mine = [r for r in runs if (r["track"], r["env_id"]) == (track, env_id)]
        for kind in dict.fromkeys(r["kind"] for r in mine):
            group = [r for r in mine if r["kind"] == kind]
            agent_specs = [f"{r['algo']}:{model_file(r)}" for r in group]
            entry = folder / ENTRIES / model_name(env_id, kind).removesuffix(".zip")
            print(f"adding {kind} to the {track}-track table of {env_id} ({len(group)} runs)", file=sys.stderr)
            records = evaluate(EvaluationConfig([env_id], agent_specs, sims=(MAIN_SIM,), suites=("test",), suite_size=k,
                                                seed=TEST_SEED[track], env_kwargs=TRACK_KWARGS[track], out=entry,
                                                plots=True, progress=progress, labels=plot_labels(group)))  # fmt: skip
            step = {r["policy"]: _step_times(r) for r in records}  # until retime below measures them as the others
            episodes = {**controllers, **_episodes(entry)}
            base = {"env_id": env_id, "sim": MAIN_SIM, "track": track}
            added = [{**base, **row} for row in _agent_rows(kind, list(zip(group, agent_specs, strict=True)), episodes,
                                                            env_id, MAIN_SIM, specs, step, k)]  # fmt: skip
            copy_models(group, models_folder(models, track), only=True)
            rows = [r for r in rows if not (_table_key(r) == key and r.get("agent") == kind)]
            at = max(i for i, r in enumerate(rows) if _table_key(r) == key)
            rows[at + 1:at + 1] = added
            new_rows += added
            data["runs"] = [r for r in data.get("runs", []) if (_track(r), r["env_id"], r["kind"]) != (track, env_id,
                                                                                                   kind)]  # fmt: skip
            data["runs"] += [{field: v for field, v in r.items() if field != "path"} for r in group]
    # The new rows' step times as --retime measures every row (its size, one process, one observation at a time).
    size = (data.get("step_time") or {}).get("references", RETIME_SIZE)
    retime({"rows": new_rows}, models, size)
    data["rows"] = rows
    stored.write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {stored} ({len(new_rows)} rows added or replaced); python baselines/results.py renders RESULTS.md")
    return data


def replot(out: pathlib.Path = OUT) -> list[pathlib.Path]:
    """The plots of every stored evaluation under ``out`` drawn again from its files, the agents named short.

    The labels come from ``leaderboard.json``'s runs (their sweep folders need not exist any more).
    """
    data = json.loads((out / "leaderboard.json").read_text())
    written = []
    for summary in sorted(out.glob("*/*/summary.json")) + sorted(out.glob("realistic/*/*/summary.json")):
        folder = summary.parent
        policies = json.loads(summary.read_text())["suite"]["policies"]
        # The run of each agent spec, by its folder name (the spec's model file is RUN/best_model.zip).
        track = "realistic" if folder.parent.parent.name == "realistic" else "ideal"
        by_name = {r["run"]: r for r in data["runs"] if r["env_id"] == folder.name and _track(r) == track}
        mine = []
        for text in policies:
            algo, _, path = text.partition(":")
            run = by_name.get(pathlib.Path(path).parent.name) if path else None
            if run is not None and algo == run["algo"]:
                mine.append({**run, "path": str(pathlib.Path(path).parent)})
        written += replot_report(folder, plot_labels(mine))
    return written


# ------------------------------------------------------------------------------------------------ submissions

SUBMISSION_FILE = "submission.json"
CHECKS = pathlib.Path("checks")  # where ``--check`` re-scores by default: beside ``submissions/``, never inside it
_REPRODUCE_RTOL = 1e-9  # a re-score on the same machine and builds is bit for bit; another build moves the last bits


def _check_submission_folder(out: pathlib.Path, overwrite: bool) -> None:
    """Check that ``out`` may take a submission: refuse one already there unless ``overwrite``.

    Only a folder a submission wrote may be replaced (its ``submission.json``, or nothing but track folders: an
    interrupted submission), and only once the new one is scored (``submit``); any other non-empty folder is
    refused, ``overwrite`` or not, so that a mistyped ``--out`` never deletes unrelated files.

    Raises:
        FileExistsError: ``out`` holds a submission and ``overwrite`` is false, or holds files no submission wrote.
    """
    if not out.is_dir() or not any(out.iterdir()):
        return
    entries = {p.name for p in out.iterdir()}
    if not (SUBMISSION_FILE in entries or entries <= set(TRACKS)):
        names = ", ".join(sorted(entries)[:3]) + (", ..." if len(entries) > 3 else "")
        raise FileExistsError(f"{out} holds files no submission wrote ({names}); expected a new folder or a "
                              "submission's: give another --out")  # fmt: skip
    if not overwrite:
        raise FileExistsError(f"{out} already holds a submission; expected a new name or --overwrite (which "
                              "replaces the whole folder)")  # fmt: skip


def submit(spec: str, name: str, tracks=TRACKS, out: pathlib.Path | None = None, size: int | None = None,
           env_ids=None, progress: bool = True, overwrite: bool = False,
           check_of: str | None = None) -> dict:  # fmt: skip
    """Score a policy spec on the test suites with the published rows' protocol; write ``out/submission.json``.

    The protocol is the board's: the test suite of each task on the main backend, episode i reset with
    ``TEST_SEED[track] + i``, the track's env options (the realistic track's fixed seeded realism draws), the
    same statistics and subsets. The published results are left as they are.

    Args:
        spec: Any policy spec of ``evaluate.py`` (``python:``, ``onnx:``, a plugin's, a model zip, ...).
        name: The submission's name (its rows' label).
        tracks: The tracks to score (``TRACKS``).
        out: The submission's folder (default ``submissions/NAME``): ``submission.json`` and each evaluation.
        size: The first K test references (default all, as the published rows).
        env_ids: The tasks (default every task).
        progress: Print each evaluation's progress.
        overwrite: Replace a submission already in ``out`` (the whole folder, so nothing stale stays); without
            it one there is refused.
        check_of: The submission file this one re-scores (``check``): recorded as ``check_of``, and
            ``--submissions`` leaves such a re-score out of its report.

    Returns:
        The submission: name, spec, tracks, versions, suite versions, seeds, suite size and its rows.

    Raises:
        FileExistsError: ``out`` already holds a submission and ``overwrite`` is false (see
            ``_check_submission_folder``).
    """
    out = pathlib.Path(out) if out is not None else pathlib.Path("submissions") / name
    _check_submission_folder(out, overwrite)
    # Scored beside ``out`` and moved in place at the end: a re-score that fails leaves the old submission whole.
    staging = out.parent / f".{out.name}.scoring"
    shutil.rmtree(staging, ignore_errors=True)
    try:
        submission = _score_submission(spec, name, tracks, staging, size, env_ids, progress)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if check_of is not None:
        submission["check_of"] = check_of
    (staging / SUBMISSION_FILE).write_text(json.dumps(submission, indent=2) + "\n")
    if out.exists():
        shutil.rmtree(out)
    staging.rename(out)
    return submission


def _score_submission(spec: str, name: str, tracks, out: pathlib.Path, size: int | None, env_ids,
                      progress: bool) -> dict:  # fmt: skip
    """``submit``'s scoring into ``out``: the submission's dict (its rows), the files of each evaluation."""
    rows = []
    env_ids = list(env_ids or ur3_gym.ENV_IDS)
    for track in tracks:
        for env_id in env_ids:
            folder = out / track / env_id
            records = evaluate(EvaluationConfig([env_id], [spec], sims=(MAIN_SIM,), suites=("test",), suite_size=size,
                                                seed=TEST_SEED[track], env_kwargs=TRACK_KWARGS[track], out=folder,
                                                plots=False, progress=progress, overwrite=True))  # fmt: skip
            eps = _episodes(folder)[(env_id, MAIN_SIM, records[0]["policy"])]
            rows.append({"env_id": env_id, "sim": MAIN_SIM, "track": track,
                         **_row(name, "submitted", _metrics(eps), _tags(eps), _step_times(records[0]),
                                suite_size=size, spec=spec)})  # fmt: skip
    from ur3_gym.suites import SUITE_VERSION

    submission = {"name": name, "spec": spec, "tracks": list(tracks), "env_ids": env_ids, "versions": versions(),
                  "suite_versions": {e: SUITE_VERSION.get(e) for e in env_ids},
                  "seeds": {t: TEST_SEED[t] for t in tracks}, "suite_size": size, "rows": rows}  # fmt: skip
    return submission


def placement(submission: dict, board: pathlib.Path = OUT) -> list[str]:
    """Markdown tables: each submitted row among the published rows of its track and task, by median RMS."""
    stored = board / "leaderboard.json"
    published = json.loads(stored.read_text())["rows"] if stored.is_file() else []
    lines = []
    for row in submission["rows"]:
        where = _table_key(row)
        peers = [r for r in published if _table_key(r) == where]
        ranked = sorted([*peers, row], key=_median)
        k = row.get("suite_size")
        refs = f"its first {k} references; the published rows: all" if k else "all references"
        lines += [f"### {row['env_id']}, {row['track']} track ({row['sim']}, test suite, {refs})", "",
                  "| rank | policy | kind | median RMS pos [mm] (95 % CI) | success |",
                  "|---|---|---|---|---|"]  # fmt: skip
        for rank, r in enumerate(ranked, 1):
            mark = "**" if r is row else ""
            median = _cell(r["all"]["rms_position_error_m"], "median")
            lines.append(f"| {rank} | {mark}{r['policy']}{mark} | {r['kind']} | {median} | "
                         f"{rate_cell(r['all']['success_rate'])} |")  # fmt: skip
        lines.append("")
    return lines


def _json_or_none(path: pathlib.Path) -> dict:
    """A JSON file's object, or an empty dict where it is no JSON object."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def read_submission(path: pathlib.Path) -> dict:
    """A ``submission.json`` (name, spec, tracks, env ids, suite size, rows); else a one-line ValueError saying why."""
    try:
        data = json.loads(pathlib.Path(path).read_text())
    except ValueError as err:
        raise ValueError(f"--check {path}: expected a submission.json of leaderboard.py --submit, got no JSON "
                         f"({err})") from None
    need = ("name", "spec", "tracks", "env_ids", "suite_size", "rows")
    missing = [key for key in need if not isinstance(data, dict) or key not in data]
    if missing:
        raise ValueError(f"--check {path}: expected a submission.json of leaderboard.py --submit with {list(need)}, "
                         f"got one without {missing}")  # fmt: skip
    return data


def check(path: pathlib.Path, out: pathlib.Path | None = None, progress: bool = False) -> tuple[bool, float]:
    """Re-score the submission in ``path`` into ``out``: whether its rows reproduce, and the largest difference.

    The re-score is a submission of its own, marked ``check_of`` (``--submissions`` leaves it out), in a folder
    outside the submission's, so that a report of ``submissions/`` ranks each submission once; a re-score already
    in ``out`` is replaced.

    Args:
        path: The ``submission.json`` to re-score.
        out: Where the re-score goes (default ``checks/NAME``, NAME the submission's name); not inside the
            submission's folder.
        progress: Print each evaluation's progress.

    Returns:
        Whether the rows reproduce, and the largest relative difference of their median, IQM and mean RMS errors.

    Raises:
        ValueError: ``path`` is no submission.json; ``out`` is the submission's folder or inside it, or holds
            another submission (only this submission's earlier re-score is replaced).
    """
    path = pathlib.Path(path)
    stored = read_submission(path)
    out = pathlib.Path(out) if out is not None else CHECKS / stored["name"]
    home = path.parent.resolve()
    if out.resolve() == home or home in out.resolve().parents:
        raise ValueError(f"--check {path}: the re-score would go into the submission's folder ({out}); expected "
                         f"a folder outside {path.parent} (default {CHECKS / stored['name']})")  # fmt: skip
    there = out / "submission.json"
    if there.is_file() and _json_or_none(there).get("check_of") != str(path):  # another submission, or its check
        raise ValueError(f"--check {path}: {out} holds another submission ({there}), which a re-score would "
                         "replace; expected a new folder or this submission's earlier re-score")  # fmt: skip
    again = submit(stored["spec"], stored["name"], stored["tracks"], out, stored["suite_size"], stored["env_ids"],
                   progress, overwrite=True, check_of=str(path))  # fmt: skip
    worst = 0.0
    for a, b in zip(stored["rows"], again["rows"], strict=True):
        for subset in ("all", "hard", "near_singular", "infeasible"):
            x, y = a[subset], b[subset]
            if (x["rms_position_error_m"] is None) != (y["rms_position_error_m"] is None):
                return False, float("inf")
            if x["rms_position_error_m"] is None:
                continue
            for stat in ("median", "iqm", "mean"):
                u, v = x["rms_position_error_m"][stat], y["rms_position_error_m"][stat]
                worst = max(worst, abs(u - v) / max(abs(u), 1e-300))
            if x["success_rate"]["value"] != y["success_rate"]["value"]:
                return False, float("inf")
    return worst <= _REPRODUCE_RTOL, worst


def build_parser() -> ArgumentParser:
    """The command line of ``leaderboard.py``."""
    parser = ArgumentParser(prog="leaderboard.py", description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", action=ListAction, nargs="+", default=list(SWEEPS), metavar="FOLDER",
                        help="folders of the runs, RL agents and students alike (default: "
                             f"{' '.join(SWEEPS)})")  # fmt: skip
    parser.add_argument("--track", action=ListAction, nargs="+", default=list(TRACKS), choices=TRACKS,
                        help="tracks to score (default both); a run's track is its realism, and a track without "
                             "runs is left out")  # fmt: skip
    parser.add_argument("--sim", action=ListAction, nargs="+", default=["kinematic", "pybullet"], choices=SIMS,
                        help="backends of the ideal track (default kinematic pybullet)")
    parser.add_argument("--pybullet-size", type=int, default=None,
                        help="test references on the backends where each env steps by itself, PyBullet and MuJoCo "
                             "(default all: about 2 min a task here with PyBullet)")
    parser.add_argument("--size", type=int, default=None, help="test references, kinematic backend (default all)")
    parser.add_argument("--env", action=ListAction, nargs="+", default=None, metavar="ID",
                        help="score these tasks only (default every task); stored rows of (task, backend) pairs "
                             "not scored stay")  # fmt: skip
    parser.add_argument("--workers", type=positive_int, default=None, metavar="N",
                        help=f"processes for the PyBullet episodes (default the cores, {default_workers()} here)")
    parser.add_argument("--no-batch", action="store_true",
                        help="kinematic suites episode by episode, not as one batch (the same rows, slower)")
    parser.add_argument("--ray", action="store_true",
                        help="each (task, backend, policy) as a Ray remote function: on the cluster of RAY_ADDRESS "
                             "(also without --ray when it is set), else on a local Ray")  # fmt: skip
    parser.add_argument("--submit", metavar="SPEC", default=None,
                        help="score this policy spec (any of evaluate.py's: python:, onnx:, torchscript:, a "
                             "plugin's, a model zip) on the test suites with the published rows' protocol; needs "
                             "--name")  # fmt: skip
    parser.add_argument("--name", default=None, help="the submission's name (--submit)")
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="the submission's folder (default submissions/NAME); --check: where to re-score "
                             f"(default {CHECKS}/NAME, outside the submission's folder)")  # fmt: skip
    parser.add_argument("--overwrite", action="store_true",
                        help="--submit: replace a submission already in its folder (the whole folder); without it "
                             "a second --submit of a name is refused")  # fmt: skip
    parser.add_argument("--check", type=pathlib.Path, default=None, metavar="FILE",
                        help="re-score a submission.json and say whether it reproduces (exit 1 if not)")
    parser.add_argument("--submissions", type=pathlib.Path, default=None, metavar="FOLDER",
                        help="report every submission.json under FOLDER placed among the published rows (no scoring)")
    parser.add_argument("--add", action="store_true",
                        help="score the agent kinds of the runs in --sweep into the stored leaderboard.json: their "
                             "rows added or replaced, every other row kept as stored, their models shipped as their "
                             "own files (kinematic backend; --track, --env filter the runs)")  # fmt: skip
    parser.add_argument("--ceiling", action="store_true",
                        help="score the ceiling rows (the privileged teacher, reading the truth) of the tracks that "
                             "have one into the stored leaderboard.json; nothing else is rescored")  # fmt: skip
    parser.add_argument("--near-singular", action="store_true",
                        help=f"score the controllers and the shipped models on the {NEAR_SUITE} suite (both tracks, "
                             "kinematic backend) into near_singular.json and its RESULTS.md section; --size: its "
                             "first K references")  # fmt: skip
    parser.add_argument("--replot", action="store_true",
                        help="only draw the plots of the stored evaluations in OUT again, from their files (with "
                             "the agents' short labels); no run is needed")  # fmt: skip
    parser.add_argument("--retime", action="store_true",
                        help="measure the step time of every stored row again (its controller or shipped model on "
                             f"its task, track and backend, the first --size test references, default "
                             f"{RETIME_SIZE}); nothing else of a row changes")  # fmt: skip
    return parser


def _submission_command(parser, args, board: pathlib.Path) -> int:
    """``--submit SPEC --name NAME`` or ``--check FILE``: score, write, print the placement; nothing else runs."""
    if args.submit is not None and args.check is not None:
        parser.error("--submit and --check: give one")
    if args.check is not None:
        if not args.check.is_file():
            parser.error(f"--check {args.check}: no such file")
        try:
            folder = args.out or CHECKS / read_submission(args.check)["name"]
            ok, worst = check(args.check, folder)
        except (ValueError, FileExistsError) as err:
            parser.error(str(err))
        print(f"{args.check}: {'reproduces' if ok else 'does NOT reproduce'} (largest relative difference of the "
              f"median, IQM and mean RMS errors: {worst:.2g}; re-scored into {folder})")  # fmt: skip
        return 0 if ok else 1
    if not args.name:
        parser.error("--submit: needs --name NAME")
    if args.env:
        for env_id in args.env:
            if env_id not in ur3_gym.ENV_IDS:
                parser.error(f"--env {env_id}: expected one of {list(ur3_gym.ENV_IDS)}")
    try:
        from ur3_gym.policies.specs import parse_policy_spec

        parse_policy_spec(args.submit)  # a bad spec: one line, before anything runs
    except ValueError as err:
        parser.error(str(err))
    out = args.out or pathlib.Path("submissions") / args.name
    try:
        _check_submission_folder(out, args.overwrite)  # refused before anything is scored
    except FileExistsError as err:
        parser.error(f"--submit --name {args.name}: {err}")
    submission = submit(args.submit, args.name, args.track, out, args.size, args.env, overwrite=args.overwrite)
    print("\n".join(placement(submission, board)))
    print(f"wrote {out / SUBMISSION_FILE}")
    return 0


ENGINES_BEGIN = "<!-- BEGIN GENERATED ENGINES (python baselines/leaderboard.py) -->"
ENGINES_END = "<!-- END GENERATED ENGINES -->"


def _row_spec(row: dict, policies) -> str:
    """The policy spec a stored row was scored with (rows stored before ``spec`` was kept: by their run)."""
    if "spec" in row:
        return row["spec"]
    if row["kind"] == "classical":
        return row["policy"]
    return next(p for p in policies if f"/{row['run']}/" in p)


def engine_comparison(data: dict, out: pathlib.Path = OUT) -> dict:
    """Each ideal-track row scored on every backend, on the test references all backends share.

    The rows of one trained model (a controller, or an agent kind's chosen seed; pooled rows are left out) on
    each backend of ``data``, with the statistics recomputed from the evaluations' ``episodes.csv`` over the
    references every backend scored (the PyBullet and MuJoCo rows score the first ``pybullet_size``), so the
    columns compare the same episodes.

    Returns:
        ``{"sims": [...], "tasks": {env id: {"n": references, "rows": [{"policy", "kind", sim: {"median",
        "median_ci", "success"}}], "ranking": {sim: [controller, ...]}}}}``; ``sims`` empty with one backend.
    """
    ideal = [r for r in data["rows"] if _track(r) == "ideal" and not r["kind"].endswith("-pooled")]
    sims = [s for s in SIMS if any(r["sim"] == s for r in ideal)]
    if len(sims) < 2:
        return {"sims": [], "tasks": {}}
    tasks = {}
    for env_id in dict.fromkeys(r["env_id"] for r in ideal):
        episodes = {sim: _episodes(out / sim / env_id) for sim in sims}
        by_label = {}
        for r in ideal:
            if r["env_id"] == env_id:
                policies = [p for (_, sim, p) in episodes[r["sim"]] if sim == r["sim"]]
                by_label.setdefault(r["policy"], {})[r["sim"]] = (r["kind"], _row_spec(r, policies))
        labels = [label for label, per_sim in by_label.items() if all(s in per_sim for s in sims)]
        groups = {(label, sim): episodes[sim][(env_id, sim, by_label[label][sim][1])] for label in labels
                  for sim in sims}  # fmt: skip
        common = set.intersection(*[{e["reference"] for e in eps} for eps in groups.values()])
        rows = []
        for label in labels:
            row = {"policy": label, "kind": by_label[label][sims[0]][0]}
            for sim in sims:
                eps = [e for e in groups[(label, sim)] if e["reference"] in common]
                stats = subset_statistics(_metrics(eps), _tags(eps))["all"]
                row[sim] = {**{k: stats["rms_position_error_m"][k] for k in ("median", "median_ci")},
                            "success": stats["success_rate"]}  # fmt: skip
            rows.append(row)
        ranking = {sim: [r["policy"] for r in sorted((r for r in rows if r["kind"] == "classical"),
                                                     key=lambda r: r[sim]["median"])] for sim in sims}  # fmt: skip
        tasks[env_id] = {"n": len(common), "rows": rows, "ranking": ranking}
    return {"sims": sims, "tasks": tasks}


def render_engines(comparison: dict) -> list[str]:
    """The cross-engine section of RESULTS.md (Markdown lines) from ``engine_comparison``."""
    sims = comparison["sims"]
    if not sims:
        return []
    out = [
        f"## Across engines: the ideal track on the {', '.join(sims)} backends\n",
        "The same controllers and trained models (the chosen seed of each agent kind, trained on the kinematic "
        "backend: zero-shot elsewhere) on the test references every backend scored. Median RMS position error "
        "[mm] with its 95 % bootstrap interval over the references, and success (every step within 5 mm and "
        "5 deg of the reference, no joint limit, no self-collision; with its interval). Regenerated by "
        "`python baselines/leaderboard.py` into `baselines/results/leaderboard/engines.json`.\n",
    ]
    header = " | ".join(f"{sim}: median RMS pos [mm] | {sim}: success" for sim in sims)
    for env_id, task in comparison["tasks"].items():
        out += [f"### {env_id} (n = {task['n']} test references)\n", f"| policy | {header} |",
                "|---|" + "---|---|" * len(sims)]  # fmt: skip
        for row in task["rows"]:
            cells = " | ".join(f"{_cell(row[sim], 'median')} | {rate_cell(row[sim]['success'])}" for sim in sims)
            out.append(f"| {row['policy']} | {cells} |")
        out.append("")
        for sim in sims:
            out.append(f"- Controllers on {sim}, best first: {', '.join(task['ranking'][sim])}.")
        out.append("")
    return out


def write_engines(data: dict, out: pathlib.Path = OUT, results_md: pathlib.Path = HERE / "RESULTS.md") -> None:
    """``engines.json`` beside ``leaderboard.json``, and its section of RESULTS.md between the ENGINES markers."""
    comparison = engine_comparison(data, out)
    if not comparison["sims"]:
        return
    (out / "engines.json").write_text(json.dumps(comparison, indent=2) + "\n")
    write_generated_section(results_md, ENGINES_BEGIN, ENGINES_END, render_engines(comparison))
    print(f"wrote {out / 'engines.json'} and its section of {results_md}")


# The "ceiling" row of a track: the privileged teacher reads the truth (true joints, true DH table, the commands
# in flight), what the students imitate, so it is a reference and not an entry. It is no bound: it looks 2 steps
# ahead, and the MPC, which plans over 10 previewed poses from the observation alone, is below it on the circle
# and the figure-eight.
CEILING = {"realistic": "python:ur3_gym.imitation.teachers:privileged_policy:horizon=2"}
CEILING_LABEL = "privileged teacher, horizon 2 (reads the truth: the students' teacher, not an entry)"


def score_ceiling(out: pathlib.Path = OUT, size: int | None = None, progress: bool = True) -> list[dict]:
    """The ceiling rows (``CEILING``) of each track that has one: the teacher on the test suite, kinematic.

    Scored episode by episode (the teacher reads its own env's truth), with the track's test seeds; the
    evaluations under ``out/<track>/ceiling/<task>/``.
    """
    rows = []
    for track, spec in CEILING.items():
        for env_id in ur3_gym.ENV_IDS:
            folder = out / track / "ceiling" / env_id
            print(f"ceiling: {env_id} ({track} track), {spec}", file=sys.stderr)
            records = evaluate(EvaluationConfig([env_id], [spec], sims=(MAIN_SIM,), suites=("test",), suite_size=size,
                                                seed=TEST_SEED[track], env_kwargs=TRACK_KWARGS[track], out=folder,
                                                plots=False, progress=progress, batch=False))  # fmt: skip
            eps = _episodes(folder)[(env_id, MAIN_SIM, spec)]
            rows.append({"env_id": env_id, "sim": MAIN_SIM, "track": track,
                         **_row(CEILING_LABEL, "ceiling", _metrics(eps), _tags(eps), _step_times(records[0]),
                                suite_size=size, spec=spec)})  # fmt: skip
    return rows


# The step-time column: how every row's time is measured (``retime``, and ``score`` for new rows).
RETIME_SIZE = 10


def _timed_spec(row: dict, models: pathlib.Path) -> str | None:
    """The spec a row's step time is measured with: its controller, or its agent kind's shipped model (None: none).

    A pooled row is timed with its kind's shipped model, the chosen seed's: the seeds' networks are the same
    size, so their compute is the same.
    """
    if row["kind"] in ("classical", "ceiling"):
        return row.get("spec", row["policy"])
    file = models_folder(models, _track(row)) / model_name(row["env_id"], row["agent"])
    return f"{row['algo']}:{portable_path(file)}" if file.is_file() else None


def retime(data: dict, models: pathlib.Path = HERE / "models", size: int = RETIME_SIZE) -> list[str]:
    """Measure every stored row's step times again, in place; the rows' other numbers stay. Returns the rows kept.

    Each policy of a (task, track, backend) is evaluated alone on the first ``size`` test references, the track's
    seeds and options, in this process (one observation at a time, torch on the threads of ``ur3_gym.threads``),
    so the column compares policies measured alike; a row gets the mean, p50 and p99 of its policy's steps
    (``STEP_KEYS``). Alone, because a batch of several policies steps them in turn: another's compute between two
    of a policy's steps (the MPC's QPs) evicts its weights from the caches, which doubled a student's step beside
    the realistic table's 14 other policies. A row whose model is not shipped keeps its times and is named in the
    list returned.
    """
    kept = []
    groups: dict[tuple[str, str, str], list[tuple[dict, str]]] = {}
    for row in [*data["rows"], *data.get("ceiling", [])]:
        spec = _timed_spec(row, models)
        if spec is None:
            kept.append(row["policy"])
            continue
        groups.setdefault((row["env_id"], _track(row), row["sim"]), []).append((row, spec))
    for (env_id, track, sim), group in groups.items():
        specs = list(dict.fromkeys(spec for _, spec in group))
        print(f"step times: {env_id} ({track} track, {sim}), {len(specs)} policies", file=sys.stderr)
        # The ceiling's teacher reads its own env's truth: it plays episode by episode (score_ceiling).
        times = {}
        for spec in specs:
            (record,) = evaluate(EvaluationConfig([env_id], [spec], sims=(sim,), suites=("test",), suite_size=size,
                                                  seed=TEST_SEED[track], env_kwargs=TRACK_KWARGS[track], out=None,
                                                  plots=False, progress=False, batch=spec != CEILING.get(track),
                                                  workers=1))  # fmt: skip
            times[spec] = _step_times(record)
        for row, spec in group:
            row.update(times[spec])
    data["step_time"] = {"references": size, "batch_size": 1, "torch_threads": torch_threads(),
                         "versions": versions()}  # fmt: skip
    return kept


def _stored_command(args, out: pathlib.Path, models: pathlib.Path) -> None:
    """``--replot`` or ``--retime``: the stored evaluations' plots drawn again, or the stored rows' step times."""
    if args.replot:
        for path in replot(out):
            print(f"wrote {path}")
        return
    size = args.size or RETIME_SIZE
    stored = out / "leaderboard.json"
    if not stored.is_file():
        raise SystemExit(f"error: --retime: no stored leaderboard at {stored} (run leaderboard.py first)")
    data = json.loads(stored.read_text())
    kept = retime(data, models, size)
    if kept:
        print(f"kept the stored step times of {len(kept)} rows without a shipped model: {kept[:4]}", file=sys.stderr)
    stored.write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {stored}; python baselines/results.py renders RESULTS.md")


def _step_note(step_time: dict | None) -> str:
    """What the step column of the tables measures (``retime``'s record), for RESULTS.md."""
    if not step_time:
        return ("Step p50 / p99 [us]: the median and the 99th percentile of the policy's compute per control step, "
                "one observation at a time.")  # fmt: skip
    threads = step_time["torch_threads"]
    return (f"Step p50 / p99 [us]: the median and the 99th percentile of the policy's compute per control step, one "
            f"observation at a time (batch size 1), torch on {threads} thread{'s' * (threads > 1)} "
            f"(`UR3_GYM_TORCH_THREADS`), over the steps of the first {step_time['references']} test references of "
            "the row's task, track and backend, every row measured in one process, each policy alone "
            "(`python baselines/leaderboard.py --retime`; leaderboard.json keeps the mean too); SB3 models act through "
            "`ur3_gym.policies.inference.DeterministicActor` (their `predict`'s actions without its per-call "
            "upkeep), and a pooled row is timed with its chosen seed's model (the same network).")


def trained_learners(rows: list[dict]) -> list[dict]:
    """The rows of learners' chosen seeds, but those chosen at step 0: untrained (a residual agent is then its base)."""
    return [r for r in rows if r["kind"] in ("learned", "student") and r.get("selected_at_timesteps") != 0]


def ceiling_line(rows: list[dict], ceiling: dict) -> str:
    """How far the best learner of a task's rows and its best controller are from the privileged teacher's median."""
    learners = trained_learners(rows)
    classical = [r for r in rows if r["kind"] == "classical"]
    top = _median(ceiling)
    parts = [f"The privileged teacher (reading the truth, 2 steps ahead): median {_mm(top * 1e3)} mm"]
    if classical:
        best = min(classical, key=_median)
        parts.append(f"best controller {best['policy']} {_mm(_median(best) * 1e3)} mm ({_median(best) / top:.2g}x)")
    if learners:
        best = min(learners, key=_median)
        parts.append(f"best learner {best['policy']} {_mm(_median(best) * 1e3)} mm ({_median(best) / top:.2g}x)")
    return "; ".join(parts) + "."


NEAR_SUITE = "near-singular-test"
# The suite the near-singular agents (gated residuals, students of the singularities) are chosen on; their shipped
# models and their index under models/NEAR_FOLDER.
NEAR_SELECTION = "near-singular-validation"
NEAR_FOLDER = "near_singular"
NEAR_INDEX = "agents.json"


def ship_near_singular_agents(runs: list[dict], models: pathlib.Path) -> None:
    """Of each (track, task, kind) of ``runs``, the seed of the lowest near-singular validation score, shipped.

    Its best model goes to ``models/near_singular/<track>/`` and its run record (with ``"model"``, the copy) into
    ``models/near_singular/agents.json``, which replaces the earlier choice of the same (track, task, kind).
    """
    folder = models / NEAR_FOLDER
    index = folder / NEAR_INDEX
    kept = json.loads(index.read_text()) if index.is_file() else []
    groups: dict[tuple, list[dict]] = {}
    for run in runs:
        groups.setdefault((run["track"], run["env_id"], run["kind"]), []).append(run)
    for key, group in groups.items():
        chosen = min(group, key=lambda r: r["validation_score"])
        name = model_name(key[1], key[2])
        (folder / key[0]).mkdir(parents=True, exist_ok=True)
        shutil.copy(pathlib.Path(chosen["path"]) / "best_model.zip", folder / key[0] / name)
        kept = [r for r in kept if (r["track"], r["env_id"], r["kind"]) != key]
        # Without its run folder (no clone has it), as leaderboard.json keeps its runs.
        record = {k: v for k, v in chosen.items() if k != "path"}
        kept.append({**record, "model": portable_path(folder / key[0] / name)})
        print(f"shipped {name} ({key[0]} track): {chosen['run']}, validation {chosen['selection']} "
              f"{chosen['validation_score'] * 1e3:.3g} mm at step {chosen['selected_at_timesteps']}", file=sys.stderr)
    index.write_text(json.dumps(sorted(kept, key=lambda r: (r["track"], r["env_id"], r["kind"])), indent=2) + "\n")


def near_singular_agents(models: pathlib.Path) -> list[dict]:
    """The agents chosen on the near-singular validation suite that ``ship_near_singular_agents`` shipped."""
    index = models / NEAR_FOLDER / NEAR_INDEX
    return json.loads(index.read_text()) if index.is_file() else []
NEAR_BEGIN = "<!-- BEGIN GENERATED NEAR-SINGULAR (python baselines/leaderboard.py --near-singular) -->"
NEAR_END = "<!-- END GENERATED NEAR-SINGULAR -->"


def near_singular(runs: list[dict], out: pathlib.Path = OUT, size: int | None = None, progress: bool = True) -> dict:
    """The controllers and the agents of ``runs`` on the near-singular test suite, on both tracks.

    Each track's controllers (``CLASSICAL_OF``) and each run's model on ``NEAR_SUITE`` with the kinematic
    backend, the realistic track's episodes reset with its test seeds as on the test suite; evaluations under
    ``out/near_singular/<track>/<task>/``.

    Returns:
        ``{"suite", "sim", "size", "rows": [{"track", "env_id", "policy", "kind", "spec", "n", "median",
        "median_ci", "mean", "mean_ci", "success"}]}``, the RMS position errors in metres.
    """
    rows = []
    for track in TRACKS:
        mine = [r for r in runs if r["track"] == track]
        for env_id in [e for e in ur3_gym.ENV_IDS if any(r["env_id"] == e for r in mine)]:
            agents = [r for r in mine if r["env_id"] == env_id]
            specs = list(CLASSICAL_OF[track])
            agent_specs = [f"{r['algo']}:{model_file(r)}" for r in agents]
            folder = out / "near_singular" / track / env_id
            print(f"{NEAR_SUITE}: {env_id} ({track} track), {len(specs)} controllers and {len(agents)} agents",
                  file=sys.stderr)  # fmt: skip
            evaluate(EvaluationConfig([env_id], specs + agent_specs, sims=(MAIN_SIM,), suites=(NEAR_SUITE,),
                                      suite_size=size, seed=TEST_SEED[track], env_kwargs=TRACK_KWARGS[track],
                                      out=folder, plots=False, progress=progress,
                                      labels=plot_labels(agents)))  # fmt: skip
            episodes = _episodes(folder)
            entries = [(spec, "classical", spec, None) for spec in specs] + [
                (spec, r["kind"], f"{short_kind(r['kind'])}, seed {r['seed']}", r)
                for r, spec in zip(agents, agent_specs, strict=True)
            ]
            for spec, kind, label, run in entries:
                eps = episodes[(env_id, MAIN_SIM, spec)]
                stats = subset_statistics(_metrics(eps), _tags(eps))["all"]
                rms = stats["rms_position_error_m"]
                row = {"track": track, "env_id": env_id, "policy": label, "kind": kind, "spec": spec,
                       "n": stats["n"], **{k: rms[k] for k in ("median", "median_ci", "mean", "mean_ci")},
                       "success": stats["success_rate"]}  # fmt: skip
                if run is not None and run.get("validation_suite") == NEAR_SELECTION:
                    row.update(policy=f"{label} (trained and chosen near singularities)",
                               validation_suite=NEAR_SELECTION, selected_at_timesteps=run["selected_at_timesteps"])
                rows.append(row)
    return {"suite": NEAR_SUITE, "sim": MAIN_SIM, "size": size, "rows": rows}


def near_singular_goal(rows: list[dict]) -> str:
    """The goal line of one (track, task): a learner with success at least the best controller's, lower mean."""
    classical = [r for r in rows if r["kind"] == "classical"]
    learners = [r for r in rows if r["kind"] != "classical"]
    if not classical or not learners:
        return "no learner scored"
    top = max(classical, key=lambda r: (r["success"]["value"], -r["mean"]))
    best = max(learners, key=lambda r: (r["success"]["value"], -r["mean"]))
    met = best["success"]["value"] >= top["success"]["value"] and best["mean"] < top["mean"]
    return (f"{'met' if met else 'missed'}: best learner {best['policy']} success {best['success']['value']:.0%}, "
            f"mean {_mm(best['mean'] * 1e3)} mm; best controller {top['policy']} success "
            f"{top['success']['value']:.0%}, mean {_mm(top['mean'] * 1e3)} mm"
            + ("" if met else f" (mean ratio {best['mean'] / top['mean']:.2g}x)"))  # fmt: skip


def near_singular_residual_goal(rows: list[dict]) -> list[str]:
    """The residual goal of one (track, task), a line per residual chosen on the near-singular validation suite.

    Met when it was chosen after step 0 (the untrained model is its base) and its test mean RMS is below its
    base controller's on the same references.
    """
    lines = []
    for r in rows:
        spec = _residual_base(r["kind"])
        if "selected_at_timesteps" not in r or spec is None:
            continue
        base = next(c for c in rows if c["kind"] == "classical" and c["spec"] == spec)
        met = r["selected_at_timesteps"] > 0 and r["mean"] < base["mean"]
        lines.append(f"Residual goal (chosen after step 0 on {r['validation_suite']}, test mean below its base's) "
                     f"{'met' if met else 'missed'}: {r['policy']}, chosen at step {r['selected_at_timesteps']}, "
                     f"mean {_mm(r['mean'] * 1e3)} mm against {base['policy']}'s {_mm(base['mean'] * 1e3)} mm "
                     f"({r['mean'] / base['mean']:.2g}x)")  # fmt: skip
    return lines


def render_near_singular(result: dict) -> list[str]:
    """The near-singular section of RESULTS.md (Markdown lines) from ``near_singular``."""
    lo, hi = NEAR_SINGULAR_DEG
    out = [
        f"## The near-singular test suite ({result['sim']} backend)\n",
        f"Feasible references within the speed limits whose exact path passes {lo} to {hi} degrees from the wrist "
        "singularity (line, circle) or the elbow singularity (figure-eight): `ur3_gym.suites`, `--suite "
        f"{result['suite']}`. The leaderboard's controllers and shipped models (one seed of each agent kind, "
        "selected on the validation suite, never on this one), and the agents trained on near-singular references "
        "(`reference_distribution=\"near-singular\"`) and chosen on the near-singular validation suite: the gated "
        "residuals (`residual_gate`: the correction acts only near a singularity; `bash baselines/leaderboard_runs.sh "
        "near-singular`) and the students of the singularities (`bash baselines/imitation_runs.sh "
        "realistic-dagger-near-singular`), each the seed of the lowest validation score. RMS position error "
        "[mm], median and mean with their 95 % bootstrap intervals, and success. Goals: a learner with success at "
        "least the best controller's and a lower mean RMS; each residual chosen after step 0 with a test mean "
        "below its base's. Regenerated by `python baselines/leaderboard.py --near-singular` into "
        "`baselines/results/leaderboard/near_singular.json`.\n",
    ]
    for track in TRACKS:
        for env_id in ur3_gym.ENV_IDS:
            rows = [r for r in result["rows"] if r["track"] == track and r["env_id"] == env_id]
            if not rows:
                continue
            out += [f"### {env_id}, {track} track (n = {rows[0]['n']})\n",
                    "| policy | median RMS pos [mm] | mean RMS pos [mm] | success |", "|---|---|---|---|"]
            for r in rows:
                out.append(f"| {r['policy']} | {_cell(r, 'median')} | {_cell(r, 'mean')} | {rate_cell(r['success'])} |")
            out += ["", f"- Goal {near_singular_goal(rows)}."]
            out += [f"- {line}." for line in near_singular_residual_goal(rows)] + [""]
    return out


def write_near_singular(result: dict, out: pathlib.Path = OUT, results_md: pathlib.Path = HERE / "RESULTS.md") -> None:
    """``near_singular.json`` beside ``leaderboard.json``, and its section of RESULTS.md between its markers."""
    (out / "near_singular.json").write_text(json.dumps(result, indent=2) + "\n")
    write_generated_section(results_md, NEAR_BEGIN, NEAR_END, render_near_singular(result))
    print(f"wrote {out / 'near_singular.json'} and its section of {results_md}")


def find_submissions(folder: pathlib.Path) -> tuple[list[pathlib.Path], list[pathlib.Path]]:
    """The submission files under ``folder``, and those left out: re-scores of ``--check`` and nested files.

    A file marked ``check_of`` is a re-score, and a ``submission.json`` inside another submission's folder (the
    ``check/`` folder older versions of ``--check`` wrote there) is one too: counting either would rank a
    submission twice.
    """
    files = sorted(pathlib.Path(folder).rglob(SUBMISSION_FILE))
    homes = {f.parent for f in files}
    kept, skipped = [], []
    for file in files:
        nested = any(parent in homes for parent in file.parent.parents)
        (skipped if nested or "check_of" in json.loads(file.read_text()) else kept).append(file)
    return kept, skipped


def _submissions_command(parser, folder: pathlib.Path, board: pathlib.Path) -> int:
    """``--submissions FOLDER``: every submission.json under it placed among the published rows (re-scores not)."""
    files, skipped = find_submissions(folder)
    if not files:
        parser.error(f"--submissions {folder}: no {SUBMISSION_FILE} under it"
                     + (f" other than {len(skipped)} re-score(s) of --check" if skipped else ""))  # fmt: skip
    if skipped:
        print(f"left out {len(skipped)} re-score(s) of --check: {', '.join(map(str, skipped))}\n")
    for file in files:
        submission = json.loads(file.read_text())
        print(f"## {submission['name']} ({submission['spec']}; {file})\n")
        print("\n".join(placement(submission, board)))
    return 0


def _add_command(args, runs: list[dict], out: pathlib.Path, models: pathlib.Path) -> int:
    """``--add``: the runs' agent kinds scored into the stored board (``add_agents``)."""
    if not runs:
        raise SystemExit(f"error: --add: no finished runs of tracks {args.track} in {', '.join(args.sweep)}")
    add_agents(runs, out, models)
    return 0


def _ceiling_command(args, out: pathlib.Path) -> int:
    """``--ceiling``: the ceiling rows scored into the stored leaderboard.json (its other rows stay)."""
    stored = out / "leaderboard.json"
    if not stored.is_file():
        raise SystemExit(f"error: --ceiling adds rows to a stored leaderboard; {stored} is missing")
    data = json.loads(stored.read_text())
    data["ceiling"] = score_ceiling(out, args.size)
    # Its step times are not --retime's any more: the step note says what they are only after another --retime.
    dropped = data.pop("step_time", None) is not None
    stored.write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote the ceiling rows into {stored} (python baselines/results.py renders them"
          + ("; leaderboard.py --retime measures every row's step time alike again)" if dropped else ")"))
    return 0


def _near_singular_command(args, out: pathlib.Path, models: pathlib.Path) -> int:
    """``--near-singular``: the shipped models of the stored leaderboard and the controllers on ``NEAR_SUITE``."""
    stored = out / "leaderboard.json"
    if not stored.is_file():
        raise SystemExit(f"error: --near-singular scores the models of a stored leaderboard; {stored} is missing")
    runs = shipped_runs(json.loads(stored.read_text()), models, args.track, args.env)
    chosen_near = [r for r in finished_runs(*map(pathlib.Path, args.sweep))
                   if r["validation_suite"] == NEAR_SELECTION and r["track"] in args.track]  # fmt: skip
    if chosen_near:
        ship_near_singular_agents(chosen_near, models)
    runs += [r for r in near_singular_agents(models)
             if r["track"] in args.track and (args.env is None or r["env_id"] in args.env)]  # fmt: skip
    result = near_singular(runs, out, args.size)
    write_near_singular(result, out, HERE / "RESULTS.md" if out == OUT else out / "RESULTS.md")
    return 0


def main(argv: list[str] | None = None, out: pathlib.Path = OUT, models: pathlib.Path = HERE / "models") -> None:
    """Command-line entry point (``out``, ``models``: where the results and model copies go)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    # One thread unless UR3_GYM_TORCH_THREADS says otherwise: the agents act on one observation at a time, where
    # more threads only add contention (and inflate the step times the leaderboard reports).
    set_torch_threads()
    if args.submit is not None or args.check is not None:
        return _submission_command(parser, args, out)
    if args.submissions is not None:
        return _submissions_command(parser, args.submissions, out)
    if args.replot or args.retime:  # from the stored files alone
        return _stored_command(args, out, models)
    sweeps = [pathlib.Path(p) for p in args.sweep]
    if args.near_singular:
        return _near_singular_command(args, out, models)
    if args.ceiling:
        return _ceiling_command(args, out)
    runs = [r for r in finished_runs(*sweeps) if args.env is None or r["env_id"] in args.env]
    runs = [r for r in runs if r["track"] in args.track]
    if args.add:
        return _add_command(args, runs, out, models)
    stored = out / "leaderboard.json"
    shipped = not runs and stored.is_file()
    if shipped:
        runs = shipped_runs(json.loads(stored.read_text()), models, args.track, args.env)
        print(f"no finished runs in {', '.join(map(str, sweeps))}: scoring the {len(runs)} shipped models of "
              f"{models / 'leaderboard'} (one seed of each agent kind; the pooled rows stored stay)", file=sys.stderr)
    if not runs:
        raise SystemExit(f"error: no finished runs of tracks {args.track}"
                         + (f" and tasks {args.env}" if args.env else "") + f" in {', '.join(map(str, sweeps))} "
                         "(bash baselines/leaderboard_runs.sh, bash baselines/imitation_runs.sh)")  # fmt: skip
    rows = []
    for track in [t for t in TRACKS if any(r["track"] == t for r in runs)]:
        sims = args.sim if track == "ideal" else [s for s in args.sim if s == MAIN_SIM]
        if not sims:
            print(f"the {track} track is scored on the kinematic backend only: not scored", file=sys.stderr)
            continue
        mine = [r for r in runs if r["track"] == track]
        rows += score(mine, sims, args.pybullet_size, out, args.size, batch=not args.no_batch, workers=args.workers,
                      ray=args.ray, track=track)  # fmt: skip
        if not shipped:
            copy_models(mine, models_folder(models, track))
    pybullet_size = args.pybullet_size
    kept_runs = []
    ceiling = json.loads(stored.read_text()).get("ceiling", []) if stored.is_file() else []  # kept: --ceiling's
    if stored.is_file():  # keep the stored rows of the (track, task, backend) triples not scored now, in task order
        old = json.loads(stored.read_text())
        redone = {_table_key(r) for r in rows}
        # Scoring shipped models rescores one seed of each kind: the stored rows of the seeds pooled stay.
        kept = [r for r in old["rows"] if _table_key(r) not in redone
                or (shipped and r["kind"].endswith("-pooled"))]
        rows = kept + rows
        scored = set() if shipped else {(r["track"], r["env_id"]) for r in runs}
        kept_runs = [r for r in old.get("runs", []) if (_track(r), r["env_id"]) not in scored]
        if all(backend(s).batched for s in args.sim):  # no per-process backend rescored: keep its subset size
            pybullet_size = old.get("pybullet_size")
        if kept:
            triples = sorted({f"{r['env_id']} {_track(r)} {r['sim']}" for r in kept})
            print(f"kept the stored rows of {', '.join(triples)} (not rescored: runs finished since then are not "
                  "in them)", file=sys.stderr)  # fmt: skip
        order = {env_id: i for i, env_id in enumerate(ur3_gym.ENV_IDS)}
        rows = _place_pooled(sorted(rows, key=lambda r: order.get(r["env_id"], len(order))))
    data = {
        "sweeps": [str(p) for p in sweeps],
        "size": args.size,
        "pybullet_size": pybullet_size,
        "anchor": ANCHOR,
        "test_seed": TEST_SEED,
        "runs": kept_runs + ([] if shipped else [{k: v for k, v in r.items() if k != "path"} for r in runs]),
        "rows": rows,
        "ceiling": ceiling,
    }
    (out / "leaderboard.json").write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {out / 'leaderboard.json'}")
    write_engines(data, out, HERE / "RESULTS.md" if out == OUT else out / "RESULTS.md")


if __name__ == "__main__":
    raise SystemExit(main())
