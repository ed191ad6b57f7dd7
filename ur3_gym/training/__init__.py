"""Train stable-baselines3 agents on the tracking tasks, reproducibly, into a self-contained run folder.

A run folder holds:

* ``config.yaml``: the resolved hyperparameters, env id and keyword arguments, seed, budget and versions;
* ``command.txt``: the exact command line;
* ``status.json``: ``state`` running, finished, interrupted or failed (with the ``error``), and timesteps;
* ``tb/``: TensorBoard logs, with the tracking errors (``tracking/*``, ``eval/*``) beside the reward;
* ``eval/curve.csv``: periodic evaluation on the fixed reference (timesteps, RMS errors, return);
* ``checkpoints/``: periodic checkpoints; ``best_model.zip`` (lowest evaluation RMS position error) and
  ``final_model.zip``.

A folder holds one run: ``train`` refuses a folder with files in it unless it resumes that run (``resume``)
or replaces it (``overwrite``). Inputs are checked before the folder is created. Ctrl-C (SIGINT) stops the
training, saves ``final_model.zip`` and marks the run interrupted (the command exits with status 130);
``--resume RUN`` continues in RUN from its newest model (the replay buffer of SAC/TD3 is not kept: it
restarts empty).

Hyperparameters come from a YAML file keyed by env id, with a ``default`` entry, each mapping an algorithm to
its keyword arguments (``configs/hyperparams.yaml``); they are read with ``yaml.safe_load``, every name and
value is checked against SB3's signatures, and names such as ``activation_fn: tanh`` are looked up in a
table, never evaluated.

Modules: ``config`` (files), ``features`` (observation scaling), ``callbacks``, ``vec`` (the training
VecEnv), ``run`` (``train``), ``cli`` (``main``).
"""

try:
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401
except ImportError as err:  # pragma: no cover - depends on the install
    raise ImportError('training needs stable-baselines3 and torch: pip install "ur3-gym[train]"') from err

from ur3_gym.algorithms import ALGORITHMS
from ur3_gym.training.callbacks import FixedReferenceEval, TrackingMetrics
from ur3_gym.training.cli import build_parser, evaluate_command, main
from ur3_gym.training.config import check_config, load_config, read_config
from ur3_gym.training.features import TrackingFeatures
from ur3_gym.training.run import DEFAULT_CONFIG, latest_checkpoint, train
from ur3_gym.training.vec import make_training_vec_env

__all__ = [
    "ALGORITHMS",
    "DEFAULT_CONFIG",
    "FixedReferenceEval",
    "TrackingFeatures",
    "TrackingMetrics",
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
