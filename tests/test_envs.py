"""The registered environments: checkers, determinism across processes, episodes, documentation, errors."""

import hashlib
import inspect
import math
import re
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from PIL import Image
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import ur3_gym
from ur3_gym import kinematics as kin
from ur3_gym.env.observation import OBS_FIELDS, markdown_table
from ur3_gym.env.single import ENV_CLASSES, OBS_SIZE, obs_slice
from ur3_gym.robots import ROBOTS
from ur3_gym.video import record_episode

BACKENDS = list(ur3_gym.sim.SIMS)  # every registered backend
CASES = [(env_id, sim) for env_id in ur3_gym.ENV_IDS for sim in BACKENDS]
# Every model with every backend, each on one id in turn, so that every model and every id appear.
MODEL_CASES = [
    (ur3_gym.ENV_IDS[i % len(ur3_gym.ENV_IDS)], robot, sim) for i, robot in enumerate(ROBOTS) for sim in BACKENDS
]


@pytest.fixture
def make():
    envs = []

    def _make(env_id="UR3LineTracking-v0", **kwargs):
        env = gym.make(env_id, **kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()


def test_ids_registered():
    assert set(ur3_gym.ENV_IDS) >= {"UR3LineTracking-v0", "UR3CircleTracking-v0", "UR3FigureEightTracking-v0"}
    for env_id in ur3_gym.ENV_IDS:
        assert env_id in gym.registry
        assert gym.spec(env_id).vector_entry_point is not None


@pytest.mark.parametrize("env_id,robot,sim", MODEL_CASES)
def test_checkers_pass_on_every_model(env_id, robot, sim):
    env = gym.make(env_id, sim=sim, robot=robot)
    try:
        gym_check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True)
        # The start pose is the first desired pose of the reference scaled to this robot.
        obs, info = env.reset(seed=0)
        assert info["position_error"] < 1e-9
        assert env.unwrapped.robot is ROBOTS[robot]
    finally:
        env.close()


@pytest.mark.parametrize("env_id,sim", CASES)
def test_checkers_pass(env_id, sim):
    env = gym.make(env_id, sim=sim)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*needs a display.*")
            gym_check_env(env.unwrapped)
            sb3_check_env(env.unwrapped, warn=True)
    finally:
        env.close()


_DETERMINISM_SCRIPT = """
import hashlib, sys
import gymnasium as gym, numpy as np
import ur3_gym
env = gym.make(sys.argv[1], sim=sys.argv[2], randomize=True, init_noise=0.05)
rng = np.random.default_rng(7)
digest = hashlib.sha256()
for episode in range(2):
    obs, _ = env.reset(seed=123 + episode)
    digest.update(obs.tobytes())
    for _ in range(40):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        digest.update(obs.tobytes())
        digest.update(np.float64(reward).tobytes())
        if terminated or truncated:
            break
env.close()
print(digest.hexdigest())
"""


@pytest.mark.parametrize("env_id,sim", CASES)
def test_same_seed_bit_identical_across_processes(env_id, sim):
    outs = [
        subprocess.run(
            [sys.executable, "-c", _DETERMINISM_SCRIPT, env_id, sim], capture_output=True, text=True, check=True
        ).stdout.split()[-1]
        for _ in range(2)
    ]
    assert outs[0] == outs[1]
    assert len(outs[0]) == 64


def test_different_seeds_differ(make):
    env = make("UR3CircleTracking-v0", sim="kinematic", randomize=True)
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    assert not np.array_equal(a, b)


@pytest.mark.parametrize("env_id,sim", CASES)
def test_random_policy_thousand_steps(env_id, sim, make):
    env = make(env_id, sim=sim, randomize=True)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    resets = 0
    for _ in range(1000):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert np.isfinite(reward) and reward <= 0
        if terminated or truncated:
            resets += 1
            obs, _ = env.reset()
    assert resets >= 1


@pytest.mark.parametrize("env_id,sim", CASES)
def test_observation_and_info_agree_with_kinematics(env_id, sim, make):
    env = make(env_id, sim=sim)
    obs, info = env.reset(seed=0)
    ref = env.unwrapped.reference
    # The start pose is the reference's first pose (through the IK).
    np.testing.assert_allclose(kin.fk(obs[obs_slice("q")].astype(float)), ref.poses(0.0), atol=1e-6)
    assert info["position_error"] < 1e-9
    rng = np.random.default_rng(1)
    dt = env.unwrapped.dt
    for k in range(1, 6):
        obs, reward, _, _, info = env.step(rng.uniform(-0.3, 0.3, 6).astype(np.float32))
        q = obs[obs_slice("q")].astype(float)
        T_ref = ref.poses(k * dt)
        T = kin.fk(q)
        np.testing.assert_allclose(info["desired_pose"], T_ref, atol=1e-12)
        np.testing.assert_allclose(info["actual_pose"], T, atol=1e-5)  # float32 observation of q
        pos_err = np.linalg.norm(T_ref[:3, 3] - T[:3, 3])
        ori_err = kin.orientation_error_angle(T_ref[:3, :3], T[:3, :3])
        assert info["position_error"] == pytest.approx(pos_err, abs=1e-5)
        assert info["orientation_error"] == pytest.approx(ori_err, abs=1e-5)
        assert reward == pytest.approx(-(info["position_error"] + 0.1 * info["orientation_error"]), rel=1e-12)
        np.testing.assert_allclose(obs[obs_slice("position_error")], T_ref[:3, 3] - T[:3, 3], atol=1e-5)
        # Desired pose for the next instant, and the mean twist that reaches it in one period.
        T_next = ref.poses((k + 1) * dt)
        np.testing.assert_allclose(obs[obs_slice("desired_position")], T_next[:3, 3], atol=1e-6)
        v = obs[obs_slice("desired_linear_velocity")]
        np.testing.assert_allclose(v * dt, T_next[:3, 3] - T_ref[:3, 3], atol=1e-7)
        assert obs[obs_slice("phase")][0] == pytest.approx(k / env.unwrapped.n_steps)


def test_episode_truncates_at_the_end_of_the_reference(make):
    env = make("UR3CircleTracking-v0", sim="kinematic", duration=1.0, control_freq=20.0)
    env.reset(seed=0)
    for k in range(20):
        _, _, terminated, truncated, _ = env.step(np.zeros(6, dtype=np.float32))
        assert not terminated
        assert truncated == (k == 19)


def test_joint_limit_violation_terminates(make):
    env = make("UR3LineTracking-v0", sim="kinematic")
    env.reset(seed=0)
    action = np.array([0, 0, 1.0, 0, 0, 0], dtype=np.float32)  # elbow at full speed towards +180 deg
    for _ in range(100):
        _, _, terminated, truncated, info = env.step(action)
        if terminated:
            break
    assert terminated and info["joint_limit_violation"]
    assert env.unwrapped.joint_state()[0][2] > math.pi


@pytest.mark.parametrize("sim", [name for name, b in ur3_gym.sim.BACKENDS.items() if b.dynamics])
def test_self_collision_terminates_with_dynamics(sim, make):
    env = make("UR3LineTracking-v0", sim=sim)
    env.reset(seed=0)
    # Lift the shoulder and fold the elbow as fast as allowed: the forearm comes down onto the base long before
    # the elbow reaches its 180 deg limit.
    for _ in range(200):
        _, _, terminated, _, info = env.step(np.array([0, 0.3, 1.0, 0, 0, 0], dtype=np.float32))
        if terminated:
            break
    assert terminated
    assert info["self_collision"] >= 1
    assert ("base_link", "forearm_link") in env.unwrapped.core.contact_pairs  # the link names, not in info
    assert not info["joint_limit_violation"]


def test_actions_clipped_and_bad_actions_raise(make):
    env = make("UR3LineTracking-v0", sim="kinematic")
    env.reset(seed=0)
    q0 = env.unwrapped.joint_state()[0]
    _, _, _, _, info = env.step(np.array([5, -5, 0, 0, 0, 0], dtype=np.float32))
    assert info["action_clipped"] == 2
    moved = env.unwrapped.joint_state()[0] - q0
    np.testing.assert_allclose(moved[:2], np.array([1, -1]) * math.pi * env.unwrapped.dt, atol=1e-12)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0, 0, 0, 0], dtype=np.float32))
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        env.step(np.zeros(7, dtype=np.float32))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"sim": "mujoko"}, "sim"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"control_freq": -1.0}, "control_freq"),
        ({"duration": 0.0}, "duration"),
        ({"robot": "ur99"}, "robot"),
        ({"physics_time_step": 0.003}, "physics_time_step"),
        ({"timing": "cubic"}, "timing"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("UR3LineTracking-v0", **kwargs)


@pytest.mark.parametrize("cls", list(ENV_CLASSES.values()))
def test_docstring_arguments_match_signature(cls):
    rows = dict(re.findall(r"^\s*\| `(\w+)` \| `([^`]*)` \|", cls.__doc__, flags=re.M))
    params = {n: p.default for n, p in inspect.signature(cls.__init__).parameters.items() if n != "self"}
    assert set(rows) == set(params)
    for name, default in params.items():
        assert rows[name] == repr(default).replace("'", '"'), name
    for section in ("Description", "Action Space", "Observation Space", "Rewards", "Starting State", "Episode End"):
        assert f"## {section}" in cls.__doc__
    # The documented observation table is the one generated from OBS_FIELDS, row for row.
    doc_rows = [line.strip() for line in cls.__doc__.splitlines() if re.match(r"\s*\| \d", line)]
    table_rows = [line for line in markdown_table().splitlines() if re.match(r"\| \d", line)]
    assert doc_rows == table_rows
    assert len(table_rows) == len(OBS_FIELDS) + 1  # the fields, then the preview group of preview_steps
    assert table_rows[-2].startswith(f"| {OBS_SIZE - 1} |") and table_rows[-1].startswith(f"| {OBS_SIZE}-")


def test_many_envs_in_one_process_are_independent():
    envs = [gym.make(env_id, sim=sim) for env_id, sim in CASES * 2]
    try:
        starts = [env.reset(seed=i)[0] for i, env in enumerate(envs)]
        # Step only the first env of each pair: its twin (same id, backend and seed) must not move.
        for _ in range(5):
            for env in envs[: len(CASES)]:
                obs, *_ = env.step(np.full(6, 0.5, dtype=np.float32))
        for i, env in enumerate(envs[len(CASES) :]):
            q_twin = env.unwrapped.joint_state()[0]
            np.testing.assert_allclose(q_twin, starts[len(CASES) + i][obs_slice("q")], atol=1e-6)
            q_moved = envs[i].unwrapped.joint_state()[0]
            assert np.abs(q_moved - q_twin).max() > 0.1
    finally:
        for env in envs:
            env.close()
            env.close()  # closing twice is safe


@pytest.mark.parametrize("sim", BACKENDS)
def test_rgb_render_and_video(sim, make, tmp_path):
    env = make("UR3CircleTracking-v0", sim=sim, render_mode="rgb_array", duration=1.0, render_size=(160, 120))
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    # The reference path is drawn in red beads.
    red = (frame[..., 0].astype(int) - frame[..., 2].astype(int)) > 80
    assert red.sum() > 5

    class Turn:  # turns the base: every kept frame differs (a GIF merges identical frames)
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.array([1, 0, 0, 0, 0, 0], dtype=np.float32), state

    path = record_episode(env.unwrapped, Turn(), tmp_path / "episode.gif", seed=0, every=5)
    with Image.open(path) as gif:
        assert gif.n_frames == 1 + 25 // 5
        assert gif.size == (160, 120)


def test_episode_hash_differs_between_backends():
    # Each backend is a different simulator, not another one in disguise.
    digests = []
    for sim in BACKENDS:
        env = gym.make("UR3LineTracking-v0", sim=sim)
        env.reset(seed=0)
        h = hashlib.sha256()
        for _ in range(10):
            obs, *_ = env.step(np.full(6, 0.5, dtype=np.float32))
            h.update(obs.tobytes())
        env.close()
        digests.append(h.hexdigest())
    assert len(set(digests)) == len(BACKENDS)


# ---------------------------------------------------------------------------------------------------- success


class _Zero:
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros((len(obs), 6) if np.ndim(obs) == 2 else 6, dtype=np.float32), state


@pytest.mark.parametrize("spec", ["analytic-ik", "zero", "clik-transpose:gain=1"])
def test_last_step_is_success_is_the_episode_success_that_sb3_and_the_evaluation_read(spec):
    """SB3's success rate (the last step's info["is_success"], as EvalCallback reads it) equals the evaluation's."""
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    from ur3_gym import controllers
    from ur3_gym.policies.rollout import episode_metrics, run_episode

    env_id, kwargs = "UR3CircleTracking-v0", {"sim": "kinematic", "duration": 3.0}
    env = gym.make(env_id, **kwargs)
    policy = _Zero() if spec == "zero" else controllers.make(spec, env)
    expected = [episode_metrics(run_episode(env, policy, seed), env)["success"] for seed in range(3)]
    env.close()
    sb3_env = DummyVecEnv([lambda: gym.make(env_id, **kwargs)])
    sb3_env.seed(0)
    seen = []

    def callback(local, _globals):
        if local["done"]:
            seen.append(bool(local["info"]["is_success"]))

    evaluate_policy(policy, sb3_env, n_eval_episodes=3, callback=callback, warn=False)
    sb3_env.close()
    assert seen == expected
    assert expected == ([True] * 3 if spec == "analytic-ik" else [False] * 3)


def test_on_track_is_per_step_and_is_success_remembers_a_miss():
    env = gym.make("UR3CircleTracking-v0", sim="kinematic")
    env.reset(seed=0)
    on_track, success = [], []
    for _ in range(60):
        _, _, _, _, info = env.step(np.zeros(6))
        on_track.append(info["on_track"])
        success.append(info["is_success"])
    env.close()
    first_miss = on_track.index(False)
    assert all(success[:first_miss]) and not any(success[first_miss:])
    assert np.array_equal(np.array(success), np.cumprod(on_track).astype(bool))


# ---------------------------------------------------------------------------------------------------- preview


@pytest.mark.parametrize("k", [1, 3])
def test_preview_steps_adds_the_next_desired_poses_in_both_envs(k):
    from ur3_gym.env.observation import OBS_SIZE, observation_size

    env = gym.make("UR3CircleTracking-v0", sim="kinematic", randomize=True, preview_steps=k)
    venv = gym.make_vec("UR3CircleTracking-v0", num_envs=2, vectorization_mode="vector_entry_point", sim="kinematic",
                        randomize=True, preview_steps=k)
    assert env.observation_space.shape == (observation_size(k),) == (OBS_SIZE + 7 * k,)
    assert venv.single_observation_space.shape == (OBS_SIZE + 7 * k,)
    obs, _ = env.reset(seed=3)
    vobs, _ = venv.reset(seed=3)
    table = env.unwrapped.table
    n = env.unwrapped.n_steps
    for step in range(n + 1):
        preview = obs[OBS_SIZE:].reshape(k, 7)
        for j in range(k):
            i = min(step + 2 + j, n)  # the poses after the next instant; the last one repeats past the end
            np.testing.assert_allclose(preview[j, :3], table.p[i], atol=1e-6)
            np.testing.assert_allclose(preview[j, 3:], table.Q[i], atol=1e-6)
        np.testing.assert_allclose(vobs[0], obs, atol=1e-6)
        assert env.observation_space.contains(obs)
        if step == n:
            break
        obs, _, terminated, truncated, _ = env.step(np.zeros(6))
        vobs, *_ = venv.step(np.zeros((2, 6)))
        assert not terminated
    # Controllers read the first 39 entries and act the same with or without the preview.
    from ur3_gym import controllers

    ctrl = controllers.make("clik-dls", env)
    np.testing.assert_array_equal(ctrl.predict(obs)[0], ctrl.predict(obs[:OBS_SIZE])[0])
    env.close()
    venv.close()


@pytest.mark.parametrize("bad", [-1, 51, 1.5, True, "2"])
def test_preview_steps_is_checked(bad):
    with pytest.raises((TypeError, ValueError), match="preview_steps"):
        gym.make("UR3CircleTracking-v0", sim="kinematic", preview_steps=bad)
