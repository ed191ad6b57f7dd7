"""Scoring the board: the controllers and the agents of a track on the test suite, into its entries.

For every track, task and backend, ``score`` evaluates the track's controllers (``Track.classical``) and every
learned agent on the test suite (``evaluate``, ``suites=("test",)``) into the board's folder, and builds the
entries (``entries``): one per controller and, per agent kind, an entry for the seed chosen on the validation
suite and, with several seeds, an entry of the seeds pooled (each reference's metrics averaged over the seeds,
then the suite statistics over the references, so the intervals resample references, the unit the suite draws).
``score_board`` merges a scoring into the stored board: the entries of the agents scored are replaced, every
other entry stays (``entries.merge_entries``); ``adding.add_agents`` scores new agent kinds into it alone.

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
from ur3_gym.evaluation import EvaluationConfig, evaluate, versions
from ur3_gym.evaluation.reports import replot_report
from ur3_gym.leaderboard.board import BoardPaths, read_board, write_board
from ur3_gym.leaderboard.entries import (
    ENTRIES_KEY,
    TEST_SUITE,
    entries_of,
    make_entry,
    merge_entries,
    model_info,
)
from ur3_gym.leaderboard.goals import ANCHOR
from ur3_gym.leaderboard.rows import (
    STEP_KEYS,
    pool_seeds,
    read_episodes,
    reference_metrics,
    reference_tags,
    step_times,
    table_row,
    wins,
)
from ur3_gym.leaderboard.runs import agent_spec, model_file, plot_labels, selection_score, short_kind
from ur3_gym.leaderboard.shipping import model_name, ship_runs
from ur3_gym.leaderboard.tracks import IDEAL, MAIN_SIM, TRACKS, get_track, track_name
from ur3_gym.sim import backend

__all__ = ["SuiteSettings", "agent_rows", "ray_map", "replot", "run_entries", "score", "score_board"]

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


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
    """Evaluate a track's controllers and agents on the test suite; the board's entries, per task and backend.

    Args:
        runs: ``runs.finished_runs`` of this track (or ``shipping.shipped_runs``).
        out: The board's folder: the evaluations go to ``out/<track folder>/<sim>/<env id>/``.
        track: The track's name (its env options, test seeds and controllers: ``tracks.Track``).
        settings: The backends, the suite sizes and where the episodes run (default ``SuiteSettings()``).
    """
    settings = settings or SuiteSettings()
    the_track = get_track(track)
    map_tasks = ray_map if settings.ray or os.environ.get("RAY_ADDRESS") else None
    entries = []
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
            base = {"env_id": env_id, "sim": sim, "track": track}
            agents = list(zip(mine, agent_specs, strict=True))
            entries += table_entries(base, TEST_SUITE, k, specs, agents, read_episodes(folder / env_id), step)
    return entries


def table_entries(base: dict, suite: str, size: int | None, specs: list[str], agents: list[tuple[dict, str]],
                  episodes: dict, step: dict) -> list[dict]:  # fmt: skip
    """One evaluated table's entries: each controller's, then each agent kind's (``agent_rows``, ``run_entries``).

    Args:
        base: The table's fields (``env_id``, ``sim``, ``track``), in the order its entries store them.
        suite: The suite scored.
        size: Its references scored (None: all).
        specs: The controllers' specs.
        agents: (run, its policy spec) of every agent on the table.
        episodes: The evaluation's episodes (``read_episodes``).
        step: Each policy's step times (``step_times``).
    """
    env_id, sim = base["env_id"], base["sim"]
    scored_with = versions()
    entries = []
    for spec in specs:
        eps = episodes[(env_id, sim, spec)]
        row = {**base, **table_row(spec, "classical", reference_metrics(eps), reference_tags(eps), step[spec],
                                   suite_size=size, spec=spec)}  # fmt: skip
        entries.append(make_entry(row, suite, "controller", spec, versions=scored_with))
    for kind in dict.fromkeys(r["kind"] for r, _ in agents):
        group = [(r, s) for r, s in agents if r["kind"] == kind]
        rows = [{**base, **row} for row in agent_rows(kind, group, episodes, env_id, sim, specs, step, size)]
        entries += run_entries(rows, [r for r, _ in group], suite, scored_with)
    return entries


def run_entries(rows: list[dict], runs: list[dict], suite: str, scored_with: dict) -> list[dict]:
    """A kind's entries from its rows (``agent_rows``, with their table's fields): its runs, model and versions.

    Args:
        rows: The kind's chosen row and, with several seeds, its pooled row.
        runs: Its runs, one a seed.
        suite: The suite scored.
        scored_with: The library versions it was scored with (``evaluation.versions``).
    """
    chosen = next(r for r in runs if r["run"] == rows[0]["run"])
    file = model_file(chosen)  # its shipped copy where it has one
    model = {"model": model_info(file)} if file.is_file() else {}
    names = [r["run"] for r in sorted(runs, key=lambda r: r["seed"])]
    return [make_entry(row, suite, "run", row["agent"], runs=[row["run"]] if "run" in row else names, **model,
                       versions=scored_with) for row in rows]  # fmt: skip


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
    chosen_on = chosen.get("validation_suite", "validation")
    if chosen_on != "validation":  # chosen on another suite (the near-singular agents): the entry says which
        info["validation_suite"] = chosen_on
    rows = [table_row(
        f"{short_kind(kind)}, seed {chosen['seed']} (chosen on {chosen_on}{at_zero})",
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


def score_board(runs: list[dict], paths: BoardPaths, settings: SuiteSettings, sweeps,
                shipped: bool = False) -> dict:  # fmt: skip
    """Score ``runs`` on every track they are of, merge the entries into the stored board and write it.

    Each track is scored on the backends of ``settings`` that it takes (``Track.every_backend``; a track left
    with none is not scored). Unless the runs are the shipped models themselves, the chosen seed's model of each
    kind is shipped first (``shipping.ship_runs``) and scored as that file. The entries scored replace the stored
    entries of their keys (``shipped``: of their keys and kinds, so that the stored pooled entries stay); every
    other stored entry stays, and so do the stored runs of the (track, task, kind) not scored and the ceiling rows.

    Args:
        runs: The runs to score (``runs.finished_runs``, or ``shipping.shipped_runs``).
        paths: The board's folder (the evaluations, ``leaderboard.json``) and the shipped models' folder.
        settings: The backends, suite sizes and where the episodes run.
        sweeps: The sweep folders the runs came from (recorded).
        shipped: The runs are the shipped models of the stored board (one seed of each kind).

    Returns:
        The board, as written to ``paths.board_file``.
    """
    entries = []
    for track in [t for t in TRACKS.values() if any(r["track"] == t.name for r in runs)]:
        sims = settings.sims if track.every_backend else tuple(s for s in settings.sims if s == MAIN_SIM)
        if not sims:
            print(f"the {track.name} track is scored on the {MAIN_SIM} backend only: not scored", file=sys.stderr)
            continue
        mine = [r for r in runs if r["track"] == track.name]
        if not shipped:
            ship_runs(mine, paths, TEST_SUITE)
        entries += score(mine, paths.out, track.name, dataclasses.replace(settings, sims=sims))
    old = read_board(paths.out) if paths.board_file.is_file() else {}
    pybullet_size = settings.pybullet_size
    if old and all(backend(s).batched for s in settings.sims):  # no per-process backend rescored: keep its size
        pybullet_size = old.get("pybullet_size")
    scored = set() if shipped else {(r["track"], r["env_id"], r["kind"]) for r in runs}
    kept_runs = [r for r in old.get("runs", []) if (track_name(r), r["env_id"], r["kind"]) not in scored]
    data = {
        # A rescore's step times are its evaluation's: the note of --retime's (``step_time``) no longer holds.
        **{k: v for k, v in old.items() if k not in ("runs", ENTRIES_KEY, "step_time")},
        "sweeps": [str(p) for p in sweeps],
        "size": settings.size,
        "pybullet_size": pybullet_size,
        "anchor": ANCHOR,
        "test_seed": {t.name: t.test_seed for t in TRACKS.values()},
        "runs": kept_runs + ([] if shipped else [{k: v for k, v in r.items() if k != "path"} for r in runs]),
        ENTRIES_KEY: merge_entries(entries_of(old), entries, by_kind=shipped, order=ur3_gym.ENV_IDS),
        "ceiling": old.get("ceiling", []),  # kept: --ceiling's
    }
    print(f"wrote {write_board(paths.out, data)}")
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
    # The run of each agent spec: by its folder name (the spec's model file is RUN/best_model.zip), or the shipped
    # run whose file it is.
    env_id = folder.parent.parent.name if folder.parent.name == "entries" else folder.name
    mine_runs = [r for r in runs if r["env_id"] == env_id and track_name(r) == track]
    by_name = {r["run"]: r for r in mine_runs}
    by_file = {model_name(r["env_id"], r["kind"]): r for r in mine_runs if r.get("shipped")}
    mine = []
    for text in policies:
        algo, _, path = text.partition(":")
        file = pathlib.Path(path)
        run = (by_name.get(file.parent.name) or by_file.get(file.name)) if path else None
        if run is None or algo != run["algo"]:
            continue
        mine.append({**run, "model": path} if run["run"] != file.parent.name else {**run, "path": str(file.parent)})
    return replot_report(folder, plot_labels(mine))
