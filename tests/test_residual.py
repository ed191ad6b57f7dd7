"""Residual agents (real SB3, real envs): composition, batched base actions, saving, scoring; validation selection."""

import csv

import gymnasium as gym
import numpy as np
import pytest
import yaml

import ur3_gym  # noqa: F401
from ur3_gym.evaluation import EvaluationConfig, evaluate, make_policy, parse_policy_spec
from ur3_gym.policies.algorithms import saved_residual
from ur3_gym.policies.residual import (
    ResidualActionWrapper,
    ResidualPolicy,
    ResidualSpec,
    combine,
    make_base,
)
from ur3_gym.robots import ROBOTS, UR3_SPEC
from ur3_gym.training import TrainConfig, TrainingWrappers, make_training_vec_env, train

ENV = "UR3CircleTracking-v0"
SHORT = {"sim": "kinematic", "duration": 2.0}
DLS = "clik-dls:gain=10,damping=0.05"
TINY = {
    "default": {
        "ppo": {
            "n_steps": 64,
            "batch_size": 64,
            "n_epochs": 1,
            "n_envs": 2,
            "eval_freq": 128,
            "checkpoint_freq": 128,
            "validation_size": 4,
            "policy_kwargs": {"net_arch": [16, 16]},
        }
    }
}


@pytest.fixture
def tiny_config(tmp_path):
    path = tmp_path / "hp.yaml"
    path.write_text(yaml.safe_dump(TINY))
    return path


def _observations(n=40):
    """Real observations along a random reference, driven by the pseudo-inverse (some near singular)."""
    env = gym.make("UR3FigureEightTracking-v0", sim="kinematic", randomize=True)
    ctrl = make_base(ResidualSpec("clik-pinv", 1.0), UR3_SPEC, env.unwrapped.dt)
    obs, _ = env.reset(seed=3)
    rows = []
    for _ in range(n):
        rows.append(obs)
        obs, *_ = env.step(ctrl.predict(obs)[0])
    env.close()
    return np.stack(rows)


@pytest.mark.parametrize(
    "spec", ["clik-pinv:gain=10", "clik-transpose:gain=1", DLS, "clik-adaptive-dls:eps=0.2", "analytic-ik"]
)
def test_a_bases_batched_actions_equal_its_predict_row_by_row(spec):
    obs = _observations()
    ctrl = make_base(ResidualSpec(spec, 1.0), UR3_SPEC, 0.04)
    batched = ctrl.actions(obs.astype(float))
    assert batched.shape == (len(obs), 6) and batched.dtype == np.float32
    np.testing.assert_allclose(batched, np.stack([ctrl.predict(o)[0] for o in obs]), atol=2e-6)


def test_combination_and_spec_checks():
    base = np.array([0.5, -0.95, 0.0, 1.0, -1.0, 0.2], dtype=np.float32)
    agent = np.array([1.0, -1.0, 3.0, 1.0, 1.0, -0.5])
    # tolerance: float64 arithmetic, no network
    np.testing.assert_allclose(combine(base, agent, 0.1), [0.6, -1.0, 0.1, 1.0, -0.9, 0.15], atol=1e-7)
    assert ResidualSpec(DLS, 0.1).as_dict() == {"base": DLS, "scale": 0.1}
    assert ResidualSpec.from_dict({"base": DLS, "scale": 0.1}) == ResidualSpec(DLS, 0.1)
    for base_spec, scale, match in (("clik-dsl", 0.1, "Did you mean clik-dls"), (DLS, 0.0, "residual-scale"),
                                    (DLS, float("nan"), "residual-scale")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            ResidualSpec(base_spec, scale)
    with pytest.raises(ValueError, match="expected a built-in controller"):
        ResidualSpec("ppo:baselines/models/ppo_UR3CircleTracking-v0_kinematic.zip", 0.1)
    with pytest.raises(ValueError, match="expected"):
        ResidualSpec.from_dict({"base": DLS})


def test_base_is_built_from_the_controllers_registry_for_an_env_or_a_robot():
    env = gym.make(ENV, sim="kinematic", robot="ur10", control_freq=50.0)
    try:
        spec = ResidualSpec(DLS, 0.1)
        from_env = make_base(spec, env=env)
        assert (from_env.robot, from_env.control_period, from_env.control_mode) == (ROBOTS["ur10"], 0.02, "velocity")
        # A robot name means the same as its RobotSpec.
        by_name = make_base(spec, "ur10", 0.02)
        assert by_name.robot is ROBOTS["ur10"] and by_name.control_period == 0.02
        assert repr(by_name) == repr(from_env) == "CLIK(method='dls', gain=10.0, damping=0.05)"
        wrapper = ResidualActionWrapper(env, spec)
        assert wrapper.base.robot is ROBOTS["ur10"] and wrapper.base.control_period == 0.02
        assert ResidualPolicy(None, from_env, 0.1).robot is ROBOTS["ur10"]  # what the evaluation's robot check reads
        with pytest.raises(ValueError, match="not both"):
            make_base(spec, "ur10", 0.02, env=env)
        with pytest.raises(ValueError, match="expected an env, or robot and control_period"):
            make_base(spec, "ur10")
    finally:
        env.close()


def _base_rollout(seed, steps, kwargs):
    """Independent reference: a single env driven by the base controller itself."""
    env = gym.make(ENV, **kwargs)
    ctrl = make_base(ResidualSpec(DLS, 1.0), env.unwrapped.robot, env.unwrapped.dt)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, *_ = env.step(ctrl.predict(obs)[0])
        out.append(obs)
    env.close()
    return np.stack(out)


@pytest.mark.parametrize("vec", ["dummy", "subproc", "native"])
def test_residual_vec_env_with_a_zero_agent_follows_the_base(vec):
    kwargs = {**SHORT, "sim": "pybullet"} if vec == "subproc" else SHORT
    venv = make_training_vec_env(ENV, 2, 5, kwargs, vec=vec, wrappers=TrainingWrappers(residual=ResidualSpec(DLS, 0.3)))
    try:
        if vec == "native":
            venv.venv.stagger = False  # full first episodes, to compare with a plain rollout
        obs = [venv.reset()]
        for _ in range(10):
            obs.append(venv.step(np.zeros((2, 6), dtype=np.float32))[0])
    finally:
        venv.close()
    obs = np.stack(obs)
    for i in range(2):
        np.testing.assert_allclose(obs[:, i], _base_rollout(5 + i, 10, kwargs), atol=1e-5)


def test_residual_wrapper_and_policy_agree():
    class Constant:  # an agent that always pushes the same correction
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            a = np.full((*np.shape(obs)[:-1], 6), 0.5, dtype=np.float32)
            return a, state

    spec = ResidualSpec(DLS, 0.2)
    env = ResidualActionWrapper(gym.make(ENV, **SHORT), spec)
    plain = gym.make(ENV, **SHORT)
    policy = ResidualPolicy(Constant(), make_base(spec, UR3_SPEC, 0.04), spec.scale)
    try:
        obs, _ = env.reset(seed=0)
        obs_p, _ = plain.reset(seed=0)
        for _ in range(15):
            obs, *_ = env.step(np.full(6, 0.5, dtype=np.float32))
            obs_p, *_ = plain.step(policy.predict(obs_p)[0])
            np.testing.assert_array_equal(obs, obs_p)
        batch = np.stack([obs, obs_p])
        np.testing.assert_array_equal(policy.predict(batch)[0][0], policy.predict(obs)[0])
    finally:
        env.close()
        plain.close()


def test_residual_training_saves_the_spec_and_evaluate_scores_it(tiny_config, tmp_path):
    run = tmp_path / "res"
    final = train(TrainConfig("ppo", ENV, run, timesteps=256, seed=0, env_kwargs=SHORT, config=tiny_config,
                              progress_bar=False, residual=DLS, residual_scale=1e-6))  # fmt: skip
    for model in (final, run / "best_model.zip", *sorted((run / "checkpoints").glob("*.zip"))):
        assert saved_residual(model) == {"base": DLS, "scale": 1e-6}, model
    resolved = yaml.safe_load((run / "config.yaml").read_text())
    assert resolved["residual"] == {"base": DLS, "scale": 1e-6} and resolved["model_selection"] == "fixed"
    env = gym.make(ENV, **SHORT)
    assert isinstance(make_policy(parse_policy_spec(f"ppo:{final}"), env), ResidualPolicy)
    env.close()
    # With a negligible scale the residual agent is its base: evaluate.py scores it as the DLS, no extra flags.
    recs = evaluate(EvaluationConfig([ENV], [f"ppo:{final}", DLS], sims=("kinematic",), env_kwargs={"duration": 2.0},
                                     out=None, progress=False))  # fmt: skip
    assert recs[0]["rms_position_error_m"] == pytest.approx(recs[1]["rms_position_error_m"], rel=1e-3)
    # Resuming keeps the saved residual; asking for another one is refused.
    with pytest.raises(ValueError, match="was trained with"):
        train(TrainConfig("ppo", ENV, run, timesteps=64, env_kwargs=SHORT, config=tiny_config, progress_bar=False,
                          resume=run, residual=DLS, residual_scale=0.5))  # fmt: skip
    train(TrainConfig("ppo", ENV, run, timesteps=64, env_kwargs=SHORT, config=tiny_config, progress_bar=False,
                      resume=run))  # fmt: skip
    assert saved_residual(run / "final_model.zip") == {"base": DLS, "scale": 1e-6}


@pytest.mark.parametrize("sim", ["kinematic", "pybullet"])
def test_randomized_training_selects_on_the_validation_suite(sim, tiny_config, tmp_path):
    run = tmp_path / sim
    kwargs = {"sim": sim, "duration": 1.0, "randomize": True}
    train(TrainConfig("ppo", ENV, run, timesteps=256, seed=0, env_kwargs=kwargs, config=tiny_config, progress_bar=False,
                      vec="dummy" if sim == "pybullet" else None, residual=DLS, residual_scale=0.1))  # fmt: skip
    assert yaml.safe_load((run / "config.yaml").read_text())["model_selection"] == "validation"
    rows = list(csv.DictReader((run / "eval" / "curve.csv").open()))
    assert len(rows) >= 2
    best = min(float(r["rms_position_error_m"]) for r in rows)
    # Independent: evaluate.py on the validation suite (4 references) gives best_model.zip the selected score.
    (rec,) = evaluate(EvaluationConfig([ENV], [f"ppo:{run / 'best_model.zip'}"], sims=(sim,),
                                       env_kwargs={"duration": 1.0}, out=None, progress=False, suites=("validation",),
                                       suite_size=4))  # fmt: skip
    assert rec["statistics"]["rms_position_error_m"]["median"] == pytest.approx(best, rel=1e-4)


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_zeroed_action_head_acts_zero(algo):
    from stable_baselines3.common.env_util import make_vec_env

    from ur3_gym.policies.algorithms import algorithm_class
    from ur3_gym.training.run import zero_action_head

    venv = make_vec_env(ENV, n_envs=1, env_kwargs=SHORT)
    kwargs = {} if algo == "ppo" else {"buffer_size": 100}
    model = algorithm_class(algo)("MlpPolicy", venv, seed=0, device="cpu", **kwargs)
    obs = _observations(10)
    assert np.abs(model.predict(obs, deterministic=True)[0]).max() > 0  # SB3's own init: not zero
    zero_action_head(model)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], 0.0)
    venv.close()


def test_residual_run_is_scored_as_its_base_before_learning(tiny_config, tmp_path):
    """The first curve row (timestep 0) of a residual run is the base controller's own validation score."""
    run = tmp_path / "res"
    kwargs = {"sim": "kinematic", "duration": 1.0, "randomize": True}
    train(TrainConfig("ppo", ENV, run, timesteps=128, seed=0, env_kwargs=kwargs, config=tiny_config, progress_bar=False,
                      residual=DLS, residual_scale=0.5))  # fmt: skip
    first = next(csv.DictReader((run / "eval" / "curve.csv").open()))
    assert int(first["timesteps"]) == 0
    (rec,) = evaluate(EvaluationConfig([ENV], [DLS], sims=("kinematic",), env_kwargs={"duration": 1.0}, out=None,
                                       progress=False, suites=("validation",), suite_size=4))  # fmt: skip
    assert float(first["rms_position_error_m"]) == pytest.approx(rec["statistics"]["rms_position_error_m"]["median"],
                                                                 rel=1e-9)  # fmt: skip


def test_a_stateful_base_is_refused_not_replaced(tmp_path):
    """The delay-compensated CLIK predicts from the commands it sent, which a residual changes: as a base it
    would act as another law (the adaptive DLS it extends), so it is refused, with the stateless choices."""
    spec = ResidualSpec("clik-delay-compensated:delay=0.012", 0.1)
    with pytest.raises(ValueError, match="stateful controller.*clik-adaptive-dls"):
        make_base(spec, "ur3", 0.04)
    with pytest.raises(ValueError, match="stateful controller"):
        train(TrainConfig("ppo", "UR3LineTracking-v0", tmp_path / "run", timesteps=64, residual=spec.base,
                          env_kwargs={"sim": "kinematic"}, progress_bar=False))  # fmt: skip
    assert not (tmp_path / "run").exists()  # refused before the run folder was made
    # The stateful controller's batched actions are its predict's (its own law, with its history).
    from ur3_gym import controllers

    env = gym.make("UR3LineTracking-v0", sim="kinematic", realism={"action_delay": 0.04})
    try:
        obs, _ = env.reset(seed=0)
        ctrl = controllers.make("clik-delay-compensated:delay=0.04", env)
        twin = controllers.make("clik-delay-compensated:delay=0.04", env)
        for _ in range(3):
            a = ctrl.actions(obs[None].astype(float))[0]
            np.testing.assert_array_equal(a, twin.predict(obs)[0])
            assert not np.allclose(a, controllers.make("clik-adaptive-dls", env).actions(obs[None].astype(float))[0])
            obs, *_ = env.step(a)
    finally:
        env.close()
