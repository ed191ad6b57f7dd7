"""Every shipped model exported to TorchScript and ONNX, and each file's test-suite record against its zip's.

For each model zip under ``baselines/models`` (the leaderboard's agents and students, both tracks, and the
older per-backend agents): ``ur3-gym-export`` to ``.pt`` and ``.onnx``, then the task's test suite scored with
the zip, the TorchScript file and the ONNX file in one evaluation (kinematic backend, the leaderboard's seeds
and the track's env options). Prints a table of the largest relative difference of the median, IQM and mean
RMS position errors and of the success rate, and writes ``baselines/results/exports.json``::

    python baselines/export_check.py            # every model, every test reference (about 10 min here)
    python baselines/export_check.py --size 20  # the first 20 references
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile

import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate, versions
from ur3_gym.leaderboard import IDEAL, TRACKS, Track
from ur3_gym.policies.algorithms import saved_algorithm
from ur3_gym.policies.exported import export_model

HERE = pathlib.Path(__file__).resolve().parent


def _task(path: pathlib.Path) -> str:
    return next(e for e in ur3_gym.ENV_IDS if e in path.name)


def _track(path: pathlib.Path) -> Track:
    """The track of a shipped model: the one whose folder holds it (``leaderboard/realistic/``), else the ideal."""
    return next((t for t in TRACKS.values() if t.folder and t.folder in path.parts), IDEAL)


def _largest(a: dict, b: dict) -> float:
    x, y = a["statistics"], b["statistics"]
    diffs = [abs(x["rms_position_error_m"][k] - y["rms_position_error_m"][k]) / abs(x["rms_position_error_m"][k])
             for k in ("median", "iqm", "mean")]  # fmt: skip
    return max(diffs + [abs(x["success_rate"]["value"] - y["success_rate"]["value"])])


def main() -> None:  # noqa: D103
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=None, help="test references (default all)")
    parser.add_argument("--out", type=pathlib.Path, default=HERE / "results" / "exports.json")
    args = parser.parse_args()
    zips = sorted((HERE / "models").rglob("*.zip"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, path in enumerate(zips):
            track = _track(path)
            env_id, algo = _task(path), saved_algorithm(path)
            files = [export_model(path, pathlib.Path(tmp) / f"{i}{suffix}") for suffix in (".pt", ".onnx")]
            specs = [f"{algo}:{path}", f"torchscript:{files[0]}", f"onnx:{files[1]}"]
            records = evaluate(EvaluationConfig([env_id], specs, sims=("kinematic",), suites=("test",),
                                                suite_size=args.size, seed=track.test_seed,
                                                env_kwargs=dict(track.env_kwargs), out=None,
                                                progress=False))  # fmt: skip
            row = {"model": path.relative_to(HERE).as_posix(), "env_id": env_id, "track": track.name, "algo": algo,
                   "median_rms_m": records[0]["statistics"]["rms_position_error_m"]["median"],
                   "torchscript": _largest(records[0], records[1]), "onnx": _largest(records[0], records[2])}
            rows.append(row)
            print(f"[{i + 1}/{len(zips)}] {row['model']}: torchscript {row['torchscript']:.2g}, onnx {row['onnx']:.2g}",
                  file=sys.stderr, flush=True)  # fmt: skip
    print("| model | track | median RMS [mm] | TorchScript: largest rel. diff | ONNX: largest rel. diff |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['model']} | {r['track']} | {r['median_rms_m'] * 1e3:.3g} | {r['torchscript']:.2g} | "
              f"{r['onnx']:.2g} |")  # fmt: skip
    worst = {k: max(r[k] for r in rows) for k in ("torchscript", "onnx")}
    print(f"largest over {len(rows)} models: TorchScript {worst['torchscript']:.2g}, ONNX {worst['onnx']:.2g} "
          "(goal: 1e-6)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"size": args.size, "rows": rows, "largest": worst,
                                    "versions": versions()}, indent=2) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
