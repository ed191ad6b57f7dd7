"""Residual agents: a learned correction added to a built-in controller's action (residual RL).

The design behind it: ``docs/design.md``, section ``ur3_gym.policies.residual``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from ur3_gym import controllers
from ur3_gym import kinematics as kin
from ur3_gym.controllers import Controller, is_stateless
from ur3_gym.env.observation import obs_slice, obs_span
from ur3_gym.policies.metadata import RESIDUAL_ATTRIBUTE  # the attribute a model saves its spec in; re-exported

__all__ = [
    "RESIDUAL_ATTRIBUTE",
    "ResidualActionWrapper",
    "ResidualPolicy",
    "ResidualSpec",
    "combine",
    "gate_factors",
    "make_base",
]

_Q = obs_slice("q")
_TWIST = obs_span("desired_linear_velocity", "desired_angular_velocity")
_ERROR = obs_span("position_error", "orientation_error")


@dataclass(frozen=True)
class ResidualSpec:
    """A residual agent's base controller and scale.

    Attributes:
        base: A built-in controller spec (``ur3_gym.controllers.BUILTIN_CONTROLLERS``), e.g. ``clik-dls:gain=10``.
        scale: Factor of the agent's action (> 0).
        gate: eps of the singularity gate (``gate_factors``), or None for no gate.
        gate_floor: The gate's factor far from singularities, in [0, 1].
    """

    base: str
    scale: float
    gate: float | None = None
    gate_floor: float = 0.0

    def __post_init__(self) -> None:
        """Check the base spec (a built-in controller, not a model), the scale and the gate."""
        controllers.parse_controller_spec(self.base, label="--residual")  # a model spec is no controller
        if not (isinstance(self.scale, (int, float)) and math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"--residual-scale: expected a finite number > 0, got {self.scale!r}")
        object.__setattr__(self, "scale", float(self.scale))
        if self.gate is not None:
            if isinstance(self.gate, bool) or not isinstance(self.gate, (int, float)) or not (
                math.isfinite(self.gate) and self.gate > 0
            ):
                raise ValueError(f"residual_gate: expected a number > 0 (eps of sigma_min) or null, got {self.gate!r}")
            object.__setattr__(self, "gate", float(self.gate))
        floor = self.gate_floor
        if isinstance(floor, bool) or not isinstance(floor, (int, float)) or not 0 <= floor <= 1:
            raise ValueError(f"residual_gate_floor: expected a number in [0, 1], got {floor!r}")
        object.__setattr__(self, "gate_floor", float(floor))

    def as_dict(self) -> dict:
        """``{"base": ..., "scale": ...}`` (and ``gate``, ``gate_floor`` with a gate): saved with the model."""
        data = {"base": self.base, "scale": self.scale}
        if self.gate is not None:
            data.update(gate=self.gate, gate_floor=self.gate_floor)
        return data

    @classmethod
    def from_dict(cls, data) -> ResidualSpec:
        """The spec saved with a model; ValueError when it is not one."""
        if not isinstance(data, dict) or not {"base", "scale"} <= set(data) <= {"base", "scale", "gate", "gate_floor"}:
            raise ValueError(f"residual spec: expected {{'base': SPEC, 'scale': S[, 'gate': EPS]}}, got {data!r}")
        return cls(str(data["base"]), data["scale"], data.get("gate"), data.get("gate_floor", 0.0))


def make_base(
    spec: ResidualSpec,
    robot=None,
    control_period: float | None = None,
    *,
    env=None,
    control_mode: str | None = None,
) -> Controller:
    """The base controller of ``spec``, for an env or for a robot and control period (``controllers.make``).

    Args:
        spec: The residual spec.
        robot: Without ``env``: the robot model or its name.
        control_period: Without ``env``: seconds between two actions.
        env: The env the residual agent acts in (its robot, period and control mode are used).
        control_mode: Without ``env``: "velocity" (the default) or "position".

    Raises:
        ValueError: Both ``env`` and ``robot``/``control_period``, or neither; or a stateful base.
    """
    base = controllers.make(spec.base, env, robot=robot, control_period=control_period, control_mode=control_mode)
    if not is_stateless(base):
        # A controller with a state of its own (the delay-compensated CLIK predicts from the commands it sent)
        # would need the commands the arm really got, which the residual changes, and a restart per episode:
        # its law as a residual's base would silently be another controller's.
        raise ValueError(
            f"residual base {spec.base!r}: a stateful controller ({type(base).__name__} keeps the commands it "
            "sent) cannot be a residual's base; use a stateless one: analytic-ik, clik-pinv, clik-transpose, "
            "clik-dls or clik-adaptive-dls"
        )
    return base


def combine(base: np.ndarray, agent: np.ndarray, scale: float, gate: np.ndarray | None = None) -> np.ndarray:
    """``clip(base + scale * gate * clip(agent, -1, 1), -1, 1)`` as float32: what the env receives.

    ``gate`` is one factor per row (``gate_factors``), or None for 1.
    """
    agent = np.clip(np.asarray(agent, dtype=np.float32), -1.0, 1.0)
    if gate is not None:
        agent = agent * np.asarray(gate, dtype=np.float32).reshape(-1, 1)
    return np.clip(np.asarray(base, dtype=np.float32) + np.float32(scale) * agent, -1.0, 1.0).astype(np.float32)


def gate_factors(spec: ResidualSpec, robot, obs) -> np.ndarray | None:
    """The singularity gate's factor (n,) of each observation (n, 39 + 7 k), or None when ``spec`` has no gate.

    ``floor + (1 - floor) * max(0, 1 - (sigma_min / eps)^2)``, sigma_min the smallest singular value of the
    Jacobian of ``robot``'s nominal model at the observed joints: 1 at a singularity, ``floor`` from eps on.
    """
    if spec.gate is None:
        return None
    obs = np.asarray(obs, dtype=float).reshape(-1, np.shape(obs)[-1])
    sigma = np.linalg.svd(kin.jacobian(obs[:, _Q], robot.dh), compute_uv=False)[:, -1]
    closeness = np.maximum(0.0, 1.0 - (sigma / spec.gate) ** 2)
    return (spec.gate_floor + (1.0 - spec.gate_floor) * closeness).astype(np.float32)


class ResidualPolicy:
    """A residual agent as one policy with SB3's ``predict``: the base controller's action plus the agent's.

    Args:
        model: The agent (an SB3 model or anything with ``predict``).
        base: The base controller.
        scale: Factor of the agent's action.
        spec: The residual spec, for its singularity gate (None: no gate).
    """

    def __init__(self, model, base: Controller, scale: float, spec: ResidualSpec | None = None) -> None:
        self.model = model
        self.base = base
        self.scale = float(scale)
        self.spec = spec
        self.observation_space = getattr(model, "observation_space", None)

    @property
    def robot(self):
        """The base controller's robot model (``ur3_gym.controllers.check_robot`` reads it)."""
        return self.base.robot

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The combined action(s) for an observation (39,) or a batch (n, 39); ``(action, state)``."""
        obs = np.asarray(observation)
        agent, state = self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        batch = obs.reshape(-1, obs.shape[-1])
        gate = gate_factors(self.spec, self.base.robot, batch) if self.spec is not None else None
        base = self.base.predict(batch)[0]  # the controller's law, on the whole batch
        action = combine(base, np.asarray(agent).reshape(len(batch), -1), self.scale, gate)
        return (action if obs.ndim == 2 else action[0]), state

    def __repr__(self) -> str:
        return f"ResidualPolicy(base={self.base!r}, scale={self.scale})"


class ResidualActionWrapper(gym.Wrapper):
    """A single env whose actions are residuals on a base controller: the env gets ``combine(base(obs), a)``.

    Args:
        env: The tracking env.
        spec: Base spec and scale; the base is built for the env's robot, control period and control mode.
    """

    def __init__(self, env: gym.Env, spec: ResidualSpec) -> None:
        super().__init__(env)
        self.residual = spec
        self.base = make_base(spec, env=env)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs):
        """Reset the env and remember the observation the base acts on."""
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        """Step with the base controller's action plus ``scale * action``."""
        if self._obs is None:
            raise RuntimeError("step() called before reset(): call reset() first")
        gate = gate_factors(self.residual, self.base.robot, self._obs[None])
        agent = np.asarray(action, dtype=np.float32).reshape(1, -1)
        full = combine(self.base.predict(self._obs[None])[0], agent, self.residual.scale, gate)[0]
        obs, reward, terminated, truncated, info = self.env.step(full)
        self._obs = obs
        return obs, reward, terminated, truncated, info
