"""Microseconds per call of fk, jacobian and ik, single and batched (N = 10,000).

Run: ``python benchmarks/bench_kinematics.py``. Prints a table and writes ``benchmarks/results/kinematics.json``.
Targets: ik single <= 30 us; batched ik <= 3 us per pose; batched fk + jacobian <= 1.5 us per q.
"""

import json
import pathlib
import timeit

import numpy as np

from ur3_gym import kinematics as kin

N = 10_000


def _per_call_us(fn, calls: int, repeat: int = 5) -> float:
    return min(timeit.repeat(fn, number=calls, repeat=repeat)) / calls * 1e6


def main() -> None:
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (N, 6))
    T = kin.fk(q)
    q1, T1 = q[0], T[0]
    rows = [
        ("fk", "single", _per_call_us(lambda: kin.fk(q1), 2000), None),
        ("jacobian", "single", _per_call_us(lambda: kin.jacobian(q1), 2000), None),
        ("fk_and_jacobian", "single", _per_call_us(lambda: kin.fk_and_jacobian(q1), 2000), None),
        ("ik", "single", _per_call_us(lambda: kin.ik(T1), 2000), 30.0),
        ("ik_closest", "single", _per_call_us(lambda: kin.ik_closest(T1, q1), 2000), None),
        ("fk", f"batch N={N}", _per_call_us(lambda: kin.fk(q), 5) / N, None),
        ("jacobian", f"batch N={N}", _per_call_us(lambda: kin.jacobian(q), 5) / N, None),
        ("fk_and_jacobian", f"batch N={N}", _per_call_us(lambda: kin.fk_and_jacobian(q), 5) / N, 1.5),
        ("ik", f"batch N={N}", _per_call_us(lambda: kin.ik(T), 5) / N, 3.0),
        ("ik_closest", f"batch N={N}", _per_call_us(lambda: kin.ik_closest(T, q), 5) / N, None),
    ]
    print(f"{'function':<16} {'mode':<14} {'us per pose':>12} {'target':>8}  ok")
    for name, mode, us, target in rows:
        ok = "" if target is None else ("yes" if us <= target else "NO")
        tgt = "" if target is None else f"<= {target:g}"
        print(f"{name:<16} {mode:<14} {us:12.2f} {tgt:>8}  {ok}")
    out = pathlib.Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    records = [{"function": n, "mode": m, "us_per_pose": u, "target_us": t} for n, m, u, t in rows]
    (out / "kinematics.json").write_text(json.dumps(records, indent=2))


if __name__ == "__main__":
    main()
