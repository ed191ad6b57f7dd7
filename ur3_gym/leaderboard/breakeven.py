"""The break-even map: where a learner overtakes the best classical controller as the arm gets less ideal.

For each task, the best classical controller and the best learner of the leaderboard's realistic track (the
lowest test median of the stored board, the learner's shipped model) are scored on the test suite of the
kinematic backend (the realistic track's test seeds) while one term of the ``typical`` preset moves and the
rest stays:

* the calibration error's scale: ``dh_error_std`` times 0, 0.5, 1, 2, 4;
* the command latency: ``action_delay`` of 0, 8, 16, 35 ms (the jitter stays the preset's 8 ms; 35 ms is the
  command-to-motion lag measured with servoj on a UR10e and a CB3 UR5, ``docs/design.md``'s realism table).

Each point once with the preset's external pose sensor and once without it (``pose_sensor_noise=None``:
encoders only, as most UR cells run; the calibration error is then unobservable to every policy). A
controller that models the command delay (the delay-compensated CLIK, the MPC) is told each point's mean
latency (``delay = action_delay + jitter / 2``), as an engineer would set it; the MPC keeps its speed-loop lag
(the preset's, which no point moves) and gets the env's preview of its horizon (``evaluate`` builds each
policy's env with the options it declares). The learner is the model trained on the preset. ``write`` writes
``breakeven.json``, ``breakeven.csv`` and ``breakeven.png``, and the section of RESULTS.md between the
BREAKEVEN markers.
"""

from __future__ import annotations

import csv
import json
import pathlib
import re
import sys

from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.evaluation.reports import write_generated_section
from ur3_gym.leaderboard.entries import TEST_SUITE, suite_entries
from ur3_gym.leaderboard.goals import trained_learners
from ur3_gym.leaderboard.rows import median, rms_cell, table_key
from ur3_gym.leaderboard.shipping import shipped_runs
from ur3_gym.leaderboard.tracks import MAIN_SIM, REALISTIC
from ur3_gym.realism import PRESETS

__all__ = ["BEGIN", "CALIBRATION_SCALES", "DELAY_MODELS", "END", "LATENCIES_S", "SENSORS", "breakeven", "conditions",
           "contenders", "controller_spec", "plot", "render", "score_point", "verdict", "write"]  # fmt: skip

BEGIN = "<!-- BEGIN GENERATED BREAKEVEN (python baselines/breakeven.py) -->"
END = "<!-- END GENERATED BREAKEVEN -->"
CALIBRATION_SCALES = (0.0, 0.5, 1.0, 2.0, 4.0)
LATENCIES_S = (0.0, 0.008, 0.016, 0.035)
SENSORS = ("pose sensor", "encoders only")
# The controllers with a command-delay model (a ``delay=`` argument), told each point's mean latency.
DELAY_MODELS = ("clik-delay-compensated", "mpc")
TYPICAL = PRESETS["typical"]


def conditions() -> list[dict]:
    """Every point of the map: ``{"axis", "value", "sensor", "realism"}`` (the realism a dict of fields)."""
    out = []
    for sensor in SENSORS:
        pose = {} if sensor == "pose sensor" else {"pose_sensor_noise": None}
        for scale in CALIBRATION_SCALES:
            realism = {"preset": "typical", "dh_error_std": [scale * s for s in TYPICAL.dh_error_std], **pose}
            out.append({"axis": "calibration", "value": scale, "sensor": sensor, "realism": realism})
        for delay in LATENCIES_S:
            out.append({"axis": "latency", "value": delay, "sensor": sensor,
                        "realism": {"preset": "typical", "action_delay": delay, **pose}})  # fmt: skip
    return out


def contenders(stored: dict, env_id: str, models: pathlib.Path) -> tuple[dict, dict]:
    """The best controller's row and the best learner's row (with its shipped ``model``) of a task's realistic track.

    Args:
        stored: The stored board (``leaderboard.json``).
        env_id: The task.
        models: The shipped models' folder (``shipping.shipped_runs``).
    """
    rows = [r for r in suite_entries(stored, TEST_SUITE) if table_key(r) == (REALISTIC.name, env_id, MAIN_SIM)
            and not r["kind"].endswith("-pooled")]  # fmt: skip
    controller = min((r for r in rows if r["kind"] == "classical"), key=median)
    learners = {r["kind"]: r for r in shipped_runs(stored, models, [REALISTIC.name], [env_id])}
    learner = min((r for r in trained_learners(rows) if r.get("agent") in learners), key=median)
    run = learners[learner["agent"]]
    label = learner["policy"].split(" (chosen", 1)[0]
    return controller, {**learner, "policy": label, "spec": f"{run['algo']}:{run['model']}"}


def controller_spec(spec: str, realism: dict) -> str:
    """A controller that models the delay told the point's mean latency; any other controller as it is.

    The delay-compensated CLIK's ``delay=`` is replaced; the MPC's too, or added where its spec leaves the
    default (the typical delay) to stand, its other arguments (the lag, the estimator) kept.
    """
    name = spec.partition(":")[0]
    if name not in DELAY_MODELS:
        return spec
    delay = realism.get("action_delay", TYPICAL.action_delay) + TYPICAL.action_delay_jitter / 2
    if re.search(r"(?<=[:,])delay=", spec):
        return re.sub(r"(?<=[:,])delay=[^,]*", f"delay={delay:g}", spec)
    return f"{spec}{',' if ':' in spec else ':'}delay={delay:g}"


def score_point(env_id: str, controller: str, learner: str, point: dict, size: int | None = None) -> dict:
    """One point of the map: the controller (told the point's latency) and the learner on the test suite.

    ``evaluate`` builds each policy's env over the point's realism with the options the policy declares (the
    MPC's preview of its horizon, a model's recorded preview), so the two are scored on the same episodes.

    Returns:
        The point (``axis``, ``value``, ``sensor``) with a ``controller`` and a ``learner`` entry each: the
        ``median`` RMS position error [m], its ``median_ci``, the ``success`` rate, the ``spec`` scored and the
        env's ``preview_steps``.
    """
    spec = controller_spec(controller, point["realism"])
    records = evaluate(EvaluationConfig([env_id], [spec, learner], sims=(MAIN_SIM,), suites=("test",),
                                        suite_size=size, seed=REALISTIC.test_seed,
                                        env_kwargs={"realism": point["realism"]}, progress=False))  # fmt: skip
    by_policy = {r["policy"]: r for r in records}
    entry = {k: v for k, v in point.items() if k != "realism"}
    for who, key in (("controller", spec), ("learner", learner)):
        stats = by_policy[key]["statistics"]
        rms = stats["rms_position_error_m"]
        entry[who] = {"median": rms["median"], "median_ci": rms["median_ci"],
                      "success": stats["success_rate"]["value"], "spec": key,
                      "preview_steps": by_policy[key]["env_kwargs"]["preview_steps"]}  # fmt: skip
    return entry


def breakeven(stored: dict, models: pathlib.Path, env_ids, size: int | None = None, progress: bool = True) -> dict:
    """Score the map; ``{"size", "tasks": {env id: {"controller", "learner", "points": [...]}}}``.

    Args:
        stored: The stored board (``leaderboard.json``), whose realistic track gives each task's contenders.
        models: The shipped models' folder.
        env_ids: The tasks.
        size: Test references a point (default all).
        progress: Print each point as it is scored.
    """
    tasks = {}
    for env_id in env_ids:
        controller, learner = contenders(stored, env_id, models)
        points = []
        for i, point in enumerate(conditions()):
            if progress:
                print(f"[{env_id} {i + 1}/{len(conditions())}] {point['axis']} {point['value']:g}, {point['sensor']}",
                      file=sys.stderr, flush=True)  # fmt: skip
            points.append(score_point(env_id, controller["policy"], learner["spec"], point, size))
        tasks[env_id] = {"controller": controller["policy"], "learner": learner["policy"],
                         "learner_spec": learner["spec"], "points": points}  # fmt: skip
    return {"size": size, "tasks": tasks}


def verdict(point: dict) -> str:
    """``learner`` / ``controller`` where its median is lower with the intervals apart, else ``tie``."""
    c, lrn = point["controller"], point["learner"]
    if lrn["median_ci"][1] < c["median_ci"][0]:
        return "learner"
    if c["median_ci"][1] < lrn["median_ci"][0]:
        return "controller"
    return "tie"


def _value(point: dict) -> str:
    """A point's value as the table shows it: ``x2`` (calibration scale) or ``16 ms`` (latency)."""
    return f"x{point['value']:g}" if point["axis"] == "calibration" else f"{point['value'] * 1e3:g} ms"


def _mm(entry: dict) -> str:
    return rms_cell(entry, "median")


def render(result: dict) -> list[str]:
    """The RESULTS.md section (Markdown lines)."""
    size = result.get("size")
    size_flag = "" if size is None else f" --size {size}"
    size_note = "" if size is None else f", on the first {size} of the 100 test references (the time it allowed)"
    out = [
        "## Where learning pays: the break-even map\n",
        "The best controller and the best learner of each task's realistic track (lowest test median) on the "
        "test suite while one term of the `typical` preset moves: the calibration error's scale (`dh_error_std` "
        "x 0 to 4) and the command latency (`action_delay` 0 to 35 ms; 35 ms is the servoj lag measured on a "
        "UR10e and a CB3 UR5), each with the preset's external pose sensor and without it (encoders only: the "
        "calibration error is then unobservable). Median RMS position error [mm] with its 95 % interval; the "
        "winner where the intervals are apart. A controller with a delay model (the delay-compensated CLIK, the "
        "MPC) is told each point's mean latency (the MPC keeps the preset's speed-loop lag and reads the env's "
        "preview of its horizon); the learner is the model trained on the preset. Regenerated by "
        f"`python baselines/breakeven.py{size_flag}` (`baselines/results/breakeven/`){size_note}.\n",
        "![break-even map](results/breakeven/breakeven.png)\n",
    ]
    for env_id, task in result["tasks"].items():
        out += [f"### {env_id}: {task['controller']} against {task['learner']}\n",
                "| axis | value | sensor | controller [mm] | learner [mm] | lower, intervals apart |",
                "|---|---|---|---|---|---|"]  # fmt: skip
        for p in task["points"]:
            out.append(f"| {p['axis']} | {_value(p)} | {p['sensor']} | {_mm(p['controller'])} | {_mm(p['learner'])} "
                       f"| {verdict(p)} |")  # fmt: skip
        wins = [p for p in task["points"] if verdict(p) == "learner"]
        where = ", ".join(f"{p['axis']} {_value(p)} ({p['sensor']})" for p in wins) or "nowhere on this map"
        out += ["", f"- The learner is below the controller with the intervals apart: {where}.", ""]
    return out


def plot(result: dict, path: pathlib.Path) -> None:
    """One row per task: the median against the calibration scale and against the latency, both sensors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = result["tasks"]
    fig, axes = plt.subplots(len(tasks), 2, figsize=(10, 3.2 * len(tasks)), squeeze=False)
    for row, (env_id, task) in enumerate(tasks.items()):
        for col, axis in enumerate(("calibration", "latency")):
            ax = axes[row][col]
            for who, color in (("controller", "tab:blue"), ("learner", "tab:red")):
                for sensor, style in zip(SENSORS, ("-", "--"), strict=True):
                    pts = [p for p in task["points"] if p["axis"] == axis and p["sensor"] == sensor]
                    x = [p["value"] * (1 if axis == "calibration" else 1e3) for p in pts]
                    y = [p[who]["median"] * 1e3 for p in pts]
                    lo = [p[who]["median_ci"][0] * 1e3 for p in pts]
                    hi = [p[who]["median_ci"][1] * 1e3 for p in pts]
                    ax.plot(x, y, style, marker="o", color=color, label=f"{task[who]} ({sensor})"[:70])
                    ax.fill_between(x, lo, hi, color=color, alpha=0.12)
            ax.set_yscale("log")
            ax.set_xlabel("calibration error scale (x typical)" if axis == "calibration" else "command latency [ms]")
            ax.set_ylabel("median RMS position error [mm]")
            ax.set_title(env_id, fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            if col == 0:  # each task its own contenders
                ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(result: dict, out: pathlib.Path, results_md: pathlib.Path) -> None:
    """The JSON, the CSV, the plot and the RESULTS.md section."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "breakeven.json").write_text(json.dumps(result, indent=2) + "\n")
    with open(out / "breakeven.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_id", "axis", "value", "sensor", "policy", "median_rms_position_error_m", "ci_low", "ci_high",
                    "success_rate"])  # fmt: skip
        for env_id, task in result["tasks"].items():
            for p in task["points"]:
                for who in ("controller", "learner"):
                    e = p[who]
                    w.writerow([env_id, p["axis"], p["value"], p["sensor"], task[who], e["median"], *e["median_ci"],
                                e["success"]])  # fmt: skip
    plot(result, out / "breakeven.png")
    write_generated_section(results_md, BEGIN, END, render(result))
    print(f"wrote {out / 'breakeven.json'}, breakeven.csv, breakeven.png and the section of {results_md}")
