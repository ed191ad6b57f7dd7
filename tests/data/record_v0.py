"""Record the stored v0 episodes (``v0_episodes.npz``) of every registered v0 id that the file lacks.

For each id, both backends, fixed and random references: reset(seed=5) with ``init_noise=0.02``, then 80 steps
of a DLS controller's actions plus Gaussian noise (std 0.05, generator seed 11). The actions are stored, so the
replay test does not depend on the controller.

The line and the circle were recorded with the first release (commit a492c72); the figure-eight with commit
491c59e, whose figure-eight episodes are bit for bit those of the commit that introduced it (5b4dfe2). An id
already in the file is never recorded again: its stored episodes are the promise the replay test checks, so
rerunning this script only adds the ids registered since (``python tests/data/record_v0.py``).
"""

import pathlib

import gymnasium as gym
import numpy as np

import ur3_gym
from ur3_gym.controllers import CLIK

KEYS = ("obs", "reward", "terminated", "truncated", "position_error", "orientation_error", "action")
PATH = pathlib.Path(__file__).resolve().parent / "v0_episodes.npz"


def record(env_id: str, sim: str, randomize: bool) -> dict:
    """One episode of ``env_id`` on ``sim``: the arrays of ``KEYS``."""
    env = gym.make(env_id, sim=sim, randomize=randomize, init_noise=0.02)
    ctrl = CLIK("dls", gain=10.0, damping=0.05)
    rng = np.random.default_rng(11)
    obs, info = env.reset(seed=5)
    rec = {key: [] for key in KEYS}
    rec["obs"].append(obs)
    rec["position_error"].append(info["position_error"])
    rec["orientation_error"].append(info["orientation_error"])
    for _ in range(80):
        action = ctrl.predict(obs)[0] + rng.normal(0, 0.05, 6).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        step = (obs, reward, terminated, truncated, info["position_error"], info["orientation_error"], action)
        for key, value in zip(KEYS, step, strict=True):
            rec[key].append(value)
        if terminated or truncated:
            break
    env.close()
    return rec


def main() -> None:
    """Add the episodes of the v0 ids missing from ``PATH``, keeping every stored array as it is."""
    stored = dict(np.load(PATH)) if PATH.exists() else {}
    have = {key.split("|", 1)[0] for key in stored}
    missing = [env_id for env_id in ur3_gym.ENV_IDS if env_id.endswith("-v0") and env_id not in have]
    for env_id in missing:
        for sim in ("kinematic", "pybullet"):
            for randomize in (False, True):
                key = f"{env_id}|{sim}|{'random' if randomize else 'fixed'}"
                for name, values in record(env_id, sim, randomize).items():
                    stored[f"{key}|{name}"] = np.asarray(values)
    if not missing:  # leave the file as it is (savez would rewrite its zip timestamps)
        print(f"{PATH}: every v0 id is stored; nothing recorded")
        return
    np.savez_compressed(PATH, **stored)
    print(f"{PATH}: recorded {missing}")


if __name__ == "__main__":
    main()
