"""Train stable-baselines3 agents on the tracking tasks, reproducibly, into a self-contained run folder.

The design behind it: ``docs/design.md``, section ``ur3_gym.training``.
"""

try:
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401
except ImportError as err:  # pragma: no cover - depends on the install
    raise ImportError('training needs stable-baselines3 and torch: pip install "ur3-gym[train]"') from err

from ur3_gym.policies.algorithms import ALGORITHMS
from ur3_gym.training.callbacks import FixedReferenceEval, TrackingMetrics
from ur3_gym.training.cli import build_parser, evaluate_command, main
from ur3_gym.training.config import RunSettings, check_config, load_config, read_config
from ur3_gym.training.features import TrackingFeatures
from ur3_gym.training.plan import DEFAULT_CONFIG, TrainConfig, latest_checkpoint
from ur3_gym.training.run import train
from ur3_gym.training.vec import TrainingWrappers, make_training_vec_env

__all__ = [
    "ALGORITHMS",
    "DEFAULT_CONFIG",
    "FixedReferenceEval",
    "RunSettings",
    "TrainConfig",
    "TrackingFeatures",
    "TrackingMetrics",
    "TrainingWrappers",
    "build_parser",
    "check_config",
    "evaluate_command",
    "latest_checkpoint",
    "load_config",
    "main",
    "make_training_vec_env",
    "read_config",
    "train",
]
