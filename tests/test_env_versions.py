"""The v0 semantics of the existing ids: stored v0 episodes replay to the same numbers, and the versioning rule.

``tests/data/v0_episodes.npz`` was recorded by ``tests/data/record_v0.py``: for each v0 id, both backends, fixed
and random references, 80 steps of noisy CLIK actions (the line and the circle with the first release, commit
a492c72; the figure-eight, added later, as it was introduced).
"""

import pathlib

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym

DATA = np.load(pathlib.Path(__file__).parent / "data" / "v0_episodes.npz")
EPISODES = sorted({key.rsplit("|", 1)[0] for key in DATA.files})


# Every v0 id that ur3_gym registers, read from Gymnasium's registry (not a hand list, which a new task would
# silently miss): ur3_gym's ids are those whose entry point is in the package.
V0_IDS = sorted(
    env_id
    for env_id, spec in gym.registry.items()
    if str(spec.entry_point).startswith("ur3_gym.") and env_id.endswith("-v0")
)


def test_every_v0_id_and_backend_is_stored():
    assert {i for i in ur3_gym.ENV_IDS if i.endswith("-v0")} <= set(V0_IDS)
    assert "UR3FigureEightTracking-v0" in V0_IDS  # the registry read finds the task added after the first release
    stored = {tuple(e.split("|")) for e in EPISODES}
    expected = {(i, s, m) for i in V0_IDS for s in ("kinematic", "pybullet") for m in ("fixed", "random")}
    assert stored == expected, f"missing {sorted(expected - stored)}; run tests/data/record_v0.py"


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
