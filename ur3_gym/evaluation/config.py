"""``EvaluationConfig``: what an evaluation scores and where it writes, with every field's check in one place.

``EvaluationConfig.checked`` resolves the defaults (every task, the backends, parsed policy specs, the reference
as an array) and refuses a bad field before any episode runs; ``check_reference`` is the check of a user's
reference poses, which the command line shares.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import ur3_gym
from ur3_gym.evaluation.reports import check_out, pyplot
from ur3_gym.names import SIMS, check_env_id, check_env_kwargs, resolve_sim
from ur3_gym.policies.specs import DEFAULT_POLICIES, PolicySpec, object_spec, parse_policy_spec
from ur3_gym.suites import check_suite_name

__all__ = ["DEFAULT_SIMS", "EvaluationConfig", "check_reference"]

DEFAULT_SIMS = SIMS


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


def _check_suites(suites, suite_size, reference) -> tuple[str, ...]:
    suites = tuple(dict.fromkeys(suites or ("fixed",)))  # in order, without repeats
    for name in suites:
        check_suite_name(name)
    if reference is not None and suites != ("fixed",):
        raise ValueError("--reference replaces the env's references: use it with --suite fixed only")
    if suite_size is not None and suite_size < 1:
        raise ValueError(f"suite_size: expected at least 1, got {suite_size}")
    return suites


def _check_workers(workers) -> int | None:
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers < 1):  # fmt: skip
        raise ValueError(f"workers: expected a whole number of processes, at least 1, got {workers!r}")
    return None if workers is None else int(workers)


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


@dataclass
class EvaluationConfig:
    """What an evaluation scores and where it writes: what ``evaluate(config)`` runs.

    ``checked()`` checks every field in one place and resolves the defaults (every task, the backends, parsed
    policy specs, the reference as an array). The command line builds one from its flags.

    Attributes:
        env_ids: Environment ids; default every id in ``ur3_gym.ENV_IDS``.
        policies: Policy specs (strings), parsed ``PolicySpec``, policy objects or ``(label, object)`` pairs.
        episodes: Episodes per combination of the ``fixed`` suite; episode i is reset with seed ``seed + i``.
        seed: Base seed.
        sims: Backends (names of ``ur3_gym.sim.BACKENDS``); default every one, or the one named by
            ``env_kwargs["sim"]`` (naming it both ways is allowed when they agree).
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
            of them), "validation", "test", "near-singular-validation", "near-singular-test" (one episode per
            held-out reference).
        suite_size: Number of held-out references (the first K of each suite); default all
            (``ur3_gym.suites.SUITE_SIZES``).
        overwrite: Write into ``out`` even when it is another tool's folder (a ``train.py`` run, a sweep, a
            leaderboard); its own files stay.
        labels: How the plots name a policy, by its spec text (e.g. ``{"ppo:runs/x/best_model.zip": "PPO
            pure s0"}``); default the spec text. Recorded in ``summary.json``; the tables and files keep the
            spec text.
        batch: Run a suite of user references on the kinematic backend (the held-out suites, and ``fixed``
            with ``reference``) as one batch of the native vector env (``ur3_gym.evaluation.batched``): the
            per-episode path's records, to rounding, in a fraction of the time. False: one episode after
            the other (the per-episode path).
        workers: Worker processes for the PyBullet episodes (``ur3_gym.evaluation.parallel``: one env each,
            each policy's episodes split by reference); 1: in this process. Default ``os.cpu_count()`` when
            there are at least ``MIN_EPISODES_PER_WORKER`` PyBullet episodes a worker (fewer run here, where a
            worker's start would cost more than it saves). The records are a serial run's. The workers are
            spawned and import the main module again: a script that calls ``evaluate`` with PyBullet
            workers must do it under ``if __name__ == "__main__":``.
        map_tasks: A ``map(fn, tasks)`` that runs ``fn`` (``run_task``) on each (env id, backend, policy)
            task elsewhere and returns the results in order (``baselines/leaderboard.py``'s Ray map); the
            report is written here. Default: every task here (PyBullet in the ``workers``).
    """

    env_ids: Sequence[str] | None = None
    policies: Sequence = DEFAULT_POLICIES
    episodes: int = 1
    seed: int = 0
    sims: Sequence[str] | None = None
    env_kwargs: dict | None = None
    out: str | pathlib.Path | None = "results/evaluation"
    plots: bool = True
    progress: bool = True
    reference: Any = None
    reference_label: str | None = None
    suites: Sequence[str] = ("fixed",)
    suite_size: int | None = None
    overwrite: bool = False
    labels: dict[str, str] | None = None
    batch: bool = True
    workers: int | None = None
    map_tasks: Callable[[Callable, list], Iterable] | None = None

    def checked(self) -> EvaluationConfig:
        """A copy with every field checked and resolved; the output folder is checked too (nothing written).

        Raises:
            ValueError: Unknown env id, policy, env kwarg, backend or suite, bad ``episodes``, ``suite_size``,
                ``workers`` or ``reference``, or an ``out`` that cannot take the report.
        """
        env_ids = list(self.env_ids or ur3_gym.ENV_IDS)
        for env_id in env_ids:
            check_env_id(env_id)
        specs = _policy_specs(self.policies)
        env_kwargs = dict(self.env_kwargs or {})
        check_env_kwargs(env_ids, env_kwargs)
        sims = tuple(resolve_sim(self.sims, env_kwargs) or DEFAULT_SIMS)
        if self.episodes < 1:
            raise ValueError(f"episodes: expected at least 1, got {self.episodes}")
        suites = _check_suites(self.suites, self.suite_size, self.reference)
        labels = _check_labels(self.labels, specs)
        workers = _check_workers(self.workers)
        reference, reference_label = self.reference, self.reference_label
        if reference is not None:
            reference = check_reference(reference)
            reference_label = reference_label or f"array {reference.shape}"
        out = self.out
        if out is not None:
            out = check_out(out, self.overwrite)  # fail now, not after the runs
            if self.plots:
                pyplot()  # likewise when matplotlib is missing
        return dataclasses.replace(self, env_ids=env_ids, policies=specs, sims=sims, env_kwargs=env_kwargs,
                                   suites=suites, labels=labels, workers=workers, reference=reference,
                                   reference_label=reference_label, out=out)  # fmt: skip


def _policy_specs(policies) -> list[PolicySpec]:
    """Specs of ``evaluate``'s policies: spec strings, ``PolicySpec``, policy objects or ``(label, object)``.

    An object's label is the pair's, else its ``label`` attribute, else its type's name; labels are unique
    (a repeated one gets ``#2``, ``#3``).
    """
    if isinstance(policies, (str, PolicySpec)) or not isinstance(policies, (list, tuple)):
        policies = [policies]
    specs, seen = [], set()
    for item in policies:
        if isinstance(item, PolicySpec):
            spec = item
        elif isinstance(item, str):
            spec = parse_policy_spec(item)
        else:
            pair = isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str)
            label, obj = item if pair else (None, item)
            spec = object_spec(obj, _unique(label or getattr(obj, "label", None) or type(obj).__name__, seen))
        if spec.text in seen:
            spec = dataclasses.replace(spec, text=_unique(spec.text, seen))
        seen.add(spec.text)
        specs.append(spec)
    return specs


def _unique(label: str, seen: set) -> str:
    text, k = str(label), 1
    while text in seen:
        k += 1
        text = f"{label}#{k}"
    return text
