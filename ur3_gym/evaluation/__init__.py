"""Evaluate classical controllers and trained agents on the tracking tasks, with the same metrics.

``evaluate`` runs every (environment, backend, policy) combination for a number of seeded episodes and
writes, under the output folder:

* ``summary.json``: ``{"suite": ..., "records": [...]}``: the suite (env ids, backends, policies, episodes,
  seeds, env kwargs, reference, versions of ur3_gym, stable-baselines3, gymnasium and pybullet) and one
  record per combination (errors, compute time, manipulability, saturation, ..., resolved env kwargs),
* ``episodes.csv``: the same metrics per episode,
* ``results.md``: a Markdown table (also printed),
* ``steps/*.csv``: the time series of each combination's first episode,
* ``plots/*.png``: joint angles, errors and reference-vs-achieved path of each first episode, like the
  report's figures, and one error comparison per task and backend.

Policy specs: a built-in name with optional arguments (``analytic-ik``, ``clik-pinv:gain=10``,
``clik-transpose:gain=1``, ``clik-dls:gain=10,damping=0.05``) or a trained SB3 model (``ppo:PATH.zip``,
``sac:PATH.zip``, ``td3:PATH.zip``).

Success (documented threshold): an episode succeeds when it reaches the end of the reference without a
termination and its position and orientation errors stay within the environment's
``success_position_threshold`` (5 mm) and ``success_orientation_threshold`` (5 deg) at every step.

How the episodes run: a suite of user references on the kinematic backend (``--suite validation|test``) as one
batch of the native vector env, every policy of a task in it (``batched``); PyBullet's episodes in worker
processes (``parallel``); the records are the per-episode path's either way (``evaluate(batch=False,
workers=1)``, ``--no-batch --workers 1``).

Modules: ``policies`` (specs and policies), ``rollout`` (episodes and metrics), ``batched`` (suites as one
vector env), ``parallel`` (PyBullet worker processes), ``reports`` (Markdown, CSV, plots, all-or-nothing
writing), ``runner`` (``evaluate``), ``cli`` (``main``).
"""

from ur3_gym.cliutil import check_env_id, did_you_mean, parse_env_kwargs
from ur3_gym.evaluation.cli import build_parser, load_reference, main
from ur3_gym.evaluation.reports import markdown_table
from ur3_gym.evaluation.runner import DEFAULT_SIMS, check_reference, evaluate, versions
from ur3_gym.policies.rollout import aggregate, episode_metrics, run_episode
from ur3_gym.policies.specs import (
    BUILTIN_POLICIES,
    DEFAULT_POLICIES,
    SB3_ALGORITHMS,
    PolicySpec,
    make_policy,
    parse_policy_spec,
)

__all__ = [
    "BUILTIN_POLICIES",
    "DEFAULT_POLICIES",
    "DEFAULT_SIMS",
    "SB3_ALGORITHMS",
    "PolicySpec",
    "aggregate",
    "build_parser",
    "check_env_id",
    "check_reference",
    "did_you_mean",
    "episode_metrics",
    "evaluate",
    "load_reference",
    "main",
    "make_policy",
    "markdown_table",
    "parse_env_kwargs",
    "parse_policy_spec",
    "run_episode",
    "versions",
]
