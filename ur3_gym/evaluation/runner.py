"""``evaluate``: every (environment, backend, policy, suite) combination for seeded episodes, and the report.

Suites (``ur3_gym.suites``): ``fixed`` runs ``episodes`` episodes on the env's own references (the fixed
benchmark reference, or random ones with ``randomize=True``), as the first release did; ``validation`` and
``test`` run one episode per held-out reference (reset seed ``seed + i`` for reference i), and their records
add the suite statistics (``ur3_gym.evaluation.stats``: median, IQM and mean with 95 % bootstrap CIs) over all
references and over the hard subset, and each episode row its reference's difficulty tags.
"""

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
from ur3_gym.evaluation.reports import (
    check_out,
    format_number,
    pyplot,
    staged_report,
    write_combination,
    write_report,
    write_suite_plots,
)
from ur3_gym.evaluation.rollout import aggregate, episode_metrics, run_episode
from ur3_gym.evaluation.stats import suite_statistics
from ur3_gym.suites import SUITE_VERSION, check_suite_name, suite_for_env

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
    """``poses`` as an (N, 4, 4) float array of flange poses (N >= 2, finite); ValueError otherwise.

    Integers and floats only: booleans, complex numbers (whose imaginary part a float conversion would drop
    with only a warning), strings, objects and records are refused.
    """
    arr = np.asarray(poses)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"reference: expected an array of real numbers, got dtype {arr.dtype}")
    arr = arr.astype(float)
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
                f"[{self.done}/{self.total}] {env_id} sim={sim} suite={record['suite']} {spec.text}: "
                f"{_headline(record)} ({seconds:.1f} s, {time.perf_counter() - self.started:.0f} s total)",
                file=sys.stderr,
                flush=True,
            )


def _headline(record: dict) -> str:
    """The RMS position error of a record as its table shows it, for the progress line.

    A held-out suite's table leads with the median over the references, not the error pooled over every
    step of every episode (``rms_position_error_m``, in no column of that table), so that is what is printed.
    """
    if record["suite"] == "fixed":
        rms, over = record["rms_position_error_m"], f"{record['episodes']} episode(s)"
        return f"RMS position error {format_number(rms * 1e3)} mm over {over}"
    stats = record["statistics"]
    median = stats["rms_position_error_m"]["median"]
    return f"median RMS position error {format_number(median * 1e3)} mm over {stats['n']} references"


_TAG_KEYS = ("wrist_deg", "elbow_deg", "shoulder_m", "max_speed_ratio", "feasible", "hard")


def _episode_plan(env, suite_name, episodes, seed, options, suite_size):
    """[(reset seed, reset options, reference index or None, tags dict or None)] of one suite on ``env``."""
    if suite_name == "fixed":
        return [(seed + i, options, None, None) for i in range(episodes)]
    held_out = suite_for_env(env, suite_name, suite_size)
    return [(seed + i, {"reference": held_out.poses[i]}, i, held_out.tags[i].as_dict()) for i in range(len(held_out))]


def _suite_record(metrics, plan, seed) -> dict:
    """The suite statistics of a held-out suite's episodes: over all references and over the hard ones."""
    hard = [m for m, (_, _, _, tags) in zip(metrics, plan, strict=True) if tags["hard"]]
    return {"statistics": suite_statistics(metrics, seed), "hard": suite_statistics(hard, seed)}


def _run_combination(env, env_id, sim, spec, policy, plan, suite_name):
    """Episodes, their rows and the record of one policy on one suite."""
    eps = [run_episode(env, policy, s, opts) for s, opts, _, _ in plan]
    metrics = [episode_metrics(ep, env) for ep in eps]
    rows = []
    for i, (m, (s, _, ref, tags)) in enumerate(zip(metrics, plan, strict=True)):
        tag_cols = {k: (tags or {}).get(k) for k in _TAG_KEYS}
        rows.append(
            {
                "env_id": env_id,
                "sim": sim,
                "suite": suite_name,
                "policy": spec.text,
                "episode": i,
                "seed": s,
                "reference": ref,
                **tag_cols,
                **m,
            }
        )
    record = {"env_id": env_id, "sim": sim, "suite": suite_name, "policy": spec.text, **aggregate(eps, metrics)}
    if suite_name != "fixed":
        record.update(_suite_record(metrics, plan, 0))
    return eps, rows, record


def _evaluate_env(env_id, sim, specs, suites, run, progress):
    """Records, episode rows and {suite: [(spec, first episode, all episodes' metrics)]} on one (env, backend)."""
    kwargs = {"sim": sim, **run["env_kwargs"]}
    resolved = resolved_env_kwargs(env_id, kwargs)
    records, rows, per_suite = [], [], {name: [] for name in suites}
    env = gym.make(env_id, **kwargs)
    try:
        plans = {
            name: _episode_plan(env, name, run["episodes"], run["seed"], run["options"], run["suite_size"])
            for name in suites
        }
        for spec in specs:
            policy = make_policy(spec, env)
            for name in suites:
                tic = time.perf_counter()
                eps, new_rows, record = _run_combination(env, env_id, sim, spec, policy, plans[name], name)
                record["env_kwargs"] = resolved
                records.append(record)
                rows += new_rows
                per_suite[name].append((spec, eps[0], new_rows))
                progress.report(env_id, sim, spec, record, time.perf_counter() - tic)
    finally:
        env.close()
    return records, rows, per_suite


def _check_suites(suites, suite_size, reference) -> tuple[str, ...]:
    suites = tuple(dict.fromkeys(suites or ("fixed",)))  # in order, without repeats
    for name in suites:
        check_suite_name(name)
    if reference is not None and suites != ("fixed",):
        raise ValueError("--reference replaces the env's references: use it with --suite fixed only")
    if suite_size is not None and suite_size < 1:
        raise ValueError(f"suite_size: expected at least 1, got {suite_size}")
    return suites


def _check_labels(labels, specs) -> dict[str, str]:
    """``labels`` as {spec text: label}, each naming a policy of ``specs`` and no two the same."""
    labels = dict(labels or {})
    texts = [spec.text for spec in specs]
    for text in labels:
        if text not in texts:
            raise ValueError(f"labels: {text!r} is none of the policies {texts}")
    shown = [labels.get(text, text) for text in texts]
    twice = sorted({label for label in shown if shown.count(label) > 1})
    if twice:
        raise ValueError(f"labels: two policies would both be shown as {twice[0]!r}")
    return labels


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
    suites=("fixed",),
    suite_size: int | None = None,
    overwrite: bool = False,
    labels: dict[str, str] | None = None,
) -> list[dict]:
    """Evaluate policies on environments, backends and reference suites; write the result files.

    Args:
        env_ids: Environment ids; default every id in ``ur3_gym.ENV_IDS``.
        policies: Policy specs (strings) or parsed ``PolicySpec``.
        episodes: Episodes per combination of the ``fixed`` suite; episode i is reset with seed ``seed + i``.
        seed: Base seed.
        sims: Backends ("pybullet", "kinematic"); default both, or the one named by ``env_kwargs["sim"]``
            (naming it both ways is allowed when they agree).
        env_kwargs: Extra ``gym.make`` keyword arguments.
        out: Output folder, or None to write nothing. Checked before any episode runs
            (``reports.check_out``: a folder or not there yet, writable, not another tool's folder). The files
            are written into a temporary folder and moved into ``out`` at the end: a failure leaves ``out`` as
            it was, and an earlier evaluation's files there are replaced, never mixed with the new ones.
        plots: Write PNG plots (needs matplotlib).
        progress: Print progress to stderr.
        reference: (n_steps + 1, 4, 4) desired flange poses (DH base frame, at the control instants) given
            to every reset as ``options={"reference": poses}``; None for the environments' own.
        reference_label: How the report names ``reference`` (e.g. its file); default its shape.
        suites: Reference suites (``ur3_gym.suites.SUITES``): "fixed" (the env's own references, ``episodes``
            of them), "validation", "test" (one episode per held-out reference).
        suite_size: Number of held-out references (the first K of each suite); default all
            (``ur3_gym.suites.SUITE_SIZE``).
        overwrite: Write into ``out`` even when it is another tool's folder (a ``train.py`` run, a sweep, a
            leaderboard); its own files stay.
        labels: How the plots name a policy, by its spec text (e.g. ``{"ppo:runs/x/best_model.zip": "PPO
            pure s0"}``); default the spec text. Recorded in ``summary.json``; the tables and files keep the
            spec text.

    Returns:
        One record per (environment, backend, policy, suite), with the resolved env kwargs; held-out suites'
        records add ``statistics`` and ``hard`` (``ur3_gym.evaluation.stats.suite_statistics``).

    Raises:
        ValueError: Unknown env id, policy, env kwarg, backend or suite, bad ``episodes``, ``suite_size`` or
            ``reference``, or an ``out`` that cannot take the report.
        OSError: Writing the report failed at the end (the message names ``--out``).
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
    suites = _check_suites(suites, suite_size, reference)
    labels = _check_labels(labels, specs)
    options = None
    if reference is not None:
        reference = check_reference(reference)
        options = {"reference": reference}
        reference_label = reference_label or f"array {reference.shape}"
    if out is not None:
        out = check_out(out, overwrite)  # fail now, not after the runs
        if plots:
            pyplot()  # likewise when matplotlib is missing
    suite = {
        "env_ids": env_ids,
        "sims": list(sims),
        "policies": [s.text for s in specs],
        "episodes": episodes,
        "seeds": [seed, seed + episodes - 1],
        "env_kwargs": env_kwargs,
        "reference": reference_label,
        "suites": list(suites),
        "suite_size": suite_size,
        "suite_versions": {env_id: SUITE_VERSION.get(env_id) for env_id in env_ids},
        "labels": labels,
        "versions": versions(),
    }
    run = {"episodes": episodes, "seed": seed, "env_kwargs": env_kwargs, "options": options, "suite_size": suite_size}
    progress_ = _Progress(len(env_ids) * len(sims) * len(specs) * len(suites), progress)
    results = [
        (env_id, sim, *_evaluate_env(env_id, sim, specs, suites, run, progress_)) for env_id in env_ids for sim in sims
    ]
    records = [r for _, _, recs, _, _ in results for r in recs]
    if out is not None:
        with staged_report(out) as folder:
            for env_id, sim, _, _, per_suite in results:
                for name, runs in per_suite.items():
                    firsts = [(spec, ep) for spec, ep, _ in runs]
                    write_combination(folder, env_id, sim, firsts, plots, suite=name, labels=labels)
                    if name != "fixed" and plots:
                        write_suite_plots(folder, env_id, sim, name, [(spec, rows) for spec, _, rows in runs],
                                          labels)  # fmt: skip
            write_report(folder, suite, records, [row for _, _, _, rows, _ in results for row in rows])
    return records
