"""Scoring the board: the controllers and the agents of a track on the test suite, into its table rows.

For every track, task and backend, ``score`` evaluates the track's controllers (``Track.classical``) and every
learned agent on the test suite (``evaluate``, ``suites=("test",)``) into the board's folder, and builds the
rows: one per controller and, per agent kind, a row for the seed chosen on the validation suite and, with
several seeds, a row of the seeds pooled (each reference's metrics averaged over the seeds, then the suite
statistics over the references, so the intervals resample references, the unit the suite draws).
``score_board`` merges a scoring into the stored board (the rows of tables not scored stay); ``add_agents``
scores new agent kinds into it and leaves every other row as stored.

The kinematic suites run as one batch of the native vector env, the PyBullet ones in worker processes (the
records of the per-episode path, which ``batch=False, workers=1`` gives); with ``ray`` or ``RAY_ADDRESS`` set,
each (task, backend, policy) is a Ray remote function instead (``ray_map``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import sys
from dataclasses import dataclass

import numpy as np

import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.evaluation.reports import replot_report
from ur3_gym.leaderboard.board import BoardPaths, read_board, write_board
from ur3_gym.leaderboard.goals import ANCHOR
from ur3_gym.leaderboard.rows import (
    STEP_KEYS,
    pool_seeds,
    read_episodes,
    reference_metrics,
    reference_tags,
    step_times,
    table_key,
    table_row,
    wins,
)
from ur3_gym.leaderboard.runs import agent_spec, plot_labels, selection_score, short_kind
from ur3_gym.leaderboard.shipping import copy_models, model_name, models_folder
from ur3_gym.leaderboard.timing import RETIME_SIZE, retime
from ur3_gym.leaderboard.tracks import IDEAL, MAIN_SIM, TRACKS, get_track, track_name
from ur3_gym.sim import backend

__all__ = ["ENTRIES", "SuiteSettings", "add_agents", "agent_rows", "place_pooled", "ray_map", "replot", "score",
           "score_board"]  # fmt: skip

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
ENTRIES = "entries"  # a task's folder of added agents' evaluations, one subfolder an agent kind (add_agents)


@dataclass(frozen=True)
class SuiteSettings:
    """How a scoring runs the test suites: the backends, how many references, and where the episodes run.

    Attributes:
        sims: The backends (a track without ``every_backend`` is scored on ``MAIN_SIM`` only).
        size: Test references on the batched backend (the first K; default all).
        pybullet_size: Test references on the backends where each env steps by itself, PyBullet and MuJoCo
            (the first K; default all).
        progress: Print each evaluation's progress.
        batch: Kinematic suites as one batch of the native vector env (False: episode by episode).
        workers: Processes for the PyBullet episodes (default the cores).
        ray: Each (task, backend, policy) as a Ray remote function (``ray_map``), as also when ``RAY_ADDRESS``
            is set.
    """

    sims: tuple[str, ...] = (MAIN_SIM,)
    size: int | None = None
    pybullet_size: int | None = None
    progress: bool = True
    batch: bool = True
    workers: int | None = None
    ray: bool = False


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


def score(runs: list[dict], out: pathlib.Path, track: str = IDEAL.name,
          settings: SuiteSettings | None = None) -> list[dict]:  # fmt: skip
    """Evaluate a track's controllers and agents on the test suite; the board's rows, per task and backend.

    Args:
        runs: ``runs.finished_runs`` of this track (or ``shipping.shipped_runs``).
        out: The board's folder: the evaluations go to ``out/<track folder>/<sim>/<env id>/``.
        track: The track's name (its env options, test seeds and controllers: ``tracks.Track``).
        settings: The backends, the suite sizes and where the episodes run (default ``SuiteSettings()``).
    """
    settings = settings or SuiteSettings()
    the_track = get_track(track)
    map_tasks = ray_map if settings.ray or os.environ.get("RAY_ADDRESS") else None
    rows = []
    env_ids = [env_id for env_id in ur3_gym.ENV_IDS if any(r["env_id"] == env_id for r in runs)]
    specs = list(the_track.classical)
    for sim in settings.sims:
        folder = out / the_track.folder / sim
        # One evaluation per task: each task has its own agents.
        for env_id in env_ids:
            mine = [r for r in runs if r["env_id"] == env_id]
            agent_specs = [agent_spec(r) for r in mine]
            k = settings.size if backend(sim).batched else settings.pybullet_size  # a subset where envs step alone
            print(f"test suite: {env_id} ({track} track, {sim}), {len(specs)} controllers and {len(mine)} agents",
                  file=sys.stderr)  # fmt: skip
            records = evaluate(EvaluationConfig([env_id], specs + agent_specs, sims=(sim,), suites=("test",),
                                                suite_size=k, seed=the_track.test_seed,
                                                env_kwargs=dict(the_track.env_kwargs), out=folder / env_id,
                                                plots=True, progress=settings.progress, labels=plot_labels(mine),
                                                batch=settings.batch, workers=settings.workers,
                                                map_tasks=map_tasks))  # fmt: skip
            step = {r["policy"]: step_times(r) for r in records}
            episodes = read_episodes(folder / env_id)
            base = {"env_id": env_id, "sim": sim, "track": track}
            for spec in specs:
                eps = episodes[(env_id, sim, spec)]
                rows.append({**base, **table_row(spec, "classical", reference_metrics(eps), reference_tags(eps),
                                                 step[spec], suite_size=k, spec=spec)})  # fmt: skip
            for kind in dict.fromkeys(r["kind"] for r in mine):
                group = [(r, s) for r, s in zip(mine, agent_specs, strict=True) if r["kind"] == kind]
                rows += [{**base, **row} for row in agent_rows(kind, group, episodes, env_id, sim, specs, step, k)]
    return rows


def agent_rows(kind, group, episodes, env_id, sim, specs, step, k) -> list[dict]:
    """An agent kind's rows: its seed chosen on validation and, with several seeds, the seeds pooled.

    Args:
        kind: The agent kind.
        group: Its (run, policy spec) pairs, one a seed.
        episodes: The table's evaluation episodes (``rows.read_episodes``), the controllers' and the seeds'.
        env_id: The task.
        sim: The backend.
        specs: The controllers' specs (the chosen row counts its wins against them).
        step: The step times (``rows.step_times``) by policy spec.
        k: The suite size scored (None: all).
    """
    chosen, chosen_spec = min(group, key=lambda g: selection_score(g[0]))
    student = chosen.get("student", False)
    eps = episodes[(env_id, sim, chosen_spec)]
    at_zero = "" if student or chosen["selected_at_timesteps"] else ", at step 0: the untrained model"
    info = {"agent": kind, "algo": chosen["algo"], "expert": chosen.get("expert"), "suite_size": k}
    rows = [table_row(
        f"{short_kind(kind)}, seed {chosen['seed']} (chosen on validation{at_zero})",
        "student" if student else "learned", reference_metrics(eps), reference_tags(eps), step[chosen_spec], **info,
        seeds=[chosen["seed"]], run=chosen["run"], spec=chosen_spec,
        selected_at_timesteps=chosen["selected_at_timesteps"],
        validation_median_rms_position_error_m=chosen["validation_median_rms_position_error_m"],
        wall_time_s=chosen["wall_time_s"], wins=wins(eps, [episodes[(env_id, sim, c)] for c in specs]))]  # fmt: skip
    if len(group) < 2:  # one seed: the pooled row would repeat the chosen one
        return rows
    pooled, tags = pool_seeds([episodes[(env_id, sim, s)] for _, s in group])
    zero = 0 if student else sum(r["selected_at_timesteps"] == 0 for r, _ in group)
    if zero == len(group):
        untrained = ", all at step 0: the untrained model"
    else:
        untrained = f", {zero} of them at step 0" if zero else ""
    rows.append(table_row(
        f"{short_kind(kind)}, {len(group)} seeds pooled{untrained}", "student-pooled" if student else "learned-pooled",
        pooled, tags, {k: float(np.mean([step[s][k] for _, s in group])) for k in STEP_KEYS}, **info,
        seeds=sorted(r["seed"] for r, _ in group),
        wall_time_s=max(r["wall_time_s"] for r, _ in group)))  # fmt: skip
    return rows


def place_pooled(rows: list[dict]) -> list[dict]:
    """The rows with each pooled row right after its kind's chosen row of the same table, where there is one.

    A rescore of the shipped models keeps the stored pooled rows, which would otherwise stand before the new rows.
    """

    def table(r):
        return *table_key(r), r.get("agent")

    placed = [r for r in rows if not r["kind"].endswith("-pooled")]
    for row in [r for r in rows if r["kind"].endswith("-pooled")]:
        chosen = row["kind"].removesuffix("-pooled")
        at = next((i for i, r in enumerate(placed) if r["kind"] == chosen and table(r) == table(row)), None)
        if at is None:  # no chosen row of its kind: after the last row of its table, or at the end
            at = max((i for i, r in enumerate(placed) if table(r)[:3] == table(row)[:3]), default=len(placed) - 1)
        placed.insert(at + 1, row)
    return placed


def _merge_stored(rows: list[dict], runs: list[dict], old: dict, shipped: bool) -> tuple[list[dict], list[dict]]:
    """The new rows among the stored board's rows of the tables not scored now, and the stored runs kept."""
    redone = {table_key(r) for r in rows}
    # Scoring shipped models rescores one seed of each kind: the stored rows of the seeds pooled stay.
    kept = [r for r in old["rows"] if table_key(r) not in redone or (shipped and r["kind"].endswith("-pooled"))]
    scored = set() if shipped else {(r["track"], r["env_id"]) for r in runs}
    kept_runs = [r for r in old.get("runs", []) if (track_name(r), r["env_id"]) not in scored]
    if kept:
        triples = sorted({f"{r['env_id']} {track_name(r)} {r['sim']}" for r in kept})
        print(f"kept the stored rows of {', '.join(triples)} (not rescored: runs finished since then are not "
              "in them)", file=sys.stderr)  # fmt: skip
    order = {env_id: i for i, env_id in enumerate(ur3_gym.ENV_IDS)}  # the stored rows and the new, in task order
    return place_pooled(sorted(kept + rows, key=lambda r: order.get(r["env_id"], len(order)))), kept_runs


def score_board(runs: list[dict], paths: BoardPaths, settings: SuiteSettings, sweeps,
                shipped: bool = False) -> dict:  # fmt: skip
    """Score ``runs`` on every track they are of, merge the rows into the stored board and write it.

    Each track is scored on the backends of ``settings`` that it takes (``Track.every_backend``; a track left
    with none is not scored); the chosen seeds' models are shipped (``shipping.copy_models``) unless the runs
    are the shipped models themselves. The stored rows of the (track, task, backend) tables not scored now stay,
    and so do the stored pooled rows when ``shipped``, the stored runs of the (track, task) pairs not scored, and
    the ceiling rows.

    Args:
        runs: The runs to score (``runs.finished_runs``, or ``shipping.shipped_runs``).
        paths: The board's folder (the evaluations, ``leaderboard.json``) and the shipped models' folder.
        settings: The backends, suite sizes and where the episodes run.
        sweeps: The sweep folders the runs came from (recorded).
        shipped: The runs are the shipped models of the stored board (one seed of each kind).

    Returns:
        The board, as written to ``paths.board_file``.
    """
    rows = []
    for track in [t for t in TRACKS.values() if any(r["track"] == t.name for r in runs)]:
        sims = settings.sims if track.every_backend else tuple(s for s in settings.sims if s == MAIN_SIM)
        if not sims:
            print(f"the {track.name} track is scored on the {MAIN_SIM} backend only: not scored", file=sys.stderr)
            continue
        mine = [r for r in runs if r["track"] == track.name]
        rows += score(mine, paths.out, track.name, dataclasses.replace(settings, sims=sims))
        if not shipped:
            copy_models(mine, models_folder(paths.models, track.name))
    pybullet_size, kept_runs, ceiling = settings.pybullet_size, [], []
    if paths.board_file.is_file():
        old = read_board(paths.out)
        ceiling = old.get("ceiling", [])  # kept: --ceiling's
        rows, kept_runs = _merge_stored(rows, runs, old, shipped)
        if all(backend(s).batched for s in settings.sims):  # no per-process backend rescored: keep its subset size
            pybullet_size = old.get("pybullet_size")
    data = {
        "sweeps": [str(p) for p in sweeps],
        "size": settings.size,
        "pybullet_size": pybullet_size,
        "anchor": ANCHOR,
        "test_seed": {t.name: t.test_seed for t in TRACKS.values()},
        "runs": kept_runs + ([] if shipped else [{k: v for k, v in r.items() if k != "path"} for r in runs]),
        "rows": rows,
        "ceiling": ceiling,
    }
    print(f"wrote {write_board(paths.out, data)}")
    return data


def add_agents(runs: list[dict], out: pathlib.Path, models: pathlib.Path, progress: bool = True) -> dict:
    """Score the agent kinds of ``runs`` into the stored board: their rows added or replaced, every other row kept.

    Each kind is evaluated alone, on its table's test suite (its stored controllers' size, seeds and options,
    the main backend), into ``<task folder>/entries/<kind>/``; its reference-by-reference wins are counted
    against the controllers' stored episodes. The rows of the same kind on that table are replaced, the others
    (controllers, other agents, pooled rows of other kinds, the ceiling) stay as stored, byte for byte; its
    chosen seed's model is shipped as its own file only (``copy_models(only=True)``), its runs replace the
    stored runs of its kind, and its step times are measured as ``timing.retime`` measures every row.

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
    data = read_board(out)
    rows, new_rows = data["rows"], []
    for track, env_id in dict.fromkeys((r["track"], r["env_id"]) for r in runs):
        key = (track, env_id, MAIN_SIM)
        classical = [r for r in rows if table_key(r) == key and r["kind"] == "classical"]
        if not classical:
            raise SystemExit(f"error: --add: the stored board has no {track}-track table of {env_id} on {MAIN_SIM} "
                             "to add to (score the track first: python baselines/leaderboard.py)")  # fmt: skip
        the_track = get_track(track)
        folder = out / the_track.folder / MAIN_SIM / env_id
        controllers = read_episodes(folder)
        specs = [r.get("spec", r["policy"]) for r in classical]
        k = classical[0].get("suite_size")
        mine = [r for r in runs if (r["track"], r["env_id"]) == (track, env_id)]
        for kind in dict.fromkeys(r["kind"] for r in mine):
            group = [r for r in mine if r["kind"] == kind]
            agent_specs = [agent_spec(r) for r in group]
            entry = folder / ENTRIES / model_name(env_id, kind).removesuffix(".zip")
            print(f"adding {kind} to the {track}-track table of {env_id} ({len(group)} runs)", file=sys.stderr)
            records = evaluate(EvaluationConfig([env_id], agent_specs, sims=(MAIN_SIM,), suites=("test",), suite_size=k,
                                                seed=the_track.test_seed, env_kwargs=dict(the_track.env_kwargs),
                                                out=entry, plots=True, progress=progress,
                                                labels=plot_labels(group)))  # fmt: skip
            step = {r["policy"]: step_times(r) for r in records}  # until retime below measures them as the others
            episodes = {**controllers, **read_episodes(entry)}
            base = {"env_id": env_id, "sim": MAIN_SIM, "track": track}
            added = [{**base, **row} for row in agent_rows(kind, list(zip(group, agent_specs, strict=True)), episodes,
                                                           env_id, MAIN_SIM, specs, step, k)]  # fmt: skip
            copy_models(group, models_folder(models, track), only=True)
            rows = [r for r in rows if not (table_key(r) == key and r.get("agent") == kind)]
            at = max(i for i, r in enumerate(rows) if table_key(r) == key)
            rows[at + 1:at + 1] = added
            new_rows += added
            data["runs"] = [r for r in data.get("runs", []) if (track_name(r), r["env_id"], r["kind"]) != (
                track, env_id, kind)]  # fmt: skip
            data["runs"] += [{field: v for field, v in r.items() if field != "path"} for r in group]
    # The new rows' step times as --retime measures every row (its size, one process, one observation at a time).
    size = (data.get("step_time") or {}).get("references", RETIME_SIZE)
    retime({"rows": new_rows}, models, size)
    data["rows"] = rows
    write_board(out, data)
    print(f"wrote {stored} ({len(new_rows)} rows added or replaced); python baselines/results.py renders RESULTS.md")
    return data


def replot(out: pathlib.Path) -> list[pathlib.Path]:
    """The plots of every stored evaluation under ``out`` drawn again from its files, the agents named short.

    The labels come from ``leaderboard.json``'s runs (their sweep folders need not exist any more).
    """
    data = read_board(out)
    written = []
    for track in TRACKS.values():
        for summary in sorted((out / track.folder).glob("*/*/summary.json")):
            written += _replot_folder(summary.parent, track.name, data["runs"])
    return written


def _replot_folder(folder: pathlib.Path, track: str, runs: list[dict]) -> list[pathlib.Path]:
    policies = json.loads((folder / "summary.json").read_text())["suite"]["policies"]
    # The run of each agent spec, by its folder name (the spec's model file is RUN/best_model.zip).
    by_name = {r["run"]: r for r in runs if r["env_id"] == folder.name and track_name(r) == track}
    mine = []
    for text in policies:
        algo, _, path = text.partition(":")
        run = by_name.get(pathlib.Path(path).parent.name) if path else None
        if run is not None and algo == run["algo"]:
            mine.append({**run, "path": str(pathlib.Path(path).parent)})
    return replot_report(folder, plot_labels(mine))
