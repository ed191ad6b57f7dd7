"""The test-suite leaderboard: classical controllers and the learned agents of a sweep on held-out references.

Usage: ``python baselines/leaderboard.py [--sweep runs/leaderboard] [--sim kinematic pybullet] [--env ID ...]``;
``python baselines/leaderboard.py --replot`` only draws the stored evaluations' plots again, from their files.

1. Reads the sweep folder of ``baselines/sweep.py`` (its ``sweep.json`` and run folders): every finished run's
   ``best_model.zip``, chosen on the validation suite during training, is a learned agent; runs are grouped
   into agent kinds (algorithm and residual base).
2. For every task and backend, evaluates the built-in controllers (``CLASSICAL``) and every learned agent on the
   test suite (``evaluate.py --suite test``: 100 references a task; ``--size`` / ``--pybullet-size`` K take the
   first K) into ``baselines/results/leaderboard/<sim>/`` (summary.json, episodes.csv,
   results.md and the per-reference plots of ``evaluate``). The agents were trained on the kinematic backend;
   on PyBullet they run zero-shot. The kinematic suites run as one batch of the native vector env, the
   PyBullet ones in ``--workers`` processes (the records of the per-episode path, which ``--no-batch
   --workers 1`` gives); with ``--ray`` or ``RAY_ADDRESS`` set, each (task, backend, policy) is a Ray remote
   function instead (``ray_map``), on a local Ray or the cluster of ``RAY_ADDRESS``, as ``sweep.py`` trains.
3. Writes ``baselines/results/leaderboard/leaderboard.json``: per task and backend one row per controller, and
   per agent kind a row for the seed chosen on the validation suite and, with several seeds, a row of the seeds
   pooled (each reference's metrics averaged over the seeds, then the suite statistics over the references, so
   the intervals resample references, the unit the suite draws); the hard subset likewise; and the trials of the
   sweep with their budgets and wall times. ``baselines/results.py`` renders it at the top of RESULTS.md.
4. Copies the chosen seed's model of each agent kind and task to ``baselines/models/leaderboard/``.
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
from ur3_gym.cliutil import ArgumentParser, positive_int
from ur3_gym.evaluation import evaluate
from ur3_gym.evaluation.parallel import default_workers
from ur3_gym.evaluation.reports import ci_cell, rate_cell, replot_report
from ur3_gym.evaluation.stats import suite_statistics

HERE = pathlib.Path(__file__).resolve().parent
OUT = HERE / "results" / "leaderboard"
CLASSICAL = (
    "analytic-ik",
    "clik-pinv:gain=10",
    "clik-transpose:gain=10",
    "clik-dls:gain=10,damping=0.05",
    "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05",
)
ANCHOR = "clik-dls:gain=10,damping=0.05"  # goal 1 of the protocol compares the best agent with this one
EPISODE_KEYS = ("rms_position_error_m", "rms_orientation_error_rad", "max_position_error_m", "success")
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
    else:
        kind = f"{cfg['algo']} pure"
    sim = cfg["env_kwargs"].get("sim", "pybullet")
    return kind if sim == "kinematic" else f"{kind} ({sim}-trained)"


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
        return f"{r['algo']}:{pathlib.Path(r['path']) / 'best_model.zip'}"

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


def finished_runs(sweep: pathlib.Path) -> list[dict]:
    """The sweep's finished runs with a best model: folder, config, kind, selection score, wall time."""
    runs = []
    for status_file in sorted(sweep.glob("*/status.json")):
        run = status_file.parent
        status = json.loads(status_file.read_text())
        if status.get("state") != "finished" or not (run / "best_model.zip").is_file():
            print(f"skipping {run.name}: {status.get('state')}", file=sys.stderr)
            continue
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        if cfg.get("model_selection") != "validation":  # trained on the fixed reference: not this protocol's agent
            print(f"skipping {run.name}: model selection {cfg.get('model_selection')!r}, not 'validation'",
                  file=sys.stderr)  # fmt: skip
            continue
        with (run / "eval" / "curve.csv").open() as f:
            curve = list(csv.DictReader(f))
        # The first row of the lowest score, as the selection callback kept it (strictly lower replaces).
        best = min(curve, key=lambda r: float(r["rms_position_error_m"]))
        runs.append({
            "run": run.name, "path": str(run), "env_id": cfg["env_id"], "algo": cfg["algo"], "kind": agent_kind(cfg),
            "seed": cfg["seed"],
            "timesteps": status["timesteps"], "wall_time_s": status["wall_time_s"],
            "validation_median_rms_position_error_m": float(best["rms_position_error_m"]),
            "selected_at_timesteps": int(best["timesteps"]),
        })  # fmt: skip
    return runs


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


def _pooled(per_seed: list[list[dict]]) -> tuple[list[dict], list[bool]]:
    """Each reference's metrics averaged over the seeds (success: the fraction of seeds), and its hard flag."""
    n = len(per_seed[0])
    for rows in per_seed:  # the same references, in the same order, for every seed
        if [r["reference"] for r in rows] != [r["reference"] for r in per_seed[0]]:
            raise ValueError("pooling seeds: their episodes are not on the same references")
    pooled = [{k: float(np.mean([_metrics([s[i]])[0][k] for s in per_seed])) for k in EPISODE_KEYS} for i in range(n)]
    return pooled, [per_seed[0][i]["hard"] == "True" for i in range(n)]


def _row(label: str, kind: str, metrics: list[dict], hard: list[bool], step_s: float | None, **extra) -> dict:
    return {
        "policy": label,
        "kind": kind,
        "all": suite_statistics(metrics),
        "hard": suite_statistics([m for m, h in zip(metrics, hard, strict=True) if h]),
        "mean_step_time_s": step_s,
        **extra,
    }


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
          progress: bool = True, batch: bool = True, workers: int | None = None, ray: bool = False
          ) -> list[dict]:  # fmt: skip
    """Evaluate controllers and agents on the test suite; the leaderboard's rows, per task and backend.

    Args:
        runs: ``finished_runs``.
        sims: Backends.
        pybullet_size: Test references with PyBullet (the first K; default all).
        out: Folder of the evaluations (``OUT/<sim>/<env id>/``).
        size: Test references with the kinematic backend (default all).
        progress: Print each evaluation's progress.
        batch: Kinematic suites as one batch of the native vector env (False: episode by episode).
        workers: Processes for the PyBullet episodes (default the cores).
        ray: Each (task, backend, policy) as a Ray remote function (``ray_map``), also when ``RAY_ADDRESS``
            is set.
    """
    map_tasks = ray_map if ray or os.environ.get("RAY_ADDRESS") else None
    rows = []
    env_ids = [env_id for env_id in ur3_gym.ENV_IDS if any(r["env_id"] == env_id for r in runs)]
    for sim in sims:
        folder = out / sim
        specs = list(CLASSICAL)
        # One evaluation per task: each task has its own agents.
        for env_id in env_ids:
            mine = [r for r in runs if r["env_id"] == env_id]
            agent_specs = [f"{r['algo']}:{pathlib.Path(r['path']) / 'best_model.zip'}" for r in mine]
            k = pybullet_size if sim == "pybullet" else size
            print(f"test suite: {env_id} ({sim}), {len(specs)} controllers and {len(mine)} agents", file=sys.stderr)
            records = evaluate([env_id], specs + agent_specs, sims=(sim,), suites=("test",), suite_size=k,
                               out=folder / env_id, plots=True, progress=progress, labels=plot_labels(mine),
                               batch=batch, workers=workers, map_tasks=map_tasks)  # fmt: skip
            step = {r["policy"]: r["mean_step_time_s"] for r in records}
            episodes = _episodes(folder / env_id)
            for spec in specs:
                eps = episodes[(env_id, sim, spec)]
                rows.append({"env_id": env_id, "sim": sim, **_row(spec, "classical", _metrics(eps),
                                                                  [e["hard"] == "True" for e in eps], step[spec],
                                                                  suite_size=k)})  # fmt: skip
            for kind in dict.fromkeys(r["kind"] for r in mine):
                group = [(r, s) for r, s in zip(mine, agent_specs, strict=True) if r["kind"] == kind]
                chosen, chosen_spec = min(group, key=lambda g: g[0]["validation_median_rms_position_error_m"])
                eps = episodes[(env_id, sim, chosen_spec)]
                rows.append({"env_id": env_id, "sim": sim, **_row(
                    f"{short_kind(kind)}, seed {chosen['seed']} (chosen on validation"
                    f"{', at step 0: the untrained model' if chosen['selected_at_timesteps'] == 0 else ''})",
                    "learned", _metrics(eps),
                    [e["hard"] == "True" for e in eps], step[chosen_spec], agent=kind, seeds=[chosen["seed"]],
                    run=chosen["run"], selected_at_timesteps=chosen["selected_at_timesteps"],
                    validation_median_rms_position_error_m=chosen["validation_median_rms_position_error_m"],
                    wins=_wins(eps, [episodes[(env_id, sim, c)] for c in specs]), suite_size=k)})  # fmt: skip
                if len(group) < 2:  # one seed: the pooled row would repeat the chosen one
                    continue
                pooled, hard = _pooled([episodes[(env_id, sim, s)] for _, s in group])
                at_zero = sum(r["selected_at_timesteps"] == 0 for r, _ in group)
                if at_zero == len(group):
                    untrained = ", all at step 0: the untrained model"
                else:
                    untrained = f", {at_zero} of them at step 0" if at_zero else ""
                rows.append({"env_id": env_id, "sim": sim, **_row(
                    f"{short_kind(kind)}, {len(group)} seeds pooled{untrained}", "learned-pooled", pooled, hard,
                    float(np.mean([step[s] for _, s in group])), agent=kind,
                    seeds=sorted(r["seed"] for r, _ in group), suite_size=k)})  # fmt: skip
    return rows


def _mm(x: float) -> str:
    return f"{x:.3g}"


def _cell(entry: dict | None, stat: str) -> str:
    """``value [low, high]`` in mm of an RMS statistic (``suite_statistics`` entry), or ``-``."""
    return ci_cell(entry, stat, 1e3, _mm)


def _table(rows: list[dict]) -> str:
    lines = [
        "| policy | median RMS pos [mm] | IQM RMS pos [mm] | success | hard: n | hard: success "
        "| hard: mean RMS pos [mm] | step [us] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        a, h = r["all"], r["hard"]
        step = "-" if r["mean_step_time_s"] is None else f"{r['mean_step_time_s'] * 1e6:.0f}"
        lines.append(
            f"| {r['policy']} | {_cell(a['rms_position_error_m'], 'median')} "
            f"| {_cell(a['rms_position_error_m'], 'iqm')} "
            f"| {rate_cell(a['success_rate'])} | {h['n']} | {rate_cell(h['success_rate'])} "
            f"| {_cell(h['rms_position_error_m'], 'mean')} | {step} |"
        )
    return "\n".join(lines)


def goals(rows: list[dict], anchor: str = ANCHOR) -> list[str]:
    """The protocol's three goals, checked on one task and backend's rows: a line each, with the numbers."""
    classical = {r["policy"]: r for r in rows if r["kind"] == "classical"}
    chosen = [r for r in rows if r["kind"] == "learned"]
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
    hard = [r for r in classical.values() if r["hard"]["n"]]
    if best["hard"]["n"] and hard:
        top_rate = max(r["hard"]["success_rate"]["value"] for r in hard)
        low = min(hard, key=lambda r: r["hard"]["rms_position_error_m"]["mean"])
        bh = best["hard"]
        ok2 = bh["success_rate"]["value"] >= top_rate and (
            bh["rms_position_error_m"]["mean"] < low["hard"]["rms_position_error_m"]["mean"])  # fmt: skip
        lines.append(
            f"goal 2 (hard references: success >= every controller's, mean RMS < every controller's): "
            f"{'met' if ok2 else 'not met'}: success {rate_cell(bh['success_rate'])} against at best {top_rate:.0%}, "
            f"mean RMS {_cell(bh['rms_position_error_m'], 'mean')} mm against {low['policy']}'s "
            f"{_cell(low['hard']['rms_position_error_m'], 'mean')} mm"
        )
    else:
        lines.append("goal 2: no hard references in this suite")
    ik_med = ik["rms_position_error_m"]["median"]
    ratio = f"{med / ik_med:.3g} times" if ik_med > 0 else "infinitely many times"
    lines.append(
        f"goal 3 (where learning cannot win): the analytic IK's median RMS is {ik_med * 1e3:.2g} mm; the best "
        f"agent's is {ratio} that"
    )
    return lines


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


def render(data: dict) -> list[str]:
    """The leaderboard section of RESULTS.md (Markdown lines) from ``leaderboard.json``."""
    rows = data["rows"]
    runs = data["runs"]
    budgets = []
    for algo in sorted({r["algo"] for r in runs}):
        mine = [r for r in runs if r["algo"] == algo]
        steps = ", ".join(f"{b:,}" for b in sorted({r["timesteps"] for r in mine}))
        budgets.append(f"{algo.upper()}: {len(mine)} run{'s' * (len(mine) > 1)} of {steps} steps")
    out = [
        "## Test-suite leaderboard (held-out references)\n",
        "Every controller and every learned agent on the **test suite** (`ur3_gym.suites`: 100 references a task "
        "that training, `randomize=True`, and model selection, the validation suite, never draw; each table scores "
        "its first *n*). Agents: "
        f"{'/'.join(sorted({r['algo'].upper() for r in runs}))}, `randomize=True`, the best model of each run "
        f"chosen on the validation suite ({'; '.join(budgets)}: `baselines/leaderboard.yaml`). A row *chosen on "
        "validation* is one trained model (the seed with the lowest validation median); a *pooled* row averages "
        "each reference's metrics over the seeds. Brackets: 95 % bootstrap intervals over the references (for a "
        "pooled row with its seeds held fixed: they do not cover the spread between seeds). *Hard*: within 3 deg "
        "of the wrist or elbow singularity, or a joint path over the speed limits, or not exactly reachable. Step: "
        "compute per control step, policy only. With PyBullet the agents run zero-shot (trained on the kinematic "
        "backend). Regenerate: `python baselines/leaderboard.py`, then `python baselines/results.py`.\n",
    ]
    for sim in ("kinematic", "pybullet"):
        for env_id in dict.fromkeys(r["env_id"] for r in rows if r["sim"] == sim):
            mine = [r for r in rows if (r["env_id"], r["sim"]) == (env_id, sim)]
            plots = f"results/leaderboard/{sim}/{env_id}/plots/{env_id}_{sim}_test"
            n = mine[0]["all"]["n"]
            out += [
                f"### {env_id}, {sim} backend (n = {n} test references)\n",
                _table(mine),
                "",
                *[f"- {line}" for line in goals(mine, data.get("anchor", ANCHOR))],
                *[f"- {line}" for line in _wins_lines(mine)],
                "",
                f"Per-episode errors: [distribution]({plots}_distribution.png), "
                f"[reference by reference against the best controller]({plots}_per_reference.png).\n",
            ]
    out += [
        "### The runs (what was tried)\n",
        "| run | task | agent | seed | timesteps | wall [min] | validation median RMS [mm] | chosen at step |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        out.append(
            f"| {r['run']} | {r['env_id']} | {r['kind']} | {r['seed']} | {r['timesteps']:,} | "
            f"{r['wall_time_s'] / 60:.1f} | {r['validation_median_rms_position_error_m'] * 1e3:.3g} | "
            f"{r['selected_at_timesteps']:,} |"
        )
    out.append("")
    return out


def copy_models(runs: list[dict], models: pathlib.Path) -> None:
    """The validation-chosen seed's best model of each (task, agent kind) into ``models`` (replacing its zips).

    Raises:
        ValueError: Two agent kinds of a task with the same file name (``short_kind`` drops the base's arguments).
    """
    names = {}  # file name -> (task, agent kind)
    for key in dict.fromkeys((r["env_id"], r["kind"]) for r in runs):
        name = re.sub(r"[^A-Za-z0-9._-]+", "_", f"{key[0]}_{short_kind(key[1])}") + ".zip"
        if names.setdefault(name, key) != key:
            raise ValueError(f"agent kinds {names[name][1]!r} and {key[1]!r} would both be saved as {name}")
    models.mkdir(parents=True, exist_ok=True)
    for stale in models.glob("*.zip"):
        stale.unlink()
    for name, key in names.items():
        group = [r for r in runs if (r["env_id"], r["kind"]) == key]
        chosen = min(group, key=lambda r: r["validation_median_rms_position_error_m"])
        shutil.copy(pathlib.Path(chosen["path"]) / "best_model.zip", models / name)


def replot(out: pathlib.Path = OUT) -> list[pathlib.Path]:
    """The plots of every stored evaluation under ``out`` drawn again from its files, the agents named short.

    The labels come from ``leaderboard.json``'s runs (their sweep folders need not exist any more).
    """
    data = json.loads((out / "leaderboard.json").read_text())
    written = []
    for summary in sorted(out.glob("*/*/summary.json")):
        folder = summary.parent
        policies = json.loads(summary.read_text())["suite"]["policies"]
        # The run of each agent spec, by its folder name (the spec's model file is RUN/best_model.zip).
        by_name = {r["run"]: r for r in data["runs"] if r["env_id"] == folder.name}
        mine = []
        for text in policies:
            algo, _, path = text.partition(":")
            run = by_name.get(pathlib.Path(path).parent.name) if path else None
            if run is not None and algo == run["algo"]:
                mine.append({**run, "path": str(pathlib.Path(path).parent)})
        written += replot_report(folder, plot_labels(mine))
    return written


def main(argv: list[str] | None = None, out: pathlib.Path = OUT, models: pathlib.Path = HERE / "models") -> None:
    """Command-line entry point (``out``, ``models``: where the results and model copies go)."""
    parser = ArgumentParser(prog="leaderboard.py", description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", default="runs/leaderboard", help="sweep folder (default runs/leaderboard)")
    parser.add_argument("--sim", nargs="+", default=["kinematic", "pybullet"], choices=["kinematic", "pybullet"])
    parser.add_argument("--pybullet-size", type=int, default=None,
                        help="test references with PyBullet (default all: about 2 min a task here)")
    parser.add_argument("--size", type=int, default=None, help="test references, kinematic backend (default all)")
    parser.add_argument("--env", nargs="+", default=None, metavar="ID",
                        help="score these tasks only (default every task); stored rows of (task, backend) pairs "
                             "not scored stay")  # fmt: skip
    parser.add_argument("--workers", type=positive_int, default=None, metavar="N",
                        help=f"processes for the PyBullet episodes (default the cores, {default_workers()} here)")
    parser.add_argument("--no-batch", action="store_true",
                        help="kinematic suites episode by episode, not as one batch (the same rows, slower)")
    parser.add_argument("--ray", action="store_true",
                        help="each (task, backend, policy) as a Ray remote function: on the cluster of RAY_ADDRESS "
                             "(also without --ray when it is set), else on a local Ray")  # fmt: skip
    parser.add_argument("--replot", action="store_true",
                        help="only draw the plots of the stored evaluations in OUT again, from their files (with "
                             "the agents' short labels); no run is needed")  # fmt: skip
    args = parser.parse_args(argv)
    if args.replot:
        for path in replot(out):
            print(f"wrote {path}")
        return
    import torch

    # One thread: the agents act on one observation at a time, where more threads only add contention (and
    # inflate the step times the leaderboard reports when anything else runs).
    torch.set_num_threads(1)
    sweep = pathlib.Path(args.sweep)
    runs = finished_runs(sweep)
    if not runs:
        raise SystemExit(f"error: no finished runs in {sweep} (run baselines/sweep.py --out {sweep} first)")
    scored = [r for r in runs if args.env is None or r["env_id"] in args.env]
    if not scored:
        raise SystemExit(f"error: no finished runs of {args.env} in {sweep}")
    rows = score(scored, args.sim, args.pybullet_size, out, args.size, batch=not args.no_batch, workers=args.workers,
                 ray=args.ray)  # fmt: skip
    stored = out / "leaderboard.json"
    pybullet_size = args.pybullet_size
    if stored.is_file():  # keep the stored rows of the (task, backend) pairs not scored now, in task order
        old = json.loads(stored.read_text())
        redone = {(r["env_id"], r["sim"]) for r in rows}
        kept = [r for r in old["rows"] if (r["env_id"], r["sim"]) not in redone]
        rows = kept + rows
        if "pybullet" not in args.sim:
            pybullet_size = old.get("pybullet_size")
        if kept:
            pairs = sorted({r["env_id"] + " " + r["sim"] for r in kept})
            print(f"kept the stored rows of {', '.join(pairs)} (not rescored: runs finished since then are not "
                  "in them)", file=sys.stderr)  # fmt: skip
        order = {env_id: i for i, env_id in enumerate(ur3_gym.ENV_IDS)}
        rows.sort(key=lambda r: order.get(r["env_id"], len(order)))
    copy_models(runs, models / "leaderboard")
    sweep_json = sweep / "sweep.json"
    data = {
        "sweep": str(sweep),
        "size": args.size,
        "pybullet_size": pybullet_size,
        "anchor": ANCHOR,
        "runs": [{k: v for k, v in r.items() if k != "path"} for r in runs],
        "sweep_trials": json.loads(sweep_json.read_text())["trials"] if sweep_json.is_file() else None,
        "rows": rows,
    }
    (out / "leaderboard.json").write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {out / 'leaderboard.json'}")


if __name__ == "__main__":
    main()
