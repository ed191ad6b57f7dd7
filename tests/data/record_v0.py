"""Record v0 episodes of the existing ids (run once at the v0 code, commit a492c72)."""
import gymnasium as gym, numpy as np, ur3_gym
from ur3_gym.controllers import CLIK
out = {}
for env_id in ("UR3LineTracking-v0", "UR3CircleTracking-v0"):
    for sim in ("kinematic", "pybullet"):
        for randomize in (False, True):
            env = gym.make(env_id, sim=sim, randomize=randomize, init_noise=0.02)
            ctrl = CLIK("dls", gain=10.0, damping=0.05)
            rng = np.random.default_rng(11)
            obs, info = env.reset(seed=5)
            rec = {"obs": [obs], "reward": [], "terminated": [], "truncated": [], "position_error": [info["position_error"]], "orientation_error": [info["orientation_error"]], "action": []}
            for _ in range(80):
                a = ctrl.predict(obs)[0] + rng.normal(0, 0.05, 6).astype(np.float32)
                obs, r, te, tr, info = env.step(a)
                for k, v in (("obs", obs), ("reward", r), ("terminated", te), ("truncated", tr), ("position_error", info["position_error"]), ("orientation_error", info["orientation_error"]), ("action", a)):
                    rec[k].append(v)
                if te or tr:
                    break
            env.close()
            key = f"{env_id}|{sim}|{'random' if randomize else 'fixed'}"
            for k, v in rec.items():
                out[f"{key}|{k}"] = np.asarray(v)
            print(key, len(rec["reward"]), rec["position_error"][-1])
np.savez_compressed("tests/data/v0_episodes.npz", **out)
