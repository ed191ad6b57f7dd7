"""Minari datasets of any policy's episodes on the tracking tasks, and their transitions for imitation.

The design behind it: ``docs/design.md``, section ``ur3_gym.imitation.datasets``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from ur3_gym.controllers import check_robot
from ur3_gym.env.core import INFO_KEYS
from ur3_gym.names import resolved_env_kwargs, versions
from ur3_gym.policies.io import History
from ur3_gym.suites import SUITE_VERSION, VALIDATION_SUITES, suite_for_env

__all__ = ["METADATA_KEY", "DatasetEpisodes", "FixedShapeInfo", "HeldOutDataWarning", "SuiteReferences",
           "collect_dataset", "dataset_record", "held_out_note", "transitions"]  # fmt: skip

METADATA_KEY = "ur3_gym"  # the dataset metadata entry that records how the dataset was made


class HeldOutDataWarning(UserWarning):
    """A student trains on episodes of a held-out suite: its scores there, or its choice, are no longer held out."""


class FixedShapeInfo(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Passes on the env's own info keys (``KEYS``: ``ur3_gym.env.core.INFO_KEYS``), each of one shape every step.

    Minari's ``record_infos`` needs the same keys and shapes at every step. The env's info has them (the
    contacts' link names are on ``env.unwrapped.core.contact_pairs``, their count in ``self_collision``); a key
    that an outer wrapper adds, of any shape, is left out of the dataset. The wrapper records its (empty)
    constructor arguments in the env's spec, so ``dataset.recover_environment()`` rebuilds it.
    """

    KEYS = INFO_KEYS

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def _filter(self, info: dict) -> dict:
        return {key: info[key] for key in self.KEYS if key in info}

    def reset(self, **kwargs):
        """Reset; the filtered info."""
        obs, info = self.env.reset(**kwargs)
        return obs, self._filter(info)

    def step(self, action):
        """Step; the filtered info."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._filter(info)


class SuiteReferences(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """``reset(options={"suite_reference": i})`` tracks reference i of a held-out suite (its poses passed on).

    Args:
        env: The tracking env.
        suite: "validation" or "test".
        size: References of the suite to hold (the first ``size``; default all).
    """

    def __init__(self, env: gym.Env, suite: str, size: int | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, suite=suite, size=size)  # recover_environment rebuilds it
        gym.Wrapper.__init__(self, env)
        self.suite = suite_for_env(env, suite, size)

    def reset(self, *, seed=None, options=None):
        """Reset on the suite reference ``options["suite_reference"]`` (other options are refused)."""
        options = dict(options or {})
        index = options.pop("suite_reference", None)
        if index is None or options:
            raise ValueError(f"SuiteReferences.reset: expected options={{'suite_reference': i}}, got {options!r}")
        return self.env.reset(seed=seed, options={"reference": self.suite.poses[int(index)]})


def _versions() -> dict:
    return versions(("minari", "gymnasium", "numpy", "stable-baselines3", "torch"))


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "as_dict"):  # a Realism
        return _jsonable(value.as_dict())
    if isinstance(value, np.generic):
        return value.item()
    return value


@dataclass(frozen=True)
class DatasetEpisodes:
    """Which episodes ``collect_dataset`` runs: one per reference of a held-out suite, or N of the env's own.

    Attributes:
        suite: "validation" or "test": one episode per suite reference (reset seed ``seed + i``).
        suite_size: Its first K references (default all).
        count: Without a suite: this many episodes of the env's own references (reset seeds ``seed + i``).
        seed: The first reset seed.
    """

    suite: str | None = None
    suite_size: int | None = None
    count: int | None = None
    seed: int = 0


def collect_dataset(env_id: str, policy_factory, dataset_id: str, *, policy_spec: str,
                    episodes: int | DatasetEpisodes, env_kwargs: dict | None = None, progress=None):  # fmt: skip
    """Run a policy's episodes in ``minari.DataCollector`` and write them as the local Minari dataset ``dataset_id``.

    Args:
        env_id: The task.
        policy_factory: ``policy_factory(env) -> policy`` (SB3's ``predict``), built for the collecting env.
        dataset_id: Minari's id, ``[namespace/]name-vN`` (e.g. ``ur3/circle-analytic-ik-v0``).
        policy_spec: The spec the policy was built from (for the metadata).
        episodes: The episodes (``DatasetEpisodes``: a suite's references, or a count of the env's own and the
            first seed); a number N: N episodes of the env's own references, seeds 0 .. N - 1.
        env_kwargs: ``gym.make`` keyword arguments (``sim``, ``realism``, ``randomize``, ...).
        progress: Called as ``progress(i, n)`` after each episode.

    Returns:
        The ``minari.MinariDataset``.

    Raises:
        ValueError: Neither or both of a suite and a count, or a bad value.
    """
    import minari

    if not isinstance(episodes, DatasetEpisodes):
        episodes = DatasetEpisodes(count=episodes)
    suite, suite_size, seed = episodes.suite, episodes.suite_size, episodes.seed
    if (suite is None) == (episodes.count is None):
        raise ValueError("collect: expected a suite or a number of episodes, not both or neither")
    env_kwargs = dict(env_kwargs or {})
    env = FixedShapeInfo(gym.make(env_id, **env_kwargs))
    if suite is not None:
        env = SuiteReferences(env, suite, suite_size)
        n = len(env.suite)
    else:
        if int(episodes.count) < 1:
            raise ValueError(f"episodes: expected at least 1, got {episodes.count}")
        n = int(episodes.count)
    collector = minari.DataCollector(env, record_infos=True)
    try:
        policy = policy_factory(collector)
        check_robot(policy, collector)
        for i in range(n):
            options = {"suite_reference": i} if suite is not None else None
            obs, _ = collector.reset(seed=seed + i, options=options)
            state, start, done = None, True, False
            while not done:
                action, state = policy.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
                obs, _, terminated, truncated, _ = collector.step(np.asarray(action, dtype=np.float32).reshape(6))
                start, done = False, terminated or truncated
            if progress is not None:
                progress(i + 1, n)
        record = {
            "policy": policy_spec,
            "env_id": env_id,
            "env_kwargs": _jsonable(env_kwargs),
            "resolved_env_kwargs": _jsonable(resolved_env_kwargs(env_id, env_kwargs)),
            "suite": suite,
            "suite_size": n if suite is not None else None,
            "suite_version": SUITE_VERSION.get(env_id) if suite is not None else None,
            "episodes": n,
            "seeds": [seed, seed + n - 1],
            "versions": _versions(),
        }
        with warnings.catch_warnings():  # author e-mail, permalink: Minari's reminders for published datasets
            warnings.simplefilter("ignore", UserWarning)
            dataset = collector.create_dataset(
                dataset_id,
                algorithm_name=policy_spec,
                author="ur3_gym (baselines/collect.py)",
                description=f"{n} episodes of {policy_spec} on {env_id} ({suite or 'own'} references), "
                f"env kwargs {record['env_kwargs']}",
            )
        dataset.storage.update_metadata({METADATA_KEY: record})
        return dataset
    finally:
        collector.close()


def dataset_record(dataset) -> dict:
    """The ``"ur3_gym"`` metadata entry of a dataset written by ``collect_dataset``.

    Raises:
        ValueError: The dataset has none (another tool wrote it).
    """
    record = dataset.storage.metadata.get(METADATA_KEY)
    if not isinstance(record, dict):
        raise ValueError(f"dataset {dataset.spec.dataset_id!r}: no {METADATA_KEY!r} metadata (not ur3_gym's collect)")
    return record


def held_out_note(dataset_id: str, record: dict, validation_suite: str = "validation") -> str | None:
    """The one line a run training on this dataset warns with, or None: whether it holds a held-out suite's episodes.

    ``collect_dataset`` records the suite its episodes track (``record["suite"]``, None for the env's own
    references). A test suite's references are the ones a model is scored on, so a model trained on them has
    seen its test; the validation suite the run chooses its model on (``validation_suite``) would choose on the
    training data. Another validation suite than the run's is no leak and gets no line.

    Args:
        dataset_id: The dataset's id, for the line.
        record: Its ``dataset_record``.
        validation_suite: The suite the training run chooses its model on.
    """
    suite = record.get("suite")
    if suite is None or (suite in VALIDATION_SUITES and suite != validation_suite):
        return None
    if suite in VALIDATION_SUITES:
        return (f"dataset {dataset_id!r} holds episodes of the {suite} suite, the one this run chooses its model on: "
                "the choice is not held out (collect the training data with --episodes N instead of --suite)")
    return (f"dataset {dataset_id!r} holds episodes of the {suite} suite: a model trained on it has seen the "
            f"references it is scored on, so its {suite} scores are not held out (collect the training data with "
            "--episodes N instead of --suite)")  # fmt: skip


def transitions(dataset, frame_stack: int = 1, command_history: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Every step's observation (with its episode's previous ones and actions) and action, for behaviour cloning.

    Args:
        dataset: A ``minari.MinariDataset``.
        frame_stack: Observations per sample (``policies.io.History``: the first repeated at an episode's
            start).
        command_history: The episode's previous actions per sample (zeros before its first).

    Returns:
        ``(obs (n, frame_stack * 39 + command_history * 6) float32, actions (n, 6) float32)``, n the dataset's steps.
    """
    xs, ys = [], []
    for episode in dataset.iterate_episodes():
        history = History(frame_stack, command_history)
        obs = np.asarray(episode.observations, dtype=np.float32)[:-1]  # the last has no action
        actions = np.asarray(episode.actions, dtype=np.float32)
        for k, o in enumerate(obs):
            xs.append(history.push(o[None], np.array([k == 0]))[0])
            history.record(actions[k : k + 1])
        ys.append(actions)
    return np.asarray(xs, dtype=np.float32), np.concatenate(ys)
