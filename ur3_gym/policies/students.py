"""Imitation students as models: behaviour cloning and DAgger students on stable-baselines3's policy classes.

The design behind it: ``docs/design.md``, section ``ur3_gym.policies.students``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from ur3_gym.env.observation import episode_starts, obs_slice, observation_size, training_scale
from ur3_gym.policies.algorithms import ACTIVATIONS, activation_class
from ur3_gym.policies.inference import deterministic_actor
from ur3_gym.policies.io import History, PolicyIO
from ur3_gym.policies.metadata import IMITATION_KEY, IO_ATTRIBUTE

__all__ = [
    "ACTIVATIONS",
    "BC",
    "DAgger",
    "IMITATION_ATTRIBUTE",
    "Student",
    "StudentActorCritic",
    "StudentArchitecture",
    "StudentFeatures",
    "StudentPolicy",
    "input_scale",
    "kinematic_scale",
    "make_student",
    "nominal_kinematics",
    "normalisation",
    "student_policy",
]

# The model attribute (saved in the zip's data) that marks a student and records how it was trained: its
# algorithm, expert, frame stack, command history. ``ur3_gym.policies.algorithms.saved_algorithm`` reads it
# without loading the model.
IMITATION_ATTRIBUTE = IMITATION_KEY
_Q = obs_slice("q")
_E = obs_slice("position_error")
_EO = obs_slice("orientation_error")
_POSE = obs_slice("position").start, obs_slice("quaternion").stop  # the measured flange pose (position, quaternion)
_NEXT = obs_slice("desired_position").start, obs_slice("desired_quaternion").stop  # the next desired pose
_TWIST = obs_slice("desired_linear_velocity").start, obs_slice("desired_angular_velocity").stop
# The damping [m, rad] of the nominal steps' damped least squares: the pseudo-inverse's steps wherever the smallest
# singular value is a few times larger, finite ones at a singularity (at most 1 / (2 damping) per unit of error).
NOMINAL_DAMPING = 0.01
# The nominal steps are clipped to this many action bounds: a step beyond the bound saturates the command anyway,
# and a state metres off the path (a student's excursion) does not blow its features up.
_STEP_CLIP = 5.0
# The floor of the nominal steps' scale [action units] (``kinematic_scale``): an entry that barely moves in the
# data (a joint the references hardly turn) is not read in micro-units.
_STEP_FLOOR = 0.01


class StudentFeatures(BaseFeaturesExtractor):
    """``(obs - mean) / scale`` per entry, the sines and cosines of every frame's joints, and its nominal steps.

    The constants are fixed at construction and saved as buffers. The joints enter a second time as
    ``sin q, cos q``: the kinematics is a polynomial in them, which an MLP fits far more precisely than the same
    function of the angles. The experts' laws are not: a CLIK step is ``J(q)^-1 e``, whose wrist rows grow as
    ``1 / sin q5`` near the wrist singularity and turn with the joints. With ``kinematics`` every frame adds
    its *nominal steps* (``steps``: the damped least-squares joint step of the nominal model to the next
    desired pose, and the joint speeds of the desired twist, in action units, over ``kinematics["scale"]``),
    so the MLP corrects a step it is given rather than inverting the Jacobian itself. They read the
    observation and the nominal model only, as a controller does; an MLP without them does not learn that
    inverse across the configurations of the near-singular references (their students drifted off at 150-300
    mm where their teacher tracks at 0.15 mm).

    Args:
        observation_space: The student's observation space: (frame_stack * (39 + 7 k) + commands * 6,), k the
            previewed poses of each frame.
        mean: Per-entry offsets (``normalisation``); default 0.
        scale: Per-entry scales; default the observation's training scale, tiled over the frames (1 for the
            commands, already in [-1, 1]).
        trig: Append ``sin q, cos q`` of each frame (12 features a frame).
        commands: Past actions at the end of the input (``History``).
        preview_steps: The env option ``preview_steps`` = k of the observations it reads (a student of the MPC
            reads the reference ahead as its teacher does).
        kinematics: ``nominal_kinematics`` of the robot (with a ``"scale"`` of 12 entries a frame,
            ``kinematic_scale``; default 1): append each frame's 12 nominal steps. None (the default, and every
            student saved before them): none.
        privileged: Entries after the commands that are the episode's true parameters, already normalised
            (``ur3_gym.imitation.adaptation.hidden_parameters``): the upper bound of adaptation, a student given
            the truth (0, the default: none; a student that reads them acts only where the truth is given).
    """

    def __init__(self, observation_space: gym.spaces.Box, mean=None, scale=None, trig: bool = True,
                 commands: int = 0, preview_steps: int = 0, kinematics: dict | None = None,
                 privileged: int = 0) -> None:  # fmt: skip
        size = int(np.prod(observation_space.shape))
        width = observation_size(preview_steps)
        inputs = size - 6 * commands - privileged
        if commands < 0 or privileged < 0 or inputs % width or inputs < width:
            raise ValueError(f"StudentFeatures: expected k * {width} + {commands} * 6 + {privileged} entries (k >= 1 "
                             f"frames of preview_steps={preview_steps}, {commands} commands, {privileged} "
                             f"privileged), got {size}")  # fmt: skip
        frames = inputs // width
        steps = 12 * frames if kinematics is not None else 0
        super().__init__(observation_space, features_dim=size + (12 * frames if trig else 0) + steps)
        mean = np.zeros(size) if mean is None else np.asarray(mean, dtype=np.float64)
        if scale is None:
            scale = np.concatenate([input_scale(frames, commands, preview_steps), np.ones(privileged)])
        scale = np.asarray(scale, dtype=np.float64)
        if mean.shape != (size,) or scale.shape != (size,) or not (scale > 0).all():
            raise ValueError(f"StudentFeatures: expected mean and positive scale of {size} entries")
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("inv_scale", torch.as_tensor(1.0 / scale, dtype=torch.float32))
        joints = np.concatenate([np.arange(_Q.start, _Q.stop) + width * f for f in range(frames)]) if trig else []
        self.register_buffer("joints", torch.as_tensor(np.asarray(joints, dtype=np.int64)))
        # A Python bool fixed here, not the buffer's length read in forward: a branch on a tensor's shape is what
        # torch.jit.trace warns about (the export traces this module), and this one never changes after __init__.
        self.trig = bool(len(joints))
        self.frames, self.width = frames, width
        self.kinematics = kinematics is not None  # a Python bool, as ``trig``
        if self.kinematics:
            self.nominal = _NominalSteps(kinematics)
            step_scale = np.asarray(kinematics.get("scale", np.ones(steps)), dtype=np.float64)
            if step_scale.shape != (steps,) or not (step_scale > 0).all():
                raise ValueError(f"StudentFeatures: expected a positive kinematics['scale'] of {steps} entries "
                                 f"(12 a frame)")  # fmt: skip
            self.register_buffer("inv_step_scale", torch.as_tensor(1.0 / step_scale, dtype=torch.float32))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Normalised observations, then ``sin q, cos q``, then the nominal steps."""
        x = (observations - self.mean) * self.inv_scale
        parts = [x]
        if self.trig:
            q = observations[:, self.joints]
            parts += [torch.sin(q), torch.cos(q)]
        if self.kinematics:
            parts.append(self.steps(observations) * self.inv_step_scale)
        return torch.cat(parts, dim=1) if len(parts) > 1 else x

    def steps(self, observations: torch.Tensor) -> torch.Tensor:
        """Every frame's 12 nominal steps (``_NominalSteps``), unscaled: (n, 12 * frames)."""
        frames = observations[:, : self.frames * self.width].reshape(-1, self.width)  # one row per frame
        return self.nominal(frames).reshape(-1, 12 * self.frames)


class _NominalSteps(torch.nn.Module):
    """The nominal steps of observations (one frame a row): ``StudentFeatures``' and ``kinematic_scale``'s.

    For a row's joints q, its measured flange pose (p, Q), the next desired pose (p*, Q*) and the desired twist
    (v, w): the geometric Jacobian J of the nominal DH table, then the damped least squares
    ``(J^T J + damping^2 I)^-1 J^T u`` of ``u = [p* - p; 2 e_o(Q*, Q)]`` (the step to the next desired pose, as the
    CLIK laws and the privileged teacher's first Newton step take it) over ``dt qd_max``, and of ``u = [v; w]``
    over ``qd_max``: 12 numbers in action units, clipped to ``_STEP_CLIP``. In float64; the solve is
    ``torch.linalg.solve``, or an unrolled Cholesky while exporting to ONNX (which has no solver).
    """

    def __init__(self, kinematics: dict) -> None:
        super().__init__()
        table = {k: np.asarray(kinematics[k], dtype=np.float64) for k in ("d", "a", "alpha", "offset", "qd_max")}
        if any(v.shape != (6,) for v in table.values()) or not (table["qd_max"] > 0).all():
            raise ValueError("StudentFeatures: kinematics needs six d, a, alpha, offset and positive qd_max")
        dt = float(kinematics["control_period"])
        ca, sa = np.cos(table["alpha"]), np.sin(table["alpha"])
        links = np.zeros((6, 4, 4))  # M_i = Tz(d_i) Tx(a_i) Rx(alpha_i)
        links[:, 0, 0], links[:, 0, 3], links[:, 3, 3] = 1.0, table["a"], 1.0
        links[:, 1, 1], links[:, 1, 2], links[:, 2, 1], links[:, 2, 2], links[:, 2, 3] = ca, -sa, sa, ca, table["d"]
        self.register_buffer("links", torch.as_tensor(links))
        self.register_buffer("offset", torch.as_tensor(table["offset"]))
        self.register_buffer("embed", torch.as_tensor(np.eye(4)[:, :2].copy()))
        self.register_buffer("lift", torch.as_tensor(np.diag([0.0, 0.0, 1.0, 1.0])))
        inv = np.concatenate([1.0 / (dt * table["qd_max"]), 1.0 / table["qd_max"]])
        self.register_buffer("inv_units", torch.as_tensor(inv.reshape(2, 6).T.copy()))  # (6, 2): fb, ff columns
        damping = float(kinematics.get("damping", NOMINAL_DAMPING))
        self.register_buffer("damped", torch.as_tensor(damping**2 * np.eye(6)))  # damping^2 I

    def forward(self, frames: torch.Tensor) -> torch.Tensor:  # noqa: D102
        o = frames.double()
        J = _jacobian(o[:, _Q] + self.offset, self.links, self.embed, self.lift)
        pose, target = o[:, _POSE[0] : _POSE[1]], o[:, _NEXT[0] : _NEXT[1]]
        step = torch.cat([target[:, :3] - pose[:, :3], 2.0 * _orientation_error(target[:, 3:], pose[:, 3:])], dim=1)
        u = torch.stack([step, o[:, _TWIST[0] : _TWIST[1]]], dim=2)  # (n, 6, 2)
        Jt = J.transpose(1, 2)
        A = Jt @ J + self.damped
        x = _spd_solve(A, Jt @ u) * self.inv_units
        return x.transpose(1, 2).reshape(-1, 12).clamp(-_STEP_CLIP, _STEP_CLIP).float()


def _jacobian(theta, links, embed, lift) -> torch.Tensor:
    """Geometric Jacobians (n, 6, 6) of a DH chain ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` (base frame).

    The columns ``[z_{i-1} x (p - o_{i-1}); z_{i-1}]`` of ``ur3_gym.kinematics.jacobian``, from the chain's
    products of the link transforms ``Rz(theta_i) M_i`` (``links``: the constant (6, 4, 4) ``M_i``; ``embed``
    (4, 2) and ``lift`` (4, 4) place a 2 x 2 rotation in a 4 x 4 transform).
    """
    c, s = torch.cos(theta), torch.sin(theta)
    turn = torch.stack([c, -s, s, c], dim=-1).reshape(theta.shape[0], 6, 2, 2)
    A = (embed @ turn @ embed.T + lift) @ links  # (n, 6, 4, 4)
    T = A[:, 0]
    frames = [T]
    for i in range(1, 5):
        T = T @ A[:, i]
        frames.append(T)
    tip = (T @ A[:, 5])[:, None, :3, 3]
    inner = torch.stack(frames, dim=1)  # the frames of joints 2..6
    z0 = torch.zeros_like(inner[:, :1, :3, 2])
    base_axis = torch.cat([z0[..., :2], z0[..., 2:] + 1.0], dim=-1)  # the base's z axis, joint 1's
    axes = torch.cat([base_axis, inner[:, :, :3, 2]], dim=1)
    arm = tip - torch.cat([z0, inner[:, :, :3, 3]], dim=1)
    return torch.cat([_cross(axes, arm), axes], dim=-1).transpose(1, 2)


def _cross(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Cross products along the last axis (of 3), by index gathers (which ONNX exports, unlike ``linalg.cross``)."""
    return u[..., [1, 2, 0]] * v[..., [2, 0, 1]] - u[..., [2, 0, 1]] * v[..., [1, 2, 0]]


def _orientation_error(desired: torch.Tensor, actual: torch.Tensor) -> torch.Tensor:
    """``kinematics.quaternion_error`` of (n, 4) quaternions ``(w, x, y, z)``, each normalised first."""
    qd = desired / torch.linalg.vector_norm(desired, dim=1, keepdim=True)
    qe = actual / torch.linalg.vector_norm(actual, dim=1, keepdim=True)
    eta_d, eps_d, eta_e, eps_e = qd[:, :1], qd[:, 1:], qe[:, :1], qe[:, 1:]
    err = eta_e * eps_d - eta_d * eps_e - _cross(eps_d, eps_e)
    eta = eta_d * eta_e + torch.sum(eps_d * eps_e, dim=1, keepdim=True)
    return torch.where(eta < 0.0, -err, err)


def _spd_solve(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """``A^-1 B`` for symmetric positive definite (n, 6, 6) ``A`` and (n, 6, k) ``B``.

    ``torch.linalg.solve``; while exporting to ONNX (no solver op there) the same solve by an unrolled Cholesky
    factorisation and two triangular substitutions, of products and square roots only.
    """
    if not torch.onnx.is_in_onnx_export():
        return torch.linalg.solve(A, B)
    rows = torch.arange(6)
    cols: list[torch.Tensor] = []
    for j in range(6):  # L's columns: A = L L^T
        v = A[:, :, j]
        if j:
            C = torch.stack(cols, dim=2)
            v = v - (C @ C[:, j, :].unsqueeze(2)).squeeze(2)
        cols.append(v / torch.sqrt(v[:, j : j + 1]) * (rows >= j).to(A.dtype))
    L = torch.stack(cols, dim=2)
    y: list[torch.Tensor] = []
    for j in range(6):  # L y = B
        r = B[:, j] if not j else B[:, j] - (L[:, j, :j].unsqueeze(1) @ torch.stack(y, dim=1)).squeeze(1)
        y.append(r / L[:, j, j : j + 1])
    x: list[torch.Tensor] = [y[0]] * 6
    for j in reversed(range(6)):  # L^T x = y
        r = y[j] if j == 5 else y[j] - (L[:, j + 1 :, j].unsqueeze(1) @ torch.stack(x[j + 1 :], dim=1)).squeeze(1)
        x[j] = r / L[:, j, j : j + 1]
    return torch.stack(x, dim=1)


def nominal_kinematics(robot, control_period: float, damping: float = NOMINAL_DAMPING) -> dict:
    """``StudentFeatures``' ``kinematics`` of a robot model: its nominal DH table, speed limits, control period.

    Args:
        robot: The robot model (``ur3_gym.robots.RobotSpec``: ``dh``, ``qd_max_array``), the nominal one.
        control_period: Seconds between two actions (the env's ``dt``).
        damping: The damped least squares' damping.

    Returns:
        A JSON-able dict (it goes into the model's saved ``policy_kwargs``); add ``"scale"``
        (``kinematic_scale``).
    """
    dh = robot.dh
    return {"d": [float(v) for v in dh.d], "a": [float(v) for v in dh.a], "alpha": [float(v) for v in dh.alpha],
            "offset": [float(v) for v in dh.offset], "qd_max": [float(v) for v in robot.qd_max_array],
            "control_period": float(control_period), "damping": float(damping)}  # fmt: skip


def kinematic_scale(obs: np.ndarray, kinematics: dict, commands: int = 0, preview_steps: int = 0,
                    floor: float = _STEP_FLOOR) -> list[float]:  # fmt: skip
    """The scale of each frame's nominal steps over (stacked) observations: their deviation, floored.

    Args:
        obs: (n, k * (39 + 7 p) + commands * 6) inputs (``History``), p = ``preview_steps``.
        kinematics: ``nominal_kinematics``.
        commands: Past actions at the end of each input.
        preview_steps: The previewed poses of each frame.
        floor: The smallest scale [action units].

    Returns:
        12 scales a frame, as a list (``kinematics["scale"]``).
    """
    obs = np.asarray(obs, dtype=np.float32)
    space = gym.spaces.Box(-np.inf, np.inf, (obs.shape[1],), np.float32)
    features = StudentFeatures(space, trig=False, commands=commands, preview_steps=preview_steps,
                               kinematics={k: v for k, v in kinematics.items() if k != "scale"})  # fmt: skip
    with torch.no_grad():
        steps = torch.cat([features.steps(torch.as_tensor(obs[i : i + 65536]))
                           for i in range(0, len(obs), 65536)]).numpy()  # fmt: skip
    return np.maximum(steps.std(axis=0, dtype=np.float64), floor).tolist()


def input_scale(frames: int, commands: int = 0, preview_steps: int = 0) -> np.ndarray:
    """The training scale of a student's input: each frame's fields (``training_scale``), then 1 per command."""
    frame = training_scale(preview_steps).astype(np.float64)
    return np.concatenate([np.tile(frame, frames), np.ones(6 * commands)])


def normalisation(obs: np.ndarray, floor: float = 0.1, commands: int = 0,
                  preview_steps: int = 0) -> tuple[list[float], list[float]]:  # fmt: skip
    """Per-entry mean and scale of (stacked) observations: the deviation, floored at ``floor`` x the field's scale.

    The scale is the standard deviation of the entry over ``obs``, but at least ``floor`` times the training
    scale of its field (``ur3_gym.env.observation.training_scale``).

    Args:
        obs: (n, k * (39 + 7 p) + commands * 6) inputs (``History``), p = ``preview_steps``.
        floor: Fraction of the training scale below which a deviation is not taken (constant entries, the
            micrometre errors of an expert).
        commands: Past actions at the end of each input.
        preview_steps: The previewed poses of each frame.

    Returns:
        ``(mean, scale)`` as lists (JSON-able: they go into the model's saved ``policy_kwargs``).
    """
    obs = np.asarray(obs, dtype=np.float64)
    base = input_scale((obs.shape[1] - 6 * commands) // observation_size(preview_steps), commands, preview_steps)
    return obs.mean(axis=0).tolist(), np.maximum(obs.std(axis=0), floor * base).tolist()


class StudentActorCritic(ActorCriticPolicy):
    """SB3's ``ActorCriticPolicy`` with an adaptation head: the episode's hidden parameters from the actor's trunk.

    The head is one linear layer on the actor's last hidden layer (``mlp_extractor.forward_actor``), the features
    the action head reads: trained beside the action (``ur3_gym.imitation.learners.fit``'s auxiliary loss), it
    makes the trunk carry an estimate of the arm (RMA's adaptation module, as an auxiliary target of one
    network). The action never reads it: the exported network and ``predict`` are the action path alone.

    Args:
        *args: ``ActorCriticPolicy``'s.
        hidden_parameters: Outputs of the head (``ur3_gym.imitation.adaptation.PARAMETER_NAMES``' count).
        **kwargs: ``ActorCriticPolicy``'s.
    """

    def __init__(self, *args, hidden_parameters: int = 0, **kwargs) -> None:
        if int(hidden_parameters) < 1:
            raise ValueError(f"StudentActorCritic: expected hidden_parameters >= 1, got {hidden_parameters}")
        self.hidden_parameters = int(hidden_parameters)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:  # before _build makes the optimizer: the head's weights are in it
        super()._build_mlp_extractor()
        self.hidden_head = torch.nn.Linear(self.mlp_extractor.latent_dim_pi, self.hidden_parameters)


class Student(BaseAlgorithm):
    """An imitation student: an SB3 ``ActorCriticPolicy`` trained by regression on expert actions (``fit``).

    ``learn`` is not its training (there is no reward to learn from): ``dagger`` and ``fit`` of this module are.
    It saves and loads like every SB3 model; ``predict(obs, deterministic=True)`` is the policy's mean action.

    Args:
        policy: "MlpPolicy" (``ActorCriticPolicy``), "AdaptationPolicy" (``StudentActorCritic``) or the class.
        env: Unused (a student is built from spaces); kept for SB3's ``load``.
        learning_rate: Adam's initial learning rate (``fit`` schedules it).
        policy_kwargs: The policy's arguments (net_arch, activation_fn, features extractor).
        spaces: ``(observation_space, action_space)``: the student's input and the env's action space.
        seed: Seed of the network's initialisation.
        device: Torch device ("cpu").
    """

    policy_aliases = {"MlpPolicy": ActorCriticPolicy, "AdaptationPolicy": StudentActorCritic}

    def __init__(self, policy="MlpPolicy", env=None, learning_rate: float = 1e-3, policy_kwargs: dict | None = None,
                 spaces: tuple[gym.spaces.Box, gym.spaces.Box] | None = None, seed: int | None = None,
                 device: str = "cpu", _init_setup_model: bool = True) -> None:  # fmt: skip
        super().__init__(policy, env=None, learning_rate=learning_rate, policy_kwargs=policy_kwargs, device=device,
                         seed=seed, support_multi_env=True)  # fmt: skip
        if spaces is not None:
            self.observation_space, self.action_space = spaces
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule,
                                        **self.policy_kwargs).to(self.device)  # fmt: skip

    def learn(self, *args, **kwargs):
        """Not how a student trains: use ``ur3_gym.imitation.learners``' ``dagger`` or ``fit`` (or ``train.py``)."""
        raise NotImplementedError(f"{type(self).__name__} learns by regression: see ur3_gym.imitation.learners")

    def trunk(self, obs: torch.Tensor) -> torch.Tensor:
        """The actor's last hidden layer of a batch of observations: what the action and adaptation heads read."""
        policy = self.policy
        return policy.mlp_extractor.forward_actor(policy.extract_features(obs, policy.pi_features_extractor))

    def mean_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """The policy's mean action (before the action space's clipping) of a batch of observations."""
        return self.policy.action_net(self.trunk(obs))

    def actions_and_parameters(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The mean actions and the adaptation head's estimate of the hidden parameters, from one trunk pass.

        Raises:
            ValueError: The student has no adaptation head (``StudentArchitecture.hidden_parameters`` 0).
        """
        head = getattr(self.policy, "hidden_head", None)
        if head is None:
            raise ValueError(f"{type(self).__name__}: no adaptation head (trained without an adaptation target)")
        latent = self.trunk(obs)
        return self.policy.action_net(latent), head(latent)

    @property
    def privileged_inputs(self) -> int:
        """Entries of the episode's true parameters at the end of its input (0: it reads the observations only)."""
        return int((getattr(self, IMITATION_ATTRIBUTE, None) or {}).get("privileged_inputs", 0))

    @property
    def frame_stack(self) -> int:
        """Observations the student reads at once (1: the current one)."""
        width = observation_size(self.preview_steps)
        size = int(np.prod(self.observation_space.shape)) - 6 * self.command_history - self.privileged_inputs
        return size // width

    @property
    def preview_steps(self) -> int:
        """The previewed poses of each observation it reads (the env option it needs; 0: none)."""
        return PolicyIO.from_dict(getattr(self, IO_ATTRIBUTE, None) or {}).preview_steps

    @property
    def command_history(self) -> int:
        """Past actions the student reads beside its observations (0: none)."""
        return int((getattr(self, IMITATION_ATTRIBUTE, None) or {}).get("command_history", 0))


class BC(Student):
    """A behaviour-cloning student (``Student``): regression on the expert's own episodes."""


class DAgger(Student):
    """A DAgger student (``Student``): regression on the expert's labels of the states the student visits."""


_CLASSES = {"bc": BC, "dagger": DAgger}


@dataclass(frozen=True)
class StudentArchitecture:
    """What a student reads and the network that reads it (``make_student``).

    Attributes:
        frame_stack: Observations it reads at once (>= 1).
        net_arch: Hidden layer widths of the policy's MLP (the value head is unused: a single linear layer).
        activation: A key of ``ACTIVATIONS``.
        command_history: Past actions it reads beside the observations (>= 0; ``History``).
        preview_steps: The env option of the observations it reads (>= 0): a student of the MPC reads the
            reference ahead, as its teacher. The model's ``IO_ATTRIBUTE`` records it (as every model's), so that
            the evaluation builds its env with that preview.
        kinematics: ``StudentFeatures``' nominal steps (``nominal_kinematics`` with its ``kinematic_scale``);
            None: none (the students before them).
        hidden_parameters: Outputs of an adaptation head on the actor's trunk (``StudentActorCritic``), trained
            to estimate the episode's hidden parameters; 0: none (the policy is SB3's ``ActorCriticPolicy``).
        privileged_inputs: Entries of the episode's true parameters appended to its input (``StudentFeatures``'
            ``privileged``): the upper bound of adaptation, which acts only where the env's truth is given.
    """

    frame_stack: int = 1
    net_arch: tuple[int, ...] = (256, 256)
    activation: str = "silu"
    command_history: int = 0
    preview_steps: int = 0
    kinematics: dict | None = None
    hidden_parameters: int = 0
    privileged_inputs: int = 0

    def check(self) -> None:
        """Raise ValueError naming the first bad field."""
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation {self.activation!r}: expected one of {list(ACTIVATIONS)}")
        for name, low in (("frame_stack", 1), ("command_history", 0), ("hidden_parameters", 0),
                          ("privileged_inputs", 0)):  # fmt: skip
            value = getattr(self, name)
            if int(value) != value or value < low:
                raise ValueError(f"{name}: expected an integer >= {low}, got {value}")
        PolicyIO(preview_steps=self.preview_steps)  # checks it: an integer >= 0


def make_student(algo: str, architecture: StudentArchitecture | None = None, mean=None, scale=None,
                 learning_rate: float = 1e-3, seed: int = 0, **fields) -> Student:  # fmt: skip
    """A fresh student for the tracking envs' action space.

    Args:
        algo: "bc" or "dagger".
        architecture: What it reads and its network (default ``StudentArchitecture()``).
        mean: ``StudentFeatures``' offsets (``normalisation`` of the first data); default 0.
        scale: Its scales; default the training scale.
        learning_rate: Adam's initial learning rate.
        seed: Seed of the initialisation.
        **fields: ``StudentArchitecture`` fields that replace the architecture's
            (``make_student("dagger", frame_stack=2, command_history=2)``).

    Returns:
        The student (its ``IMITATION_ATTRIBUTE`` holds the algorithm, frame stack and command history; callers
        add the expert).
    """
    if algo not in _CLASSES:
        raise ValueError(f"algo {algo!r}: expected one of {list(_CLASSES)}")
    arch = dataclasses.replace(architecture or StudentArchitecture(), **fields)
    arch.check()
    io = PolicyIO(preview_steps=arch.preview_steps)
    frames, commands, privileged = int(arch.frame_stack), int(arch.command_history), int(arch.privileged_inputs)
    size = observation_size(io.preview_steps) * frames + 6 * commands + privileged
    spaces = (gym.spaces.Box(-np.inf, np.inf, (size,), np.float32), gym.spaces.Box(-1.0, 1.0, (6,), np.float32))
    extractor = {"mean": mean, "scale": scale, "commands": commands}
    # Each only when set: the saved policy_kwargs of a student without it stay as they were.
    if io.preview_steps:
        extractor["preview_steps"] = io.preview_steps
    if arch.kinematics is not None:
        extractor["kinematics"] = dict(arch.kinematics)
    if privileged:
        extractor["privileged"] = privileged
    kwargs = {"net_arch": {"pi": [int(w) for w in arch.net_arch], "vf": []},
              "activation_fn": activation_class(arch.activation), "features_extractor_class": StudentFeatures,
              "features_extractor_kwargs": extractor}  # fmt: skip
    policy = "MlpPolicy"
    if arch.hidden_parameters:
        policy, kwargs["hidden_parameters"] = "AdaptationPolicy", int(arch.hidden_parameters)
    model = _CLASSES[algo](policy, learning_rate=learning_rate, policy_kwargs=kwargs, spaces=spaces, seed=seed)
    record = {"algo": algo, "frame_stack": frames, "command_history": commands}
    if privileged:
        record["privileged_inputs"] = privileged
    setattr(model, IMITATION_ATTRIBUTE, record)
    if io.preview_steps:
        setattr(model, IO_ATTRIBUTE, io.as_dict())
    return model


# ---------------------------------------------------------------------------------------------- memory


class StudentPolicy:
    """A student with memory as a policy of the env's own observation (SB3's ``predict``).

    It keeps each batch row's last observations and actions (``History``): call it once per control step,
    with ``episode_start`` where an episode begins (the phase-0 observation of a reset counts as one too); the
    actions it returns are the commands it remembers (the env executes them, clipped).

    Args:
        model: The student.
    """

    def __init__(self, model: Student) -> None:
        self.model = model
        commands = model.command_history
        # One frame's width from the input's size: a student's, or an exported student network's (its metadata).
        width = (int(np.prod(model.observation_space.shape)) - 6 * commands) // model.frame_stack
        self.history = History(model.frame_stack, commands, width)
        self._actor = deterministic_actor(model)  # predict's actions without its per-call upkeep

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The action(s) (6,) or (n, 6) of an observation (39 + 7 k,) or a batch (n, 39 + 7 k)."""
        obs = np.asarray(observation, dtype=np.float32)
        memory = self.history.push(obs, episode_starts(obs, episode_start))
        action, _ = self._actor.predict(memory, deterministic=True)
        self.history.record(action)
        return (action[0] if obs.ndim == 1 else action), state

    def __repr__(self) -> str:
        return (f"StudentPolicy({type(self.model).__name__}, frame_stack={self.model.frame_stack}, "
                f"command_history={self.history.commands})")  # fmt: skip


def student_policy(model: Student):
    """The policy that acts for a student in an env: the model (``deterministic_actor``), or a ``StudentPolicy``.

    Raises:
        ValueError: The student reads the episode's true parameters (``privileged_inputs``): only a policy that
            reads the env's truth acts for it (``ur3_gym.imitation.adaptation.informed_student``).
    """
    if getattr(model, "privileged_inputs", 0):  # an exported network (policies.exported.Network) has none
        raise ValueError("this student is given the episode's true parameters (train.py --privileged-inputs): it acts "
                         "only where the env's truth is read; score it as "
                         "python:ur3_gym.imitation.adaptation:informed_student:model=PATH")  # fmt: skip
    if model.frame_stack == 1 and model.command_history == 0:
        return deterministic_actor(model)
    return StudentPolicy(model)
