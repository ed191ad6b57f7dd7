"""``evaluate``: every (environment, backend, policy, suite) combination for seeded episodes, and the report.

The design behind it: ``docs/design.md``, section ``ur3_gym.evaluation.runner``.
"""

from __future__ import annotations

import contextlib
import sys
import time
import warnings
from dataclasses import dataclass, field

import gymnasium as gym

from ur3_gym import names
from ur3_gym.evaluation.batched import make_batch_env, run_policies
from ur3_gym.evaluation.config import DEFAULT_SIMS, EvaluationConfig, check_reference
from ur3_gym.evaluation.parallel import collect, default_workers, episode_pool, submit_episodes
from ur3_gym.evaluation.reports import (
    staged_report,
    write_combination,
    write_report,
    write_suite_plots,
)
from ur3_gym.evaluation.stats import subset_statistics
from ur3_gym.evaluation.tables import format_number
from ur3_gym.names import resolved_env_kwargs
from ur3_gym.policies.rollout import aggregate, episode_metrics, run_episode
from ur3_gym.policies.specs import (
    EnvMismatchWarning,
    PolicySpec,
    env_conditions,
    make_policy,
    mismatch_line,
    policy_copy,
    policy_env_kwargs,
    policy_kind,
    trained_on,
)
from ur3_gym.policies.user import PolicyActionError, PolicyFailure, is_batchable
from ur3_gym.records import EpisodeRecord, SuiteRecord
from ur3_gym.sim import BACKENDS, backend
from ur3_gym.suites import SUITE_SIZES, SUITE_VERSION, suite_for_env
from ur3_gym.threads import torch_threads_set

__all__ = ["DEFAULT_SIMS", "EvaluationConfig", "evaluate", "versions", "check_reference", "run_task"]


def versions() -> dict[str, str | None]:
    """Installed versions of ur3_gym, stable-baselines3, gymnasium and every backend's engine (None: not installed)."""
    engines = [entry.distribution for entry in BACKENDS.values() if entry.distribution]
    return names.versions(("stable-baselines3", "gymnasium", *engines))


@dataclass
class _Progress:
    total: int
    enabled: bool
    done: int = 0
    started: float = field(default_factory=time.perf_counter)

    def report(self, env_id: str, sim: str, spec: PolicySpec, record: SuiteRecord, seconds: float) -> None:
        self.done += 1
        if self.enabled:
            print(
                f"[{self.done}/{self.total}] {env_id} sim={sim} suite={record.suite} {spec.text}: "
                f"{_headline(record)} ({seconds:.1f} s, {time.perf_counter() - self.started:.0f} s total)",
                file=sys.stderr,
                flush=True,
            )


def _headline(record: SuiteRecord) -> str:
    """The RMS position error of a record as its table shows it, for the progress line.

    A held-out suite's table leads with the median over the references, not the error pooled over every
    step of every episode (``rms_position_error_m``, in no column of that table), so that is what is printed.
    """
    if not record.held_out:
        rms, over = record.rms_position_error_m, f"{record.episodes} episode(s)"
        return f"RMS position error {format_number(rms * 1e3)} mm over {over}"
    stats = record.statistics
    median = stats["rms_position_error_m"]["median"]
    return f"median RMS position error {format_number(median * 1e3)} mm over {stats['n']} references"


_TAG_KEYS = ("wrist_deg", "elbow_deg", "shoulder_m", "max_speed_ratio", "feasible", "hard")


def _episode_plan(env, suite_name, episodes, seed, options, suite_size):
    """[(reset seed, reset options, reference index or None, tags dict or None)] of one suite on ``env``."""
    if suite_name == "fixed":
        return [(seed + i, options, None, None) for i in range(episodes)]
    held_out = suite_for_env(env, suite_name, suite_size)
    return [(seed + i, {"reference": held_out.poses[i]}, i, held_out.tags[i].as_dict()) for i in range(len(held_out))]


def _held_out_statistics(metrics, plan, seed) -> dict:
    """A held-out suite's statistics: all references, the hard, near-singular and infeasible ones."""
    subsets = subset_statistics(metrics, [tags for _, _, _, tags in plan], seed)
    return {"statistics": subsets.pop("all"), **subsets}


def _run_combination(env, env_id, sim, spec, eps, plan, suite_name) -> tuple[list[dict], dict]:
    """The episode rows of one policy's episodes on one suite, and its record's fields but the env's and model's."""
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
    fields = {"env_id": env_id, "sim": sim, "suite": suite_name, "policy": spec.text, **aggregate(eps, metrics)}
    if suite_name != "fixed":
        fields.update(_held_out_statistics(metrics, plan, 0))
    return rows, fields


def _mode(sim: str, plan: list, run: dict, pool) -> str:
    """How a plan's episodes run: "batch" (one vector env), "workers" (the pool) or "serial" (here, in turn).

    Batched: the kinematic backend with a user reference for every episode (the held-out suites; ``fixed``
    with ``reference``), whose desired poses the batch records from the references themselves; the env's
    own references (drawn, or the fixed one) run one by one.
    """
    if backend(sim).batched and run["batch"] and all(opts and "reference" in opts for _, opts, _, _ in plan):
        return "batch"
    if not backend(sim).batched and pool is not None:
        return "workers"
    return "serial"


def _batch_episodes(env, env_id, kwargs, specs, policies, plan) -> tuple[list[list[EpisodeRecord]], float]:
    """Every policy's episodes of ``plan`` as one batch (``run_policies``), and the seconds it took a policy."""
    tic = time.perf_counter()
    # A second instance of each policy times single observations: the step times stay the per-step compute
    # (what the per-episode path records), not the batch's cost over N.
    twins = [policy_copy(spec, policy, env) for spec, policy in zip(specs, policies, strict=True)]
    references = [opts["reference"] for _, opts, _, _ in plan]
    venv = make_batch_env(env_id, len(specs) * len(plan), kwargs)
    try:
        episodes = run_policies(venv, policies, references, [s for s, *_ in plan], twins)
    finally:
        venv.close()
    return episodes, (time.perf_counter() - tic) / len(specs)


def _option_groups(env_id, sim, specs, suites, run, pool) -> list[dict]:
    """Each policy's group: the policies that need the same env options share one env, its plans and modes.

    A group is a dict of ``kwargs`` (``gym.make``'s), ``resolved`` (every option), ``env``, ``plans`` and
    ``modes`` (per suite) and ``members`` (indices into ``specs``); the list has one entry per policy.
    """
    base = {"sim": sim, **run["env_kwargs"]}
    groups: list[dict] = []
    member = []
    try:
        for i, spec in enumerate(specs):
            own = {**base, **policy_env_kwargs(spec)}
            resolved = resolved_env_kwargs(env_id, own)
            group = next((g for g in groups if g["resolved"] == resolved), None)
            if group is None:
                group = {"kwargs": own, "resolved": resolved, "env": gym.make(env_id, **own), "members": []}
                groups.append(group)
                group["plans"] = {
                    name: _episode_plan(
                        group["env"], name, run["episodes"], run["seed"], run["options"], run["suite_size"]
                    )
                    for name in suites
                }
                group["modes"] = {name: _mode(sim, group["plans"][name], run, pool) for name in suites}
            group["members"].append(i)
            member.append(group)
    except BaseException:
        for group in groups:
            group["env"].close()
        raise
    return member


def _run_batches(env_id, specs, suites, groups, policy) -> dict:
    """``{(policy index, suite): (its episodes, seconds a policy of its batch)}`` of every batched suite.

    A stateful policy that takes one observation at a time (``user.is_batchable``) is left out: it plays its
    episodes in turn instead.
    """
    batched = {}
    for group, name in [(g, name) for g in groups for name in suites if g["modes"][name] == "batch"]:
        idx = [i for i in group["members"] if is_batchable(policy(i))]
        if not idx:
            continue
        try:
            eps, sec = _batch_episodes(group["env"], env_id, group["kwargs"], [specs[i] for i in idx],
                                       [policy(i) for i in idx], group["plans"][name])  # fmt: skip
        except (PolicyActionError, PolicyFailure) as err:
            raise type(err)(f"{err} ({env_id}, suite {name}, batched: row i is reference i)") from err.__cause__
        batched.update({(i, name): (eps[j], sec) for j, i in enumerate(idx)})
    return batched


def _evaluate_env(env_id, sim, specs, suites, run, progress, pool=None):
    """One (env, backend)'s records, episode rows, {suite: [(spec, first episode, rows)]} and seconds a record.

    The records are ``SuiteRecord``, the episodes ``EpisodeRecord`` (``ur3_gym.records``).

    Each policy acts in an env with the options it needs (``policies.policy_env_kwargs``: a model's
    ``preview_steps``, a controller's declared ones such as the MPC's preview), over the evaluation's: policies
    that need the same options share one env (and one batch), and every env runs the same references with the
    same reset seeds (an option that only adds observation entries changes no episode), so all policies are
    scored on the same episodes.
    """
    records, rows, per_suite, seconds = [], [], {name: [] for name in suites}, []
    member = _option_groups(env_id, sim, specs, suites, run, pool)
    groups = list({id(g): g for g in member}.values())
    futures = {}
    try:
        # Every worker task first, so that the workers run while the results are read in order.
        for i, spec in enumerate(specs):
            for name in suites:
                if member[i]["modes"][name] == "workers" and not spec.in_process:  # an object stays here
                    futures[i, name] = submit_episodes(
                        pool, run["workers"], env_id, member[i]["kwargs"], spec, member[i]["plans"][name]
                    )
        policies: dict[int, object] = {}

        def policy(i):
            if i not in policies:
                policies[i] = make_policy(specs[i], member[i]["env"])
            return policies[i]

        batched = _run_batches(env_id, specs, suites, groups, policy)
        trained = [trained_on(spec) for spec in specs]  # each model's training conditions, read once
        for i, spec in enumerate(specs):
            env, plans = member[i]["env"], member[i]["plans"]
            for name in suites:
                tic = time.perf_counter()
                plan = plans[name]
                if (i, name) in futures:
                    eps = collect(futures.pop((i, name)))
                elif (i, name) in batched:
                    eps, tic = batched[i, name][0], tic - batched[i, name][1]
                else:
                    eps = [_user_episode(env, policy(i), s, opts, ref, env_id, name)
                           for s, opts, ref, _ in plan]  # fmt: skip
                new_rows, fields = _run_combination(env, env_id, sim, spec, eps, plan, name)
                record = SuiteRecord(**fields, env_kwargs=member[i]["resolved"],
                                     **_conditions(trained[i], member[i]["resolved"]))  # fmt: skip
                records.append(record)
                rows += new_rows
                per_suite[name].append((spec, eps[0], new_rows))
                seconds.append(time.perf_counter() - tic)
                if progress is not None:
                    progress.report(env_id, sim, spec, record, seconds[-1])
    finally:
        for pending in futures.values():  # a failure: the queued tasks are not run
            for future in pending:
                future.cancel()
        for group in groups:
            group["env"].close()
    return records, rows, per_suite, seconds


def _conditions(trained: dict | None, resolved: dict) -> dict:
    """A record's ``trained_on`` and ``scored_on`` (robot, backend, realism) for a model that says; else nothing."""
    return {} if trained is None else {"trained_on": trained, "scored_on": env_conditions(resolved)}


def _user_episode(env, policy, seed, options, reference, env_id, suite):
    """``run_episode``, a user policy's failure naming the episode it happened in."""
    try:
        return run_episode(env, policy, seed, options)
    except (PolicyActionError, PolicyFailure) as err:
        where = f"{env_id}, suite {suite}" + (f", reference {reference}" if reference is not None else "")
        raise type(err)(f"{err} ({where}, reset seed {seed})") from err.__cause__


def run_task(task: tuple) -> tuple:
    """One (env id, backend, policies) task of ``evaluate``: what its ``map_tasks`` runs elsewhere.

    Args:
        task: ``(env_id, sim, specs, suites, run)`` as ``evaluate`` builds them (``run``: episodes, seed, env
            kwargs, reset options, suite size, batch; its episodes run here, in this process).

    Returns:
        ``(records, episode rows, {suite: [(spec, first episode, rows)]}, seconds a record)``: the records are
        ``SuiteRecord``, the episodes ``EpisodeRecord``.
    """
    env_id, sim, specs, suites, run = task
    return _evaluate_env(env_id, sim, specs, suites, run, None)


# A spawned worker takes about 2 s to start (its imports and env): below this many PyBullet episodes a worker
# the default runs them here, where a short evaluation (the default one: 24 episodes) is faster.
MIN_EPISODES_PER_WORKER = 16


def _pool_size(env_ids, sims, specs, suites, run, workers: int | None) -> int:
    """Worker processes to start for the PyBullet episodes; 0: run them in this process."""
    if all(backend(sim).batched for sim in sims):  # worker processes serve the backends stepped one env at a time
        return 0
    episodes = len(env_ids) * len(specs) * sum(
        run["episodes"] if name == "fixed" else run["suite_size"] or SUITE_SIZES[name] for name in suites
    )
    if workers is None:  # the default: the cores, where the work pays for starting them
        n = min(default_workers(), episodes // MIN_EPISODES_PER_WORKER)
    else:
        n = min(workers, episodes)
    return n if n >= 2 else 0


def _run_here(env_ids, sims, specs, suites, run, progress) -> list:
    """[(env id, sim, records, rows, per suite)] of every (env, backend), PyBullet's episodes in the workers."""
    pool = episode_pool(run["workers"]) if run["workers"] > 1 else None
    try:
        return [(env_id, sim, *_evaluate_env(env_id, sim, specs, suites, run, progress, pool)[:3])
                for env_id in env_ids for sim in sims]  # fmt: skip
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)


def _run_mapped(map_tasks, env_ids, sims, specs, suites, run, progress) -> list:
    """``_run_here``'s results from one ``run_task`` per (env, backend, policy), run by ``map_tasks``."""
    # Model paths made absolute: a task may run in another working folder (a Ray worker's); the spec text,
    # which the records and files name, stays as given.
    moved = [PolicySpec(s.text, s.name, s.args, s.path.resolve() if s.path else None, metadata=s.metadata)
             for s in specs]  # fmt: skip
    keys = [(env_id, sim, i) for env_id in env_ids for sim in sims for i in range(len(specs))]
    tasks = [(env_id, sim, (moved[i],), suites, {**run, "workers": 1}) for env_id, sim, i in keys]
    outputs = list(map_tasks(run_task, tasks))
    if len(outputs) != len(tasks):
        raise RuntimeError(f"map_tasks: expected {len(tasks)} results, one per task, got {len(outputs)}")
    merged = {}
    for (env_id, sim, i), (recs, rows, per_suite, seconds) in zip(keys, outputs, strict=True):
        _, _, all_recs, all_rows, all_suites = merged.setdefault(
            (env_id, sim), (env_id, sim, [], [], {name: [] for name in suites}))  # fmt: skip
        all_recs += recs
        all_rows += rows
        for name, entries in per_suite.items():
            all_suites[name] += [(specs[i], ep, r) for _, ep, r in entries]
        for record, sec in zip(recs, seconds, strict=True):
            progress.report(env_id, sim, specs[i], record, sec)
    return list(merged.values())


def evaluate(config: EvaluationConfig) -> list[dict]:
    """Run ``config``: policies on environments, backends and reference suites; write the result files.

    Every field is checked (``EvaluationConfig.checked``) before any episode runs.

    Args:
        config: What to score and where to write it.

    Returns:
        One record per (environment, backend, policy, suite), with the resolved env kwargs; held-out suites'
        records add ``statistics`` and ``hard`` (``ur3_gym.evaluation.stats.suite_statistics``). Each is a dict,
        the record of ``summary.json``: ``ur3_gym.records.SuiteRecord.to_json()`` (``SuiteRecord.from_json``
        gives it back typed).

    Raises:
        TypeError: ``config`` is not an ``EvaluationConfig``.
        ValueError: Unknown env id, policy, env kwarg, backend or suite, bad ``episodes``, ``suite_size``,
            ``workers`` or ``reference``, or an ``out`` that cannot take the report.
        OSError: Writing the report failed at the end (the message names ``--out``).

    Warns:
        EnvMismatchWarning: A model scored under another robot, backend or realism than it was trained on (what
            ``policies.specs.trained_on`` reads); its records keep ``trained_on`` beside ``scored_on``.
    """
    if not isinstance(config, EvaluationConfig):
        raise TypeError(f"evaluate: expected an EvaluationConfig (evaluate(EvaluationConfig(env_ids, policies, "
                        f"...))), got {type(config).__name__}")  # fmt: skip
    checked = config.checked()
    # The agents' step times measure the policy, not torch's pool of threads; controllers alone need no torch.
    with torch_threads_set() if _may_use_torch(checked.policies) else contextlib.nullcontext():
        return _evaluate(checked)


def _may_use_torch(specs: list[PolicySpec]) -> bool:
    """Whether any policy may run torch: every one but the built-in controllers (models, files, user code)."""
    return any(policy_kind(spec).runs_torch for spec in specs)


def _warn_mismatches(records: list[SuiteRecord]) -> None:
    """One ``EnvMismatchWarning`` line per model and (task, backend) scored off its training conditions.

    Here, in the process that called ``evaluate``, from the records: a task mapped elsewhere (Ray, a worker)
    would print its warning where nobody reads it.
    """
    said = set()
    for record in records:
        if record.trained_on is None or (record.policy, record.env_id, record.sim) in said:
            continue
        said.add((record.policy, record.env_id, record.sim))
        line = mismatch_line(record.policy, record.env_id, record.trained_on, record.scored_on)
        if line is not None:
            warnings.warn(line, EnvMismatchWarning, stacklevel=4)  # evaluate's caller: _evaluate, evaluate above


def _evaluate(c: EvaluationConfig) -> list[dict]:
    """Run a checked config (``EvaluationConfig.checked``)."""
    env_ids, specs, sims, episodes, seed, env_kwargs = c.env_ids, c.policies, c.sims, c.episodes, c.seed, c.env_kwargs
    suites, suite_size, labels, out, plots, map_tasks = c.suites, c.suite_size, c.labels, c.out, c.plots, c.map_tasks
    reference_label, batch, workers, progress = c.reference_label, c.batch, c.workers, c.progress
    options = None if c.reference is None else {"reference": c.reference}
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
        "batch": bool(batch),
        "versions": versions(),
    }
    run = {"episodes": episodes, "seed": seed, "env_kwargs": env_kwargs, "options": options, "suite_size": suite_size,
           "batch": bool(batch)}  # fmt: skip
    # Processes for PyBullet's episodes (1: this one); a mapped task runs its own episodes in its process.
    run["workers"] = 1 if map_tasks is not None else max(1, _pool_size(env_ids, sims, specs, suites, run, workers))
    suite["workers"] = run["workers"]
    progress_ = _Progress(len(env_ids) * len(sims) * len(specs) * len(suites), progress)
    if map_tasks is None:
        results = _run_here(env_ids, sims, specs, suites, run, progress_)
    else:
        results = _run_mapped(map_tasks, env_ids, sims, specs, suites, run, progress_)
    records = [r for _, _, recs, _, _ in results for r in recs]
    _warn_mismatches(records)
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
    return [record.to_json() for record in records]
