"""The leaderboard's renderings: its RESULTS.md sections and the README's headline table, from the board's entries.

``render`` is the test-suite leaderboard at the top of RESULTS.md: an introduction, then for every track
(``tracks.TRACKS``, in order) one table per task and backend, the main backend's first, each with the goals its
track reads (``tracks.TrackGoals``, ``goals``), the reference-by-reference wins and links to its plots; then the
table of every run. ``render_submissions`` is the section of the submissions on the board, ``headline_table``
the README's table. Every table reads every entry of its (track, task, backend, suite): the runs' agents, those
added one at a time and the submissions.
"""

from __future__ import annotations

import ur3_gym
from ur3_gym.evaluation.reports import rate_cell, step_cell
from ur3_gym.leaderboard.entries import TEST_SUITE, suite_entries
from ur3_gym.leaderboard.goals import (
    ACCURACY_TASK,
    ANCHOR,
    ceiling_line,
    goals,
    precision_goals,
    rtde_line,
    student_goals,
    tasks_met,
    time_to_accuracy,
)
from ur3_gym.leaderboard.rows import median, mm_text, rms_cell
from ur3_gym.leaderboard.shipping import NEAR_SELECTION
from ur3_gym.leaderboard.tracks import IDEAL, MAIN_SIM, TRACKS, Track, track_name
from ur3_gym.names import SIMS

__all__ = ["HEADLINE_KINDS", "headline_table", "render", "render_submissions", "step_note", "table", "test_runs",
           "wins_lines"]  # fmt: skip

# The README's headline: the ideal track on the main backend, the controllers and each learner's chosen seed.
HEADLINE_KINDS = ("classical", "learned", "student")


def test_runs(data: dict) -> list[dict]:
    """The board's runs of the test suite's learners (not those chosen on the near-singular validation suite)."""
    return [r for r in data.get("runs", []) if r.get("validation_suite") != NEAR_SELECTION]


def table(rows: list[dict]) -> str:
    """A board table (Markdown): each row's medians, success, near-singular and infeasible subsets, step times."""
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
            inf_cells = (f"{inf['n']} | {rms_cell(inf['rms_position_error_m'], 'mean')} | "
                         f"{rms_cell(inf['max_position_error_m'], 'median')}")  # fmt: skip
        lines.append(
            f"| {r['policy']} | {rms_cell(a['rms_position_error_m'], 'median')} "
            f"| {rms_cell(a['rms_position_error_m'], 'iqm')} "
            f"| {rate_cell(a['success_rate'])} | {near['n']} | {rate_cell(near['success_rate'])} "
            f"| {rms_cell(near['rms_position_error_m'], 'mean')} | {inf_cells} | {step} |"
        )
    return "\n".join(lines)


def wins_lines(rows: list[dict]) -> list[str]:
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


def step_note(step_time: dict | None) -> str:
    """What the step column of the tables measures (``timing.retime``'s record), for RESULTS.md."""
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


def _introduction(data: dict) -> list[str]:
    runs = test_runs(data)
    budgets = []
    for algo in sorted({r["algo"] for r in runs}):
        mine = [r for r in runs if r["algo"] == algo]
        unit = "labels" if mine[0].get("student") else "steps"
        steps = ", ".join(f"{b:,}" for b in sorted({r["timesteps"] for r in mine}))
        budgets.append(f"{algo.upper()}: {len(mine)} run{'s' * (len(mine) > 1)} of {steps} {unit}")
    return [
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
        "degradation (mean RMS, max error) compares. " + step_note(data.get("step_time")) + " With PyBullet "
        "the agents run zero-shot (trained on the kinematic backend). Students (BC, DAgger: "
        "`ur3_gym.imitation.learners`) "
        "count their expert's labels where the RL agents count steps. A *submission* (`leaderboard.py --submit`, "
        "entered with `--add-submission`) is scored with the same protocol and stands in its tables under its "
        "name. The tables are the board's entries (`baselines/results/leaderboard/leaderboard.json`): "
        "`python baselines/leaderboard.py` scores them, `--add` and `--add-submission` add one agent's, and "
        "`python baselines/leaderboard.py --render` regenerates this section and the others of the board.\n",
    ]


def _goal_lines(track: Track, mine: list[dict], ceiling: list[dict], data: dict) -> list[str]:
    """The goals under a main-backend table of ``track``, and its ceiling's line."""
    env_id = mine[0]["env_id"]
    lines = precision_goals(mine, track.name, env_id) + student_goals(mine, track.name, env_id)
    lines += [ceiling_line(mine, c) for c in ceiling]
    if track.goals.rtde:
        lines += [line for line in [rtde_line(mine)] if line]
    if track.goals.time_to_accuracy and env_id == ACCURACY_TASK:
        lines += [line for line in [time_to_accuracy(test_runs(data), track.name)] if line]
    return lines


def _table_section(track: Track, mine: list[dict], data: dict) -> list[str]:
    """One table of ``track`` (a task on a backend), the lines under it and the links to its plots."""
    env_id, sim = mine[0]["env_id"], mine[0]["sim"]
    root = "results/leaderboard" + (f"/{track.folder}" if track.folder else "")
    plots = f"{root}/{sim}/{env_id}/plots/{env_id}_{sim}_test"
    ceiling = [c for c in data.get("ceiling", []) if (c["env_id"], c["sim"], c["track"]) ==
               (env_id, sim, track.name)]  # fmt: skip
    extra = _goal_lines(track, mine, ceiling, data) if sim == MAIN_SIM else []
    protocol = goals(mine, data.get("anchor", ANCHOR)) if track.goals.protocol else []
    return [
        f"### {env_id}, {track.name} track, {sim} backend (n = {mine[0]['all']['n']} test references)\n",
        table(mine + ceiling),
        "",
        *[f"- {line}" for line in protocol],
        *[f"- {line}" for line in extra],
        *[f"- {line}" for line in wins_lines(mine)],
        "",
        f"Per-episode errors: [distribution]({plots}_distribution.png), "
        f"[reference by reference against the best controller]({plots}_per_reference.png).\n",
    ]


def _track_section(track: Track, data: dict) -> list[str]:
    """Every table of ``track`` (the main backend's first), under its heading where it has one."""
    mine_track = [r for r in suite_entries(data, TEST_SUITE) if track_name(r) == track.name]
    if not mine_track:
        return []
    out = [f"### {track.title}\n\n{track.intro}\n"] if track.intro else []
    for sim in sorted(SIMS, key=lambda name: name != MAIN_SIM):  # the main backend's tables first
        for env_id in dict.fromkeys(r["env_id"] for r in mine_track if r["sim"] == sim):
            out += _table_section(track, [r for r in mine_track if (r["env_id"], r["sim"]) == (env_id, sim)], data)
    if track.goals.below_controllers:
        for what, fn in (("the best learned agent", precision_goals),
                         ("a student of the privileged teacher", student_goals)):  # fmt: skip
            met, n = tasks_met(suite_entries(data, TEST_SUITE), fn, track.name)
            out.append(f"{track.name.capitalize()}-track goal ({what} below every controller's median with the 95 % "
                       f"intervals apart, on at least 2 of the 3 tasks): met on {met} of {n} tasks: "
                       f"**{'met' if met >= 2 else 'not met'}**.\n")  # fmt: skip
    return out


def render(data: dict) -> list[str]:
    """The leaderboard section of RESULTS.md (Markdown lines) from the board's test-suite entries."""
    out = _introduction(data)
    for track in TRACKS.values():
        out += _track_section(track, data)
    out += [
        "### The runs (what was tried)\n",
        "| run | task | track | agent | seed | timesteps (labels) | wall [min] | validation median RMS [mm] "
        "| chosen at step | wall to 1 mm [min] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in test_runs(data):
        to_mm = r.get("wall_s_to_1mm")
        out.append(
            f"| {r['run']} | {r['env_id']} | {track_name(r)} | {r['kind']} | {r['seed']} | {r['timesteps']:,} | "
            f"{r['wall_time_s'] / 60:.1f} | {r['validation_median_rms_position_error_m'] * 1e3:.3g} | "
            f"{r['selected_at_timesteps']:,} | {'-' if to_mm is None else f'{to_mm / 60:.1f}'} |"
        )
    out.append("")
    return out


def render_submissions(data: dict) -> list[str]:
    """The submissions' section of RESULTS.md (Markdown lines): each submission's entries placed in their tables.

    A submission's rows stand in the test-suite tables above; here each gets its rank by median among its table's
    entries (the pooled entries left out), beside the table's best controller.
    """
    tests = suite_entries(data, TEST_SUITE)
    mine = [e for e in tests if e["source"] == "submission"]
    out = ["## Submissions\n",
           "Agents scored with the board's protocol by `python baselines/leaderboard.py --submit SPEC --name NAME` "
           "into their own folder (nothing published changes), then entered with `--add-submission "
           "FOLDER/submission.json` (its rows become the board's entries, nothing scored again; "
           "`--check FILE` re-scores one elsewhere and says whether it reproduces). Rank: by median RMS position "
           "error among its table's entries, the pooled seeds left out.\n"]
    if not mine:
        return out + ["No submission is on the stored board yet.\n"]
    for name in dict.fromkeys(e["agent"] for e in mine):
        entries = [e for e in mine if e["agent"] == name]
        first = entries[0]
        model = first.get("model")
        out += [f"### {name}\n",
                f"`{first['spec']}`; `{first['submission']}`"
                + (f"; model file sha256 `{model['sha256']}`" if model else "")
                + (f"; scored with ur3_gym {first['versions'].get('ur3_gym')}" if first.get("versions") else "")
                + ".\n",
                "| task | track | rank | median RMS pos [mm] | success | best controller | its median [mm] |",
                "|---|---|---|---|---|---|---|"]  # fmt: skip
        for e in entries:
            table = [t for t in tests if (t["track"], t["env_id"], t["sim"]) == (e["track"], e["env_id"], e["sim"])
                     and not t["kind"].endswith("-pooled")]  # fmt: skip
            rank = 1 + sum(median(t) < median(e) for t in table if t is not e)
            best = min((t for t in table if t["kind"] == "classical"), key=median)
            out.append(f"| {e['env_id']} | {e['track']} | {rank} of {len(table)} | "
                       f"{rms_cell(e['all']['rms_position_error_m'], 'median')} | "
                       f"{rate_cell(e['all']['success_rate'])} | {best['policy']} | {mm_text(median(best) * 1e3)} |")
        out.append("")
    return out


def headline_table(data: dict) -> tuple[list[str], list[list[str]]]:
    """The README's headline table: every policy's median RMS position error [mm] and success on each task.

    The ideal track on the main backend: the controllers, then each learner as its seed chosen on validation
    (``HEADLINE_KINDS``: not the pooled entries). Its header and rows; a residual agent chosen at step 0 on
    every task says that it is its base.
    """
    from ur3_gym.env.single import ENV_CLASSES

    rows = [e for e in suite_entries(data, TEST_SUITE) if e["sim"] == MAIN_SIM and e["track"] == IDEAL.name
            and e["kind"] in HEADLINE_KINDS]  # fmt: skip
    env_ids = [env_id for env_id in ur3_gym.ENV_IDS if any(row["env_id"] == env_id for row in rows)]
    labels: dict[str, dict[str, dict]] = {}
    for row in rows:
        label = f"`{row['policy']}`" if row["kind"] == "classical" else str(row["policy"]).split(", seed")[0]
        labels.setdefault(label, {})[row["env_id"]] = row

    def cell(row):
        if row is None:
            return "-"
        stats = row["all"]
        return f"{stats['rms_position_error_m']['median'] * 1e3:.3g} ({stats['success_rate']['value']:.0%})"

    def name(label, by_env):
        step0 = all(row.get("selected_at_timesteps") == 0 for row in by_env.values())
        return label + (" (at step 0: its base)" if step0 and "residual" in label else "")

    header = ["Policy", *(ENV_CLASSES[e].task.name.replace("_", "-").capitalize() for e in env_ids)]
    return header, [[name(label, by_env), *(cell(by_env.get(e)) for e in env_ids)]
                    for label, by_env in labels.items()]  # fmt: skip
