"""Record the stored v0 episodes (``v0_episodes.npz``); run once with the first release, commit a492c72.

For each existing id, both backends, fixed and random references: reset(seed=5) with ``init_noise=0.02``, then
80 steps of a DLS controller's actions plus Gaussian noise (std 0.05, generator seed 11). The actions are stored,
so the replay test does not depend on the controller.
"""

import gymnasium as gym
import numpy as np

import ur3_gym  # noqa: F401  (registers the ids)
from ur3_gym.controllers import CLIK

KEYS = ("obs", "reward", "terminated", "truncated", "position_error", "orientation_error", "action")


def record(env_id: str, sim: str, randomize: bool) -> dict:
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
    out = {}
    for env_id in ("UR3LineTracking-v0", "UR3CircleTracking-v0"):
        for sim in ("kinematic", "pybullet"):
            for randomize in (False, True):
                key = f"{env_id}|{sim}|{'random' if randomize else 'fixed'}"
                for name, values in record(env_id, sim, randomize).items():
                    out[f"{key}|{name}"] = np.asarray(values)
    np.savez_compressed("tests/data/v0_episodes.npz", **out)


if __name__ == "__main__":
    main()
