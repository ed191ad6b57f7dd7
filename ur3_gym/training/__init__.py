"""Train stable-baselines3 agents on the tracking tasks, reproducibly, into a self-contained run folder.

A run folder holds:

* ``config.yaml``: the resolved hyperparameters, env id and keyword arguments, seed, budget, vectorisation,
  number of envs, residual and versions: everything ``--resume`` continues the run with;
* ``command.txt``: the exact command line that started the run, then one line per resume;
* ``status.json``: ``state`` running, finished, interrupted or failed (with the ``error``), timesteps, and
  the model this session resumed from;
* ``tb/``: TensorBoard logs, with the tracking errors (``tracking/*``, ``eval/*``) beside the reward;
* ``eval/curve.csv``: periodic evaluation on the fixed reference (timesteps, RMS errors, return);
* ``checkpoints/``: the newest ``keep_checkpoints`` periodic checkpoints (a config run key, default 5);
  ``best_model.zip`` (lowest evaluation RMS position error) and ``final_model.zip``. Every model file is
  written whole or not at all (a Ctrl-C during a save leaves no truncated zip).

A folder holds one run: ``train`` refuses a folder with files in it unless it resumes that run (``resume``)
or replaces it (``overwrite``). Inputs are checked before the folder is created. Ctrl-C (SIGINT) stops the
training, saves ``final_model.zip`` and marks the run interrupted (the command exits with status 130; the
command restores Python's SIGINT handler first, which a background start from a non-interactive shell
leaves ignored). ``--resume RUN`` (or the newest checkpoint of RUN) continues the run as it was configured,
from its newest model, to its budget (``--timesteps N``: N more steps); a flag that would change the run is
refused. The replay buffer of SAC/TD3 is not kept: it restarts empty. The envs restart from the run's seed.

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

from ur3_gym.policies.algorithms import ALGORITHMS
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
