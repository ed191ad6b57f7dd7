"""Suite evaluation, batched against episode by episode in one run, and the committed leaderboard reproduced.

Run: ``python benchmarks/bench_evaluation.py [--size K] [--skip-ppo] [--leaderboard] [--pybullet-size K]``.

* ``classical``: ``evaluate.py --suite test --sim kinematic`` with the leaderboard's classical controllers
  (``ur3_gym.leaderboard.IDEAL.classical``, the ideal track's) on the three tasks: one batch of the native vector
  env per task (``EvaluationConfig(batch=True)``, the default) against the per-episode path (``batch=False``),
  measured one after the other in this run. Target: at least 10x.
* ``classical + PPO``: the same with each task's shipped PPO agent added
  (``baselines/models/leaderboard/ENV_ppo_pure.zip``). Target: at least 5x.
* ``--leaderboard``: the leaderboard's classical controllers and shipped agents (the seed of each agent kind
  chosen on validation, students included; the ideal track) on the test suite, kinematic (batched against per
  episode, every reference, or ``--size``) and PyBullet (``--workers`` processes against one, the first
  ``--pybullet-size`` references): each reference's metrics against the committed
  ``baselines/results/leaderboard/<sim>/<task>/episodes.csv``, and with the whole suite each row's statistics
  (median, IQM, mean, their intervals, success, the hard subset) against ``leaderboard.json``.

Each timing is the whole ``evaluate`` call (rollouts, metrics, bootstrap statistics; no files but the
leaderboard's episodes.csv, no plots), after a warm-up that tabulates the suites (cached, shared by both paths)
and imports everything. "max rel diff" is the largest relative difference between the two paths' records (the
floats; integers, counts and flags must be equal). Prints a table and writes ``benchmarks/results/evaluation.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import sys
import tempfile
import time

import gymnasium as gym

import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.leaderboard import IDEAL, suite_entries
from ur3_gym.leaderboard.rows import table_key
from ur3_gym.leaderboard.shipping import model_name
from ur3_gym.sim import backend
from ur3_gym.suites import SUITE_SIZE, suite_for_env
from ur3_gym.threads import set_torch_threads

ROOT = pathlib.Path(__file__).resolve().parent.parent
MODELS = ROOT / "baselines" / "models" / "leaderboard"
BOARD = ROOT / "baselines" / "results" / "leaderboard"
TIMING = ("mean_step_time_s", "p50_step_time_s", "p95_step_time_s", "p99_step_time_s")
REL, ABS = 1e-6, 1e-12  # the records' rounding tolerance (tests/test_batched_evaluation.py)



def _warm(env_ids, size: int | None) -> None:
    """Tabulate the suites (cached for both paths) and import what an evaluation imports."""
    for env_id in env_ids:
        suite_for_env(gym.make(env_id, sim="kinematic"), "test", size)
    evaluate(EvaluationConfig(env_ids[:1], ["clik-dls"], sims=("kinematic",), suites=("test",), suite_size=1, out=None,
                              progress=False))  # fmt: skip


def _timed_evaluate(*args, **kwargs) -> tuple[list[dict], float]:
    """``evaluate``'s records and its seconds."""
    tic = time.perf_counter()
    records = evaluate(EvaluationConfig(*args, **kwargs))
    return records, time.perf_counter() - tic


def _diff(a, b, worst: list, bad: list, where: str = "") -> None:
    """Walk two records: the largest relative float difference into ``worst``, unequal non-floats into ``bad``."""
    if isinstance(a, dict):
        for key in a:
            if key not in TIMING:
                _diff(a[key], b.get(key), worst, bad, f"{where}.{key}")
    elif isinstance(a, list):
        for i, (x, y) in enumerate(zip(a, b or [], strict=False)):
            _diff(x, y, worst, bad, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        if a != b:
            worst[0] = max(worst[0], abs(a - b) / max(abs(a), abs(b)))
            if abs(a - b) > max(REL * max(abs(a), abs(b)), ABS):
                bad.append(f"{where}: {a!r} != {b!r}")
    elif a != b:
        bad.append(f"{where}: {a!r} != {b!r}")


def compare(a, b) -> tuple[float, list[str]]:
    """(largest relative float difference, the differences beyond rounding) of two record lists or dicts."""
    worst, bad = [0.0], []
    _diff(a, b, worst, bad)
    return worst[0], bad


def speed_section(name: str, env_ids, specs_of, size: int | None, target: float) -> dict:
    """One task set evaluated both ways on the kinematic backend; the times and the records' agreement."""
    common = dict(sims=("kinematic",), suites=("test",), suite_size=size, out=None, progress=False)
    batched, t_batch, serial, t_serial = [], 0.0, [], 0.0
    for env_id in env_ids:  # per task: each task has its own agent
        recs, t = _timed_evaluate([env_id], specs_of(env_id), **common)
        batched, t_batch = batched + recs, t_batch + t
        recs, t = _timed_evaluate([env_id], specs_of(env_id), batch=False, **common)
        serial, t_serial = serial + recs, t_serial + t
    worst, bad = compare(batched, serial)
    return {"section": name, "size": size or SUITE_SIZE, "tasks": len(env_ids), "policies": len(specs_of(env_ids[0])),
            "per_episode_s": t_serial, "batched_s": t_batch, "speedup": t_serial / t_batch, "target": target,
            "max_rel_diff": worst, "mismatches": bad[:10], "n_mismatches": len(bad)}  # fmt: skip


def _agents(rows: list[dict], env_id: str, sim: str) -> list[tuple[str, str, dict]]:
    """[(shipped model spec, committed spec, leaderboard row)] of a task's chosen agents."""
    out = []
    for row in rows:
        if table_key(row) != (IDEAL.name, env_id, sim):
            continue
        if row["kind"] not in ("learned", "student"):
            continue
        algo = row.get("algo") or row["agent"].split()[0]
        name = model_name(env_id, row["agent"])
        # Where baselines/leaderboard_runs.sh and imitation_runs.sh put the run (the committed spec's path).
        folder = "runs/imitation" if row["kind"] == "student" else "runs/leaderboard/ideal"
        out.append((f"{algo}:{MODELS / name}", f"{algo}:{folder}/{row['run']}/best_model.zip", row))
    return out


def _episode_rows(folder: pathlib.Path) -> dict[str, list[dict]]:
    with (folder / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    out: dict[str, list[dict]] = {}
    for r in rows:
        out.setdefault(r["policy"], []).append(r)
    return out


def _as_numbers(rows: list[dict]) -> list[dict]:
    skip = {"env_id", "sim", "suite", "policy", *TIMING}
    out = []
    for r in rows:
        row = {}
        for k, v in r.items():
            if k in skip:
                continue
            try:
                row[k] = float(v)  # every number as a float: the two files print them alike
            except ValueError:
                row[k] = v  # flags ("True"), empty cells
        out.append(row)
    return out


def leaderboard_section(sim: str, size: int | None, workers: int | None) -> dict:
    """The committed leaderboard's classical and shipped-agent results of one backend, reproduced both ways."""
    data = json.loads((BOARD / "leaderboard.json").read_text())
    fast = {"batch": True, "workers": workers} if backend(sim).batched else {"workers": workers}
    slow = {"batch": False, "workers": 1}
    out = {"sim": sim, "size": size or SUITE_SIZE, "tasks": [], "fast": fast, "slow": slow}
    t_fast = t_slow = 0.0
    for env_id in ur3_gym.ENV_IDS:
        agents = _agents(suite_entries(data), env_id, sim)
        specs = list(IDEAL.classical) + [spec for spec, _, _ in agents]
        rename = {spec: committed for spec, committed, _ in agents}
        committed = _episode_rows(BOARD / sim / env_id)
        task = {"env_id": env_id, "policies": specs}
        with tempfile.TemporaryDirectory() as tmp:
            runs = {}
            for label, mode in (("fast", fast), ("slow", slow)):
                folder = pathlib.Path(tmp) / label
                recs, t = _timed_evaluate([env_id], specs, sims=(sim,), suites=("test",), suite_size=size, out=folder,
                                          plots=False, progress=False, **mode)  # fmt: skip
                runs[label] = (recs, _episode_rows(folder), t)
            t_fast, t_slow = t_fast + runs["fast"][2], t_slow + runs["slow"][2]
            task.update(fast_s=runs["fast"][2], slow_s=runs["slow"][2])
            # Each path's per-reference metrics against the committed episodes (the first K references).
            for label, (_, eps, _) in runs.items():
                worst, bad = 0.0, []
                for spec in specs:
                    mine = _as_numbers(eps[spec])
                    theirs = _as_numbers(committed[rename.get(spec, spec)][: len(mine)])
                    w, b = compare(mine, theirs)
                    worst, bad = max(worst, w), bad + [f"{spec}: {m}" for m in b]
                task[f"{label}_vs_committed_episodes"] = {"max_rel_diff": worst, "mismatches": bad[:10],
                                                          "n_mismatches": len(bad)}  # fmt: skip
            w, b = compare(runs["fast"][0], runs["slow"][0])
            task["fast_vs_slow_records"] = {"max_rel_diff": w, "mismatches": b[:10], "n_mismatches": len(b)}
            if size is None:  # the whole suite: the leaderboard's rows themselves
                rows = {r["policy"]: r for r in suite_entries(data) if (r["env_id"], r["sim"], r["track"]) == (
                    env_id, sim, IDEAL.name)}  # fmt: skip
                by_spec = {spec: rows[spec] for spec in IDEAL.classical} | {spec: row for spec, _, row in agents}
                worst, bad = 0.0, []
                for rec in runs["fast"][0]:
                    row = by_spec[rec["policy"]]
                    w, b = compare({"all": rec["statistics"], "hard": rec["hard"]},
                                   {"all": row["all"], "hard": row["hard"]})  # fmt: skip
                    worst, bad = max(worst, w), bad + [f"{rec['policy']}: {m}" for m in b]
                task["rows_vs_leaderboard_json"] = {"max_rel_diff": worst, "mismatches": bad[:10],
                                                    "n_mismatches": len(bad)}  # fmt: skip
        out["tasks"].append(task)
        print(f"  {env_id} {sim}: fast {task['fast_s']:.1f} s, per episode {task['slow_s']:.1f} s", flush=True)
    out.update(fast_s=t_fast, slow_s=t_slow, speedup=t_slow / t_fast)
    return out


def _table(sections: list[dict]) -> str:
    lines = ["| section | suite size | tasks x policies | per episode [s] | batched [s] | speedup | target "
             "| max rel diff | mismatches |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for s in sections:
        lines.append(f"| {s['section']} | {s['size']} | {s['tasks']} x {s['policies']} | {s['per_episode_s']:.1f} "
                     f"| {s['batched_s']:.1f} | {s['speedup']:.1f}x | >= {s['target']:g}x | {s['max_rel_diff']:.1e} "
                     f"| {s['n_mismatches']} |")  # fmt: skip
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=None, help=f"test references a task (default all {SUITE_SIZE})")
    parser.add_argument("--skip-ppo", action="store_true", help="skip the section with the PPO agents")
    parser.add_argument("--leaderboard", action="store_true", help="also reproduce the committed leaderboard")
    parser.add_argument("--pybullet-size", type=int, default=10,
                        help="references a task of the PyBullet leaderboard check (default 10; 0: skip it)")
    parser.add_argument("--workers", type=int, default=None, help="PyBullet worker processes (default the cores)")
    parser.add_argument("--skip-kinematic-leaderboard", action="store_true",
                        help="with --leaderboard, check the PyBullet backend only")
    parser.add_argument("--skip-speed", action="store_true", help="skip the classical and PPO sections")
    args = parser.parse_args()
    threads = set_torch_threads()  # as the leaderboard scores (ur3_gym.threads: one, unless the variable says)
    env_ids = list(ur3_gym.ENV_IDS)
    _warm(env_ids, args.size)
    results: dict = {"size": args.size or SUITE_SIZE, "torch_threads": threads, "sections": []}
    if not args.skip_speed:
        results["sections"].append(speed_section("classical", env_ids, lambda env_id: list(IDEAL.classical), args.size,
                                                 10))  # fmt: skip
        print(_table(results["sections"]), flush=True)
    if not (args.skip_ppo or args.skip_speed):
        def with_ppo(env_id):
            return [*IDEAL.classical, f"ppo:{MODELS / f'{env_id}_ppo_pure.zip'}"]

        results["sections"].append(speed_section("classical + PPO", env_ids, with_ppo, args.size, 5))
    print(_table(results["sections"]))
    if args.leaderboard:
        results["leaderboard"] = []
        if not args.skip_kinematic_leaderboard:
            results["leaderboard"].append(leaderboard_section("kinematic", args.size, args.workers))
        if args.pybullet_size:
            results["leaderboard"].append(leaderboard_section("pybullet", args.pybullet_size, args.workers))
        for lb in results["leaderboard"]:
            checks = [(t["env_id"], key, t[key]["n_mismatches"], t[key]["max_rel_diff"]) for t in lb["tasks"]
                      for key in t if key.endswith(("episodes", "records", "json"))]  # fmt: skip
            print(f"leaderboard {lb['sim']} (first {lb['size']} references): fast {lb['fast_s']:.1f} s, per episode "
                  f"{lb['slow_s']:.1f} s ({lb['speedup']:.1f}x)")  # fmt: skip
            for env_id, key, n, worst in checks:
                print(f"  {env_id} {key}: {n} mismatches, max rel diff {worst:.1e}")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    name = "evaluation.json" if results["sections"] else "evaluation_leaderboard.json"
    (out / name).write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out / name}")


if __name__ == "__main__":
    sys.exit(main())
