"""Experts that label states for imitation: the classical controllers, and a privileged teacher.

The design behind it: ``docs/design.md``, section ``ur3_gym.imitation.teachers``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ur3_gym import controllers
from ur3_gym import kinematics as kin
from ur3_gym.controllers import Controller, adaptive_dls_velocities
from ur3_gym.env.observation import episode_starts, obs_slice
from ur3_gym.realism import CommandPipeline, Realism

__all__ = [
    "PRIVILEGED_TEACHERS",
    "ControllerExpert",
    "Expert",
    "ExpertPolicy",
    "PrivilegedTeacher",
    "batch_truth",
    "check_expert_spec",
    "expert_env_options",
    "jacobian_tables",
    "make_expert",
    "privileged_policy",
]

_Q = obs_slice("q")
_P_NEXT = obs_slice("desired_position")
_Q_NEXT = obs_slice("desired_quaternion")
_V = obs_slice("desired_linear_velocity")
_W = obs_slice("desired_angular_velocity")

# name -> the spec arguments of the privileged teacher and their defaults (``privileged-clik:horizon=3``).
PRIVILEGED_TEACHERS: dict[str, dict[str, float]] = {
    "privileged-clik": {"horizon": 2.0, "iterations": 3.0, "damping": 0.05, "eps": 0.05},
}


def _batch(obs) -> np.ndarray:
    """Observations as an (N, 39 + 7 k) float64 batch (a single one as N = 1), whatever the preview."""
    obs = np.asarray(obs, dtype=float)
    return obs.reshape(-1, obs.shape[-1])


class Expert:
    """An expert that labels a batch of states; subclasses implement ``act``.

    Attributes:
        spec: The spec it was built from.
        privileged: Whether it reads the truth (``act`` then needs ``truth``).
    """

    spec: str = ""
    privileged: bool = False

    def act(self, obs: np.ndarray, episode_start: np.ndarray, truth: dict | None = None) -> np.ndarray:
        """Actions (N, 6) float32 in [-1, 1] for observations (N, 39); rows of ``episode_start`` start afresh.

        Args:
            obs: Observations of N envs.
            episode_start: (N,) bools: the rows whose episode begins with this observation.
            truth: ``privileged()`` of the same N envs (batch form: ``batch_truth`` for a single env); only a
                privileged expert reads it.
        """
        raise NotImplementedError

    def executed(self, actions: np.ndarray) -> None:
        """The actions (N, 6) the envs received after the last ``act`` (the expert's own, or a student's)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.spec!r})"


class ControllerExpert(Expert):
    """A built-in controller as an expert: the observation and the nominal model only, as when it is scored.

    The controller labels the whole batch in one call of its law (``Controller.actions``, batched by
    construction), once per step; a stateful one (``clik-delay-compensated``) keeps its history per row.

    Args:
        controller: The controller (``controllers.make(spec, env)``).
        spec: Its spec, for the record.
    """

    def __init__(self, controller: Controller, spec: str = "") -> None:
        self.controller = controller
        self.spec = spec or repr(controller)

    @property
    def robot(self):
        """The controller's robot (``controllers.check_robot`` reads it)."""
        return self.controller.robot

    def act(self, obs, episode_start, truth=None):  # noqa: D102
        obs = _batch(obs)  # (N, 39 + 7 k): the MPC reads the previewed poses
        return self.controller.actions(obs, np.asarray(episode_start, dtype=bool))

    def executed(self, actions) -> None:
        """The actions the arm received (a student's, where it acted): a stateful controller records them."""
        self.controller.executed(actions)


def jacobian_tables(q: np.ndarray, d, a, alpha, offset) -> tuple[np.ndarray, np.ndarray]:
    """Flange poses and geometric Jacobians of a batch whose rows each have their own DH table.

    The chain of ``kinematics.fk_tables`` (``A_i = Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``), with the
    Jacobian's columns ``[z_{i-1} x (p - o_{i-1}); z_{i-1}]`` as ``kinematics.jacobian`` builds them.

    Args:
        q: Joint angles (N, 6) [rad].
        d: Link offsets (N, 6) [m], a row per table.
        a: Link lengths (N, 6) [m].
        alpha: Link twists (N, 6) [rad].
        offset: Joint offsets (N, 6) [rad].

    Returns:
        ``(T, J)``: poses (N, 4, 4) and Jacobians (N, 6, 6) in the DH base frame.
    """
    q = np.asarray(q, dtype=float)
    n = len(q)
    theta = (q + offset).T
    cq, sq = np.cos(theta), np.sin(theta)
    ca_all, sa_all = np.cos(np.asarray(alpha).T), np.sin(np.asarray(alpha).T)
    a_all, d_all = np.asarray(a).T, np.asarray(d).T
    P = np.zeros((3, n))
    X, Y, Z = np.tile([[1.0], [0.0], [0.0]], n), np.tile([[0.0], [1.0], [0.0]], n), np.tile([[0.0], [0.0], [1.0]], n)
    zs, os_ = [], []
    for i in range(6):
        zs.append(Z)
        os_.append(P)
        c, s, ca, sa = cq[i], sq[i], ca_all[i], sa_all[i]
        u = c * X + s * Y
        w = s * X - c * Y
        P = P + a_all[i] * u + d_all[i] * Z
        X, Y, Z = u, sa * Z - ca * w, sa * w + ca * Z
    T = np.zeros((n, 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = X.T, Y.T, Z.T, P.T
    T[:, 3, 3] = 1.0
    J = np.empty((n, 6, 6))
    for j in range(6):
        J[:, :3, j] = np.cross(zs[j].T, (P - os_[j]).T)
        J[:, 3:, j] = zs[j].T
    return T, J


def batch_truth(truth: dict) -> dict:
    """A single env's ``privileged()`` in the batch form of the vector env's (a leading axis of one)."""
    out = dict(truth)
    for key in ("q", "qd", "flange", "pending"):
        out[key] = np.asarray(truth[key])[None]
    out["dh"] = [truth["dh"]]
    return out


class PrivilegedTeacher(Expert):
    """CLIK on the true robot with a model of the commands in flight: a teacher that reads the truth.

    What it reads: from the observation only the reference (the desired pose of the next instant and the desired
    twist); from ``truth`` (``privileged()``) the true joints and speeds, each env's true DH table and flange
    pose, and the realism terms. What it does, each control step, for all N envs at once:

    1. The joint step to the next desired pose on the *true* table: ``dq_1`` from ``iterations`` Newton steps
       ``q <- q + J#(q) [p_next - p(q); 2 e_o(q)]`` of the true IK from the true joints (the adaptive DLS inverse
       ``J#`` near singularities), and the joint speed of the desired twist, ``qd_ref = J# v_d``. Targets for the next H
       instants: ``q*_h = q + dq_1 + (h - 1) dt qd_ref``.
    2. The commands in flight: a ``realism.CommandPipeline`` of the env's true delay (``action_delay`` plus the
       mean of its jitter: the per-command jitter draws are not in the truth), speed-loop lag, acceleration bound
       and control mode, fed the commands the envs really received (``executed``) and set to the true joints and
       speeds at every step (a Smith predictor of the true plant). It predicts the joints at the next H instants
       for a command held over them, ``q_h(u) = c_h + b_h u``: ``c_h`` with u = 0 and ``b_h`` from a unit command
       (exact where the pipeline is linear: velocity control without an acceleration bound).
    3. The command that best meets the targets over the horizon, ``u = sum_h b_h (q*_h - c_h) / sum_h b_h^2``,
       per joint, as an action ``u / qd_max`` clipped to [-1, 1].

    On the ideal arm with ``horizon=1`` this is the dead-beat IK on the true table (the analytic IK's law to
    second order); a longer horizon spreads a correction over H periods, which a lagging speed loop needs.

    Args:
        robot: The robot model (nominal): speed limits and control period come from it and ``control_period``.
        control_period: Seconds between two actions.
        horizon: H, the instants the command is chosen for (>= 1).
        iterations: Newton steps of the true IK (>= 1).
        damping: lambda_max of the adaptive DLS inverse.
        eps: Its singular-value threshold.
    """

    privileged = True

    def __init__(self, robot, control_period: float, horizon: int = 2, iterations: int = 3, damping: float = 0.05,
                 eps: float = 0.05, spec: str = "") -> None:  # fmt: skip
        for name, value in (("horizon", horizon), ("iterations", iterations)):
            if int(value) != value or value < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {value}")
        self.iterations = int(iterations)
        self.robot = robot
        self.dt = float(control_period)
        self.horizon = int(horizon)  # a float from a spec ("horizon=3") is checked whole above
        self.damping, self.eps = float(damping), float(eps)
        self.spec = spec or (f"privileged-clik:horizon={self.horizon},iterations={self.iterations},"
                             f"damping={damping:g},eps={eps:g}")
        self._qd_max = robot.qd_max_array
        self._pipe: CommandPipeline | None = None
        self._realism: Realism | None = None
        self._gain: np.ndarray | None = None  # b_h, (H,): the joints' response to a unit command held

    def _model(self, realism: Realism, n: int) -> Realism:
        """The pipeline model of the true terms (the jitter as its mean); (re)built for a new batch or terms."""
        model = dataclasses.replace(realism, action_delay=realism.action_delay + 0.5 * realism.action_delay_jitter,
                                    action_delay_jitter=0.0, preset="custom")  # fmt: skip
        if self._realism != model or self._pipe is None or self._pipe.n != n:
            self._realism = model
            self._pipe = CommandPipeline(model, n, self.dt, self._qd_max) if model.shapes_commands else None
            self._gain = None
        return model

    def _predict(self, u: np.ndarray) -> np.ndarray:
        """Joints (H, N, 6) at the next H instants for the command ``u`` (N, 6) [rad/s] held, from the model."""
        pipe = self._pipe
        saved = pipe.get_state()
        out = []
        for _ in range(self.horizon):
            pipe.send(u / self._qd_max, None)
            pipe.begin_period()
            pipe.advance(self.dt)
            pipe.end_period()
            out.append(pipe.q.copy())
        pipe.set_state(saved)
        return np.stack(out)

    def act(self, obs, episode_start, truth=None):  # noqa: D102
        if truth is None:
            raise ValueError("privileged-clik: a privileged teacher needs the truth (env.unwrapped.privileged())")
        obs = _batch(obs)  # (N, 39 + 7 k): the previewed poses, if any, are not read
        n = len(obs)
        q, qd = np.asarray(truth["q"], dtype=float), np.asarray(truth["qd"], dtype=float)
        self._model(truth["realism"], n)
        tables = truth["dh"]
        d, a, alpha, off = (np.array([getattr(t, c) for t in tables]) for c in ("d", "a", "alpha", "offset"))
        Q_next = obs[:, _Q_NEXT] / np.linalg.norm(obs[:, _Q_NEXT], axis=1, keepdims=True)
        q1, J0 = q.copy(), None
        for _ in range(self.iterations):  # Newton on the true table: one step is off by ~|dq|^2 (0.04 mm here)
            T, J = jacobian_tables(q1, d, a, alpha, off)
            J0 = J if J0 is None else J0
            Q1 = kin.quaternion_from_rotation(T[:, :3, :3])
            step = np.concatenate([obs[:, _P_NEXT] - T[:, :3, 3], 2.0 * kin.quaternion_error(Q_next, Q1)], axis=1)
            q1 = q1 + adaptive_dls_velocities(J, step, self.damping, self.eps)
        dq1 = q1 - q
        qd_ref = adaptive_dls_velocities(J0, np.concatenate([obs[:, _V], obs[:, _W]], axis=1), self.damping, self.eps)
        h = np.arange(1, self.horizon + 1)[:, None, None]
        target = q + dq1 + (h - 1) * self.dt * qd_ref  # (H, N, 6)
        pipe = self._pipe
        if pipe is None:  # commands act at once and exactly: q_h = q + h dt u
            c, b = np.broadcast_to(q, target.shape), (h * self.dt) * np.ones((1, n, 6))
        else:
            start = np.asarray(episode_start, dtype=bool).reshape(-1)
            if start.any():
                pipe.reset(np.flatnonzero(start), q[start])
            pipe.q, pipe.qd = q.copy(), qd.copy()  # the truth replaces the model's own integration
            c = self._predict(np.zeros((n, 6)))
            if self._gain is None:  # the same for every joint and env in a linear pipeline
                self._gain = (self._predict(np.ones((n, 6))) - c)[:, 0, 0]
            b = self._gain[:, None, None]
        u = np.sum(b * (target - c), axis=0) / np.sum(b * b, axis=0)
        return np.clip(u / self._qd_max, -1.0, 1.0).astype(np.float32)

    def executed(self, actions) -> None:
        """Send the received commands through the pipeline model (the commands in flight)."""
        pipe = self._pipe
        if pipe is None:
            return
        pipe.send(np.clip(np.asarray(actions, dtype=float), -1.0, 1.0), None)
        pipe.begin_period()
        pipe.advance(self.dt)
        pipe.end_period()


class ExpertPolicy:
    """An expert as a policy of one env (SB3's ``predict``): for collecting its own episodes (datasets, scores).

    A privileged expert reads the env's truth (``env.unwrapped.privileged()``) at every call; the action it
    returns is the one the env receives (``executed``). Call it once per step, in order.

    Args:
        expert: The expert.
        env: The single env it acts in.
    """

    def __init__(self, expert: Expert, env) -> None:
        self.expert = expert
        self.env = env
        self._started = False

    @property
    def robot(self):
        """The robot the expert was built for (``controllers.check_robot``)."""
        return getattr(self.expert, "robot", None)

    def reset(self) -> None:
        """Start a new episode at the next call. Having it makes the policy stateful for the evaluation.

        A stateful policy of one observation at a time plays its episodes in turn in its own env
        (``policies.user.is_batchable``): on the batched path this env would never step, and a privileged
        expert would read the truth of an arm standing still.
        """
        self._started = False

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The expert's action (6,) for one observation (39,).

        ``episode_start=None`` is not a start (SB3's convention); a new episode is also seen by its phase-0
        observation, and the first call always starts one.
        """
        start = episode_starts(np.asarray(observation)[None], episode_start)
        if not self._started:
            start[:], self._started = True, True
        truth = batch_truth(self.env.unwrapped.privileged()) if self.expert.privileged else None
        action = self.expert.act(np.asarray(observation)[None], start, truth)
        self.expert.executed(action)
        return action[0], state

    def __repr__(self) -> str:
        return f"ExpertPolicy({self.expert.spec!r})"


def privileged_policy(env, **arguments) -> ExpertPolicy:
    """The privileged teacher as a policy of one env, for ``python:`` specs: the reachable ceiling of a track.

    ``python:ur3_gym.imitation.teachers:privileged_policy:horizon=2`` scores it like any policy (episode by
    episode: it reads its own env's truth, so no batched path can share it).

    Args:
        env: The env it acts in.
        **arguments: The teacher's arguments (``horizon``, ``damping``, ``eps``: ``make_expert``).
    """
    spec = "privileged-clik" + (":" + ",".join(f"{k}={v}" for k, v in arguments.items()) if arguments else "")
    return ExpertPolicy(make_expert(spec, env), env)


def _parse_args(text: str, name: str, allowed: dict[str, float]) -> dict[str, float]:
    args = dict(allowed)
    rest = text.partition(":")[2]
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq or key not in allowed:
            raise ValueError(f"expert {text!r}: expected arguments key=value with key in {sorted(allowed)}, "
                             f"got {item!r}")
        try:
            args[key] = float(value)
        except ValueError:
            raise ValueError(f"expert {text!r}: expected a number for {key}, got {value!r}") from None
    return args


def check_expert_spec(spec: str) -> str:
    """``spec`` if it names an expert (a built-in controller spec or a privileged teacher) with valid arguments.

    Raises:
        ValueError: An unknown name or argument, or a value that is not a number.
    """
    name = str(spec).partition(":")[0]
    if name in PRIVILEGED_TEACHERS:
        _parse_args(spec, name, PRIVILEGED_TEACHERS[name])
    elif name in controllers.BUILTIN_CONTROLLERS:
        controllers.parse_controller_spec(spec, label="expert")
    else:
        valid = [*controllers.BUILTIN_CONTROLLERS, *PRIVILEGED_TEACHERS]
        raise ValueError(f"expert {spec!r}: unknown expert {name!r}; expected a built-in controller spec or a "
                         f"privileged teacher, one of {valid}")  # fmt: skip
    return spec


def expert_env_options(spec: str) -> dict:
    """The env options an expert spec needs (the MPC's preview of its horizon; ``{}`` for the others).

    The students' envs are built with them, so that the student reads what its teacher reads.

    Raises:
        ValueError: An unknown spec or argument (``check_expert_spec``).
    """
    check_expert_spec(spec)
    if str(spec).partition(":")[0] in PRIVILEGED_TEACHERS:
        return {}
    return controllers.required_env_options(spec)


def make_expert(spec: str, env) -> Expert:
    """The expert of a spec, for an env (single, wrapped or the native vector env): its robot and period.

    Args:
        spec: A built-in controller spec (``clik-adaptive-dls:gain=10``, ``analytic-ik``, ...: the observation
            only) or a privileged teacher (``privileged-clik[:horizon=H,damping=L,eps=E]``: reads the truth).
        env: The env it labels.

    Returns:
        The expert.

    Raises:
        ValueError: An unknown spec or argument.
    """
    check_expert_spec(spec)
    name = str(spec).partition(":")[0]
    if name in PRIVILEGED_TEACHERS:
        args = _parse_args(spec, name, PRIVILEGED_TEACHERS[name])
        base = getattr(env, "unwrapped", env)
        return PrivilegedTeacher(base.robot, base.dt, args["horizon"], args["iterations"], args["damping"], args["eps"],
                                 spec=spec)
    return ControllerExpert(controllers.make(spec, env), spec)

