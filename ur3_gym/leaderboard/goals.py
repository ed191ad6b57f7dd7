"""The goals under the board's tables: each a line that says whether it is met, with the numbers that decide it.

Which goals a table reads is its track's (``tracks.TrackGoals``): the protocol's three goals (the best agent
against the anchor controller, the hard references, the analytic IK), the precision goals (the best pure agent's
accuracy, every residual over its base, the best learned agent below every controller), the student goals (the
DAgger student's accuracy and training time, the privileged teacher's students below every controller, a
controller's student against its teacher), the time to accuracy, and the MPC's step against a UR's control period.
"""

from __future__ import annotations

from ur3_gym.controllers import required_env_options
from ur3_gym.evaluation.reports import rate_cell
from ur3_gym.leaderboard.rows import mean, median, median_ci, mm_text, rms_cell
from ur3_gym.leaderboard.runs import ACCURACY_M, residual_base
from ur3_gym.leaderboard.tracks import IDEAL, MAIN_SIM, REALISTIC, get_track, track_name

__all__ = ["ACCURACY_GOAL_S", "ACCURACY_TASK", "ANCHOR", "COPY_ACCURACY", "COPY_SPEED", "DAGGER_GOAL_M",
           "PURE_GOAL_M", "RTDE_PERIOD_S", "STUDENT_TIME_GOAL_S", "SUCCESS_SHARE", "apart_below", "beats_line",
           "ceiling_line", "copy_goal", "goals", "precision_goals", "rtde_line", "student_goals", "tasks_met",
           "time_to_accuracy", "trained_learners"]  # fmt: skip

ANCHOR = "clik-dls:gain=10,damping=0.05"  # goal 1 of the protocol compares the best agent with this one
# The precision goals: the best pure agent's median RMS [m] on the ideal track (and its success at least
# SUCCESS_SHARE of the best controller's); time to accuracy on the line (first validation median <= 1 mm).
PURE_GOAL_M = {"UR3LineTracking-v0": 1e-3, "UR3CircleTracking-v0": 1e-3, "UR3FigureEightTracking-v0": 5e-3}
SUCCESS_SHARE = 0.8
ACCURACY_GOAL_S = 10 * 60
ACCURACY_TASK = "UR3LineTracking-v0"  # the task whose runs the time-to-accuracy goal reads
# The student goals: the DAgger student's median RMS [m] on the ideal track, trained within STUDENT_TIME_GOAL_S.
DAGGER_GOAL_M = {"UR3LineTracking-v0": 1e-4, "UR3CircleTracking-v0": 1e-4, "UR3FigureEightTracking-v0": 1e-3}
STUDENT_TIME_GOAL_S = 15 * 60
COPY_ACCURACY = 1.3  # a controller's student: its median at most this times its teacher's ...
COPY_SPEED = 0.1  # ... at this fraction of the teacher's step time (p50) or less
# A UR's RTDE control period, which the MPC's step is read against: 125 Hz on the CB3 series, 500 Hz on e-Series.
RTDE_PERIOD_S = {"CB3": 8e-3, "e-Series": 2e-3}


def goals(rows: list[dict], anchor: str = ANCHOR) -> list[str]:
    """The protocol's three goals, checked on one task and backend's rows: a line each, with the numbers.

    The best learned agent is the lowest validation median of the runs' chosen seeds; each submission of the
    table (which has no validation score) gets goals 1 and 2 of its own.
    """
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
    med, ik = median(best), median(classical["analytic-ik"])
    lines = [
        *note[: bool(base_only)],
        f"best learned agent (lowest validation median among those chosen after step 0): {best['policy']}",
        _anchor_goal(best, classical, anchor),
        _hard_goal(best, classical),
    ]
    ratio = f"{med / ik:.3g} times" if ik > 0 else "infinitely many times"
    lines.append(
        f"goal 3 (where learning cannot win): the analytic IK's median RMS is {ik * 1e3:.2g} mm; the best "
        f"agent's is {ratio} that"
    )
    for r in [r for r in rows if r["kind"] == "submitted"]:
        lines += [f"submission {r['policy']}: {_anchor_goal(r, classical, anchor)}",
                  f"submission {r['policy']}: {_hard_goal(r, classical)}"]  # fmt: skip
    return lines


def _anchor_goal(best: dict, classical: dict[str, dict], anchor: str) -> str:
    """Goal 1 of the protocol: the agent's median at most the anchor controller's, with a success >= 95 %."""
    b, dls = best["all"], classical[anchor]["all"]
    ok1 = median(best) <= dls["rms_position_error_m"]["median"] and b["success_rate"]["value"] >= 0.95
    top = max(classical.values(), key=lambda r: r["all"]["success_rate"]["value"])
    return (f"goal 1 (median RMS <= {anchor}'s, success >= 95 %): {'met' if ok1 else 'not met'}: median "
            f"{rms_cell(b['rms_position_error_m'], 'median')} mm against "
            f"{rms_cell(dls['rms_position_error_m'], 'median')} mm, success {rate_cell(b['success_rate'])} (the most "
            f"of any controller: {top['policy']}'s {top['all']['success_rate']['value']:.0%})")  # fmt: skip


def _hard_goal(best: dict, classical: dict[str, dict]) -> str:
    """Goal 2 of the protocol: the best agent's success and mean RMS on the near-singular references.

    Met with a success at least every controller's and a mean RMS below every controller's (older boards: on
    the hard references).
    """
    part = "near_singular" if "near_singular" in best else "hard"
    name = "near-singular" if part == "near_singular" else "hard"
    hard = [r for r in classical.values() if r[part]["n"]]
    if not (best[part]["n"] and hard):
        return f"goal 2: no {name} references in this suite"
    top_rate = max(r[part]["success_rate"]["value"] for r in hard)
    low = min(hard, key=lambda r: r[part]["rms_position_error_m"]["mean"])
    bh = best[part]
    ok2 = bh["success_rate"]["value"] >= top_rate and (
        bh["rms_position_error_m"]["mean"] < low[part]["rms_position_error_m"]["mean"])  # fmt: skip
    return (f"goal 2 ({name} references: success >= every controller's, mean RMS < every controller's): "
            f"{'met' if ok2 else 'not met'}: success {rate_cell(bh['success_rate'])} against at best {top_rate:.0%}, "
            f"mean RMS {rms_cell(bh['rms_position_error_m'], 'mean')} mm against {low['policy']}'s "
            f"{rms_cell(low[part]['rms_position_error_m'], 'mean')} mm")  # fmt: skip


def _possessive(name: str) -> str:
    return f"{name}'" if name.endswith("s") else f"{name}'s"


def rtde_line(rows: list[dict]) -> str | None:
    """The planners' one-step p99 against a UR's RTDE control periods (``RTDE_PERIOD_S``), or None without one.

    A planner is a controller that reads the previewed reference (``controllers.required_env_options`` asks for a
    preview): the MPC among the built-in ones, whose step is the one that might not fit a control period.
    """
    mpc = [r for r in rows if r["kind"] == "classical" and r.get("p99_step_time_s") is not None
           and "preview_steps" in required_env_options(r.get("spec", r["policy"]))]  # fmt: skip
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


def apart_below(agent: dict, classical: list[dict]) -> tuple[bool, bool]:
    """Whether the agent's median is below every controller's, and its 95 % interval below all of theirs."""
    below = all(median(agent) < median(c) for c in classical)
    return below, below and all(median_ci(agent)[1] < median_ci(c)[0] for c in classical)


def beats_line(label: str, agent: dict, classical: list[dict]) -> str:
    """The goal line ``label`` of an agent below every controller's median with the 95 % intervals apart."""
    below, apart = apart_below(agent, classical)
    best = min(classical, key=median)
    gap = ""
    if not below:
        gap = f" (gap: {median(agent) / median(best):.3g} x its median)"
    elif not apart:
        gap = (f" (the intervals overlap: the agent's up to {median_ci(agent)[1] * 1e3:.3g} mm, {best['policy']}'s "
               f"from {median_ci(best)[0] * 1e3:.3g} mm)")  # fmt: skip
    return (f"{label}: {'met' if apart else 'not met'}: {agent['policy']}: median "
            f"{rms_cell(agent['all']['rms_position_error_m'], 'median')} mm against the best controller's "
            f"({best['policy']}) {rms_cell(best['all']['rms_position_error_m'], 'median')} mm{gap}")  # fmt: skip


def _pure_agent_goal(pure: list[dict], classical: list[dict], env_id: str) -> str:
    """The best pure agent's median against ``PURE_GOAL_M`` and its success against the best controller's."""
    best = min(pure, key=lambda r: r["validation_median_rms_position_error_m"])
    top = max(r["all"]["success_rate"]["value"] for r in classical)
    goal, success = PURE_GOAL_M[env_id], best["all"]["success_rate"]["value"]
    ok = median(best) <= goal and success >= SUCCESS_SHARE * top
    gaps = [f"median {median(best) / goal:.3g} x the goal"] if median(best) > goal else []
    if success < SUCCESS_SHARE * top:
        gaps.append(f"success {success:.0%} < {SUCCESS_SHARE:.0%} of {top:.0%}")
    return (f"goal (best pure agent: median RMS <= {goal * 1e3:g} mm, success >= {SUCCESS_SHARE:.0%} of the "
            f"best controller's): {'met' if ok else 'not met'}: {best['policy']}: median "
            f"{rms_cell(best['all']['rms_position_error_m'], 'median')} mm, success {success:.0%} (best "
            f"controller {top:.0%})" + (f" (gap: {'; '.join(gaps)})" if gaps else ""))  # fmt: skip


def precision_goals(rows: list[dict], track: str, env_id: str) -> list[str]:
    """The precision goals on one (track, task) table, a line each.

    The best pure agent's accuracy (a track with ``TrackGoals.pure_agent``), every residual over its base, and
    the best learned agent below every controller (``TrackGoals.below_controllers``).
    """
    wanted = get_track(track).goals
    classical = [r for r in rows if r["kind"] == "classical"]
    by_spec = {r["policy"]: r for r in classical}
    chosen = [r for r in rows if r["kind"] == "learned"]
    lines = []
    pure = [r for r in chosen if residual_base(r["agent"]) is None and r["selected_at_timesteps"] > 0]
    if wanted.pure_agent and pure and env_id in PURE_GOAL_M:
        lines.append(_pure_agent_goal(pure, classical, env_id))
    for r in [r for r in chosen if residual_base(r["agent"])]:
        base = by_spec.get(residual_base(r["agent"]))
        after = r["selected_at_timesteps"] > 0
        lower = base is not None and mean(r) < mean(base)
        against = "its base is not on this table" if base is None else (
            f"test mean RMS {mean(r) * 1e3:.3g} mm against its base's {mean(base) * 1e3:.3g} mm")
        lines.append(f"goal (residual chosen after step 0, test mean RMS below its base's): "
                     f"{'met' if after and lower else 'not met'}: {r['policy']}: chosen at step "
                     f"{r['selected_at_timesteps']:,}, {against}")  # fmt: skip
    if wanted.below_controllers and classical:
        learned = [r for r in rows if r["kind"] in ("learned", "student") and r.get("selected_at_timesteps", 1) > 0]
        if learned:
            best = min(learned, key=lambda r: r["validation_median_rms_position_error_m"])
            lines.append(beats_line("goal (best learned agent below every controller's median, 95 % intervals "
                                    "apart)", best, classical))  # fmt: skip
        lines += [beats_line(f"goal (submission {r['policy']} below every controller's median, 95 % intervals "
                             "apart)", r, classical) for r in rows if r["kind"] == "submitted"]  # fmt: skip
    return lines


def _dagger_goals(students: list[dict], env_id: str) -> list[str]:
    """The DAgger students' median against ``DAGGER_GOAL_M``, trained within ``STUDENT_TIME_GOAL_S``."""
    lines = []
    goal = DAGGER_GOAL_M.get(env_id)
    for r in [s for s in students if s["algo"] == "dagger" and goal is not None]:
        med, wall = median(r), r["wall_time_s"]
        gaps = [f"median {med / goal:.3g} x the goal"] if med > goal else []
        if wall > STUDENT_TIME_GOAL_S:
            gaps.append(f"{wall / 60:.1f} min to train, over the {STUDENT_TIME_GOAL_S // 60}")
        lines.append(f"goal (DAgger median RMS <= {goal * 1e3:g} mm, trained in <= {STUDENT_TIME_GOAL_S // 60} "
                     f"min): {'not met' if gaps else 'met'}: {r['policy']}: median "
                     f"{rms_cell(r['all']['rms_position_error_m'], 'median')} mm, trained in {wall / 60:.1f} min"
                     + (f" (gap: {'; '.join(gaps)})" if gaps else ""))  # fmt: skip
    return lines


def student_goals(rows: list[dict], track: str, env_id: str) -> list[str]:
    """The student goals on one (track, task) table, a line each.

    The DAgger student's accuracy and training time (``TrackGoals.dagger``), a student of the privileged
    teacher below every controller (``TrackGoals.below_controllers``), a controller's student against its
    teacher (``TrackGoals.controller_copy``).
    """
    wanted = get_track(track).goals
    classical = [r for r in rows if r["kind"] == "classical"]
    students = [r for r in rows if r["kind"] == "student"]
    lines = _dagger_goals(students, env_id) if wanted.dagger else []
    if wanted.below_controllers and classical:
        teacher = [s for s in students if (s.get("expert") or "").startswith("privileged")]
        lines += [beats_line("goal (a student of the privileged teacher below every controller's median, 95 % "
                             "intervals apart)", r, classical) for r in teacher]  # fmt: skip
    if wanted.controller_copy:
        by_spec = {r.get("spec", r["policy"]): r for r in classical}
        for r in [s for s in students if s.get("expert") in by_spec]:  # a controller's student: the deployable copy
            lines.append(copy_goal(r, by_spec[r["expert"]]))
    return lines


def copy_goal(student: dict, teacher: dict) -> str:
    """The goal line of a controller's student (the MPC's): as accurate within a factor, at a fraction of its step."""
    ratio = median(student) / median(teacher)
    fast = None
    if student.get("p50_step_time_s") and teacher.get("p50_step_time_s"):
        fast = student["p50_step_time_s"] / teacher["p50_step_time_s"]
    ok = ratio <= COPY_ACCURACY and fast is not None and fast <= COPY_SPEED
    step = ("no step times" if fast is None else
            f"step p50 {student['p50_step_time_s'] * 1e6:.0f} us against {teacher['p50_step_time_s'] * 1e6:.0f} us "
            f"({fast:.2g}x)")  # fmt: skip
    return (f"goal (a student of {teacher['policy']}: median <= {COPY_ACCURACY:g}x its teacher's at <= "
            f"{COPY_SPEED:g}x its step time): {'met' if ok else 'not met'}: {student['policy']}: median "
            f"{rms_cell(student['all']['rms_position_error_m'], 'median')} mm against "
            f"{rms_cell(teacher['all']['rms_position_error_m'], 'median')} mm ({ratio:.3g}x), {step}")


def tasks_met(rows: list[dict], goal_fn, track: str = REALISTIC.name) -> tuple[int, int]:
    """On how many tasks of a track (main backend) one of ``goal_fn``'s below-every-controller lines is met.

    Args:
        rows: The board's test-suite entries.
        goal_fn: ``precision_goals`` or ``student_goals``.
        track: The track's name.

    Returns:
        The tasks where it is met, and the tasks scored.
    """
    tasks = dict.fromkeys(r["env_id"] for r in rows if track_name(r) == track and r["sim"] == MAIN_SIM)
    met = 0
    for env_id in tasks:
        mine = [r for r in rows if (track_name(r), r["env_id"], r["sim"]) == (track, env_id, MAIN_SIM)]
        lines = [line for line in goal_fn(mine, track, env_id) if "below every controller" in line]
        met += any(": met: " in line for line in lines)
    return met, len(tasks)


def time_to_accuracy(runs: list[dict], track: str = IDEAL.name) -> str | None:
    """The time-to-accuracy goal's line: the fastest pure line run of ``track`` to a validation median <= 1 mm."""
    # A residual agent starts at its base's accuracy: the goal is about a pure agent's learning.
    line = [r for r in runs if r["env_id"] == ACCURACY_TASK and track_name(r) == track
            and not r.get("student") and residual_base(r.get("kind", "")) is None and "wall_s_to_1mm" in r]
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


def trained_learners(rows: list[dict]) -> list[dict]:
    """The rows of learners' chosen seeds, but those chosen at step 0: untrained (a residual agent is then its base)."""
    return [r for r in rows if r["kind"] in ("learned", "student") and r.get("selected_at_timesteps") != 0]


def ceiling_line(rows: list[dict], ceiling: dict) -> str:
    """How far the best learner of a task's rows and its best controller are from the privileged teacher's median.

    The learners: the runs' trained chosen seeds (``trained_learners``) and the submissions.
    """
    learners = trained_learners(rows) + [r for r in rows if r["kind"] == "submitted"]
    classical = [r for r in rows if r["kind"] == "classical"]
    top = median(ceiling)
    parts = [f"The privileged teacher (reading the truth, 2 steps ahead): median {mm_text(top * 1e3)} mm"]
    if classical:
        best = min(classical, key=median)
        parts.append(f"best controller {best['policy']} {mm_text(median(best) * 1e3)} mm ({median(best) / top:.2g}x)")
    if learners:
        best = min(learners, key=median)
        parts.append(f"best learner {best['policy']} {mm_text(median(best) * 1e3)} mm ({median(best) / top:.2g}x)")
    return "; ".join(parts) + "."
