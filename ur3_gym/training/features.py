"""The feature extractor of the learned policies: each observation field divided by its typical magnitude."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from ur3_gym.env.observation import preview_steps_of, training_scale

__all__ = ["TrackingFeatures"]


class TrackingFeatures(BaseFeaturesExtractor):
    """Divides each observation field by its typical magnitude (``ur3_gym.env.observation.training_scale``).

    Fixed scales (not running statistics), so that millimetre errors and radian joints reach the network at
    similar sizes and a saved model is self-contained: the scale is a buffer of the saved state.

    Args:
        observation_space: The environments' observation space, ``(39 + 7 k,)`` with ``preview_steps`` = k.
    """

    def __init__(self, observation_space: gym.spaces.Box) -> None:
        shape = observation_space.shape
        try:
            if len(shape) != 1:
                raise ValueError(f"expected a vector, got shape {shape}")
            k = preview_steps_of(shape[0])
        except ValueError as err:
            raise ValueError(f"TrackingFeatures: {err}") from None
        super().__init__(observation_space, features_dim=shape[0])
        scale = (1.0 / training_scale(k).astype(np.float64)).astype(np.float32)
        self.register_buffer("scale", torch.as_tensor(scale))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Scaled observations."""
        return observations * self.scale
