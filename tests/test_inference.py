"""The shortcut of SB3's deterministic predict gives predict's actions bit for bit, and only where it can."""

from __future__ import annotations

import pathlib

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC

import ur3_gym  # noqa: F401
from ur3_gym.policies.algorithms import algorithm_class, saved_algorithm
from ur3_gym.policies.inference import DeterministicActor, deterministic_actor, is_shortcut
from ur3_gym.policies.specs import make_policy, parse_policy_spec

ROOT = pathlib.Path(__file__).resolve().parent.parent
MODELS = sorted((ROOT / "baselines" / "models" / "leaderboard").rglob("*.zip"))


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize("path", MODELS, ids=[str(p.relative_to(ROOT / "baselines" / "models")) for p in MODELS])
def test_a_shipped_model_acts_as_its_predict_bit_for_bit(path):
    model = algorithm_class(saved_algorithm(path)).load(path, device="cpu")
    actor = DeterministicActor(model)
    assert actor.shortcut  # PPO and the students: actor-critic policies with a Gaussian
    obs = np.random.default_rng(0).normal(0.0, 1.0, (200, *model.observation_space.shape))
    obs[:5] *= 100.0  # far outside the training data
    one_by_one = np.stack([actor.predict(o)[0] for o in obs])
    assert one_by_one.dtype == np.float32
    # SB3's own predict, one observation at a time and as a batch, in float64 and float32
    np.testing.assert_array_equal(one_by_one, np.stack([model.predict(o, deterministic=True)[0] for o in obs]))
    np.testing.assert_array_equal(actor.predict(obs)[0], model.predict(obs, deterministic=True)[0])
    obs32 = obs.astype(np.float32)
    np.testing.assert_array_equal(actor.predict(obs32)[0], model.predict(obs32, deterministic=True)[0])


def test_a_model_in_training_mode_is_put_back_in_eval_mode_and_its_actions_clipped():
    model = PPO("MlpPolicy", gym.make("UR3LineTracking-v0", sim="kinematic"), seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})  # fmt: skip
    with torch.no_grad():
        model.policy.action_net.bias[:3] += 5.0  # means beyond the action space on three joints
    actor = DeterministicActor(model)
    model.policy.set_training_mode(True)
    obs = np.random.default_rng(2).normal(size=(8, 39))
    action = actor.predict(obs)[0]
    assert not model.policy.training
    np.testing.assert_array_equal(action, model.predict(obs, deterministic=True)[0])
    assert (action[:, :3] == 1.0).all() and (np.abs(action[:, 3:]) < 1.0).all()


def test_what_the_shortcut_cannot_reproduce_goes_through_predict():
    env = gym.make("UR3LineTracking-v0", sim="kinematic")
    sac = SAC("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [16]}, learning_starts=0)
    assert not is_shortcut(sac)  # its actor squashes: the model's own predict
    actor = DeterministicActor(sac)
    obs = np.random.default_rng(1).normal(size=(4, 39))
    np.testing.assert_array_equal(actor.predict(obs)[0], sac.predict(obs, deterministic=True)[0])
    ppo = PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [16]})
    ppo.set_random_seed(3)
    stochastic = DeterministicActor(ppo).predict(obs, deterministic=False)[0]
    ppo.set_random_seed(3)
    np.testing.assert_array_equal(stochastic, ppo.predict(obs, deterministic=False)[0])
    with pytest.raises(ValueError, match=r"expected shape \(39,\) or \(n, 39\), got \(2, 3\)"):
        DeterministicActor(ppo).predict(np.zeros((2, 3)))
    assert deterministic_actor(actor) is actor and deterministic_actor("clik-dls") == "clik-dls"


def test_make_policy_scores_a_model_through_the_shortcut():
    env = gym.make("UR3CircleTracking-v0", sim="kinematic")
    path = MODELS[0].parent / "UR3CircleTracking-v0_dagger_of_privileged-clik_horizon_1.zip"
    policy = make_policy(parse_policy_spec(f"dagger:{path}"), env)
    assert isinstance(policy, DeterministicActor) and policy.shortcut
