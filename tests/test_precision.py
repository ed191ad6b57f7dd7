"""The precision training settings: each transform against a hand computation, schedules, config keys, the saved
PolicyIO and ``preview_steps`` end to end through train.py and evaluate.py (real SB3, real envs)."""

import dataclasses
import json
import math

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

import ur3_gym  # noqa: F401
from ur3_gym import controllers
from ur3_gym import kinematics as kin
from ur3_gym.env.observation import OBS_SIZE, obs_slice, observation_size, training_scale
from ur3_gym.evaluation import EvaluationConfig, evaluate, make_policy, parse_policy_spec, run_episode
from ur3_gym.policies.algorithms import saved_attribute
from ur3_gym.policies.inference import DeterministicActor
from ur3_gym.policies.io import (
    INTEGRAL_SCALE,
    INTEGRAL_TIME_CONSTANT,
    IO_ATTRIBUTE,
    ErrorIntegral,
    PolicyIO,
    RewardSpec,
    TrainedPolicy,
    action_rate_penalty,
    feature_vector,
    heading_frame,
    precision_reward,
    rotate_quaternions_z,
    rotate_vectors_z,
)
from ur3_gym.policies.residual import ResidualSpec, combine, gate_factors
from ur3_gym.policies.specs import policy_env_kwargs
from ur3_gym.robots import UR3_SPEC
from ur3_gym.training import DEFAULT_CONFIG, TrainConfig, load_config, main, train
from ur3_gym.training.callbacks import LogStdCap
from ur3_gym.training.config import apply_overrides, parse_overrides, read_config
from ur3_gym.training.features import TrackingFeatures
from ur3_gym.training.schedules import LinearSchedule, parse_schedule
from ur3_gym.training.vec import (
    ActionScaleVecEnv,
    FeatureVecEnv,
    TrainingRewardVecEnv,
    TrainingWrappers,
    make_training_vec_env,
)

ENV = "UR3CircleTracking-v0"
SHORT = {"sim": "kinematic", "duration": 2.0}  # 50 steps an episode
TINY = {
    "default": {
        "ppo": {
            "n_steps": 32,
            "batch_size": 64,
            "n_epochs": 1,
            "n_envs": 4,
            "eval_freq": 128,
            "checkpoint_freq": 128,
            "validation_size": 4,
            "policy_kwargs": {"net_arch": [16, 16]},
        }
    }
}
SIGMAS = (0.01, 0.001, 0.0001)


@pytest.fixture
def tiny_config(tmp_path):
    path = tmp_path / "hp.yaml"
    path.write_text(yaml.safe_dump(TINY))
    return path


def _observations(n=30, preview_steps=0, seed=3):
    """Real observations of a random circle tracked by the adaptive DLS (start noise: non-zero errors)."""
    env = gym.make(ENV, sim="kinematic", randomize=True, init_noise=0.05, preview_steps=preview_steps)
    ctrl = controllers.make("clik-adaptive-dls", env)
    obs, _ = env.reset(seed=seed)
    rows = []
    for _ in range(n):
        rows.append(obs)
        obs, *_ = env.step(ctrl.predict(obs)[0])
    env.close()
    return np.stack(rows).astype(np.float64)


class _RawObservations(VecEnvWrapper):
    """Records the observations and infos that pass through it (to check the wrappers above it by hand)."""

    def __init__(self, venv):
        super().__init__(venv)
        self.obs, self.infos, self.actions = [], [], []

    def reset(self):
        obs = self.venv.reset()
        self.obs.append(np.array(obs, dtype=np.float64))
        return obs

    def step_async(self, actions):
        self.actions.append(np.array(actions))
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.obs.append(np.array(obs, dtype=np.float64))
        self.infos.append([dict(i) for i in infos])
        return obs, rewards, dones, infos


# ------------------------------------------------------------------------------------------------ training reward
def test_precision_reward_at_known_errors():
    got = precision_reward([0.0, 0.001, 0.01, 0.1], SIGMAS)
    by_hand = [
        3.0,
        (1 - math.tanh(0.1)) + (1 - math.tanh(1.0)) + (1 - math.tanh(10.0)),  # 1 mm: 0.9003 + 0.2384 + 4e-9
        (1 - math.tanh(1.0)) + (1 - math.tanh(10.0)) + (1 - math.tanh(100.0)),
        (1 - math.tanh(10.0)) + 2 * (1 - math.tanh(100.0)),
    ]
    np.testing.assert_allclose(got, by_hand, rtol=1e-12)
    assert got[1] == pytest.approx(1.1387378535, abs=1e-9)
    # Each tenfold smaller error earns about one more unit: the reward resolves the last millimetre.
    assert np.all(np.diff(got) < 0)
    assert precision_reward([-0.001], SIGMAS)[0] == pytest.approx(got[1])  # |e|


def test_action_rate_penalty_by_hand():
    a = np.array([[0.5, 0.0, 0.0, 0.0, 0.0, -0.2], [0.1] * 6])
    prev = np.array([[0.2, 0.0, 0.0, 0.0, 0.0, 0.2], [0.0] * 6])
    np.testing.assert_allclose(action_rate_penalty(a, prev, [True, True]), [0.3**2 + 0.4**2, 6 * 0.01])
    np.testing.assert_allclose(action_rate_penalty(a, prev, [False, True]), [0.0, 0.06])  # an episode's first step


def test_training_reward_wrapper_adds_the_terms_to_the_env_reward():
    spec = RewardSpec(SIGMAS, tanh_weight=0.5, action_rate=2.0)
    # As make_training_vec_env builds it: the env's reward scaled inside, the terms added at the same scale.
    ten = TrainingWrappers(reward_scale=10.0)
    scaled = TrainingRewardVecEnv(make_training_vec_env(ENV, 3, 7, SHORT, vec="native", wrappers=ten), spec,
                                  reward_scale=10.0)  # fmt: skip
    venv = make_training_vec_env(ENV, 3, 7, SHORT, vec="native", wrappers=ten)  # the same envs, plain
    reference = TrainingRewardVecEnv(venv, RewardSpec(), reward_scale=10.0)  # no term: only the scaled env reward
    scaled.reset(), reference.reset()
    rng = np.random.default_rng(0)
    previous, has_previous, ended = np.zeros((3, 6)), np.zeros(3, dtype=bool), 0
    for _ in range(60):  # past an episode end of every env (staggered starts, 50 steps an episode)
        action = rng.uniform(-0.05, 0.05, (3, 6)).astype(np.float32)
        _, r, dones, infos = scaled.step(action)
        _, r_env, _, _ = reference.step(action)
        errors = np.array([i["position_error"] for i in infos])
        rate = np.where(has_previous, np.sum((action - previous) ** 2, axis=1), 0.0)
        expected = r_env + 10.0 * (0.5 * precision_reward(errors, SIGMAS) - 2.0 * rate)
        np.testing.assert_allclose(r, expected, rtol=1e-5, atol=1e-5)
        for i in np.flatnonzero(dones):  # Monitor-style statistics keep the env's own return
            assert infos[i]["episode"]["r"] < 0
            ended += 1
        previous, has_previous = action.astype(np.float64), ~dones
    assert ended >= 3
    scaled.close(), reference.close()


def test_residual_size_penalty_is_on_the_scaled_residual():
    spec = RewardSpec(residual_size=3.0)
    plain = make_training_vec_env(ENV, 2, 1, SHORT, vec="native")
    wrapped = TrainingRewardVecEnv(make_training_vec_env(ENV, 2, 1, SHORT, vec="native"), spec, 1.0, agent_gain=0.1)
    plain.reset(), wrapped.reset()
    action = np.full((2, 6), 0.5, dtype=np.float32)
    _, r_plain, _, _ = plain.step(action)
    _, r, _, _ = wrapped.step(action)
    np.testing.assert_allclose(r, r_plain - 3.0 * 6 * 0.05**2, rtol=1e-6)


# ------------------------------------------------------------------------------------------------ features
def test_rotations_about_z_by_hand():
    np.testing.assert_allclose(rotate_vectors_z(np.array([[1.0, 0.0, 0.5]]), np.array([-np.pi / 2])),
                               [[0.0, -1.0, 0.5]], atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(rotate_vectors_z(np.array([[1.0, 2.0, 3.0]]), np.array([np.pi])), [[-1, -2, 3]],
                               atol=1e-12)  # fmt: skip
    rng = np.random.default_rng(1)
    Q = rng.normal(size=(5, 4))
    Q = Q / np.linalg.norm(Q, axis=1, keepdims=True)
    R = kin.rotations.rotation_from_quaternion(Q)
    angle = rng.uniform(-np.pi, np.pi, 5)
    c, s = np.cos(angle), np.sin(angle)
    Rz = np.zeros((5, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    expected = kin.rotations.quaternion_from_rotation(Rz @ R)  # w >= 0
    got = rotate_quaternions_z(kin.rotations.quaternion_from_rotation(R), angle)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    assert np.all(got[:, 0] >= 0)


def test_heading_frame_turns_every_cartesian_field_by_minus_q1():
    obs = _observations(5, preview_steps=2)
    out = heading_frame(obs)
    q1 = obs[:, obs_slice("q")][:, 0]
    c, s = np.cos(q1), np.sin(q1)
    for name in ("position", "desired_position", "desired_linear_velocity", "desired_angular_velocity",
                 "position_error", "orientation_error"):  # fmt: skip
        v = obs[:, obs_slice(name)]
        by_hand = np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)  # Rz(-q1) v
        np.testing.assert_allclose(out[:, obs_slice(name)], by_hand, atol=1e-12, err_msg=name)
    for name in ("q", "qd", "phase"):
        np.testing.assert_array_equal(out[:, obs_slice(name)], obs[:, obs_slice(name)])
    preview = obs[:, OBS_SIZE:].reshape(5, 2, 7)
    turned = out[:, OBS_SIZE:].reshape(5, 2, 7)
    p = preview[..., :3]
    np.testing.assert_allclose(turned[..., 0], c[:, None] * p[..., 0] + s[:, None] * p[..., 1], atol=1e-12)
    R = kin.rotations.rotation_from_quaternion(obs[:, obs_slice("desired_quaternion")])
    Rz = np.zeros((5, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, s, -s, c, 1.0  # Rz(-q1)
    np.testing.assert_allclose(out[:, obs_slice("desired_quaternion")],
                               kin.rotations.quaternion_from_rotation(Rz @ R), atol=1e-6)  # fmt: skip


def test_heading_features_are_the_same_at_every_heading():
    """The arm and its whole task turned about the base z axis by delta: the features (but q1) do not change."""
    obs = _observations(4)
    delta = 0.7
    turned = obs.copy()
    turned[:, obs_slice("q").start] += delta
    for name in ("position", "desired_position", "desired_linear_velocity", "desired_angular_velocity",
                 "position_error", "orientation_error"):  # fmt: skip
        turned[:, obs_slice(name)] = rotate_vectors_z(obs[:, obs_slice(name)], np.full(4, delta))
    for name in ("quaternion", "desired_quaternion"):
        turned[:, obs_slice(name)] = rotate_quaternions_z(obs[:, obs_slice(name)], np.full(4, delta))
    io = PolicyIO(features=("heading",))
    a, b = feature_vector(obs, io), feature_vector(turned, io)
    keep = np.ones(a.shape[1], dtype=bool)
    keep[obs_slice("q").start] = False
    np.testing.assert_allclose(a[:, keep], b[:, keep], atol=1e-5)
    assert not np.allclose(feature_vector(obs, PolicyIO())[:, keep], feature_vector(turned, PolicyIO())[:, keep])


def test_sincos_and_scaling_by_hand():
    obs = _observations(3, preview_steps=1)
    io = PolicyIO(preview_steps=1, features=("sincos",))
    f = feature_vector(obs, io)
    n = observation_size(1)
    assert f.shape == (3, n + 12) == (3, io.feature_size)
    np.testing.assert_allclose(f[:, :n], obs / training_scale(1), rtol=1e-6)
    q = obs[:, obs_slice("q")]
    np.testing.assert_allclose(f[:, n : n + 6], np.sin(q), atol=1e-7)
    np.testing.assert_allclose(f[:, n + 6 : n + 12], np.cos(q), atol=1e-7)
    with pytest.raises(ValueError, match="preview_steps=1"):
        feature_vector(obs[:, :OBS_SIZE], io)


def test_error_integral_over_a_few_steps_by_hand():
    obs = _observations(4)
    dt, lam = 0.04, math.exp(-0.04 / INTEGRAL_TIME_CONSTANT)
    e = np.concatenate([obs[:, obs_slice("position_error")], obs[:, obs_slice("orientation_error")]], axis=1)
    integral = ErrorIntegral(dt)
    integral.start(obs[:1])
    for k in range(1, 4):
        integral.advance(obs[k : k + 1])
    by_hand = dt * (lam**3 * e[0] + lam**2 * e[1] + lam * e[2] + e[3])
    np.testing.assert_allclose(integral.value[0], by_hand, rtol=1e-12)
    assert np.abs(by_hand).max() > 1e-5  # the errors are not zero: the check has teeth
    f = feature_vector(obs[3:4], PolicyIO(features=("error_integral",)), integral.value)
    np.testing.assert_allclose(f[0, -6:], by_hand / INTEGRAL_SCALE, rtol=1e-5)
    # Under heading the integral (kept in the base frame) is turned with the rest.
    g = feature_vector(obs[3:4], PolicyIO(features=("heading", "error_integral")), integral.value)
    q1 = obs[3, obs_slice("q")][0]
    np.testing.assert_allclose(g[0, -6:-3], rotate_vectors_z(by_hand[None, :3], np.array([-q1]))[0] / INTEGRAL_SCALE,
                               rtol=1e-5)  # fmt: skip


def test_feature_vec_env_restarts_the_integral_and_matches_the_evaluation_policy():
    """The training wrapper's features equal TrainedPolicy's on the same raw observations, episode ends included."""
    io = PolicyIO(features=("heading", "sincos", "error_integral"), control_period=0.04)
    raw = _RawObservations(make_training_vec_env(ENV, 2, 5, SHORT, vec="native"))
    venv = FeatureVecEnv(raw, io)
    assert venv.observation_space.shape == (OBS_SIZE + 18,)
    feats = [venv.reset()]
    rng = np.random.default_rng(0)
    dones_seen = []
    for _ in range(55):
        f, _, dones, infos = venv.step(rng.uniform(-0.02, 0.02, (2, 6)).astype(np.float32))
        feats.append(f)
        dones_seen.append(dones.copy())
        for i in np.flatnonzero(dones):
            assert infos[i]["terminal_observation"].shape == (OBS_SIZE + 18,)
    assert np.any(dones_seen)
    # The same raw observations through the evaluation's policy wrapper (episode_start where an episode began).
    policy = TrainedPolicy(None, io)
    starts = [np.ones(2, dtype=bool)] + dones_seen
    for k, (obs, start) in enumerate(zip(raw.obs, starts, strict=True)):
        np.testing.assert_allclose(policy.features(obs, start), feats[k], rtol=1e-5, atol=1e-6)
    # A new episode's integral starts at dt * e_0.
    k, i = next((k, i) for k, d in enumerate(dones_seen) for i in np.flatnonzero(d))
    obs = raw.obs[k + 1][i]
    e0 = np.concatenate([obs[obs_slice("position_error")], obs[obs_slice("orientation_error")]])
    assert venv.inputs.integral is not None
    q1 = obs[obs_slice("q")][0]
    turned = np.concatenate([rotate_vectors_z(e0[None, :3], np.array([-q1]))[0],
                             rotate_vectors_z(e0[None, 3:], np.array([-q1]))[0]])  # fmt: skip
    np.testing.assert_allclose(feats[k + 1][i, -6:], 0.04 * turned / INTEGRAL_SCALE, rtol=1e-4, atol=1e-6)
    venv.close()


def test_action_scale_wrapper_sends_the_scaled_action():
    scale = [0.5, 0.1, 1.0, 0.2, 0.02, 0.3]
    raw = _RawObservations(make_training_vec_env(ENV, 2, 0, SHORT, vec="native"))
    venv = ActionScaleVecEnv(raw, scale)
    venv.reset()
    venv.step(np.array([[1.0, -1.0, 0.5, 2.0, -3.0, 0.0]] * 2, dtype=np.float32))
    np.testing.assert_allclose(raw.actions[0][0], [0.5, -0.1, 0.5, 0.2, -0.02, 0.0], rtol=1e-6)
    with pytest.raises(ValueError, match="action_scale"):
        PolicyIO(action_scale=[0.5] * 5)
    with pytest.raises(ValueError, match="action_scale"):
        PolicyIO(action_scale=1.5)


def test_tracking_features_take_the_preview_rows():
    space = gym.spaces.Box(-1, 1, (observation_size(3),))
    extractor = TrackingFeatures(space)
    assert extractor.features_dim == OBS_SIZE + 21
    np.testing.assert_allclose(extractor.scale.numpy(), 1 / training_scale(3), rtol=1e-6)
    with pytest.raises(ValueError, match="39 \\+ 7 k"):
        TrackingFeatures(gym.spaces.Box(-1, 1, (40,)))


# ------------------------------------------------------------------------------------------------ residual gate
def test_residual_gate_by_hand():
    spec = ResidualSpec("clik-adaptive-dls", 0.1, gate=0.05, gate_floor=0.2)
    obs = np.zeros((3, OBS_SIZE))
    q = np.array([[0.0, -1.2, 1.0, -1.4, 0.0, 0.3],  # q5 = 0: wrist singular
                  [0.3, -1.0, 1.5, -1.9, -1.6, 0.2],  # far from every singularity
                  [0.3, -1.0, 1.5, -1.9, -0.03, 0.2]])  # near the wrist singularity  # fmt: skip
    obs[:, obs_slice("q")] = q
    sigma = np.linalg.svd(kin.jacobian(q, UR3_SPEC.dh), compute_uv=False)[:, -1]
    by_hand = 0.2 + 0.8 * np.maximum(0.0, 1 - (sigma / 0.05) ** 2)
    g = gate_factors(spec, UR3_SPEC, obs)
    np.testing.assert_allclose(g, by_hand, rtol=1e-6)
    assert g[0] == pytest.approx(1.0, abs=1e-6) and g[1] == pytest.approx(0.2) and 0.2 < g[2] < 1.0
    base = np.zeros((3, 6), dtype=np.float32)
    np.testing.assert_allclose(combine(base, np.ones((3, 6)), 0.1, g), 0.1 * by_hand[:, None] * np.ones((3, 6)),
                               rtol=1e-6)  # fmt: skip
    assert gate_factors(ResidualSpec("clik-adaptive-dls", 0.1), UR3_SPEC, obs) is None
    # Saved and read back with the model; the old two-key dict still loads.
    assert ResidualSpec.from_dict(spec.as_dict()) == spec
    assert ResidualSpec.from_dict({"base": "clik-pinv", "scale": 0.1}).gate is None
    with pytest.raises(ValueError, match="residual_gate"):
        ResidualSpec("clik-pinv", 0.1, gate=-1.0)


# ------------------------------------------------------------------------------------------------ schedules, config
def test_lin_schedule_parsed():
    schedule = parse_schedule("lin_6e-4")
    assert schedule(1.0) == pytest.approx(6e-4) and schedule(0.5) == pytest.approx(3e-4) and schedule(0.0) == 0.0
    assert parse_schedule("lin_0.2") == LinearSchedule(0.2) and repr(schedule) == "lin_0.0006"
    for bad in ("lin_", "lin_fast", "6e-4", "lin_-1", "lin_0"):
        with pytest.raises(ValueError):
            parse_schedule(bad)


def test_config_takes_schedules_and_the_new_run_keys(tiny_config):
    hp = load_config(tiny_config, ENV, "ppo")
    items = ["learning_rate=lin_6e-4", "clip_range=lin_0.2", "target_kl=0.02", "policy_kwargs.log_std_init=-4",
             "features=[sincos]", "training_reward.tanh_sigmas=[0.01]", "selection=hard_mean"]  # fmt: skip
    ok = apply_overrides(hp, parse_overrides(items), "ppo")
    assert ok["learning_rate"] == "lin_6e-4" and ok["policy_kwargs"] == {"net_arch": [16, 16], "log_std_init": -4}
    assert ok["training_reward"] == {"tanh_sigmas": [0.01]}
    for bad, match in [("learning_rate=lin_fast", "lin_<number>"), ("n_epochs=lin_3", "int"),
                       ("features=[heading,heading]", "twice"), ("selection=best", "median"),
                       ("training_reward.tanh_sigmas=[-1]", "tanh_sigmas"), ("preview_steps=-1", "non-negative"),
                       ("log_std_maxx=-3", "log_std_max"), ("policy_kwargs.log_std_init=lin_1", "float")]:  # fmt: skip
        with pytest.raises(ValueError, match=match):
            apply_overrides(hp, parse_overrides([bad]), "ppo")
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_overrides(["learning_rate"])


def test_selection_reads_the_named_validation_suite_and_never_a_test_suite(tiny_config, tmp_path):
    # validation_suite=near-singular-validation: every reference model selection scores passes within the
    # near-singular band of the wrist singularity (the circle's), which the plain validation suite's rarely do.
    from ur3_gym.suites import NEAR_SINGULAR_DEG
    from ur3_gym.training.callbacks import ValidationSuiteEval

    env = gym.make(ENV, **SHORT)
    near = ValidationSuiteEval(env, tmp_path, 10, 4, suite_name="near-singular-validation")
    assert len(near.suite) == 4
    assert all(NEAR_SINGULAR_DEG[0] <= t.wrist_deg <= NEAR_SINGULAR_DEG[1] and t.feasible for t in near.suite.tags)
    with pytest.raises(ValueError, match="near-singular-validation"):
        ValidationSuiteEval(env, tmp_path, 10, 4, suite_name="near-singular-test")
    env.close()
    hp = load_config(tiny_config, ENV, "ppo")
    assert apply_overrides(hp, parse_overrides(["validation_suite=near-singular-validation"]), "ppo")[
        "validation_suite"] == "near-singular-validation"  # fmt: skip
    for bad in ("test", "near-singular-test"):
        with pytest.raises(ValueError, match="near-singular-validation"):
            apply_overrides(hp, parse_overrides([f"validation_suite={bad}"]), "ppo")


@pytest.mark.parametrize("path", [DEFAULT_CONFIG, "baselines/leaderboard.yaml"])
def test_shipped_configs_have_the_precision_variants(path):
    read_config(path)
    line = load_config(path, "UR3LineTracking-v0", "ppo", "native", "precision")
    residual = load_config(path, "UR3LineTracking-v0", "ppo", "native", "precision-residual")
    assert line["learning_rate"] == "lin_6e-4" and line["eval_freq"] == 100_000 and line["features"] == ["heading"]
    assert line["target_kl"] == 0.05 and line["training_reward"]["tanh_sigmas"] == [0.01, 0.001, 0.0001]
    assert "action_scale" not in line and not line.get("normalize_reward")  # measured not to help (the ablation)
    assert residual["selection"] == "mean" and residual["training_reward"]["residual_size"] > 0
    assert residual["residual_log_std_init"] < line.get("policy_kwargs", {}).get("log_std_init", -2.0)
    assert residual["features"] == ["heading"] and residual["learning_rate"] == "lin_2e-4"
    assert load_config(path, "UR3LineTracking-v0", "ppo", "native")["policy_kwargs"]["log_std_init"] == -2.0
    with pytest.raises(ValueError, match="no variant 'precison'.*precision"):
        load_config(path, "UR3LineTracking-v0", "ppo", "native", "precison")


def test_trained_model_gets_the_schedule_and_its_cap(tiny_config, tmp_path):
    seen, rates = [], []

    class Watch(BaseCallback):
        def _on_step(self):
            seen.append(float(self.model.policy.log_std.detach().max()))
            return True

        def _on_rollout_start(self):
            rates.append(self.model.policy.optimizer.param_groups[0]["lr"])

    venv = make_training_vec_env(ENV, 2, 0, SHORT, vec="native")
    from ur3_gym.training.run import _make_model

    hp = {**load_config(tiny_config, ENV, "ppo"), "learning_rate": "lin_1e-3", "policy_kwargs": {"log_std_init": 0.0}}
    model = _make_model("ppo", hp, venv, 0, tmp_path, None)
    assert isinstance(model.learning_rate, LinearSchedule) and model.lr_schedule(1.0) == pytest.approx(1e-3)
    model.learn(128, callback=[LogStdCap(-1.5), Watch()])
    assert max(seen) <= -1.5 + 1e-6  # every rollout step ran with std <= exp(-1.5)
    # 64 steps a rollout of 128: the first update at progress remaining 0.5, the last at 0.
    assert rates[1] == pytest.approx(5e-4) and model.policy.optimizer.param_groups[0]["lr"] == 0.0
    venv.close()


def test_log_std_cap_moves_with_the_progress(tiny_config, tmp_path):
    cap = LogStdCap([-2.0, -4.0])
    assert (cap.cap(1.0), cap.cap(0.5), cap.cap(0.0)) == (-2.0, -3.0, -4.0)
    starts = []

    class Watch(BaseCallback):
        def _on_rollout_start(self):
            starts.append(float(self.model.policy.log_std.detach().max()))

        def _on_step(self):
            return True

    venv = make_training_vec_env(ENV, 2, 0, SHORT, vec="native")
    from ur3_gym.training.run import _make_model

    hp = {**load_config(tiny_config, ENV, "ppo"), "policy_kwargs": {"log_std_init": 0.0}}
    model = _make_model("ppo", hp, venv, 0, tmp_path, None)
    model.learn(192, callback=[LogStdCap([-1.0, -3.0]), Watch()])  # 3 rollouts of 64: progress 1, 2/3, 1/3
    np.testing.assert_allclose(starts, [-1.0, -1.0 - 2 / 3, -1.0 - 4 / 3], atol=1e-5)  # the std never grew past it
    venv.close()
    with pytest.raises(ValueError, match="start, end"):
        apply_overrides(load_config(tiny_config, ENV, "ppo"), {"log_std_max": [-2.0, -3.0, -4.0]}, "ppo")


# ------------------------------------------------------------------------------------------------ end to end
def test_preview_and_features_end_to_end_through_train_and_evaluate(tiny_config, tmp_path):
    """train.py --hp preview_steps, features, action scale, precision reward, return normalisation, mean
    selection; evaluate.py scores the model with no flag beside a controller and a model of other options."""
    run = tmp_path / "run"
    scale = "[0.5,0.5,0.5,0.5,0.1,0.3]"
    argv = ["--env", ENV, "--sim", "kinematic", "--env-kwargs", "randomize=true", "duration=2",
            "--config", str(tiny_config), "--timesteps", "256", "--out", str(run), "--no-progress",
            "--hp", "preview_steps=2", "features=[heading,sincos,error_integral]", f"action_scale={scale}",
            "normalize_reward=true", "training_reward={tanh_sigmas: [0.01, 0.001, 0.0001], action_rate: 1.0}",
            "learning_rate=lin_6e-4", "log_std_max=-3", "selection=mean"]  # fmt: skip
    assert main(argv) == 0
    resolved = yaml.safe_load((run / "config.yaml").read_text())
    assert resolved["env_kwargs"]["preview_steps"] == 2 and resolved["overrides"]["preview_steps"] == 2
    saved = saved_attribute(run / "best_model.zip", IO_ATTRIBUTE)
    assert saved["preview_steps"] == 2 and saved["features"] == ["heading", "sincos", "error_integral"]
    assert saved["action_scale"] == [0.5, 0.5, 0.5, 0.5, 0.1, 0.3]
    assert (run / "vecnormalize.pkl").is_file()
    header, *rows = (run / "eval" / "curve.csv").read_text().splitlines()
    cols = header.split(",")
    assert all(r.split(",")[cols.index("score")] == r.split(",")[cols.index("mean_rms_position_error_m")]
               for r in rows)  # fmt: skip
    # A plain model (no preview) beside it and a controller, one evaluation, the same references.
    plain = tmp_path / "plain"
    train(TrainConfig("ppo", ENV, plain, timesteps=128, env_kwargs={**SHORT, "randomize": True}, config=tiny_config,
                      progress_bar=False))  # fmt: skip
    assert policy_env_kwargs(parse_policy_spec(f"ppo:{run / 'best_model.zip'}")) == {"preview_steps": 2}
    assert policy_env_kwargs(parse_policy_spec(f"ppo:{plain / 'best_model.zip'}")) == {"preview_steps": 0}
    out = tmp_path / "eval"
    from ur3_gym.evaluation.cli import main as evaluate_main

    specs = [f"ppo:{run / 'best_model.zip'}", "clik-adaptive-dls", f"ppo:{plain / 'best_model.zip'}"]
    assert evaluate_main(["--env", ENV, "--sim", "kinematic", "--env-kwargs", "duration=2", "--suite", "validation",
                          "--suite-size", "3", "--no-plots", "--out", str(out),
                          *[a for s in specs for a in ("--policy", s)]]) == 0  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    kwargs = {r["policy"]: r["env_kwargs"]["preview_steps"] for r in summary["records"]}
    assert kwargs == {specs[0]: 2, specs[1]: 0, specs[2]: 0}
    assert "runs with preview_steps=2" in (out / "results.md").read_text()
    # The controller's episodes are those of an evaluation of it alone: the same references and seeds.
    alone = evaluate(EvaluationConfig([ENV], ["clik-adaptive-dls"], sims=("kinematic",), env_kwargs={"duration": 2.0},
                                      suites=("validation",), suite_size=3, out=None, progress=False))  # fmt: skip
    dls = next(r for r in summary["records"] if r["policy"] == "clik-adaptive-dls")
    median = dls["statistics"]["rms_position_error_m"]["median"]
    assert median == alone[0]["statistics"]["rms_position_error_m"]["median"]
    # The suite ran batched, each model in the batch of its own options: the per-episode path's records.
    serial = evaluate(EvaluationConfig([ENV], specs, sims=("kinematic",), env_kwargs={"duration": 2.0},
                                       suites=("validation",), suite_size=3, out=None, progress=False,
                                       batch=False))  # fmt: skip
    for got, ref in zip(summary["records"], serial, strict=True):
        assert got["policy"] == ref["policy"]
        assert got["statistics"].keys() == ref["statistics"].keys()
        for key, stats in got["statistics"].items():
            if not isinstance(stats, dict):  # a count
                assert stats == ref["statistics"][key], key
                continue
            for stat in stats.keys() & {"median", "iqm", "mean", "rate"}:
                assert stats[stat] == pytest.approx(ref["statistics"][key][stat], rel=1e-4), (key, stat)


def test_make_policy_refuses_an_env_without_the_model_preview(tiny_config, tmp_path):
    run = tmp_path / "run"
    train(TrainConfig("ppo", ENV, run, timesteps=128, env_kwargs=SHORT, config=tiny_config, progress_bar=False,
                      overrides={"preview_steps": 1}))  # fmt: skip
    spec = parse_policy_spec(f"ppo:{run / 'final_model.zip'}")
    with pytest.raises(ValueError, match="preview_steps=1"):
        make_policy(spec, gym.make(ENV, sim="kinematic"))
    env = gym.make(ENV, sim="kinematic", preview_steps=1)
    policy = make_policy(spec, env)
    assert isinstance(policy, DeterministicActor) and isinstance(policy.model, PPO)  # no features, no action scale
    assert run_episode(env, policy, seed=0).position_error.size > 1


def test_trained_policy_applies_the_action_scale_to_the_model(tiny_config, tmp_path):
    run = tmp_path / "run"
    train(TrainConfig("ppo", ENV, run, timesteps=128, env_kwargs=SHORT, config=tiny_config, progress_bar=False,
                      overrides={"action_scale": [0.5, 0.1, 1.0, 0.2, 0.02, 0.3], "features": ["sincos"]}))  # fmt: skip
    env = gym.make(ENV, sim="kinematic")
    policy = make_policy(parse_policy_spec(f"ppo:{run / 'final_model.zip'}"), env)
    assert isinstance(policy, TrainedPolicy)
    obs = _observations(4)
    model = PPO.load(run / "final_model.zip")
    raw, _ = model.predict(feature_vector(obs, policy.io), deterministic=True)
    got, _ = policy.predict(obs, episode_start=np.ones(4, dtype=bool))
    # tolerance: one model, same inputs, same kernels
    np.testing.assert_allclose(got, np.array([0.5, 0.1, 1.0, 0.2, 0.02, 0.3]) * np.clip(raw, -1, 1), rtol=1e-6)


def test_resume_refuses_other_features_and_keeps_the_return_statistics(tiny_config, tmp_path):
    run = tmp_path / "run"
    kwargs = {"env_kwargs": SHORT, "config": tiny_config, "progress_bar": False}
    train(TrainConfig("ppo", ENV, run, timesteps=128, overrides={"features": ["sincos"], "normalize_reward": True},
                      **kwargs))  # fmt: skip
    with pytest.raises(ValueError, match="features"):
        train(TrainConfig("ppo", ENV, run, timesteps=128, resume=run, overrides={"normalize_reward": True}, **kwargs))
    train(TrainConfig("ppo", ENV, run, timesteps=128, resume=run,
                      overrides={"features": ["sincos"], "normalize_reward": True}, **kwargs))  # fmt: skip
    assert json.loads((run / "status.json").read_text())["timesteps"] >= 256
    assert list((run / "checkpoints").glob("ppo_vecnormalize_*_steps.pkl"))


def test_preview_steps_given_twice_must_agree(tiny_config, tmp_path):
    with pytest.raises(ValueError, match="preview_steps: the config says 2"):
        train(TrainConfig("ppo", ENV, tmp_path / "r", timesteps=64, env_kwargs={**SHORT, "preview_steps": 1},
                          config=tiny_config, progress_bar=False, overrides={"preview_steps": 2}))  # fmt: skip
    assert not (tmp_path / "r").exists()
    with pytest.raises(ValueError, match="log_std_max"):
        train(TrainConfig("sac", ENV, tmp_path / "s", timesteps=64, env_kwargs=SHORT, progress_bar=False,
                          overrides={"log_std_max": -3.0}))  # fmt: skip


def test_sweep_grid_takes_a_variant(tmp_path):
    from ur3_gym.training.sweep import SweepGrid, grid

    axes = SweepGrid(["ppo"], ["UR3LineTracking-v0"], ["kinematic"], ["none"], [0])
    trials = grid(dataclasses.replace(axes, variant="precision"), tmp_path)
    assert trials[0].variant == "precision" and trials[0].name == "ppo_UR3LineTracking-v0_kinematic_pure_vprecision_s0"
    assert grid(axes, tmp_path)[0].name.endswith("_pure_s0")
    with pytest.raises(ValueError, match="no variant 'fast'"):
        grid(dataclasses.replace(axes, variant="fast"), tmp_path)


def test_ablation_steps_add_one_change_each():
    from ur3_gym.leaderboard import ablation

    line = [ablation.step_overrides(i, "UR3LineTracking-v0", 50_000) for i in range(len(ablation.STEPS))]
    for before, after in zip(line, line[1:], strict=False):
        assert set(before) <= set(after)  # nothing is taken away
        changed = {k for k in after if k not in before or after[k] != before[k]}
        assert changed and (changed <= {"features"} or not changed & set(before))  # a new key, or one feature more
        assert set(before.get("features", [])) <= set(after.get("features", []))
    scaled = next(i for i, (_, _, o) in enumerate(ablation.STEPS) if "action_scale" in o)
    assert line[scaled]["action_scale"] == ablation.ACTION_SCALE["UR3LineTracking-v0"]
    assert ablation.step_overrides(scaled, "UR3FigureEightTracking-v0", 50_000)["action_scale"] is None
    assert "action_scale" not in line[scaled - 1]
    hp = load_config("baselines/leaderboard.yaml", "UR3LineTracking-v0", "ppo", "native")
    apply_overrides(hp, line[-1], "ppo", where="ablation")  # every step is a valid config
    # The rendering of a stored result (two evaluations of one run) names the first 1 mm crossing.
    results = {"timesteps": 100, "eval_every": 50, "seeds": [0], "steps": [{"name": "baseline", "adds": "-"}],
               "reference": "random",
               "runs": [{"env_id": "UR3LineTracking-v0", "step": 0, "name": "baseline", "seed": 0, "curve": [
                   {"timesteps": 0, "wall_s": 1.0, "median_rms_m": 0.1, "mean_rms_m": 0.2},
                   {"timesteps": 50, "wall_s": 9.0, "median_rms_m": 0.0008, "mean_rms_m": 0.002}]}]}  # fmt: skip
    text = "\n".join(ablation.render(results))
    assert "| baseline | 0.80 | 50 | 0.80 | 2.00 | 9 | 9 |" in text
    with pytest.raises(ValueError, match=r"steps: 10 is no step index \(0..9\)"):
        ablation.AblationConfig("leaderboard.yaml", "runs", steps=(10,))
    with pytest.raises(ValueError, match="ladder: 'cumulative'"):
        ablation.AblationConfig("leaderboard.yaml", "runs", ladder="cumulative")


def test_the_ablation_command_line_renders_a_stored_result(tmp_path, capsys):
    import importlib.util
    import pathlib

    spec = importlib.util.spec_from_file_location(
        "ablation_cli", pathlib.Path(__file__).resolve().parent.parent / "baselines" / "ablation.py"
    )
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    with pytest.raises(SystemExit) as exit_info:  # checked before any training
        cli.main(["--steps", "0", "12", "--runs", str(tmp_path / "runs")])
    assert exit_info.value.code == 2 and "--steps: 12 is no step index (0..9)" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()
    curve = [{"timesteps": 0, "wall_s": 1.0, "median_rms_m": 0.1, "mean_rms_m": 0.2}]
    results = {"timesteps": 100, "eval_every": 50, "seeds": [0], "steps": [{"name": "baseline", "adds": "-"}],
               "reference": "fixed", "runs": [{"env_id": "UR3LineTracking-v0", "step": 0, "name": "baseline",
                                               "seed": 0, "curve": curve}]}  # fmt: skip
    (tmp_path / "ablation_fixed_x.json").write_text(json.dumps(results))
    assert cli.main(["--render", "--reference", "fixed", "--name", "x", "--out", str(tmp_path)]) == 0
    stored = json.loads((tmp_path / "ablation_fixed_x.json").read_text())
    assert stored["stem"] == "ablation_fixed_x" and stored["summary"][0]["best_median_mm"] == [100.0]
    assert (tmp_path / "ablation_fixed_x.png").is_file()
    assert "![ablation](results/ablation/ablation_fixed_x.png)" in (tmp_path / "ablation_fixed_x.md").read_text()
