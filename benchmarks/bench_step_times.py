"""Step time of every shipped model, as the leaderboard measures it, beside the same model exported to ONNX.

Run: ``python benchmarks/bench_step_times.py [--size K]``. Each model of ``baselines/models/leaderboard`` (both
tracks) is exported to ONNX (``ur3-gym-export``) into a scratch folder; the zip and the ONNX file are scored in one
evaluation, on the first K test references of their task and track (default 10), kinematic backend, torch's
threads as ``ur3_gym.threads`` sets them, one observation at a time per policy: the step column of the
leaderboard. Prints a table and writes ``benchmarks/results/step_times.json``.
Claim checked: every SB3 model's step is within 2x of its ONNX export's.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import tempfile

import ur3_gym  # noqa: F401
from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.leaderboard import IDEAL, TRACKS
from ur3_gym.policies.algorithms import saved_algorithm
from ur3_gym.policies.exported import export_model
from ur3_gym.threads import set_torch_threads

ROOT = pathlib.Path(__file__).resolve().parent.parent
MODELS = ROOT / "baselines" / "models" / "leaderboard"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=10, help="test references per model (default 10)")
    args = parser.parse_args()
    threads = set_torch_threads()
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for path in sorted(MODELS.rglob("*.zip")):
            # The track whose models folder holds it (``leaderboard/realistic/``; the ideal track's: the top).
            track = next((t for t in TRACKS.values() if t.folder and path.parent.name == t.folder), IDEAL)
            env_id = path.name.split("_", 1)[0]
            onnx = export_model(path, pathlib.Path(scratch) / f"{track.name}_{path.stem}.onnx")
            algo = saved_algorithm(path)
            zip_spec, onnx_spec = f"{algo}:{path}", f"onnx:{onnx}"
            records = evaluate(EvaluationConfig([env_id], [zip_spec, onnx_spec], sims=("kinematic",), suites=("test",),
                                                suite_size=args.size, seed=track.test_seed,
                                                env_kwargs=dict(track.env_kwargs), out=None, plots=False,
                                                progress=False))  # fmt: skip
            step = {r["policy"]: r["mean_step_time_s"] * 1e6 for r in records}
            row = {"model": str(path.relative_to(ROOT)), "track": track.name, "algo": algo, "zip_us": step[zip_spec],
                   "onnx_us": step[onnx_spec], "ratio": step[zip_spec] / step[onnx_spec]}  # fmt: skip
            rows.append(row)
            print(f"{row['model'][len('baselines/models/leaderboard/'):]:<78} {row['zip_us']:8.0f} "
                  f"{row['onnx_us']:8.0f} {row['ratio']:6.2f}", flush=True)  # fmt: skip
    worst = max(r["ratio"] for r in rows)
    print(f"{len(rows)} models, torch threads {threads}, {args.size} test references each: zip / ONNX step time "
          f"at most {worst:.2f}x ({'within' if worst <= 2 else 'NOT within'} 2x)")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(exist_ok=True)
    (out / "step_times.json").write_text(json.dumps({"torch_threads": threads, "size": args.size, "rows": rows},
                                                    indent=2) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
