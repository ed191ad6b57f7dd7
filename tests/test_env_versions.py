"""The v0 semantics of the existing ids: stored v0 episodes replay to the same numbers, and the versioning rule.

``tests/data/v0_episodes.npz`` was recorded by ``tests/data/record_v0.py`` with the first release (commit
a492c72): for each existing id, both backends, fixed and random references, 80 steps of noisy CLIK actions.
"""

import pathlib

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym

DATA = np.load(pathlib.Path(__file__).parent / "data" / "v0_episodes.npz")
EPISODES = sorted({key.rsplit("|", 1)[0] for key in DATA.files})


def test_every_v0_id_and_backend_is_stored():
    assert {tuple(e.split("|")[:2]) for e in EPISODES} == {
        (i, s) for i in ("UR3LineTracking-v0", "UR3CircleTracking-v0") for s in ("kinematic", "pybullet")
    }


@pytest.mark.parametrize("episode", EPISODES)
def test_stored_v0_episode_replays_identically(episode):
    env_id, sim, mode = episode.split("|")
    env = gym.make(env_id, sim=sim, randomize=mode == "random", init_noise=0.02)
    try:
        obs, info = env.reset(seed=5)
        observations, rewards, pos, ori = [obs], [], [info["position_error"]], [info["orientation_error"]]
        flags = []
        for action in DATA[f"{episode}|action"]:
            obs, reward, terminated, truncated, info = env.step(action)
            observations.append(obs)
            rewards.append(reward)
            pos.append(info["position_error"])
            ori.append(info["orientation_error"])
            flags.append((terminated, truncated))
    finally:
        env.close()
    np.testing.assert_array_equal(np.array(observations), DATA[f"{episode}|obs"])
    np.testing.assert_array_equal(np.array(rewards), DATA[f"{episode}|reward"])
    np.testing.assert_array_equal(np.array(pos), DATA[f"{episode}|position_error"])
    np.testing.assert_array_equal(np.array(ori), DATA[f"{episode}|orientation_error"])
    np.testing.assert_array_equal(np.array(flags)[:, 0], DATA[f"{episode}|terminated"])
    np.testing.assert_array_equal(np.array(flags)[:, 1], DATA[f"{episode}|truncated"])


def test_package_version_is_the_distribution_version():
    import re

    text = (pathlib.Path(__file__).parent.parent / "pyproject.toml").read_text()
    assert re.search(r'^version = "([^"]+)"', text, flags=re.M).group(1) == ur3_gym.__version__
