"""The fixed-reference tables of RESULTS.md, beside the leaderboard: controllers, UR models, agents, large-batch PPO.

What ``baselines/results.py`` writes under the leaderboard's section (``rendering.render``) and the studies':

1. ``classical_sections``: every built-in controller on every task and both backends (fixed references), and
   the report's controllers on random references (``RANDOM_EPISODES`` episodes from seed ``RANDOM_SEED``).
2. ``model_sections``: analytic IK, CLIK pinv, DLS and transpose (K = 10) and the MPC (the ideal track's, without
   a delay or lag to model) on every UR model, every task and every backend (fixed references, scaled to each
   robot): a table per model. The evaluation builds each env with the preview the MPC declares
   (``controllers.required_env_options``).
3. ``learned_sections``: the learned agents trained on the fixed references by ``train.py`` or
   ``baselines/sweep.py`` scored on them, aggregated over seeds (mean and standard deviation), their learning
   curves drawn, and the best model of each (algorithm, task, backend) copied to the models folder; without
   run folders, from the stored ``learned_summary.json``.
4. ``batch_learning_sections``: large-batch PPO on the native vector env (``benchmarks/learning_per_step.py``'s
   CSV files and ``ppo_variants.json``).

``write_results`` rewrites the part of RESULTS.md between the GENERATED markers; the prose around it stays.
"""

from __future__ import annotations

import csv
import json
import pathlib
import shutil
import sys

import numpy as np

from ur3_gym.evaluation import DEFAULT_POLICIES, EvaluationConfig, evaluate, markdown_table
from ur3_gym.evaluation.reports import write_generated_section
from ur3_gym.leaderboard.tracks import IDEAL_MPC
from ur3_gym.records import RunFolder
from ur3_gym.training.run import run_budget

__all__ = ["BEGIN", "END", "FIXED_POLICIES", "MODEL_POLICIES", "RANDOM_EPISODES", "RANDOM_POLICIES", "RANDOM_SEED",
           "batch_learning_sections", "classical_sections", "learned_sections", "model_sections",
           "write_results"]  # fmt: skip

RANDOM_EPISODES, RANDOM_SEED = 5, 1000  # random references: unseen by agents trained on the fixed ones
# The ideal arm has no command delay or speed-loop lag: the MPC is scored as on the leaderboard's ideal track, beside
# the evaluation's default controllers (the report's and their successors; evaluate.py's main job leaves it out).
FIXED_POLICIES = (*DEFAULT_POLICIES, IDEAL_MPC)
RANDOM_POLICIES = ("analytic-ik", "clik-pinv:gain=10", "clik-transpose:gain=10", "clik-dls:gain=10,damping=0.05",
                   IDEAL_MPC)  # fmt: skip
MODEL_POLICIES = ("analytic-ik", "clik-pinv:gain=10", "clik-dls:gain=10,damping=0.05", "clik-transpose:gain=10",
                  IDEAL_MPC)  # fmt: skip
BEGIN, END = "<!-- BEGIN GENERATED (python baselines/results.py) -->", "<!-- END GENERATED -->"


def classical_sections(results: pathlib.Path) -> list[str]:
    """The controllers on the fixed references and on random ones, evaluated into ``results/classical*/``."""
    classical = evaluate(EvaluationConfig(policies=FIXED_POLICIES, out=results / "classical", plots=True))
    random_refs = evaluate(EvaluationConfig(policies=RANDOM_POLICIES, episodes=RANDOM_EPISODES, seed=RANDOM_SEED,
                                            env_kwargs={"randomize": True}, out=results / "classical_random",
                                            plots=False))  # fmt: skip
    suite = json.loads((results / "classical" / "summary.json").read_text())["suite"]
    return [
        "## Classical controllers (fixed references)\n", markdown_table(classical, suite),
        f"## Classical controllers on random references ({RANDOM_EPISODES} episodes, seeds {RANDOM_SEED}.."
        f"{RANDOM_SEED + RANDOM_EPISODES - 1})\n", markdown_table(random_refs),
    ]  # fmt: skip


def learned_sections(runs: pathlib.Path, results: pathlib.Path, models: pathlib.Path) -> list[str]:
    """The learned agents' section: the fixed-reference runs of ``runs`` scored, or the stored summary's rows.

    Args:
        runs: The folder of ``train.py`` run folders; without any, the rows of ``results/learned_summary.json``.
        results: The results folder (``learned/``, the learning curves, ``learned_summary.json``).
        models: Where the best model of each (algorithm, task, backend) is copied.

    Returns:
        The section's lines; none without runs or a stored summary.
    """
    stored = results / "learned_summary.json"
    if runs.is_dir() and any(runs.glob(f"*/{RunFolder.STATUS}")):
        per_seed, aggregated = _learned(runs, results, models)
        stored.write_text(json.dumps({"aggregated": aggregated, "per_seed": per_seed}, indent=2))
    elif stored.is_file():
        print(f"no trained runs in {runs}: learned rows from {stored}", file=sys.stderr)
        aggregated = json.loads(stored.read_text())["aggregated"]
    else:
        aggregated = None
        print(f"no trained runs in {runs}: learned rows left out (baselines/sweep.py --out runs)", file=sys.stderr)
    if not aggregated:
        return []
    return ["## Learned agents (best model of each seed, fixed references)\n", _learned_table(aggregated)]


def write_results(path: pathlib.Path, sections: list[str]) -> None:
    """The sections into ``path`` between the GENERATED markers (a new file: a title and the markers first)."""
    write_generated_section(path, BEGIN, END, sections, missing=f"# Results\n\n{BEGIN}\n{END}\n")


def _learned(runs: pathlib.Path, results: pathlib.Path, models: pathlib.Path) -> tuple[list[dict], list[dict]]:
    """Every fixed-reference run of ``runs`` scored (per seed, and aggregated over the seeds of a group)."""
    out = results / "learned"
    groups: dict[tuple[str, str, str], list[tuple[pathlib.Path, dict]]] = {}  # (run folder, its config)
    for status in sorted(runs.glob(f"*/{RunFolder.STATUS}")):
        folder = RunFolder(status.parent)
        run = folder.path
        state = folder.status.get("state", "finished")  # runs older than the state key finished
        has_best = folder.best_model.is_file()
        if state not in ("finished", "interrupted") or not has_best:
            print(
                f"skipping {run}: status {state}, best_model.zip {'present' if has_best else 'missing'}",
                file=sys.stderr,
            )
            continue
        cfg = folder.config
        if cfg.get("residual") or cfg.get("model_selection", "fixed") != "fixed":
            # Residual agents and agents of the held-out protocol are the leaderboard's (baselines/leaderboard.py),
            # not rows of this fixed-reference table, which groups runs by algorithm, task and backend only.
            print(f"skipping {run}: a leaderboard run (baselines/leaderboard.py scores it)", file=sys.stderr)
            continue
        sim = cfg["env_kwargs"].get("sim", "pybullet")
        groups.setdefault((cfg["algo"], cfg["env_id"], sim), []).append((run, cfg))
    per_seed, aggregated = [], []
    for i, ((algo, env_id, sim), group) in enumerate(sorted(groups.items())):
        print(f"[{i + 1}/{len(groups)}] scoring {algo} on {env_id} ({sim}), {len(group)} seed(s)", file=sys.stderr)
        specs = [f"{algo}:{run / 'best_model.zip'}" for run, _ in group]
        records = evaluate(EvaluationConfig([env_id], specs, sims=(sim,), out=out / f"{algo}_{env_id}_{sim}",
                                            plots=True, progress=False))  # fmt: skip
        random_refs = evaluate(EvaluationConfig([env_id], specs, sims=(sim,), episodes=RANDOM_EPISODES,
                                                seed=RANDOM_SEED, env_kwargs={"randomize": True},
                                                out=out / f"{algo}_{env_id}_{sim}_random", plots=False,
                                                progress=False))  # fmt: skip
        for (run, cfg), r in zip(group, records, strict=True):
            r.update(algo=algo, seed=cfg["seed"], run=run.name, timesteps=run_budget(run, cfg))
            per_seed.append(r)
        rms = np.array([r["rms_position_error_m"] for r in records])
        ori = np.array([r["rms_orientation_error_rad"] for r in records])
        best = group[int(np.argmin(rms))][0]
        models.mkdir(exist_ok=True)
        shutil.copy(best / "best_model.zip", models / f"{algo}_{env_id}_{sim}.zip")
        aggregated.append({
            "algo": algo, "env_id": env_id, "sim": sim, "seeds": len(group),
            "timesteps": run_budget(*group[0]),
            "rms_position_error_mm_mean": float(rms.mean() * 1e3), "rms_position_error_mm_std": float(rms.std() * 1e3),
            "rms_orientation_error_deg_mean": float(np.degrees(ori.mean())),
            "rms_orientation_error_deg_std": float(np.degrees(ori.std())),
            "max_position_error_mm_best_seed": float(min(r["max_position_error_m"] for r in records) * 1e3),
            "mean_step_time_us": float(np.mean([r["mean_step_time_s"] for r in records]) * 1e6),
            "success_rate": float(np.mean([r["success_rate"] for r in records])),
            "random_rms_position_error_mm_mean": float(np.mean([r["rms_position_error_m"] for r in random_refs]) * 1e3),
            "random_success_rate": float(np.mean([r["success_rate"] for r in random_refs])),
        })  # fmt: skip
        _plot_curves(
            [run for run, _ in group],
            results / f"learning_curves_{algo}_{env_id}_{sim}.png",
            f"{algo} {env_id} {sim}",
        )
    return per_seed, aggregated


def _plot_curves(group: list[pathlib.Path], path: pathlib.Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for run in group:
        rows = list(csv.DictReader((run / "eval" / "curve.csv").open()))
        steps = [int(r["timesteps"]) for r in rows]
        err = [float(r["rms_position_error_m"]) * 1e3 for r in rows]
        ax.semilogy(steps, err, marker=".", label=run.name.rsplit("_", 1)[-1])
    ax.set(xlabel="training timesteps", ylabel="RMS position error [mm]", title=f"{title}: fixed reference")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _model_table(records: list[dict]) -> str:
    lines = [
        "| task | backend | policy | RMS pos [mm] | max pos [mm] | RMS ori [deg] | saturated steps | limit hits "
        "| success |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        lines.append(
            f"| {r['env_id']} | {r['sim']} | {r['policy']} | {r['rms_position_error_m'] * 1e3:.3g} "
            f"| {r['max_position_error_m'] * 1e3:.3g} | {np.degrees(r['rms_orientation_error_rad']):.3g} "
            f"| {r['saturation_steps']} | {r['joint_limit_hits']} | {r['success_rate']:.0%} |"
        )
    return "\n".join(lines)


def model_sections(out: pathlib.Path) -> list[str]:
    """The section of every UR model: the controllers on each model's fixed references, evaluated into ``out``."""
    from ur3_gym.robots import ROBOTS

    sections = [
        "## Every UR model (fixed references scaled to the robot)\n",
        "Positions scaled about the shoulder by the reach ratio, durations by the slowest joint's speed ratio "
        "(`ur3_gym/tasks/base.py`); the figure-eight is then slid until its far tip bends the elbow as on the UR3.\n",
    ]
    for i, (name, spec) in enumerate(ROBOTS.items()):
        print(f"[{i + 1}/{len(ROBOTS)}] every task on the {spec.name}", file=sys.stderr)
        records = evaluate(EvaluationConfig(policies=MODEL_POLICIES, env_kwargs={"robot": name}, out=out / name,
                                            plots=False, progress=False))  # fmt: skip
        shutil.rmtree(out / name / "steps", ignore_errors=True)  # 15 MB of per-step series: regenerable, not kept
        sections += [f"### {spec.name} (`robot=\"{name}\"`, reach {spec.reach:.4f} m)\n", _model_table(records), ""]
    return sections


def _mm(row: dict) -> str:
    ended = " (ended)" if row["terminated"] == "True" else ""
    return f"{float(row['rms_position_error_m']) * 1e3:.2f}{ended}"


def _at(run: list[dict], steps: int) -> str:
    return _mm(min(run, key=lambda r: abs(int(r["timesteps"]) - steps)))


def _curve_row(config: str, seed: str, run: list[dict]) -> str:
    ok = [r for r in run if r["terminated"] != "True"]
    best = min(ok, key=lambda r: float(r["rms_position_error_m"])) if ok else None
    best_text = f"{_mm(best)} ({int(best['timesteps']):,})" if best else "-"
    failed = sum(r["terminated"] == "True" for r in run)
    return (f"| {config} | {seed} | {_at(run, 300_000)} | {_at(run, 600_000)} | {_at(run, 1_200_000)} | {best_text} "
            f"| {failed}/{len(run)} | {float(run[-1]['wall_s']):.0f} |")  # fmt: skip


def batch_learning_sections(results: pathlib.Path) -> list[str]:
    """The section on large-batch PPO (``benchmarks/learning_per_step.py``), from its CSV files."""
    sections = []
    for path in sorted(p for p in results.glob("learning_*.csv") if not p.name.startswith("learning_variants_")):
        rows = list(csv.DictReader(path.open()))
        task = path.stem.removeprefix("learning_")
        lines = [
            f"### {task}: PPO, default config (4 envs in one process) against the large-batch config (native)\n",
            f"![learning curves](results/{path.stem}.png)\n",
            "| config | seed | RMS pos at 300k [mm] | at 600k | at 1.2M | best [mm] (at) "
            "| evaluations ended on a joint limit | wall [s] |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for config in dict.fromkeys(r["config"] for r in rows):
            for seed in dict.fromkeys(r["seed"] for r in rows if r["config"] == config):
                lines.append(_curve_row(config, seed, [r for r in rows if (r["config"], r["seed"]) == (config, seed)]))
        sections += ["\n".join(lines), ""]
    variants = results / "ppo_variants.json"
    if variants.is_file():
        data = json.loads(variants.read_text())
        steps = range(100_000, 700_000, 100_000)
        lines = [
            f"### The trade-off: PPO learn steps/s against learning per step ({data['task']})\n",
            "Steps/s: `python benchmarks/ppo_variants.py` (one run, end to end as train.py builds the model, "
            "kinematic backend, random references); RMS: median over 3 seeds on the fixed reference "
            "(`learning_per_step.py` and `learning_per_step.py --variants`). What makes PPO faster on this CPU "
            "(fewer epochs, larger minibatches, smaller networks) costs learning per step.\n",
            "| config | steps/s, 1 thread | 2 threads | best / default's best | "
            + " | ".join(f"{s // 1000}k [mm]" for s in steps)
            + " |",
            "|---|---|---|---|" + "---|" * len(steps),
        ]
        def best(r):
            return max(r["steps_per_s_1_threads"], r["steps_per_s_2_threads"])

        base = best(data["rows"][0])
        for r in data["rows"]:
            curve = r["median_rms_m_by_timesteps"]
            cells = ["-" if str(s) not in curve else f"{curve[str(s)] * 1e3:.2f}" for s in steps]
            lines.append(f"| {r['config']} | {r['steps_per_s_1_threads']:,.0f} | {r['steps_per_s_2_threads']:,.0f} "
                         f"| {best(r) / base:.1f} | " + " | ".join(cells) + " |")  # fmt: skip
        sections += ["\n".join(lines), ""]
    if sections:
        title = "## Large-batch PPO on the native vector env (fixed reference, `benchmarks/learning_per_step.py`)\n"
        sections.insert(0, title)
    return sections


def _learned_table(aggregated: list[dict]) -> str:
    lines = [
        "| agent | task | backend | seeds | timesteps | RMS pos [mm] mean ± std | RMS ori [deg] mean ± std "
        "| max pos, best seed [mm] | step [us] | success | random refs: RMS pos [mm] | random refs: success |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for a in aggregated:
        lines.append(
            f"| {a['algo'].upper()} | {a['env_id']} | {a['sim']} | {a['seeds']} | {a['timesteps']:,} "
            f"| {a['rms_position_error_mm_mean']:.1f} ± {a['rms_position_error_mm_std']:.1f} "
            f"| {a['rms_orientation_error_deg_mean']:.2f} ± {a['rms_orientation_error_deg_std']:.2f} "
            f"| {a['max_position_error_mm_best_seed']:.1f} | {a['mean_step_time_us']:.0f} | {a['success_rate']:.0%} "
            f"| {a['random_rms_position_error_mm_mean']:.1f} | {a['random_success_rate']:.0%} |"
        )
    return "\n".join(lines)
