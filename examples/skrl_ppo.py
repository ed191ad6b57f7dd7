r"""An skrl PPO agent trained on the native vector env, then scored by ur3_gym through a ``python:`` spec.

Train (a few seconds at the default budget; raise ``--timesteps`` for a real agent)::

    python examples/skrl_ppo.py --timesteps 2048 --out skrl_policy.pt

Score it on the circle's test suite with the protocol's statistics (``python:`` runs this module's code)::

    python baselines/evaluate.py --env UR3CircleTracking-v0 --sim kinematic --suite test \\
        --policy python:examples.skrl_ppo:make_policy:path=skrl_policy.pt --out results/skrl

The policy file holds the network's weights only (``torch.save`` of a state dict, read back with
``weights_only=True``: no pickle of code).
"""

from __future__ import annotations

import argparse
import pathlib

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch import nn

import ur3_gym  # noqa: F401  (registers the envs)
from ur3_gym.policies.user import batched

ENV_ID = "UR3CircleTracking-v0"
HIDDEN = 64


def network(observations: int = 39, actions: int = 6) -> nn.Module:
    """The policy's mean: an MLP from the observation to the action."""
    return nn.Sequential(nn.Linear(observations, HIDDEN), nn.Tanh(), nn.Linear(HIDDEN, actions))


def train(timesteps: int, out: pathlib.Path, n_envs: int = 16, seed: int = 0) -> pathlib.Path:
    """Train skrl's PPO on ``n_envs`` native envs for ``timesteps`` env steps; save the policy's weights to ``out``."""
    from skrl.agents.torch import ExperimentCfg
    from skrl.agents.torch.ppo import PPO, PPO_CFG
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.memories.torch import RandomMemory
    from skrl.models.torch import DeterministicMixin, GaussianMixin, Model
    from skrl.trainers.torch import SequentialTrainer

    class Policy(GaussianMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
            GaussianMixin.__init__(self, clip_actions=True)
            self.net = network(self.num_observations, self.num_actions)
            self.log_std = nn.Parameter(torch.full((self.num_actions,), -1.0))

        def compute(self, inputs, role=""):
            return self.net(inputs["observations"]), {"log_std": self.log_std}

    class Value(DeterministicMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
            DeterministicMixin.__init__(self)
            self.net = nn.Sequential(nn.Linear(self.num_observations, HIDDEN), nn.Tanh(), nn.Linear(HIDDEN, 1))

        def compute(self, inputs, role=""):
            return self.net(inputs["observations"]), {}

    torch.manual_seed(seed)
    # SAME_STEP autoreset: skrl stores every step as a transition (README, "Third-party libraries").
    venv = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", sim="kinematic",
                        randomize=True, autoreset_mode=AutoresetMode.SAME_STEP)  # fmt: skip
    env = wrap_env(venv, wrapper="gymnasium")
    rollouts = 32
    spaces = {"observation_space": env.observation_space, "action_space": env.action_space, "device": "cpu"}
    agent = PPO(models={"policy": Policy(**spaces), "value": Value(**spaces)},
                memory=RandomMemory(memory_size=rollouts, num_envs=env.num_envs, device="cpu"),
                cfg=PPO_CFG(rollouts=rollouts, learning_epochs=4, mini_batches=4,
                            experiment=ExperimentCfg(directory=str(out.parent / "skrl_logs"))), **spaces)  # fmt: skip
    cfg = {"timesteps": max(1, timesteps // n_envs), "headless": True, "disable_progressbar": True,
           "close_environment_at_exit": False}  # fmt: skip
    SequentialTrainer(env=env, agents=agent, cfg=cfg).train()
    env.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(agent.policy.net.state_dict(), out)
    return out


def make_policy(env, path: str = "skrl_policy.pt"):
    """The ``python:`` factory: the trained network's mean action, batched, for ``env`` (ur3_gym calls it)."""
    net = network(env.observation_space.shape[0], env.action_space.shape[0])
    net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    net.eval()

    def act(observations: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return torch.clamp(net(torch.as_tensor(observations, dtype=torch.float32)), -1.0, 1.0).numpy()

    return batched(act)


def main() -> None:  # noqa: D103
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=2048)
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("skrl_policy.pt"))
    args = parser.parse_args()
    print(f"wrote {train(args.timesteps, args.out)}")


if __name__ == "__main__":
    main()
