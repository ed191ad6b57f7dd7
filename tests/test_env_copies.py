"""Copies of an env (deepcopy, pickle, another process) are independent envs in the same state."""

import copy
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym  # noqa: F401

BACKENDS = list(ur3_gym.sim.SIMS)  # every registered backend


def _run(env, actions):
    out = []
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        out.append((obs, reward, terminated, truncated))
    return out


@pytest.mark.parametrize("sim", BACKENDS)
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copy_steps_like_the_original_and_independently(sim, how):
    env = gym.make("UR3CircleTracking-v0", sim=sim, randomize=True, init_noise=0.05)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    _run(env, rng.uniform(-0.5, 0.5, (7, 6)).astype(np.float32))  # mid-episode, with speeds commanded
    twin = copy.deepcopy(env) if how == "deepcopy" else pickle.loads(pickle.dumps(env))
    try:
        assert twin.unwrapped.sim is not env.unwrapped.sim
        actions = rng.uniform(-0.5, 0.5, (10, 6)).astype(np.float32)
        a, b = _run(env, actions), _run(twin, actions)
        for (oa, ra, ta, tra), (ob, rb, tb, trb) in zip(a, b, strict=True):
            np.testing.assert_array_equal(oa, ob)
            assert ra == rb and ta == tb and tra == trb
        # Same generator state: the next random reference is the same.
        np.testing.assert_array_equal(env.reset()[0], twin.reset()[0])
        # Independent: stepping the copy leaves the original where it is.
        q = env.unwrapped.joint_state()[0]
        twin.step(np.ones(6, dtype=np.float32))
        np.testing.assert_array_equal(env.unwrapped.joint_state()[0], q)
    finally:
        twin.close()
        env.close()
        env.close()


_CHILD = """
import pickle, sys
import numpy as np
env = pickle.loads(sys.stdin.buffer.read())
obs, reward, *_ = env.step(np.full(6, 0.2, dtype=np.float32))
sys.stdout.write(repr(float(reward)) + " " + obs.tobytes().hex())
env.close()
"""


@pytest.mark.parametrize("sim", BACKENDS)
def test_env_unpickled_in_another_process_steps(sim):
    env = gym.make("UR3LineTracking-v0", sim=sim)
    env.reset(seed=0)
    env.step(np.full(6, 0.1, dtype=np.float32))
    blob = pickle.dumps(env)
    obs, reward, *_ = env.step(np.full(6, 0.2, dtype=np.float32))
    env.close()
    out = subprocess.run([sys.executable, "-c", _CHILD], input=blob, capture_output=True, check=True).stdout.decode()
    child_reward, child_obs = out.split()[-2:]
    assert float(child_reward) == reward
    assert child_obs == obs.tobytes().hex()


def test_step_before_reset_is_a_clear_error():
    env = gym.make("UR3LineTracking-v0", sim="kinematic").unwrapped
    try:
        with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
            env.step(np.zeros(6, dtype=np.float32))
    finally:
        env.close()


@pytest.mark.parametrize("duration", [1e6, 1e9])
def test_duration_beyond_the_bound_is_a_clear_error(duration):
    with pytest.raises(ValueError, match=r"duration: expected at most 100000 control steps \(4000 s at 25 Hz\)"):
        gym.make("UR3LineTracking-v0", sim="kinematic", duration=duration)
