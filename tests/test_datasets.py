"""Minari datasets (ur3_gym.imitation.datasets, baselines/collect.py): written, read back, replayed, described."""

import json
import pathlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym  # noqa: F401
from ur3_gym import controllers
from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.imitation.datasets import (
    METADATA_KEY,
    DatasetEpisodes,
    FixedShapeInfo,
    SuiteReferences,
    collect_dataset,
    dataset_record,
    transitions,
)
from ur3_gym.imitation.teachers import ExpertPolicy, make_expert
from ur3_gym.realism import resolve_realism

minari = pytest.importorskip("minari")
ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = "UR3CircleTracking-v0"


@pytest.fixture(autouse=True)
def _datasets_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))


def _replay(dataset, env_id, env_kwargs, suite=None):
    """Each episode's actions in a fresh env reset as the dataset's: its observations, step by step."""
    env = FixedShapeInfo(gym.make(env_id, **env_kwargs))
    if suite is not None:
        env = SuiteReferences(env, suite)
    metas = list(dataset.storage.get_episode_metadata(dataset.episode_indices))
    for meta, episode in zip(metas, dataset.iterate_episodes(), strict=True):
        options = {"suite_reference": int(meta["id"])} if suite is not None else None
        obs, info = env.reset(seed=int(meta["seed"]), options=options)
        seen = [obs]
        for action in episode.actions:
            obs, _, terminated, truncated, info = env.step(action)
            seen.append(obs)
        yield episode, np.array(seen), terminated, truncated


def test_suite_dataset_round_trip_replays_its_observations():
    ds = collect_dataset(ENV, lambda env: controllers.make("clik-adaptive-dls", env), "ur3/circle-dls-test-v0",
                         policy_spec="clik-adaptive-dls", env_kwargs={"sim": "kinematic"},
                         episodes=DatasetEpisodes(suite="test", suite_size=3, seed=5))  # fmt: skip
    loaded = minari.load_dataset("ur3/circle-dls-test-v0")
    # The same episodes as the evaluation of the same policy on the same suite (one ends at a joint limit).
    scored = evaluate(EvaluationConfig([ENV], ["clik-adaptive-dls"], sims=("kinematic",), suites=("test",),
                                       suite_size=3, out=None, progress=False))[0]  # fmt: skip
    assert loaded.total_episodes == 3 and loaded.total_steps == ds.total_steps == scored["steps"]
    record = dataset_record(loaded)
    assert record["policy"] == "clik-adaptive-dls" and record["suite"] == "test" and record["suite_size"] == 3
    assert resolve_realism(record["resolved_env_kwargs"]["realism"]).preset == "ideal" and record["versions"]["minari"]
    assert [int(m["seed"]) for m in loaded.storage.get_episode_metadata(loaded.episode_indices)] == [5, 6, 7]
    n = 0
    for episode, seen, terminated, truncated in _replay(loaded, ENV, {"sim": "kinematic"}, "test"):
        np.testing.assert_array_equal(seen, episode.observations)
        assert bool(episode.truncations[-1]) == truncated and bool(episode.terminations[-1]) == terminated
        assert set(episode.infos) == set(FixedShapeInfo.KEYS)
        steps = len(episode.actions)
        assert episode.infos["actual_pose"].shape == (steps + 1, 4, 4)
        assert episode.infos["self_collision"].dtype.kind == "i"
        if truncated:  # the controller tracks: a real dataset
            assert steps == 150 and np.all(episode.infos["position_error"][1:] < 1e-3)
        n += int(truncated)
    assert n == 3 - scored["terminated_episodes"] >= 1


def test_realistic_random_dataset_replays_with_its_seeds_and_names_its_realism():
    kwargs = {"sim": "kinematic", "randomize": True, "realism": "typical"}
    collect_dataset(ENV, lambda env: ExpertPolicy(make_expert("privileged-clik", env), env), "ur3/circle-teacher-v0",
                    policy_spec="privileged-clik", env_kwargs=kwargs,
                    episodes=DatasetEpisodes(count=2, seed=11))  # fmt: skip
    loaded = minari.load_dataset("ur3/circle-teacher-v0")
    record = loaded.storage.metadata[METADATA_KEY]
    assert record["env_kwargs"]["realism"] == "typical" and record["suite"] is None and record["episodes"] == 2
    assert resolve_realism(record["resolved_env_kwargs"]["realism"]).action_delay == 0.008
    for episode, seen, _, _ in _replay(loaded, ENV, kwargs):
        np.testing.assert_array_equal(seen, episode.observations)  # the same draws from the same seed
    obs, actions = transitions(loaded)
    assert obs.shape == (300, 39) and actions.shape == (300, 6)
    stacked, _ = transitions(loaded, frame_stack=3)
    np.testing.assert_array_equal(stacked[:, -39:], obs)  # newest frame last
    np.testing.assert_array_equal(stacked[0, :39], obs[0])  # an episode's start repeats its first observation
    np.testing.assert_array_equal(stacked[5, :39], obs[3])
    np.testing.assert_array_equal(stacked[150, :39], obs[150])  # the second episode starts afresh
    remembered, _ = transitions(loaded, frame_stack=1, command_history=2)
    assert remembered.shape == (300, 39 + 12)
    np.testing.assert_array_equal(remembered[:, :39], obs)
    np.testing.assert_array_equal(remembered[[0, 150], 39:], 0.0)  # no command before an episode's first step
    np.testing.assert_array_equal(remembered[151, 39:], np.concatenate([np.zeros(6), actions[150]]))
    np.testing.assert_array_equal(remembered[10, 39:], np.concatenate([actions[8], actions[9]]))  # oldest first


def test_fixed_shape_info_drops_the_variable_contact_list_and_keeps_the_count():
    pytest.importorskip("pybullet")
    env = FixedShapeInfo(gym.make(ENV, sim="pybullet", init_noise=0.0))
    base = env.unwrapped
    env.reset(seed=0)
    # Fold the elbow onto the upper arm at full speed until two links touch.
    raw = None
    for _ in range(200):
        obs, _, terminated, truncated, info = env.step(np.array([0, 0, 1.0, 0, 0, 0], dtype=np.float32))
        if base.core.contact_pairs:
            raw = list(base.core.contact_pairs)
            break
        if terminated or truncated:
            break
    assert raw, "no self-contact reached: the test needs one"
    assert "contact_pairs" not in info and info["self_collision"] == len(raw)
    assert set(info) == set(FixedShapeInfo.KEYS)


def test_collect_command_line_writes_a_dataset(tmp_path):
    out = subprocess.run(
        [sys.executable, str(ROOT / "baselines" / "collect.py"), "--env", ENV, "--policy", "analytic-ik",
         "--episodes", "2", "--sim", "kinematic", "--env-kwargs", "randomize=true", "--realism", "typical",
         "--out", "ur3/cli-ik-v0"],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "2 episodes, 300 steps" in out.stdout
    loaded = minari.load_dataset("ur3/cli-ik-v0")
    record = dataset_record(loaded)
    assert record["policy"] == "analytic-ik" and record["env_kwargs"] == {"randomize": True, "realism": "typical",
                                                                          "sim": "kinematic"}  # fmt: skip
    json.dumps(record)  # JSON all through
    bad = subprocess.run([sys.executable, str(ROOT / "baselines" / "collect.py"), "--env", ENV, "--policy",
                          "privileged-clik:horizn=2", "--episodes", "1", "--out", "ur3/x-v0"],
                         capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    assert bad.returncode == 2 and bad.stderr.startswith("error: ") and "horizon" in bad.stderr


@pytest.mark.parametrize(
    "env_kwargs, suite",
    [({"sim": "kinematic"}, "test"), ({"sim": "kinematic", "randomize": True, "realism": "typical"}, None)],
    ids=["kinematic-suite", "realistic-random"],
)
def test_recovered_environment_steps_like_the_collected_one(env_kwargs, suite):
    where = DatasetEpisodes(suite=suite, suite_size=2, seed=3) if suite else DatasetEpisodes(count=2, seed=3)
    collect_dataset(ENV, lambda env: controllers.make("clik-pinv:gain=10", env), "ur3/circle-recover-v0",
                    policy_spec="clik-pinv:gain=10", env_kwargs=env_kwargs, episodes=where)  # fmt: skip
    loaded = minari.load_dataset("ur3/circle-recover-v0")
    metas = list(loaded.storage.get_episode_metadata(loaded.episode_indices))
    for eval_env in (False, True):
        env = loaded.recover_environment(eval_env=eval_env)
        try:
            # The rebuilt env is the collected one: the same id, kwargs and wrappers (suite references included).
            assert env.spec.id == ENV and env.spec.kwargs["sim"] == "kinematic"
            wrappers = [w.entry_point.rsplit(":", 1)[1] for w in env.spec.additional_wrappers]
            assert wrappers == ["FixedShapeInfo", "SuiteReferences"] if suite else ["FixedShapeInfo"]
            for meta, episode in zip(metas, loaded.iterate_episodes(), strict=True):
                options = {"suite_reference": int(meta["id"])} if suite else None
                obs, info = env.reset(seed=int(meta["seed"]), options=options)
                seen = [obs]
                for action in episode.actions:
                    seen.append(env.step(action)[0])
                np.testing.assert_array_equal(np.array(seen), episode.observations)
                assert set(info) == set(FixedShapeInfo.KEYS)
        finally:
            env.close()
