"""The v0 semantics of the existing ids: stored v0 episodes replay to the same numbers, and the versioning rule.

``tests/data/v0_episodes.npz`` was recorded by ``tests/data/record_v0.py``: for each v0 id, both backends, fixed
and random references, 80 steps of noisy CLIK actions (the line and the circle with the first release, commit
a492c72; the figure-eight, added later, as it was introduced).
"""

import os
import pathlib
import subprocess
import sys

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


# The stored episodes were recorded with one build of numpy, PyBullet and the C library; another build may round
# the last bit of a sum or a sine differently (seen: numpy 2.4.6 moved rewards by 1.7e-18). So floats are compared
# to a stated tolerance: float64 to 1e-12 relative (1e-15 absolute for quantities that are zero in exact arithmetic
# and carry rounding), the float32 observations to one float32 rounding (a float64 that moved in its last bit can
# round to the neighbouring float32). Integers, flags and shapes are compared exactly. Bit-for-bit determinism is
# promised on one machine only, and checked there by test_same_seed_in_two_processes_is_bit_identical.
RTOL, ATOL = 1e-12, 1e-15
RTOL_FLOAT32, ATOL_FLOAT32 = 2.0**-23, 1e-12


def _replay(env_id: str, sim: str, mode: str, actions) -> dict:
    env = gym.make(env_id, sim=sim, randomize=mode == "random", init_noise=0.02)
    try:
        obs, info = env.reset(seed=5)
        out = {"obs": [obs], "reward": [], "position_error": [info["position_error"]],
               "orientation_error": [info["orientation_error"]], "terminated": [], "truncated": []}  # fmt: skip
        for action in actions:
            obs, reward, terminated, truncated, info = env.step(action)
            for key, value in (("obs", obs), ("reward", reward), ("terminated", terminated),
                               ("truncated", truncated), ("position_error", info["position_error"]),
                               ("orientation_error", info["orientation_error"])):  # fmt: skip
                out[key].append(value)
    finally:
        env.close()
    return {key: np.array(value) for key, value in out.items()}


@pytest.mark.parametrize("episode", EPISODES)
def test_stored_v0_episode_replays_identically(episode):
    got = _replay(*episode.split("|"), DATA[f"{episode}|action"])
    for key in ("obs", "reward", "position_error", "orientation_error", "terminated", "truncated"):
        stored = DATA[f"{episode}|{key}"]
        assert got[key].shape == stored.shape and got[key].dtype == stored.dtype, key
        if stored.dtype == np.float32:
            np.testing.assert_allclose(got[key], stored, rtol=RTOL_FLOAT32, atol=ATOL_FLOAT32, err_msg=key)
        elif stored.dtype.kind == "f":
            np.testing.assert_allclose(got[key], stored, rtol=RTOL, atol=ATOL, err_msg=key)
        else:
            np.testing.assert_array_equal(got[key], stored, err_msg=key)


_CHILD = """
import hashlib, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from test_env_versions import DATA, EPISODES, _replay
digest = hashlib.sha256()
for episode in EPISODES:
    if "|random" in episode:
        for key, value in sorted(_replay(*episode.split("|"), DATA[episode + "|action"]).items()):
            digest.update(key.encode() + np.ascontiguousarray(value).tobytes())
print(digest.hexdigest())
"""


def test_same_seed_in_two_processes_is_bit_identical():
    # The promise that holds bit for bit: one machine, one set of builds, the same seed, two fresh processes
    # (no state shared through a cache, a hash seed or a lazily built table).
    here = str(pathlib.Path(__file__).parent)
    digests = [
        subprocess.run([sys.executable, "-c", _CHILD, here], capture_output=True, text=True, check=True,
                       env={**os.environ, "PYTHONHASHSEED": str(seed)}).stdout.split()[-1]
        for seed in (1, 2)
    ]  # fmt: skip
    assert digests[0] == digests[1]
    assert len(digests[0]) == 64


def test_package_version_is_the_distribution_version():
    import re

    text = (pathlib.Path(__file__).parent.parent / "pyproject.toml").read_text()
    assert re.search(r'^version = "([^"]+)"', text, flags=re.M).group(1) == ur3_gym.__version__
