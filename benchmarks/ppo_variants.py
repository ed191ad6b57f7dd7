"""PPO learn steps/s against learning per step: today's default, the large-batch config and its faster variants.

Run: ``python benchmarks/ppo_variants.py [--iterations 6]``, on an otherwise idle machine. Measures, in one run,
PPO learn steps/s end to end as ``train.py`` builds the model (``bench_vector.ppo_steps_per_s``: kinematic
``UR3LineTracking-v0``, ``randomize=True``, no callbacks) for today's default config on DummyVecEnv, the
large-batch ``native`` config and each variant of ``learning_per_step.VARIANTS``, with 1 and 2 torch threads; then
joins the learning curves of ``baselines/results/learning_<task>.csv`` and ``learning_variants_<task>.csv``
(``learning_per_step.py`` and ``learning_per_step.py --variants``: median over the seeds of the RMS error on the
fixed reference at each evaluation). Prints a table and writes ``baselines/results/ppo_variants.json`` (beside the
curves: ``baselines/results.py`` puts the table in RESULTS.md).
"""

from __future__ import annotations

import argparse
import csv
import json

import bench_vector
import numpy as np
from learning_per_step import OUT as CURVES
from learning_per_step import VARIANTS

TASK = bench_vector.ENV_ID


def _curves() -> dict[str, dict[int, float]]:
    """Config -> {timesteps rounded to 100k: median RMS [m] over the seeds}."""
    table: dict[str, dict[int, list[float]]] = {}
    for name in (f"learning_{TASK}.csv", f"learning_variants_{TASK}.csv"):
        path = CURVES / name
        if not path.is_file():
            continue
        with path.open() as f:
            for r in csv.DictReader(f):
                step = round(int(r["timesteps"]) / 100_000) * 100_000
                table.setdefault(r["config"], {}).setdefault(step, []).append(float(r["rms_position_error_m"]))
    return {c: {s: float(np.median(v)) for s, v in sorted(d.items())} for c, d in table.items()}


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=6, help="rollout + update cycles timed per row")
    args = parser.parse_args()
    today, large = bench_vector.ppo_configs()
    setups = [("default (DummyVecEnv)", "dummy", today), ("large-batch (native)", "native", large)]
    for name, override in VARIANTS.items():
        kwargs = {**large.get("policy_kwargs", {}), **override.get("policy_kwargs", {})}
        setups.append((f"large-batch (native), {name}", "native", {**large, **override, "policy_kwargs": kwargs}))
    curves = _curves()
    rows = []
    for name, vec, hp in setups:
        row = {"config": name, "vec": vec}
        for threads in (1, 2):
            iterations = max(1, args.iterations // 3) if vec == "dummy" else args.iterations
            row[f"steps_per_s_{threads}_threads"] = bench_vector.ppo_steps_per_s(vec, hp["n_envs"], hp, iterations,
                                                                                 threads)  # fmt: skip
        row["median_rms_m_by_timesteps"] = curves.get(name, {})
        rows.append(row)
        print(f"{name:<50} {row['steps_per_s_1_threads']:9,.0f} {row['steps_per_s_2_threads']:9,.0f}", flush=True)
    def best(row):
        return max(row["steps_per_s_1_threads"], row["steps_per_s_2_threads"])

    base = best(rows[0])
    print(f"\n{'config':<50} {'1 thread':>9} {'2 threads':>9} {'x default':>9}  median RMS [mm] at 100k..600k")
    for row in rows:
        curve = [row["median_rms_m_by_timesteps"].get(s) for s in range(100_000, 700_000, 100_000)]
        text = " ".join("-" if v is None else f"{v * 1e3:.2f}" for v in curve)
        print(f"{row['config']:<50} {row['steps_per_s_1_threads']:9,.0f} {row['steps_per_s_2_threads']:9,.0f} "
              f"{best(row) / base:9.1f}  {text}")
    CURVES.mkdir(parents=True, exist_ok=True)
    (CURVES / "ppo_variants.json").write_text(json.dumps({"task": TASK, "rows": rows}, indent=2) + "\n")
    print(f"wrote {CURVES / 'ppo_variants.json'}")


if __name__ == "__main__":
    main()
