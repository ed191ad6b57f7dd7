"""The evaluation's typed records: one recorder for the per-episode and the batched paths, and JSON both ways.

Real envs, controllers and a shipped SB3 model, no mocks. The two paths are compared as the batched evaluation's
tests compare their records (``test_batched_evaluation``: floats to rounding, relative 1e-6 and absolute 1e-12;
flags, counts and shapes exactly; step times are measured, not compared). The stored result files are the
``summary.json`` records that ``SuiteRecord`` must give back key for key and float for float.
"""

import json
import pathlib

import gymnasium as gym
import numpy as np
import pytest

from ur3_gym.evaluation import EvaluationConfig, evaluate, make_policy, parse_policy_spec
from ur3_gym.evaluation.batched import make_batch_env, run_batch, run_policies
from ur3_gym.policies.rollout import run_episode
from ur3_gym.records import EpisodeRecord, EpisodeRecorder, SuiteRecord
from ur3_gym.records.evaluation import EPISODE_SERIES
from ur3_gym.suites import suite_for_env

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = "UR3CircleTracking-v0"
SHORT = {"duration": 2.0}
PPO_PURE = ROOT / "baselines" / "models" / "leaderboard" / f"{ENV}_ppo_pure.zip"
REL, ABS = 1e-6, 1e-12


class FullSpeed:
    """Drives the shoulder and the elbow at full speed: every step saturated, a joint limit within a few steps."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        action = np.zeros((*np.shape(obs)[:-1], 6), dtype=np.float32)
        action[..., 1:3] = 1.0
        return action, state


def _assert_same_episode(a: EpisodeRecord, b: EpisodeRecord, where: str) -> None:
    assert (a.steps, a.terminated) == (b.steps, b.terminated), where
    for name in EPISODE_SERIES[:-1]:
        x, y = getattr(a, name), getattr(b, name)
        assert (x.shape, x.dtype) == (y.shape, y.dtype), (where, name)
        if name == "step_time":
            assert np.all(x > 0) and np.all(y > 0), (where, name)
        elif x.dtype == bool:
            np.testing.assert_array_equal(x, y, err_msg=f"{where}: {name}")
        else:
            np.testing.assert_allclose(x, y, rtol=REL, atol=ABS, err_msg=f"{where}: {name}")


@pytest.mark.parametrize("env_kwargs", [SHORT, {**SHORT, "realism": "typical"}], ids=["ideal", "realism-typical"])
def test_the_per_episode_and_the_batched_paths_give_the_same_records(env_kwargs):
    """Each reference's record from ``run_episode`` and from one batch of every policy (``run_policies``)."""
    env = gym.make(ENV, sim="kinematic", **env_kwargs)
    poses = suite_for_env(env, "test", 3).poses
    texts = ["analytic-ik", "clik-dls:gain=10,damping=0.05", f"ppo:{PPO_PURE}"]
    policies = [make_policy(parse_policy_spec(text), env) for text in texts] + [FullSpeed()]
    names = [*texts, "full speed"]
    # The full-speed rows end on a joint limit after a few steps while the others' go on: the recorder stops each.
    batched = run_policies(make_batch_env(ENV, len(policies) * len(poses), env_kwargs), policies, poses, 7)
    for name, episodes in zip(names, batched, strict=True):
        for i, (pose, batch_episode) in enumerate(zip(poses, episodes, strict=True)):
            fresh = FullSpeed() if name == "full speed" else make_policy(parse_policy_spec(name), env)
            one = run_episode(env, fresh, 7 + i, {"reference": pose})
            _assert_same_episode(one, batch_episode, f"{name}, reference {i}")
    full = batched[3][0]
    assert full.terminated and full.steps < 10 and full.saturated.all() and full.joint_limit[-1]
    assert any(not ep.terminated and ep.steps == 50 and len(ep.t) == 51 for eps in batched[:3] for ep in eps)
    env.close()


def test_an_episode_record_goes_to_json_and_back():
    env = gym.make(ENV, sim="kinematic", **SHORT)
    episode = run_episode(env, FullSpeed(), 0)
    data = episode.to_json()
    assert list(data) == list(EPISODE_SERIES) and data["terminated"] is True
    again = EpisodeRecord.from_json(json.loads(json.dumps(data)))
    for name in EPISODE_SERIES[:-1]:
        value = getattr(again, name)
        np.testing.assert_array_equal(value, getattr(episode, name))
        assert value.dtype == getattr(episode, name).dtype
    assert again.terminated is True and again.to_json() == data
    with pytest.raises(ValueError, match=r"missing key\(s\) \['reward'\]"):
        EpisodeRecord.from_json({k: v for k, v in data.items() if k != "reward"})
    with pytest.raises(ValueError, match=r"unexpected key\(s\) \['action'\]"):
        EpisodeRecord.from_json({**data, "action": []})
    with pytest.raises(ValueError, match=r"'q' has shape \(7, 6\), expected \(8, 6\)"):
        EpisodeRecord.from_json({**data, "q": data["q"][:-1]})
    with pytest.raises(TypeError, match="expected a dict, got list"):
        EpisodeRecord.from_json([data])
    env.close()


def _info(n: int, k: int) -> dict:
    """A batch's info at state k: every value k (the time 0.04 k), so that a recorded row says its state."""
    pose = np.tile(np.eye(4), (n, 1, 1))
    pose[:, :3, 3] = k
    return {"time": np.full(n, 0.04 * k), "q": np.full((n, 6), float(k)), "position_error": np.full(n, 1e-3 * k),
            "orientation_error": np.full(n, 2e-3 * k), "actual_pose": pose, "desired_pose": pose + 0.5,
            "joint_limit_violation": np.array([k == 1, False])[:n]}  # fmt: skip


def test_the_recorder_grows_and_stops_each_episode_where_it_ends():
    recorder = EpisodeRecorder(2, capacity=1)  # 3 steps: the room doubles as the episodes go on
    recorder.record_reset(_info(2, 0))
    actions = np.array([[1.0, 0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0, 0]], dtype=np.float32)
    for k in (1, 2, 3):
        with pytest.raises(RuntimeError, match="still running"):
            recorder.episodes()
        recorder.record_step_time(slice(None), 1e-3 * k)
        recorder.record_step(actions, np.full(2, -0.1 * k), np.array([k == 1, False]), np.array([False, k == 3]),
                             _info(2, k))  # fmt: skip
    first, second = recorder.episodes()
    # The first ended on a termination after step 1: its row in the later steps is not recorded.
    assert first.terminated and first.steps == 1 and first.t.tolist() == [0.0, 0.04]
    assert first.joint_limit.tolist() == [True] and first.saturated.tolist() == [True]
    np.testing.assert_array_equal(first.desired_position, [[0.5] * 3, [1.5] * 3])
    # The second was truncated after step 3: not a termination.
    assert not second.terminated and second.steps == 3 and second.reward.tolist() == [-0.1, -0.2, -0.30000000000000004]
    assert second.saturated.tolist() == [False] * 3 and second.step_time.tolist() == [1e-3, 2e-3, 3e-3]
    np.testing.assert_array_equal(second.q, np.repeat(np.arange(4.0), 6).reshape(4, 6))


def test_run_batch_records_the_references_positions_as_desired():
    env = gym.make(ENV, sim="kinematic", **SHORT)
    poses = suite_for_env(env, "test", 2).poses
    episodes = run_batch(make_batch_env(ENV, 2, SHORT), make_policy(parse_policy_spec("clik-dls"), env), poses, 0)
    for pose, episode in zip(poses, episodes, strict=True):
        assert isinstance(episode, EpisodeRecord)
        np.testing.assert_array_equal(episode.desired_position, np.asarray(pose)[: episode.steps + 1, :3, 3])
    env.close()


def _stored_records() -> list[tuple[str, dict]]:
    """(file, record) of every ``summary.json`` of an evaluation under ``baselines/results``."""
    found = []
    for path in sorted((ROOT / "baselines" / "results").rglob("summary.json")):
        data = json.loads(path.read_text())
        if isinstance(data, dict):  # the learned/ files are an older list of records
            found += [(str(path.relative_to(ROOT)), record) for record in data["records"]]
    return found


def test_the_stored_suite_records_regenerate_key_for_key_and_float_for_float():
    stored = _stored_records()
    typed, older = 0, []
    for where, record in stored:
        try:
            suite_record = SuiteRecord.from_json(record)
        except ValueError as err:
            older.append((where, str(err)))
            continue
        assert json.dumps(suite_record.to_json()) == json.dumps(record), where
        assert suite_record.held_out == (record["suite"] != "fixed"), where
        typed += 1
    assert typed > 500 and len(older) < 0.1 * len(stored)
    # The records of before the step-time percentiles (the ablation's) are refused, naming what they lack.
    assert all("missing key(s) ['p50_step_time_s', 'p99_step_time_s']" in err for _, err in older), older[:1]
    assert {"trained_on", "scored_on"} <= {key for _, r in stored for key in r}, "no stored record with a model's"


def test_evaluate_returns_the_dicts_of_its_summary_and_the_suite_record_types_them(tmp_path):
    records = evaluate(EvaluationConfig([ENV], ["clik-dls", "analytic-ik"], sims=("kinematic",),
                                        suites=("fixed", "test"), suite_size=3, env_kwargs=SHORT, out=tmp_path,
                                        plots=False, progress=False))  # fmt: skip
    assert all(type(r) is dict for r in records)  # evaluate's documented return: the summary's records
    assert records == json.loads((tmp_path / "summary.json").read_text())["records"]
    typed = [SuiteRecord.from_json(r) for r in records]
    assert [r.to_json() for r in typed] == records
    assert [(r.policy, r.suite, r.held_out) for r in typed] == [
        ("clik-dls", "fixed", False), ("clik-dls", "test", True), ("analytic-ik", "fixed", False),
        ("analytic-ik", "test", True)]  # fmt: skip
    assert "statistics" not in records[0] and typed[1].statistics["n"] == 3 and typed[1].hard["n"] >= 0


def test_a_suite_record_names_the_key_it_misses_or_does_not_know():
    (where, record), *_ = [(w, r) for w, r in _stored_records() if "statistics" in r and "trained_on" in r]
    SuiteRecord.from_json(record)
    with pytest.raises(ValueError, match=r"SuiteRecord.from_json: missing key\(s\) \['sim'\]"):
        SuiteRecord.from_json({k: v for k, v in record.items() if k != "sim"})
    with pytest.raises(ValueError, match=r"unexpected key\(s\) \['algo', 'seed'\]; a SuiteRecord holds \['env_id'"):
        SuiteRecord.from_json({**record, "algo": "ppo", "seed": 0})  # what baselines/results.py adds to its rows
    with pytest.raises(ValueError, match=r"missing key\(s\) \['hard'\]; statistics, hard, near_singular, infeasible "
                                         "go together"):  # fmt: skip
        SuiteRecord.from_json({k: v for k, v in record.items() if k != "hard"})
    with pytest.raises(ValueError, match=r"missing key\(s\) \['scored_on'\]; trained_on, scored_on go together"):
        SuiteRecord.from_json({k: v for k, v in record.items() if k != "scored_on"})
    with pytest.raises(TypeError, match="SuiteRecord.from_json: expected a dict, got str"):
        SuiteRecord.from_json(where)
    # Without a group, a record is a fixed suite's (or of a policy that says nothing of its training).
    plain = {k: v for k, v in record.items() if k not in ("statistics", "hard", "near_singular", "infeasible",
                                                         "trained_on", "scored_on")}  # fmt: skip
    assert SuiteRecord.from_json(plain).to_json() == plain and not SuiteRecord.from_json(plain).held_out
