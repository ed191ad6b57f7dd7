"""``evaluate``: every (environment, backend, policy) combination for seeded episodes, and the report."""

from __future__ import annotations

import importlib.metadata
import pathlib
import sys
import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

import ur3_gym
from ur3_gym.cliutil import SIMS, check_env_id, check_env_kwargs, resolve_sim, resolved_env_kwargs
from ur3_gym.evaluation.policies import DEFAULT_POLICIES, PolicySpec, make_policy, parse_policy_spec
from ur3_gym.evaluation.reports import pyplot, staged_report, write_combination, write_report
from ur3_gym.evaluation.rollout import aggregate, episode_metrics, run_episode

__all__ = ["DEFAULT_SIMS", "evaluate", "versions", "check_reference"]

DEFAULT_SIMS = SIMS


def versions() -> dict[str, str | None]:
    """Installed versions of ur3_gym, stable-baselines3, gymnasium and pybullet (None: not installed)."""
    out: dict[str, str | None] = {"ur3_gym": ur3_gym.__version__}
    for dist in ("stable-baselines3", "gymnasium", "pybullet"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    return out


def check_reference(poses) -> np.ndarray:
    """``poses`` as an (N, 4, 4) float array of flange poses (N >= 2, finite); ValueError otherwise."""
    arr = np.asarray(poses, dtype=float)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4) or arr.shape[0] < 2:
        raise ValueError(f"reference: expected an (n_steps + 1, 4, 4) array of poses, n_steps >= 1, got {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=(1, 2)))
    if bad.size:
        raise ValueError(f"reference: {bad.size} pose(s) not finite, the first at instants {bad[:3].tolist()}")
    return arr


@dataclass
class _Progress:
    total: int
    enabled: bool
    done: int = 0
    started: float = field(default_factory=time.perf_counter)

    def report(self, env_id: str, sim: str, spec: PolicySpec, record: dict, seconds: float) -> None:
        self.done += 1
        if self.enabled:
            print(
                f"[{self.done}/{self.total}] {env_id} sim={sim} {spec.text}: RMS position error "
                f"{record['rms_position_error_m'] * 1e3:.4g} mm over {record['episodes']} episode(s) ({seconds:.1f} s, "
                f"{time.perf_counter() - self.started:.0f} s total)",
                file=sys.stderr,
                flush=True,
            )


def _evaluate_env(env_id, sim, specs, episodes, seed, env_kwargs, options, progress):
    """Records, episode rows and [(spec, first episode)] of every policy on one (environment, backend)."""
    kwargs = {"sim": sim, **env_kwargs}
    resolved = resolved_env_kwargs(env_id, kwargs)
    records, rows, first = [], [], []
    env = gym.make(env_id, **kwargs)
    try:
        for spec in specs:
            policy = make_policy(spec, env)
            tic = time.perf_counter()
            eps = [run_episode(env, policy, seed + i, options) for i in range(episodes)]
            metrics = [episode_metrics(ep, env) for ep in eps]
            rows += [{"env_id": env_id, "sim": sim, "policy": spec.text, "episode": i, "seed": seed + i, **m}
                     for i, m in enumerate(metrics)]  # fmt: skip
            record = {"env_id": env_id, "sim": sim, "policy": spec.text, **aggregate(eps, metrics),
                      "env_kwargs": resolved}  # fmt: skip
            records.append(record)
            first.append((spec, eps[0]))
            progress.report(env_id, sim, spec, record, time.perf_counter() - tic)
    finally:
        env.close()
    return records, rows, first


def evaluate(
    env_ids=None,
    policies=DEFAULT_POLICIES,
    episodes: int = 1,
    seed: int = 0,
    sims=None,
    env_kwargs: dict | None = None,
    out: str | pathlib.Path | None = "results/evaluation",
    plots: bool = True,
    progress: bool = True,
    reference=None,
    reference_label: str | None = None,
) -> list[dict]:
    """Evaluate policies on environments and backends; write the result files.

    Args:
        env_ids: Environment ids; default every id in ``ur3_gym.ENV_IDS``.
        policies: Policy specs (strings) or parsed ``PolicySpec``.
        episodes: Episodes per combination; episode i is reset with seed ``seed + i``.
        seed: Base seed.
        sims: Backends ("pybullet", "kinematic"); default both, or the one named by ``env_kwargs["sim"]``
            (naming it both ways is allowed when they agree).
        env_kwargs: Extra ``gym.make`` keyword arguments.
        out: Output folder, or None to write nothing. The files are written into a temporary folder and
            moved into ``out`` at the end: a failure leaves ``out`` as it was, and an earlier evaluation's
            files there are replaced, never mixed with the new ones.
        plots: Write PNG plots (needs matplotlib).
        progress: Print progress to stderr.
        reference: (n_steps + 1, 4, 4) desired flange poses (DH base frame, at the control instants) given
            to every reset as ``options={"reference": poses}``; None for the environments' own.
        reference_label: How the report names ``reference`` (e.g. its file); default its shape.

    Returns:
        One record per (environment, backend, policy), with the resolved env kwargs.

    Raises:
        ValueError: Unknown env id, policy, env kwarg or backend, bad ``episodes`` or ``reference``.
    """
    env_ids = list(env_ids or ur3_gym.ENV_IDS)
    for env_id in env_ids:
        check_env_id(env_id)
    specs = [p if isinstance(p, PolicySpec) else parse_policy_spec(p) for p in policies]
    env_kwargs = dict(env_kwargs or {})
    check_env_kwargs(env_ids, env_kwargs)
    sims = resolve_sim(sims, env_kwargs) or DEFAULT_SIMS
    if episodes < 1:
        raise ValueError(f"episodes: expected at least 1, got {episodes}")
    options = None
    if reference is not None:
        reference = check_reference(reference)
        options = {"reference": reference}
        reference_label = reference_label or f"array {reference.shape}"
    if out is not None and plots:
        pyplot()  # fail now, not after the runs, when matplotlib is missing
    suite = {
        "env_ids": env_ids,
        "sims": list(sims),
        "policies": [s.text for s in specs],
        "episodes": episodes,
        "seeds": [seed, seed + episodes - 1],
        "env_kwargs": env_kwargs,
        "reference": reference_label,
        "versions": versions(),
    }
    progress_ = _Progress(len(env_ids) * len(sims) * len(specs), progress)
    results = [
        (env_id, sim, *_evaluate_env(env_id, sim, specs, episodes, seed, env_kwargs, options, progress_))
        for env_id in env_ids
        for sim in sims
    ]
    records = [r for _, _, recs, _, _ in results for r in recs]
    if out is not None:
        with staged_report(pathlib.Path(out)) as folder:
            for env_id, sim, _, _, first in results:
                write_combination(folder, env_id, sim, first, plots)
            write_report(folder, suite, records, [row for _, _, _, rows, _ in results for row in rows])
    return records
