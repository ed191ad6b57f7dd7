"""What the package writes and reads back, as typed objects: an evaluation's records and a training run's folder.

``EpisodeRecord`` is one episode's time series, ``EpisodeRecorder`` the one recording of them that the
per-episode rollout and the batched evaluation share; ``SuiteRecord`` is one (environment, backend, policy,
suite) combination's metrics, as ``summary.json`` stores them. ``RunFolder`` reads and writes a ``train.py`` run
folder (``config.yaml``, ``status.json``, the models, the curves, the versions). Nothing here imports torch,
stable-baselines3 or another unit of the package, so that every layer can use it cheaply.
"""

from ur3_gym.records.evaluation import EpisodeRecord, EpisodeRecorder, SuiteRecord
from ur3_gym.records.run_folder import RunFolder, checkpoint_steps

__all__ = ["EpisodeRecord", "EpisodeRecorder", "RunFolder", "SuiteRecord", "checkpoint_steps"]
