"""Stateful policies read ``episode_start=None`` as SB3 does ("not a start") and notice a new episode by themselves.

A user calls ``predict(obs)`` in a loop, as with any SB3 model. A policy that keeps a state across steps (the
delay-compensated CLIK's commands in flight, the privileged teacher's model of the arm, a student's frame stack,
an agent's error integral) must then act exactly as in the loop that passes the episode starts: it sees each
reset by the observation's phase at 0.
"""

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym  # noqa: F401
from ur3_gym import controllers
from ur3_gym.env.observation import episode_starts, obs_slice
from ur3_gym.imitation.teachers import ExpertPolicy, make_expert
from ur3_gym.policies.io import PolicyIO, TrainedPolicy, feature_vector
from ur3_gym.policies.students import StudentPolicy, make_student

ENV = "UR3CircleTracking-v0"
REALISTIC = {"sim": "kinematic", "randomize": True, "realism": "typical", "duration": 1.0}


class _LinearModel:
    """A fixed linear map of the features to an action: a model whose every input shows in its output."""

    def __init__(self, size: int) -> None:
        self.weights = np.random.default_rng(0).standard_normal((size, 6)) * 0.05

    def predict(self, feats, state=None, episode_start=None, deterministic=True):
        return np.tanh(np.asarray(feats) @ self.weights).astype(np.float32), state


def _integral_agent(env):
    io = PolicyIO(features=("error_integral",), control_period=0.04)
    size = feature_vector(np.zeros((1, env.observation_space.shape[0]), np.float32), io,
                          np.zeros((1, 6))).shape[1]  # fmt: skip
    return TrainedPolicy(_LinearModel(size), io)


POLICIES = {
    "delay-compensated CLIK": lambda env: controllers.make("clik-delay-compensated:delay=0.016", env),
    "privileged teacher": lambda env: ExpertPolicy(make_expert("privileged-clik:horizon=2", env), env),
    "frame-stacked student": lambda env: StudentPolicy(make_student("bc", frame_stack=3, net_arch=(16,))),
    "error-integral agent": _integral_agent,
}


def _episodes(make_policy, pass_starts: bool, episodes: int = 3):
    """Actions of ``episodes`` back-to-back episodes of one policy object (seeds 7, 8, ...)."""
    env = gym.make(ENV, **REALISTIC)
    try:
        policy = make_policy(env)
        actions = []
        for i in range(episodes):
            obs, _ = env.reset(seed=7 + i)
            start, done = True, False
            while not done:
                kwargs = {"episode_start": np.array([start])} if pass_starts else {}
                action, _ = policy.predict(obs, **kwargs)
                actions.append(np.asarray(action, dtype=np.float32).reshape(6))
                obs, _, terminated, truncated, _ = env.step(actions[-1])
                start, done = False, terminated or truncated
        return np.array(actions)
    finally:
        env.close()


@pytest.mark.parametrize("name", list(POLICIES))
def test_predict_in_a_loop_equals_the_loop_that_passes_the_starts(name):
    told = _episodes(POLICIES[name], pass_starts=True)
    untold = _episodes(POLICIES[name], pass_starts=False)
    assert len(told) == len(untold) > 2 * 25  # three episodes, the last one at least begun
    np.testing.assert_array_equal(untold, told)


def test_a_policy_that_forgot_the_starts_would_be_seen():
    # The check above can fail: a policy whose state is never cleared acts otherwise in the later episodes.
    class NeverStarts:
        def __init__(self, env):
            self.inner = controllers.make("clik-delay-compensated:delay=0.016", env)

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            obs = np.asarray(obs).copy()
            obs[obs_slice("phase")] = np.maximum(obs[obs_slice("phase")], 1e-9)  # hides the reset's phase 0
            return self.inner.predict(obs)

    told = _episodes(POLICIES["delay-compensated CLIK"], pass_starts=True)
    never = _episodes(NeverStarts, pass_starts=False)
    np.testing.assert_array_equal(never[:25], told[:25])  # the first call starts the state either way
    assert not np.array_equal(never[25:], told[25:])


def test_episode_starts_reads_the_phase_and_the_flags():
    obs = np.zeros((3, 39), np.float32)
    obs[:, obs_slice("phase")] = [[0.0], [0.5], [0.04]]
    assert episode_starts(obs).tolist() == [True, False, False]
    assert episode_starts(obs, [False, True, False]).tolist() == [True, True, False]
    assert episode_starts(obs[1], True).tolist() == [True]
