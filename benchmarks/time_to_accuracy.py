"""Time to accuracy: wall-clock from a run's start to its first validation median <= 1 mm on the line.

Run: ``python benchmarks/time_to_accuracy.py [--timesteps 1000000] [--seeds 0] [--runs FOLDER ...]``.

Trains the best config of the leaderboard (``baselines/leaderboard.yaml``'s large-batch PPO with ``--variant
precision``: the settings the ablation measured to help) on ``UR3LineTracking-v0``, random references, the
validation suite every 100 k steps, on this machine, and reads each run's ``eval/curve.csv``: ``wall_s`` of the
first row whose validation median RMS position error is at most 1 mm (the clock starts with the run: the env's
construction, the first evaluation and every later one are included). ``--runs`` instead reads the curves of
runs (e.g. ``runs/leaderboard/ideal``, the leaderboard's own pure line runs) without training. The precision goal:
10 minutes. Prints a table and writes ``benchmarks/results/time_to_accuracy.json`` (with the load average: on a
shared machine the wall-clock grows with it).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import pathlib
import platform
import tempfile

from ur3_gym.cliutil import ListAction
from ur3_gym.records import RunFolder

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = "UR3LineTracking-v0"
ACCURACY_M = 1e-3
GOAL_S = 600.0


def first_reach(curve_csv: pathlib.Path, accuracy_m: float = ACCURACY_M) -> dict:
    """The first validation row at or below ``accuracy_m``: its steps and wall seconds (None: never), and the best."""
    with curve_csv.open() as f:
        rows = list(csv.DictReader(f))
    hit = next((r for r in rows if float(r["rms_position_error_m"]) <= accuracy_m), None)
    best = min(rows, key=lambda r: float(r["rms_position_error_m"]))
    return {
        "reached_at_timesteps": None if hit is None else int(hit["timesteps"]),
        "wall_s_to_accuracy": None if hit is None else float(hit["wall_s"]),
        "best_validation_median_m": float(best["rms_position_error_m"]),
        "last_wall_s": float(rows[-1]["wall_s"]),
        "last_timesteps": int(rows[-1]["timesteps"]),
    }


def _train(seed: int, timesteps: int, out: pathlib.Path) -> pathlib.Path:
    from ur3_gym.training import TrainConfig, train

    run = out / f"ppo_line_precision_s{seed}"
    train(TrainConfig("ppo", ENV, run, timesteps=timesteps, seed=seed, config=ROOT / "baselines" / "leaderboard.yaml",
                      env_kwargs={"sim": "kinematic", "randomize": True}, variant="precision", progress_bar=False,
                      overwrite=True))  # fmt: skip
    return run


def main(argv: list[str] | None = None) -> list[dict]:
    """Command-line entry point; the rows of the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=1_000_000, help="budget of each run (default 1 M)")
    parser.add_argument("--seeds", type=int, action=ListAction, nargs="+", default=[0])
    parser.add_argument("--runs", type=pathlib.Path, action=ListAction, nargs="+", default=None,
                        help="read the line runs in these folders instead of training")  # fmt: skip
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "benchmarks" / "results" / "time_to_accuracy.json")
    args = parser.parse_args(argv)
    rows = []
    if args.runs:
        for folder in args.runs:
            for curve in sorted(folder.glob(f"*{ENV}*/eval/curve.csv")):
                cfg = RunFolder(curve.parent.parent).config
                if cfg.get("residual") or "imitation" in cfg:  # a residual starts at its base's accuracy
                    continue
                rows.append({"run": str(curve.parent.parent), **first_reach(curve)})
    else:
        with tempfile.TemporaryDirectory() as tmp:
            for seed in args.seeds:
                run = _train(seed, args.timesteps, pathlib.Path(tmp))
                rows.append({"run": f"precision seed {seed} ({args.timesteps:,} steps)",
                             **first_reach(run / "eval" / "curve.csv")})  # fmt: skip
    print(f"{'run':<60} {'to 1 mm [s]':>11} {'at steps':>10} {'best [mm]':>9}")
    for r in rows:
        wall = "-" if r["wall_s_to_accuracy"] is None else f"{r['wall_s_to_accuracy']:.0f}"
        steps = "-" if r["reached_at_timesteps"] is None else f"{r['reached_at_timesteps']:,}"
        print(f"{r['run'][-60:]:<60} {wall:>11} {steps:>10} {r['best_validation_median_m'] * 1e3:9.3f}")
    reached = [r["wall_s_to_accuracy"] for r in rows if r["wall_s_to_accuracy"] is not None]
    fastest = min(reached) if reached else None
    verdict = "never reached" if fastest is None else f"{fastest:.0f} s ({'met' if fastest <= GOAL_S else 'not met'})"
    print(f"fastest to a validation median <= 1 mm: {verdict}; goal {GOAL_S:.0f} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"env_id": ENV, "accuracy_m": ACCURACY_M, "goal_s": GOAL_S, "fastest_s": fastest,
                                    "rows": rows, "load_average": os.getloadavg(), "machine": platform.machine(),
                                    "cpus": os.cpu_count()}, indent=2) + "\n")  # fmt: skip
    print(f"wrote {args.out}")
    return rows


if __name__ == "__main__":
    main()
