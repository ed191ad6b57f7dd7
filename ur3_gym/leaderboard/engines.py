"""Across engines: each row of a track scored on every backend, compared on the test references they share.

``engine_comparison`` recomputes, from the evaluations' ``episodes.csv``, the statistics of each trained model
(a controller, or an agent kind's chosen seed) of the ideal track on every backend it was scored on, over the
references every backend scored (the PyBullet and MuJoCo rows score the first ``pybullet_size``), so that the
columns compare the same episodes; ``write_engines`` writes ``engines.json`` and its section of RESULTS.md.
"""

from __future__ import annotations

import json
import pathlib

from ur3_gym.evaluation.reports import rate_cell, write_generated_section
from ur3_gym.evaluation.stats import subset_statistics
from ur3_gym.leaderboard.entries import TEST_SUITE, suite_entries
from ur3_gym.leaderboard.rows import read_episodes, reference_metrics, reference_tags, rms_cell
from ur3_gym.leaderboard.tracks import IDEAL, Track, track_name
from ur3_gym.names import SIMS

__all__ = ["ENGINES_BEGIN", "ENGINES_END", "engine_comparison", "render_engines", "row_spec", "write_engines"]

ENGINES_BEGIN = "<!-- BEGIN GENERATED ENGINES (python baselines/leaderboard.py) -->"
ENGINES_END = "<!-- END GENERATED ENGINES -->"


def row_spec(row: dict, policies) -> str:
    """The policy spec a stored row was scored with (rows stored before ``spec`` was kept: by their run)."""
    if "spec" in row:
        return row["spec"]
    if row["kind"] == "classical":
        return row["policy"]
    return next(p for p in policies if f"/{row['run']}/" in p)


def engine_comparison(data: dict, out: pathlib.Path, track: Track = IDEAL) -> dict:
    """Each row of ``track`` scored on every backend, on the test references all backends share.

    The rows of one trained model (a controller, or an agent kind's chosen seed; pooled rows are left out) on
    each backend of ``data``, with the statistics recomputed from the evaluations' ``episodes.csv`` over the
    references every backend scored, so the columns compare the same episodes.

    Args:
        data: The board (its test-suite entries).
        out: The board's folder (its evaluations).
        track: The track compared (one scored on every backend: ``Track.every_backend``).

    Returns:
        ``{"sims": [...], "tasks": {env id: {"n": references, "rows": [{"policy", "kind", sim: {"median",
        "median_ci", "success"}}], "ranking": {sim: [controller, ...]}}}}``; ``sims`` empty with one backend.
    """
    mine = [r for r in suite_entries(data, TEST_SUITE) if track_name(r) == track.name
            and not r["kind"].endswith("-pooled")]  # fmt: skip
    sims = [s for s in SIMS if any(r["sim"] == s for r in mine)]
    if len(sims) < 2:
        return {"sims": [], "tasks": {}}
    tasks = {}
    for env_id in dict.fromkeys(r["env_id"] for r in mine):
        episodes = {sim: read_episodes(out / track.folder / sim / env_id) for sim in sims}
        tasks[env_id] = _task_comparison([r for r in mine if r["env_id"] == env_id], episodes, sims)
    return {"sims": sims, "tasks": tasks}


def _task_comparison(rows: list[dict], episodes: dict, sims: list[str]) -> dict:
    """One task's entry of ``engine_comparison``: its rows on every backend and each backend's controller ranking."""
    env_id = rows[0]["env_id"]
    by_label = {}
    for r in rows:
        policies = [p for (_, sim, p) in episodes[r["sim"]] if sim == r["sim"]]
        by_label.setdefault(r["policy"], {})[r["sim"]] = (r["kind"], row_spec(r, policies))
    labels = [label for label, per_sim in by_label.items() if all(s in per_sim for s in sims)]
    groups = {(label, sim): episodes[sim][(env_id, sim, by_label[label][sim][1])] for label in labels
              for sim in sims}  # fmt: skip
    common = set.intersection(*[{e["reference"] for e in eps} for eps in groups.values()])
    compared = []
    for label in labels:
        row = {"policy": label, "kind": by_label[label][sims[0]][0]}
        for sim in sims:
            eps = [e for e in groups[(label, sim)] if e["reference"] in common]
            stats = subset_statistics(reference_metrics(eps), reference_tags(eps))["all"]
            row[sim] = {**{k: stats["rms_position_error_m"][k] for k in ("median", "median_ci")},
                        "success": stats["success_rate"]}  # fmt: skip
        compared.append(row)
    ranking = {sim: [r["policy"] for r in sorted((r for r in compared if r["kind"] == "classical"),
                                                 key=lambda r: r[sim]["median"])] for sim in sims}  # fmt: skip
    return {"n": len(common), "rows": compared, "ranking": ranking}


def render_engines(comparison: dict, track: Track = IDEAL) -> list[str]:
    """The cross-engine section of RESULTS.md (Markdown lines) from ``engine_comparison`` of ``track``."""
    sims = comparison["sims"]
    if not sims:
        return []
    out = [
        f"## Across engines: the {track.name} track on the {', '.join(sims)} backends\n",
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
            cells = " | ".join(f"{rms_cell(row[sim], 'median')} | {rate_cell(row[sim]['success'])}" for sim in sims)
            out.append(f"| {row['policy']} | {cells} |")
        out.append("")
        for sim in sims:
            out.append(f"- Controllers on {sim}, best first: {', '.join(task['ranking'][sim])}.")
        out.append("")
    return out


def write_engines(data: dict, out: pathlib.Path, results_md: pathlib.Path) -> bool:
    """``engines.json`` beside ``leaderboard.json``, and its section of RESULTS.md between the ENGINES markers.

    Returns:
        Whether they were written (not where the board has one backend only).
    """
    comparison = engine_comparison(data, out)
    if not comparison["sims"]:
        return False
    (out / "engines.json").write_text(json.dumps(comparison, indent=2) + "\n")
    write_generated_section(results_md, ENGINES_BEGIN, ENGINES_END, render_engines(comparison))
    return True
