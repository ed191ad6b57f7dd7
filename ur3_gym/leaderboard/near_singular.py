"""The near-singular test suite: the board's controllers and shipped models where the arm nears a singularity.

Feasible references within the speed limits whose exact path passes close to the wrist or elbow singularity
(``ur3_gym.suites``, ``NEAR_SUITE``), scored on every track beside the agents trained on near-singular
references and chosen on the near-singular validation suite (``NEAR_SELECTION``: the gated residuals and the
students of the singularities), which ``ship_near_singular_agents`` ships with an index of their runs. Writes
``near_singular.json`` and its section of RESULTS.md.
"""

from __future__ import annotations

import json
import pathlib
import shutil
import sys

import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.evaluation.reports import rate_cell, write_generated_section
from ur3_gym.evaluation.stats import subset_statistics
from ur3_gym.leaderboard.rows import mm_text, read_episodes, reference_metrics, reference_tags, rms_cell
from ur3_gym.leaderboard.runs import agent_spec, plot_labels, residual_base, short_kind
from ur3_gym.leaderboard.shipping import model_name
from ur3_gym.leaderboard.tracks import MAIN_SIM, TRACKS
from ur3_gym.names import portable_path
from ur3_gym.suites import NEAR_SINGULAR_DEG

__all__ = ["NEAR_BEGIN", "NEAR_END", "NEAR_FOLDER", "NEAR_INDEX", "NEAR_SELECTION", "NEAR_SUITE",
           "near_singular_agents", "near_singular_goal", "near_singular_residual_goal", "render_near_singular",
           "score_near_singular", "ship_near_singular_agents", "write_near_singular"]  # fmt: skip

NEAR_SUITE = "near-singular-test"
# The suite the near-singular agents (gated residuals, students of the singularities) are chosen on; their shipped
# models and their index under models/NEAR_FOLDER.
NEAR_SELECTION = "near-singular-validation"
NEAR_FOLDER = "near_singular"
NEAR_INDEX = "agents.json"
NEAR_BEGIN = "<!-- BEGIN GENERATED NEAR-SINGULAR (python baselines/leaderboard.py --near-singular) -->"
NEAR_END = "<!-- END GENERATED NEAR-SINGULAR -->"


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


def score_near_singular(runs: list[dict], out: pathlib.Path, size: int | None = None, progress: bool = True) -> dict:
    """The controllers and the agents of ``runs`` on the near-singular test suite, on every track.

    Each track's controllers (``Track.classical``) and each run's model on ``NEAR_SUITE`` with the main
    backend, each track's episodes reset with its test seeds as on the test suite; evaluations under
    ``out/near_singular/<track>/<task>/``.

    Args:
        runs: The agents to score (``shipping.shipped_runs``, ``near_singular_agents``), of any track.
        out: The board's folder.
        size: The first K references of the suite (default all).
        progress: Print each evaluation's progress.

    Returns:
        ``{"suite", "sim", "size", "rows": [{"track", "env_id", "policy", "kind", "spec", "n", "median",
        "median_ci", "mean", "mean_ci", "success"}]}``, the RMS position errors in metres.
    """
    rows = []
    for track in TRACKS.values():
        mine = [r for r in runs if r["track"] == track.name]
        for env_id in [e for e in ur3_gym.ENV_IDS if any(r["env_id"] == e for r in mine)]:
            agents = [r for r in mine if r["env_id"] == env_id]
            specs = list(track.classical)
            agent_specs = [agent_spec(r) for r in agents]
            folder = out / NEAR_FOLDER / track.name / env_id
            print(f"{NEAR_SUITE}: {env_id} ({track.name} track), {len(specs)} controllers and {len(agents)} agents",
                  file=sys.stderr)  # fmt: skip
            evaluate(EvaluationConfig([env_id], specs + agent_specs, sims=(MAIN_SIM,), suites=(NEAR_SUITE,),
                                      suite_size=size, seed=track.test_seed, env_kwargs=dict(track.env_kwargs),
                                      out=folder, plots=False, progress=progress,
                                      labels=plot_labels(agents)))  # fmt: skip
            episodes = read_episodes(folder)
            entries = [(spec, "classical", spec, None) for spec in specs] + [
                (spec, r["kind"], f"{short_kind(r['kind'])}, seed {r['seed']}", r)
                for r, spec in zip(agents, agent_specs, strict=True)
            ]
            rows += [{"track": track.name, "env_id": env_id, **_row(entry, episodes, env_id)} for entry in entries]
    return {"suite": NEAR_SUITE, "sim": MAIN_SIM, "size": size, "rows": rows}


def _row(entry: tuple, episodes: dict, env_id: str) -> dict:
    """A near-singular row (after its track and task) from its (spec, kind, label, run) and the episodes."""
    spec, kind, label, run = entry
    eps = episodes[(env_id, MAIN_SIM, spec)]
    stats = subset_statistics(reference_metrics(eps), reference_tags(eps))["all"]
    rms = stats["rms_position_error_m"]
    row = {"policy": label, "kind": kind, "spec": spec, "n": stats["n"],
           **{k: rms[k] for k in ("median", "median_ci", "mean", "mean_ci")},
           "success": stats["success_rate"]}  # fmt: skip
    if run is not None and run.get("validation_suite") == NEAR_SELECTION:
        row.update(policy=f"{label} (trained and chosen near singularities)", validation_suite=NEAR_SELECTION,
                   selected_at_timesteps=run["selected_at_timesteps"])  # fmt: skip
    return row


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
            f"mean {mm_text(best['mean'] * 1e3)} mm; best controller {top['policy']} success "
            f"{top['success']['value']:.0%}, mean {mm_text(top['mean'] * 1e3)} mm"
            + ("" if met else f" (mean ratio {best['mean'] / top['mean']:.2g}x)"))  # fmt: skip


def near_singular_residual_goal(rows: list[dict]) -> list[str]:
    """The residual goal of one (track, task), a line per residual chosen on the near-singular validation suite.

    Met when it was chosen after step 0 (the untrained model is its base) and its test mean RMS is below its
    base controller's on the same references.
    """
    lines = []
    for r in rows:
        spec = residual_base(r["kind"])
        if "selected_at_timesteps" not in r or spec is None:
            continue
        base = next(c for c in rows if c["kind"] == "classical" and c["spec"] == spec)
        met = r["selected_at_timesteps"] > 0 and r["mean"] < base["mean"]
        lines.append(f"Residual goal (chosen after step 0 on {r['validation_suite']}, test mean below its base's) "
                     f"{'met' if met else 'missed'}: {r['policy']}, chosen at step {r['selected_at_timesteps']}, "
                     f"mean {mm_text(r['mean'] * 1e3)} mm against {base['policy']}'s {mm_text(base['mean'] * 1e3)} mm "
                     f"({r['mean'] / base['mean']:.2g}x)")  # fmt: skip
    return lines


def render_near_singular(result: dict) -> list[str]:
    """The near-singular section of RESULTS.md (Markdown lines) from ``score_near_singular``."""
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
                out.append(f"| {r['policy']} | {rms_cell(r, 'median')} | {rms_cell(r, 'mean')} "
                           f"| {rate_cell(r['success'])} |")  # fmt: skip
            out += ["", f"- Goal {near_singular_goal(rows)}."]
            out += [f"- {line}." for line in near_singular_residual_goal(rows)] + [""]
    return out


def write_near_singular(result: dict, out: pathlib.Path, results_md: pathlib.Path) -> None:
    """``near_singular.json`` beside ``leaderboard.json``, and its section of RESULTS.md between its markers."""
    (out / "near_singular.json").write_text(json.dumps(result, indent=2) + "\n")
    write_generated_section(results_md, NEAR_BEGIN, NEAR_END, render_near_singular(result))
    print(f"wrote {out / 'near_singular.json'} and its section of {results_md}")
