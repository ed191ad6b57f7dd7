"""Evaluate classical controllers and trained agents on the tracking tasks, with the same metrics.

The design behind it: ``docs/design.md``, section ``ur3_gym.evaluation``.
"""

from ur3_gym.cliutil import check_env_id, did_you_mean, parse_env_kwargs
from ur3_gym.evaluation.cli import build_parser, load_reference, main
from ur3_gym.evaluation.config import DEFAULT_SIMS, EvaluationConfig, check_reference
from ur3_gym.evaluation.runner import evaluate, versions
from ur3_gym.evaluation.tables import markdown_table
from ur3_gym.policies.rollout import aggregate, episode_metrics, run_episode
from ur3_gym.policies.specs import DEFAULT_POLICIES, PolicySpec, make_policy, parse_policy_spec

__all__ = [
    "DEFAULT_POLICIES",
    "DEFAULT_SIMS",
    "EvaluationConfig",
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
