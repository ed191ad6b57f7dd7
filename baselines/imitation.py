"""Leaderboard rows of the imitation students (BC, DAgger) beside the classical controllers, on two tracks.

Usage: ``python baselines/imitation.py [--runs runs/imitation] [--size K]``

1. Reads the run folders of ``train.py --algo bc|dagger`` under ``--runs`` (finished runs with a
   ``best_model.zip``, chosen on the validation suite after every round). A run's track is its realism: the
   *ideal* track (``realism`` absent or ``"ideal"``) or the *realistic* one (``realism="typical"``).
2. Per track and task, scores the classical controllers (the leaderboard's, plus the delay-compensated CLIK
   told the typical delay on the realistic track) and every student on the **test suite** (kinematic backend,
   ``evaluate.py --suite test``) into ``baselines/results/imitation/<track>/<task>/``. The realistic track's
   test episodes are reset with seeds ``TEST_SEED + i`` (the calibration, noise and jitter draws), apart from
   every seed of training (env i of a run of seed s: ``s * n_envs + i``) and of validation (``0 .. 99``).
3. Writes ``baselines/results/imitation/imitation.json``: per track and task one row per controller, and per
   student kind (algorithm, expert, frame stack) the seed chosen on validation and the seeds pooled (each
   reference's metrics averaged over the seeds), with the 95 % bootstrap intervals of the leaderboard
   (``baselines/leaderboard.py``), and the runs with their wall-clock to train. ``render`` turns it into the
   RESULTS.md section (``baselines/results.py`` calls it), with the issue's goals checked under each table.
4. Copies the chosen seed's model of each student kind to ``baselines/models/imitation/``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import pathlib
import re
import shutil
import sys

import numpy as np
import yaml

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import leaderboard  # noqa: E402  (baselines/leaderboard.py: the rows, tables and cells)

import ur3_gym  # noqa: E402
from ur3_gym.evaluation import evaluate  # noqa: E402
from ur3_gym.realism import PRESETS  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
OUT = HERE / "results" / "imitation"
TEST_SEED = 1_000_000  # realistic track: test episode i is reset with TEST_SEED + i (its realism draws)
TYPICAL = PRESETS["typical"]
TYPICAL_DELAY = TYPICAL.action_delay + 0.5 * TYPICAL.action_delay_jitter
CLASSICAL = {
    "ideal": leaderboard.CLASSICAL,
    "realistic": (
        *leaderboard.CLASSICAL,
        f"clik-delay-compensated:gain=10,damping=0.05,eps=0.05,delay={TYPICAL_DELAY:g}",
    ),
}
TRACK_KWARGS = {"ideal": {}, "realistic": {"realism": "typical"}}
# The goals: the DAgger student's median RMS [m] on the ideal track, and its training budget [s].
IDEAL_GOAL_M = {"UR3LineTracking-v0": 1e-4, "UR3CircleTracking-v0": 1e-4, "UR3FigureEightTracking-v0": 1e-3}
TIME_GOAL_S = 15 * 60


def track_of(cfg: dict) -> str:
    """``ideal`` or ``realistic`` (``typical``) from a run's ``config.yaml``; other realism: its own name."""
    realism = cfg["env_kwargs"].get("realism")
    if realism in (None, "ideal"):
        return "ideal"
    return "realistic" if realism == "typical" else str(realism)


def student_kind(cfg: dict) -> str:
    """``DAgger of privileged-clik`` (``, 4 frames``): what a run trained."""
    algo = {"bc": "BC", "dagger": "DAgger"}[cfg["algo"]]
    source = cfg.get("expert") or f"dataset {cfg.get('dataset')}"
    frames = cfg["imitation"]["frame_stack"]
    return f"{algo} of {source}" + (f", {frames} frames" if frames > 1 else "")


def finished_runs(folder: pathlib.Path) -> list[dict]:
    """The finished student runs under ``folder``: config, kind, track, validation choice, wall time."""
    runs = []
    for status_file in sorted(folder.glob("*/status.json")):
        run = status_file.parent
        status = json.loads(status_file.read_text())
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        if status.get("state") != "finished" or not (run / "best_model.zip").is_file() or "imitation" not in cfg:
            print(f"skipping {run.name}: {status.get('state')}", file=sys.stderr)
            continue
        with (run / "eval" / "curve.csv").open() as f:
            curve = list(csv.DictReader(f))
        best = min(curve, key=lambda r: float(r["rms_position_error_m"]))
        runs.append({
            "run": run.name, "path": str(run), "env_id": cfg["env_id"], "algo": cfg["algo"], "kind": student_kind(cfg),
            "track": track_of(cfg), "seed": cfg["seed"], "expert": cfg.get("expert"), "labels": status["timesteps"],
            "wall_time_s": status["wall_time_s"], "rounds": cfg["imitation"]["rounds"],
            "settings": cfg["imitation"], "torch_threads": cfg.get("torch_threads"),
            "validation_median_rms_position_error_m": float(best["rms_position_error_m"]),
            "selected_at_labels": int(best["timesteps"]),
        })  # fmt: skip
    return runs


def score(runs: list[dict], out: pathlib.Path, size: int | None = None, progress: bool = True) -> list[dict]:
    """Test-suite rows of every (track, task): the controllers, each student kind's chosen seed and its pool."""
    rows = []
    for track in dict.fromkeys(r["track"] for r in runs):
        kwargs = TRACK_KWARGS.get(track, {"realism": track})
        seed = 0 if track == "ideal" else TEST_SEED
        for env_id in [e for e in ur3_gym.ENV_IDS if any((r["env_id"], r["track"]) == (e, track) for r in runs)]:
            mine = [r for r in runs if (r["env_id"], r["track"]) == (env_id, track)]
            specs = list(CLASSICAL.get(track, CLASSICAL["realistic"]))
            agent = [f"{r['algo']}:{pathlib.Path(r['path']) / 'best_model.zip'}" for r in mine]
            labels = {s: f"{r['kind']} s{r['seed']}" for s, r in zip(agent, mine, strict=True)}
            print(f"test suite: {env_id} ({track}), {len(specs)} controllers and {len(mine)} students", file=sys.stderr)
            records = evaluate([env_id], specs + agent, sims=("kinematic",), suites=("test",), suite_size=size,
                               seed=seed, env_kwargs=kwargs, out=out / track / env_id, plots=True, progress=progress,
                               labels=labels)  # fmt: skip
            step = {r["policy"]: r["mean_step_time_s"] for r in records}
            episodes = leaderboard._episodes(out / track / env_id)
            base = {"env_id": env_id, "track": track, "sim": "kinematic", "test_seed": seed}
            for spec in specs:
                eps = episodes[(env_id, "kinematic", spec)]
                rows.append({**base, **leaderboard._row(spec, "classical", leaderboard._metrics(eps),
                                                        [e["hard"] == "True" for e in eps], step[spec])})  # fmt: skip
            for kind in dict.fromkeys(r["kind"] for r in mine):
                group = [(r, s) for r, s in zip(mine, agent, strict=True) if r["kind"] == kind]
                chosen, chosen_spec = min(group, key=lambda g: g[0]["validation_median_rms_position_error_m"])
                eps = episodes[(env_id, "kinematic", chosen_spec)]
                rows.append({**base, **leaderboard._row(
                    f"{kind}, seed {chosen['seed']} (chosen on validation)", "student", leaderboard._metrics(eps),
                    [e["hard"] == "True" for e in eps], step[chosen_spec], agent=kind, algo=chosen["algo"],
                    expert=chosen["expert"], seeds=[chosen["seed"]], run=chosen["run"],
                    wall_time_s=chosen["wall_time_s"],
                    validation_median_rms_position_error_m=chosen["validation_median_rms_position_error_m"])})
                if len(group) < 2:
                    continue
                pooled, hard = leaderboard._pooled([episodes[(env_id, "kinematic", s)] for _, s in group])
                rows.append({**base, **leaderboard._row(
                    f"{kind}, {len(group)} seeds pooled", "student-pooled", pooled, hard,
                    float(np.mean([step[s] for _, s in group])), agent=kind, algo=chosen["algo"],
                    expert=chosen["expert"], seeds=sorted(r["seed"] for r, _ in group),
                    wall_time_s=max(r["wall_time_s"] for r, _ in group))})  # fmt: skip
    return rows


def _median(row: dict) -> float:
    return row["all"]["rms_position_error_m"]["median"]


def _ci(row: dict) -> list[float]:
    return row["all"]["rms_position_error_m"]["median_ci"] or [_median(row)] * 2


def goals(rows: list[dict], track: str, env_id: str) -> list[str]:
    """The issue's goals on one (track, task): a line each, with the numbers (and the gap where missed)."""
    classical = [r for r in rows if r["kind"] == "classical"]
    students = [r for r in rows if r["kind"] == "student"]
    lines = []
    cell = lambda r: leaderboard._cell(r["all"]["rms_position_error_m"], "median")  # noqa: E731
    if track == "ideal":
        goal = IDEAL_GOAL_M.get(env_id)
        for r in [s for s in students if s["algo"] == "dagger"]:
            med, wall = _median(r), r["wall_time_s"]
            gaps = []
            if med > goal:
                gaps.append(f"median {med / goal:.3g} x the goal")
            if wall > TIME_GOAL_S:
                gaps.append(f"{wall / 60:.1f} min to train, over the {TIME_GOAL_S // 60}")
            lines.append(f"goal (DAgger median RMS <= {goal * 1e3:g} mm, trained in <= {TIME_GOAL_S // 60} min): "
                         f"{'not met' if gaps else 'met'}: {r['policy']}: median {cell(r)} mm, trained in "
                         f"{wall / 60:.1f} min" + (f" (gap: {'; '.join(gaps)})" if gaps else ""))  # fmt: skip
        return lines or ["goal: no DAgger student on this task"]
    teacher = [s for s in students if (s.get("expert") or "").startswith("privileged")]
    if not teacher:
        return ["goal: no student of the privileged teacher on this task"]
    best = min(classical, key=_median)
    for r in teacher:
        apart = all(_ci(r)[1] < _ci(c)[0] for c in classical)
        below = all(_median(r) < _median(c) for c in classical)
        gap = "" if below else f" (gap: {_median(r) / _median(best):.3g} x its median)"
        if below and not apart:
            gap = f" (the intervals overlap: student up to {_ci(r)[1] * 1e3:.3g} mm, {best['policy']} from " \
                  f"{_ci(best)[0] * 1e3:.3g} mm)"
        lines.append(f"goal (a student of the privileged teacher below every controller's median, 95 % intervals "
                     f"apart): {'met' if below and apart else 'not met'}: {r['policy']}: median {cell(r)} mm against "
                     f"the best controller's ({best['policy']}) {cell(best)} mm{gap}")  # fmt: skip
    return lines


def met_realistic(rows: list[dict]) -> tuple[int, int]:
    """On how many realistic tasks a privileged-teacher student meets the goal, of how many scored."""
    tasks = dict.fromkeys(r["env_id"] for r in rows if r["track"] == "realistic")
    met = 0
    for env_id in tasks:
        mine = [r for r in rows if (r["track"], r["env_id"]) == ("realistic", env_id)]
        met += any(line.split(": ", 2)[1] == "met" for line in goals(mine, "realistic", env_id))
    return met, len(tasks)


def render(data: dict) -> list[str]:
    """The imitation section of RESULTS.md (Markdown lines) from ``imitation.json``."""
    rows, runs = data["rows"], data["runs"]
    out = [
        "## Imitation: BC and DAgger students (test suite)\n",
        "Students of `train.py --algo bc|dagger` (`ur3_gym.imitation`: an SB3 `ActorCriticPolicy` MLP fitted to an "
        "expert's actions; BC: the same rounds and fits with the expert acting throughout; DAgger: the student acts, "
        "mixed with the expert by beta_i = 0.5^i, the expert labels the visited states, the labels aggregate) on the "
        "task's random references (`randomize=True`), the round chosen on the validation suite, scored on the **test "
        "suite** (kinematic backend) beside the classical controllers, with the leaderboard's 95 % bootstrap "
        "intervals over the references. *Ideal* track: the nominal arm. *Realistic* track: `realism=\"typical\"`, "
        f"test episodes reset with seeds {data['test_seed']:,} + i (their calibration, noise and jitter draws), "
        "apart from training's and validation's; the privileged teacher (`privileged-clik`: the true DH table, "
        "joints and delay, read through `privileged()`) labels, the student sees the observation only. Regenerate: "
        "`python baselines/imitation.py`, then `python baselines/results.py`.\n",
    ]
    for track in ("ideal", "realistic"):
        for env_id in dict.fromkeys(r["env_id"] for r in rows if r["track"] == track):
            mine = [r for r in rows if (r["track"], r["env_id"]) == (track, env_id)]
            plots = f"results/imitation/{track}/{env_id}/plots/{env_id}_kinematic_test"
            out += [
                f"### {env_id}, {track} track (n = {mine[0]['all']['n']} test references)\n",
                leaderboard._table(mine),
                "",
                *[f"- {line}" for line in goals(mine, track, env_id)],
                "",
                f"Per-episode errors: [distribution]({plots}_distribution.png), "
                f"[reference by reference]({plots}_per_reference.png).\n",
            ]
    if any(r["track"] == "realistic" for r in rows):
        met, n = met_realistic(rows)
        out.append(f"Realistic-track goal (on at least 2 of the 3 tasks): met on {met} of {n} tasks scored: "
                   f"**{'met' if met >= 2 else 'not met'}**.\n")  # fmt: skip
    out += [
        "### The student runs\n",
        f"Machine: {data.get('machine', '?')}.\n",
        "| run | task | track | student | seed | labels | rounds | wall [min] | validation median RMS [mm] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        out.append(f"| {r['run']} | {r['env_id']} | {r['track']} | {r['kind']} | {r['seed']} | {r['labels']:,} | "
                   f"{r['rounds']} | {r['wall_time_s'] / 60:.1f} | "
                   f"{r['validation_median_rms_position_error_m'] * 1e3:.3g} |")  # fmt: skip
    out.append("")
    out += [f"{line}\n" for line in data.get("notes", [])]
    return out


def copy_models(runs: list[dict], models: pathlib.Path) -> None:
    """The validation-chosen seed's best model of each (track, task, student kind) into ``models``."""
    models.mkdir(parents=True, exist_ok=True)
    for stale in models.glob("*.zip"):
        stale.unlink()
    for key in dict.fromkeys((r["track"], r["env_id"], r["kind"]) for r in runs):
        group = [r for r in runs if (r["track"], r["env_id"], r["kind"]) == key]
        chosen = min(group, key=lambda r: r["validation_median_rms_position_error_m"])
        name = re.sub(r"[^A-Za-z0-9._-]+", "_", "_".join(key)) + ".zip"
        shutil.copy(pathlib.Path(chosen["path"]) / "best_model.zip", models / name)


def main(argv: list[str] | None = None, out: pathlib.Path = OUT, models: pathlib.Path = HERE / "models") -> None:
    """Command-line entry point (``out``, ``models``: where the results and model copies go)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="runs/imitation", help="folder of the student runs (default runs/imitation)")
    parser.add_argument("--size", type=int, default=None, help="test references a task (default all 100)")
    parser.add_argument("--machine", default=None, help="the machine and its load, for the runs table")
    parser.add_argument("--notes", default=None, help="a text file of notes (what was tried) to render under it")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)  # one observation at a time: more threads only add contention
    runs = finished_runs(pathlib.Path(args.runs))
    if not runs:
        raise SystemExit(f"error: no finished student runs in {args.runs}")
    rows = score(runs, out, args.size)
    copy_models(runs, models / "imitation")
    data = {
        "runs_folder": args.runs,
        "size": args.size,
        "test_seed": TEST_SEED,
        "machine": args.machine or f"{os.cpu_count()} cores",
        "notes": pathlib.Path(args.notes).read_text().strip().split("\n\n") if args.notes else [],
        "runs": [{k: v for k, v in r.items() if k != "path"} for r in runs],
        "rows": rows,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "imitation.json").write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {out / 'imitation.json'}")


if __name__ == "__main__":
    main()
