"""The feature extractor of the learned policies: each observation field divided by its typical magnitude."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from ur3_gym.observation import OBS_SIZE, training_scale

__all__ = ["TrackingFeatures"]


class TrackingFeatures(BaseFeaturesExtractor):
    """Divides each observation field by its typical magnitude (``ur3_gym.observation.training_scale``).

    Fixed scales (not running statistics), so that millimetre errors and radian joints reach the network at
    similar sizes and a saved model is self-contained: the scale is a buffer of the saved state.

    Args:
        observation_space: The environments' observation space, ``(OBS_SIZE,)``.
    """

    def __init__(self, observation_space: gym.spaces.Box) -> None:
        if observation_space.shape != (OBS_SIZE,):
            raise ValueError(
                f"TrackingFeatures: expected observations of shape ({OBS_SIZE},), got {observation_space.shape}"
            )
        super().__init__(observation_space, features_dim=OBS_SIZE)
        scale = (1.0 / training_scale().astype(np.float64)).astype(np.float32)
        self.register_buffer("scale", torch.as_tensor(scale))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Scaled observations."""
        return observations * self.scale
