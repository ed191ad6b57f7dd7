"""An SB3 actor-critic model's deterministic action, as its ``predict`` computes it, without the per-call upkeep.

For the small MLPs here, most of a call of SB3's ``predict`` is not the network: it puts the policy in eval mode
(a walk over every module), checks the observation against the space, and builds the action distribution (a
``torch.distributions.Normal`` whose arguments it validates) to take its mode. Measured on a 2-core machine, one
thread, one observation (the shipped circle PPO agent, best of five runs of 2,000 calls): ``predict`` 158 us, this
shortcut 50 us; scored on 10 test references, the agent's step time (features included) went from 554 us to
247 us, against 185 us for the same model exported to ONNX.
The leaderboard's step time is meant to measure the policy, so the models it scores act through
``DeterministicActor``: the same arithmetic in the same order (observations to a float32 tensor, the features
extractor, the actor's MLP, the mean action, clipped to the action space), so the actions are ``predict``'s bit for
bit (``tests/test_inference.py``), with the upkeep done once.

Only what this shortcut reproduces exactly takes it: an ``ActorCriticPolicy`` (PPO, A2C and the imitation
students) with a diagonal Gaussian, a flat ``Box`` observation and action, no output squashing. Everything else
(SAC and TD3, whose actors squash; a stochastic action) goes through the model's own ``predict``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DeterministicActor", "deterministic_actor", "is_shortcut"]


def is_shortcut(model) -> bool:
    """Whether ``DeterministicActor`` computes ``model``'s deterministic action itself (else it asks ``predict``)."""
    try:
        import gymnasium as gym
        from stable_baselines3.common.distributions import DiagGaussianDistribution
        from stable_baselines3.common.policies import ActorCriticPolicy
    except ImportError:
        return False
    policy = getattr(model, "policy", None)
    return (isinstance(policy, ActorCriticPolicy) and isinstance(policy.action_dist, DiagGaussianDistribution)
            and not policy.squash_output and isinstance(policy.observation_space, gym.spaces.Box)
            and isinstance(policy.action_space, gym.spaces.Box) and len(policy.observation_space.shape) == 1)


class DeterministicActor:
    """An SB3 model as a policy whose deterministic ``predict`` is its network's mean action, computed directly.

    ``predict(obs, deterministic=True)`` returns what ``model.predict(obs, deterministic=True)`` returns, bit for
    bit, for a model that ``is_shortcut`` accepts; any other call (a stochastic action, another kind of model) is
    the model's own ``predict``. The model stays reachable as ``model`` (the batched evaluation finds its networks
    there).

    Args:
        model: An SB3 model (``BaseAlgorithm``).
    """

    def __init__(self, model) -> None:
        self.model = model
        self.shortcut = is_shortcut(model)
        if self.shortcut:
            policy = model.policy
            self._obs_shape = tuple(policy.observation_space.shape)
            self._action_shape = tuple(policy.action_space.shape)
            self._low, self._high = policy.action_space.low, policy.action_space.high

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The action (a,) of an observation (d,), or the actions (n, a) of a batch (n, d); ``(action, state)``."""
        if not (self.shortcut and deterministic):
            return self.model.predict(observation, state=state, episode_start=episode_start,
                                      deterministic=deterministic)  # fmt: skip
        import torch

        policy = self.model.policy
        if policy.training:  # trained since the last call (model selection during training): eval mode again
            policy.set_training_mode(False)
        obs = np.array(observation)
        if obs.shape == self._obs_shape:
            vectorized = False
        elif obs.shape[1:] == self._obs_shape:
            vectorized = True
        else:
            raise ValueError(f"observation: expected shape {self._obs_shape} or (n, {self._obs_shape[0]}), "
                             f"got {obs.shape}")  # fmt: skip
        obs = obs.reshape((-1, *self._obs_shape))
        with torch.no_grad():
            tensor = torch.as_tensor(obs, device=policy.device)
            features = policy.extract_features(tensor, policy.pi_features_extractor)
            mean = policy.action_net(policy.mlp_extractor.forward_actor(features))
        actions = np.clip(mean.cpu().numpy().reshape((-1, *self._action_shape)), self._low, self._high)
        return (actions if vectorized else actions.squeeze(axis=0)), state

    def __repr__(self) -> str:
        return f"DeterministicActor({type(self.model).__name__})"


def deterministic_actor(model):
    """``model`` as a ``DeterministicActor`` (an SB3 model), or itself (anything else, or one already wrapped)."""
    if isinstance(model, DeterministicActor) or not hasattr(model, "policy"):
        return model
    return DeterministicActor(model)
