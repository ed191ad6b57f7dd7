"""The near-singular test suite: the board's controllers and shipped models where the arm nears a singularity.

Feasible references within the speed limits whose exact path passes close to the wrist or elbow singularity
(``ur3_gym.suites``, ``NEAR_SUITE``), scored on every track beside the agents trained on near-singular
references and chosen on the near-singular validation suite (``NEAR_SELECTION``: the gated residuals and the
students of the singularities), whose runs the board keeps and whose models ``shipping.ship_runs`` ships under
``models/near_singular/<track>/``. Its results are the board's entries of suite ``near-singular-test``, built as
the test suite's (``rows.table_row``, ``scoring.agent_rows``); ``render_near_singular`` is its RESULTS.md section.
"""

from __future__ import annotations

import pathlib
import sys

import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.evaluation.reports import rate_cell
from ur3_gym.leaderboard.board import NEAR_FOLDER, table_folder
from ur3_gym.leaderboard.entries import NEAR_SUITE
from ur3_gym.leaderboard.rows import (
    mean,
    mm_text,
    read_episodes,
    rms_cell,
    step_times,
)
from ur3_gym.leaderboard.runs import agent_spec, plot_labels, residual_base
from ur3_gym.leaderboard.scoring import table_entries
from ur3_gym.leaderboard.shipping import NEAR_SELECTION, model_name, suite_models
from ur3_gym.leaderboard.tracks import MAIN_SIM, TRACKS
from ur3_gym.names import portable_path
from ur3_gym.suites import NEAR_SINGULAR_DEG

__all__ = ["NEAR_BEGIN", "NEAR_END", "NEAR_FOLDER", "NEAR_SELECTION", "NEAR_SUITE", "near_singular_agents",
           "near_singular_goal", "near_singular_residual_goal", "render_near_singular",
           "score_near_singular"]  # fmt: skip

NEAR_BEGIN = "<!-- BEGIN GENERATED NEAR-SINGULAR (python baselines/leaderboard.py --near-singular) -->"
NEAR_END = "<!-- END GENERATED NEAR-SINGULAR -->"
_LEARNERS = ("learned", "student", "submitted")  # an entry of one model that is no controller


def near_singular_agents(stored: dict, models: pathlib.Path) -> list[dict]:
    """The shipped agents chosen on the near-singular validation suite, from the board's runs.

    One run of each (track, task, kind): the one marked ``shipped``, with ``"model"`` its file under
    ``models/near_singular/<track>/`` (``shipping.suite_models``); kinds without a shipped file are left out.
    """
    out = []
    for run in stored.get("runs", []):
        if run.get("validation_suite") != NEAR_SELECTION or not run.get("shipped"):
            continue
        file = suite_models(models, run["track"], NEAR_SUITE) / model_name(run["env_id"], run["kind"])
        if file.is_file():
            out.append({**run, "model": portable_path(file)})
    return out


def score_near_singular(runs: list[dict], out: pathlib.Path, size: int | None = None, progress: bool = True
                        ) -> list[dict]:  # fmt: skip
    """The controllers and the agents of ``runs`` on the near-singular test suite, on every track: its entries.

    Each track's controllers (``Track.classical``) and each run's model on ``NEAR_SUITE`` with the main
    backend, each track's episodes reset with its test seeds as on the test suite; evaluations under
    ``out/near_singular/<track>/<task>/``. A kind's entries are the test suite's (``scoring.agent_rows``): its
    chosen seed, and its seeds pooled where ``runs`` hold several.

    Args:
        runs: The agents to score (``shipping.shipped_runs``, ``near_singular_agents``), of any track.
        out: The board's folder.
        size: The first K references of the suite (default all).
        progress: Print each evaluation's progress.

    Returns:
        The entries (suite ``near-singular-test``), a table's controllers first.
    """
    entries = []
    for track in TRACKS.values():
        mine = [r for r in runs if r["track"] == track.name]
        for env_id in [e for e in ur3_gym.ENV_IDS if any(r["env_id"] == e for r in mine)]:
            agents = [r for r in mine if r["env_id"] == env_id]
            specs = list(track.classical)
            agent_specs = [agent_spec(r) for r in agents]
            folder = table_folder(out, track.name, MAIN_SIM, env_id, NEAR_SUITE)
            print(f"{NEAR_SUITE}: {env_id} ({track.name} track), {len(specs)} controllers and {len(agents)} agents",
                  file=sys.stderr)  # fmt: skip
            records = evaluate(EvaluationConfig([env_id], specs + agent_specs, sims=(MAIN_SIM,),
                                                suites=(NEAR_SUITE,), suite_size=size, seed=track.test_seed,
                                                env_kwargs=dict(track.env_kwargs), out=folder, plots=False,
                                                progress=progress, labels=plot_labels(agents)))  # fmt: skip
            step = {r["policy"]: step_times(r) for r in records}
            base = {"track": track.name, "env_id": env_id, "sim": MAIN_SIM}
            entries += table_entries(base, NEAR_SUITE, size, specs, list(zip(agents, agent_specs, strict=True)),
                                     read_episodes(folder), step)
    return entries


def _success(row: dict) -> float:
    return row["all"]["success_rate"]["value"]


def near_singular_goal(rows: list[dict]) -> str:
    """The goal line of one (track, task): a learner with success at least the best controller's, lower mean.

    Every learner of the table counts (the agents of the runs, the submissions), each seed's model on its own
    (not the pooled entries).
    """
    classical = [r for r in rows if r["kind"] == "classical"]
    learners = [r for r in rows if r["kind"] in _LEARNERS]
    if not classical or not learners:
        return "no learner scored"
    top = max(classical, key=lambda r: (_success(r), -mean(r)))
    best = max(learners, key=lambda r: (_success(r), -mean(r)))
    met = _success(best) >= _success(top) and mean(best) < mean(top)
    return (f"{'met' if met else 'missed'}: best learner {best['policy']} success {_success(best):.0%}, "
            f"mean {mm_text(mean(best) * 1e3)} mm; best controller {top['policy']} success "
            f"{_success(top):.0%}, mean {mm_text(mean(top) * 1e3)} mm"
            + ("" if met else f" (mean ratio {mean(best) / mean(top):.2g}x)"))  # fmt: skip


def near_singular_residual_goal(rows: list[dict]) -> list[str]:
    """The residual goal of one (track, task), a line per residual chosen on the near-singular validation suite.

    Met when it was chosen after step 0 (the untrained model is its base) and its test mean RMS is below its
    base controller's on the same references.
    """
    lines = []
    for r in rows:
        spec = residual_base(r.get("agent", ""))
        if r.get("validation_suite") is None or spec is None or r["kind"] not in _LEARNERS:
            continue
        base = next(c for c in rows if c["kind"] == "classical" and c["spec"] == spec)
        met = r["selected_at_timesteps"] > 0 and mean(r) < mean(base)
        lines.append(f"Residual goal (chosen after step 0 on {r['validation_suite']}, test mean below its base's) "
                     f"{'met' if met else 'missed'}: {r['policy']}, chosen at step {r['selected_at_timesteps']}, "
                     f"mean {mm_text(mean(r) * 1e3)} mm against {base['policy']}'s {mm_text(mean(base) * 1e3)} mm "
                     f"({mean(r) / mean(base):.2g}x)")  # fmt: skip
    return lines


def render_near_singular(entries: list[dict]) -> list[str]:
    """The near-singular section of RESULTS.md (Markdown lines) from the board's entries of ``NEAR_SUITE``."""
    lo, hi = NEAR_SINGULAR_DEG
    out = [
        f"## The near-singular test suite ({MAIN_SIM} backend)\n",
        f"Feasible references within the speed limits whose exact path passes {lo} to {hi} degrees from the wrist "
        "singularity (line, circle) or the elbow singularity (figure-eight): `ur3_gym.suites`, `--suite "
        f"{NEAR_SUITE}`. The leaderboard's controllers and shipped models (one seed of each agent kind, "
        "selected on the validation suite, never on this one), and the agents trained on near-singular references "
        "(`reference_distribution=\"near-singular\"`) and chosen on the near-singular validation suite: the gated "
        "residuals (`residual_gate`: the correction acts only near a singularity; `bash baselines/leaderboard_runs.sh "
        "near-singular`) and the students of the singularities (`bash baselines/imitation_runs.sh "
        "realistic-dagger-near-singular`), each the seed of the lowest validation score. RMS position error "
        "[mm], median and mean with their 95 % bootstrap intervals, and success. Goals: a learner with success at "
        "least the best controller's and a lower mean RMS; each residual chosen after step 0 with a test mean "
        "below its base's. The board's entries of this suite (`baselines/results/leaderboard/leaderboard.json`): "
        "`python baselines/leaderboard.py --near-singular` scores them again, `--add --suite "
        f"{NEAR_SUITE} --sweep FOLDER` adds an agent kind's.\n",
    ]
    for track in TRACKS:
        for env_id in ur3_gym.ENV_IDS:
            rows = [r for r in entries if (r["track"], r["env_id"]) == (track, env_id)]
            if not rows:
                continue
            out += [f"### {env_id}, {track} track (n = {rows[0]['all']['n']})\n",
                    "| policy | median RMS pos [mm] | mean RMS pos [mm] | success |", "|---|---|---|---|"]
            for r in rows:
                rms = r["all"]["rms_position_error_m"]
                out.append(f"| {r['policy']} | {rms_cell(rms, 'median')} | {rms_cell(rms, 'mean')} "
                           f"| {rate_cell(r['all']['success_rate'])} |")  # fmt: skip
            out += ["", f"- Goal {near_singular_goal(rows)}."]
            out += [f"- {line}." for line in near_singular_residual_goal(rows)] + [""]
    return out
