"""Gymnasium environments: track a Cartesian reference with a UR arm's flange.

The environment joins separate parts: the simulator (``ur3_gym.sim``: joints in, joint states out), the task
(``ur3_gym.tasks``: which references), the robot (``ur3_gym.robots``) and the task logic written once for one
env and for a batch (``ur3_gym.env.laws``: observation, reward, success, termination, start state).
Controllers read only the observation.

One env class per registered task is generated here (``UR3LineTrackingEnv``, ...); ``ENV_CLASSES`` maps the
env ids to them. No code branches on a task's name.
"""

from __future__ import annotations

import os
import textwrap
import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ur3_gym.env import laws as tracking
from ur3_gym.env import options as env_options
from ur3_gym.env.core import TrackingCore, episode_steps
from ur3_gym.env.observation import OBS_LAYOUT, OBS_SIZE, markdown_table, obs_slice, observation_bounds
from ur3_gym.env.options import EnvConfig, env_signature
from ur3_gym.names import did_you_mean
from ur3_gym.sim import backend, make_sim
from ur3_gym.tasks import TASKS, Task
from ur3_gym.tasks import references as traj

__all__ = ["OBS_LAYOUT", "OBS_SIZE", "UR3TrackingEnv", "ENV_CLASSES", "RESET_OPTIONS", "episode_steps", "obs_slice"]



class UR3TrackingEnv(gym.Env):
    """Track a Cartesian reference with a UR arm's flange by commanding joint velocities (or increments).

    Shared implementation of the generated per-task classes (``UR3LineTrackingEnv``, ...); see their
    docstrings for the spaces, reward and arguments. The arguments are those of ``ur3_gym.env.options.ENV_OPTIONS``
    (checked there); every behaviour of a step and a reset is the tracking core's (``ur3_gym.env.core``), for one
    env: this class adds Gymnasium's API, the generator, rendering and copies.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 25}

    task: Task | None = None  # set by the generated subclasses

    def __init__(self, **kwargs) -> None:
        if self.task is None:
            raise TypeError("UR3TrackingEnv is abstract: make a registered id (ur3_gym.ENV_IDS)")
        self.config = EnvConfig.from_kwargs(kwargs, self.metadata["render_modes"])
        c = self.config
        c.expose(self)
        self.sim_backend = c.sim
        self._backend = backend(c.sim)
        # Per-instance copy: never mutate the class-level dict.
        self.metadata = {**type(self).metadata, "render_fps": self.control_freq}
        self.sim = self._make_sim(c.physics_time_step)
        # A batched backend is integrated by the core itself (its simulator only draws); another steps its own.
        self.core = TrackingCore(c, self.task, 1, None if self._backend.batched else self.sim)
        self.duration = self.core.duration
        self._default_n_steps = self.core.default_n_steps
        self.n_steps = self._default_n_steps
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        low, high = observation_bounds(self.robot, c.preview_steps)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.table: tracking.ReferenceTable | None = None
        self._started = False
        self._reference_drawn = False

    __init__.__signature__ = env_signature()

    def _make_sim(self, physics_time_step: float):
        gui = self.render_mode == "human"
        if gui and not os.environ.get("DISPLAY"):
            # Headless machines (CI, servers) still run a human-mode env, e.g. under gymnasium's checker.
            gym.logger.warn("render_mode='human' needs a display ($DISPLAY is not set): no window will open")
            gui = False
        if self._backend.batched:  # draws only: the core integrates a batched backend
            return make_sim(self.sim_backend, spec=self.robot, time_step=self.dt, substeps=1, gui=gui)
        substeps = round(self.dt / physics_time_step)
        if substeps < 1 or abs(substeps * physics_time_step - self.dt) > 1e-9:
            raise ValueError(
                f"physics_time_step: the control period {self.dt} s must be a whole multiple of it, "
                f"got {physics_time_step} s"
            )
        return make_sim(self.sim_backend, spec=self.robot, time_step=physics_time_step, substeps=substeps, gui=gui,
                        realism=self.realism)

    @property
    def reference(self) -> traj.Reference | None:
        """The built-in reference of the current episode (None for a user reference)."""
        return self.core.references[0]

    def privileged(self) -> dict:
        """The truth, for a privileged teacher only: true joints, true DH table, true flange pose, the terms.

        The observation never holds it and the classical controllers never read it (``TrackingCore.privileged``
        lists the keys; here each for the one env: ``q`` (6,), ``dh`` a ``DHTable``, ``flange`` (4, 4)).
        """
        truth = self.core.privileged()
        return {key: (value[0] if key in ("q", "qd", "dh", "flange", "pending") else value)
                for key, value in truth.items()}

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The true joint positions [rad] and velocities [rad/s], (6,) copies."""
        return self.core.q[0].copy(), self.core.qd[0].copy()

    # ---------------------------------------------------------------------------------------------- gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode on the reference's first pose; see the class docstring.

        Args:
            seed: Seed of ``np_random``.
            options: ``{"reference": poses}`` tracks a user reference this episode: an array
                (n_steps + 1, 4, 4) of desired flange poses in the DH base frame at the control instants (the
                episode lasts n_steps), or a callable t -> (4, 4) sampled at the env's control instants.
                It is checked against the workspace like the built-in references. Other keys are refused.

        Returns:
            ``(observation, info)``.
        """
        super().reset(seed=seed)
        options = check_reset_options(options, RESET_OPTIONS)
        core = self.core
        core.reset_env(0, self.np_random, options.get("reference"))
        self.table = core.bank.fixed if core.slot[0] == 0 else core.last_table
        self.n_steps = int(core.n_steps[0])
        self._started = True
        self._reference_drawn = False
        obs, info = self._observe(0)
        if self.render_mode == "human":
            self._render_human()
        return obs, info

    def step(self, action):
        """Apply one normalised action for one control period; see the class docstring."""
        if not self._started:
            raise RuntimeError("step() called before reset(): call reset() first")
        a = np.asarray(action, dtype=float)
        if a.shape != (6,):
            raise ValueError(f"action: expected shape (6,), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action: expected finite values in [-1, 1], got {a.tolist()}")
        core = self.core
        if core.k[0] >= self.n_steps:
            raise RuntimeError("step() called after the episode ended; call reset()")
        clipped = core.apply(a[None])
        obs, info = self._observe(int(clipped[0]))
        terminated = bool(info["joint_limit_violation"]) or bool(info["self_collision"])  # a bool, not a 0-d array
        truncated = bool(core.k[0] >= self.n_steps) and not terminated
        reward = float(core.rewards(info["position_error"], info["orientation_error"]))
        if self.render_mode == "human":
            self._render_human()
        return obs, reward, terminated, truncated, info

    def _observe(self, clipped: int):
        core = self.core
        obs, info, _ = core.observe_one(clipped)
        info["desired_pose"] = self.table.T[int(core.k[0])].copy()
        # The names of the links in contact stay out of info (core.contact_pairs): a key that appears only on
        # contact, holding a list of varying length, fails Minari's record_infos (every step must have the
        # reset's keys) and is an object array in Gymnasium's vector envs.
        return obs, info

    # ---------------------------------------------------------------------------------------------- copies

    def __getstate__(self) -> dict:
        """Constructor arguments and the episode state: a copy builds its own simulator from them."""
        return {
            "init_kwargs": self.config.kwargs(),
            "sim": None if self._backend.batched else self.sim.get_state(),
            "core": self.core.get_state(),
            "episode": {"table": self.table, "n_steps": self.n_steps, "_started": self._started},
            "np_random": None if self._np_random is None else self._np_random.bit_generator.state,
            "np_random_seed": self._np_random_seed,
        }

    def __setstate__(self, state: dict) -> None:
        """Rebuild the env from its arguments (a new simulator) and put it in the saved state."""
        self.__init__(**state["init_kwargs"])
        self.core.set_state(state["core"])
        self.__dict__.update(state["episode"])
        if state["sim"] is not None:
            self.sim.set_true_table(self.core.true_dh[0])
            self.sim.set_state(state["sim"])
        if state["np_random"] is not None:
            rng = np.random.Generator(np.random.PCG64())
            rng.bit_generator.state = state["np_random"]
            self._np_random = rng
        self._np_random_seed = state["np_random_seed"]

    # ---------------------------------------------------------------------------------------------- render

    def _show_reference(self) -> None:
        if self.table is None:
            return
        if not self._reference_drawn:
            self.sim.show_reference(path=self.table.p[:: max(1, self.n_steps // 100)])
            self._reference_drawn = True
        self.sim.show_reference(target=self.table.p[min(int(self.core.k[0]), self.n_steps)])

    def _sync_drawing(self) -> None:
        if self._backend.batched:  # the drawing arm shows the core's true joints
            self.sim.reset(self.core.q[0], self.core.qd[0])

    def _render_human(self) -> None:
        self._show_reference()
        if self._backend.batched:
            self._sync_drawing()
            self.sim.render(*self.render_size)  # moves the arm in the GUI
        time.sleep(self.dt)

    def render(self):
        """An (H, W, 3) uint8 frame with the reference path and the current target, in ``rgb_array`` mode."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        self._show_reference()
        if self.render_mode == "rgb_array":
            self._sync_drawing()
            return self.sim.render(*self.render_size)
        return None

    def close(self) -> None:
        """Close the simulator; safe to call twice."""
        self.sim.close()


# Keys ``reset(options=...)`` takes.
RESET_OPTIONS = ("reference",)


def check_reset_options(options, allowed) -> dict:
    """``options`` as a dict, with every key one of ``allowed`` (else a ValueError with close matches)."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise TypeError(f"options: expected a dict or None, got {type(options).__name__}")
    for key in options:
        if key not in allowed:
            raise ValueError(f"options: unknown key {key!r}; expected {list(allowed)}." + did_you_mean(key, allowed))
    return options


_ENV_DOC = """

    ## Description
{description}

    ## Action Space
    ``Box(-1, 1, (6,), float32)``: joint velocities normalised by the robot's speed limits
    (``RobotSpec.qd_max``; on the UR3 pi rad/s for joints 0-2 and 2 pi rad/s for the wrists, on the UR5
    pi rad/s for all). Values outside [-1, 1] are clipped (counted in ``info["action_clipped"]``); NaN or inf
    raise ValueError. With ``realism={{"control": "position"}}`` an action a is a joint position increment
    ``a * qd_max * dt`` for the period (the UR controller's servoj), within the same speed limits.

    ## Observation Space
    ``Box(({obs_size},), float32)``, defined by the table ``ur3_gym.env.observation.OBS_FIELDS`` (bounds, training
    scales). Frames: the DH base frame of ``ur3_gym.kinematics`` (ROS ``base_link`` turned by Rz(pi));
    quaternions (w, x, y, z).

{obs_table}

    The desired twist is the mean over the coming period (the finite difference of the desired poses),
    so that a discrete-time controller's feedforward moves exactly onto the next desired pose.

    ## Rewards
    ``r = -(|e_p| + w * e_o)`` after each step, with ``|e_p|`` the position error [m], ``e_o`` the angle [rad]
    of the rotation between desired and actual orientation (from the quaternion error) and ``w`` =
    ``orientation_weight``. ``info`` carries ``position_error`` [m], ``orientation_error`` [rad],
    ``desired_pose`` and ``actual_pose`` (the true flange pose, 4x4), ``q`` (the true joints), ``time`` [s],
    ``action_clipped``, ``joint_limit_violation``, ``self_collision`` (the number of pairs of links in
    contact; their link names are ``env.unwrapped.core.contact_pairs``), ``on_track`` (both errors under the
    thresholds at this step) and ``is_success`` (the episode so far: every step on track and no termination;
    on the last step, the episode's success as the evaluation defines it). Every step has these keys, each of
    a fixed shape and dtype (``ur3_gym.env.core.INFO_KEYS``): numbers are numpy scalars (float64, int64), flags
    0-d bool arrays, so that vector envs, replay buffers and dataset writers batch them into typed arrays.

    ## Starting State
    The joints of the analytic-IK solution of the reference's first pose nearest the robot's home pose
    ``RobotSpec.home_q`` = (0, -90, 90, -90, -90, 0) deg (shoulder lifted, elbow up, wrist down), within the
    joint limits, plus a uniform perturbation of +-``init_noise`` rad per joint; zero joint velocities.

    ## Episode End
    * Truncation: the end of the reference, after ``round(duration * control_freq)`` steps (at most
      ``ur3_gym.env.laws.MAX_EPISODE_STEPS`` = {max_steps}), or n_steps for a user reference of n_steps + 1 poses.
    * Termination: a joint outside its position limits (``info["joint_limit_violation"]``), or, in the
      PyBullet backend, two links of the arm in contact (``info["self_collision"]`` > 0).

    ## Arguments
    Keyword arguments (``ur3_gym.env.options.ENV_OPTIONS``: each is checked for its type and range; an unknown
    one is a TypeError with the close matches):

{arg_table}

    ## Realism
    ``realism`` (off by default) makes the simulated arm differ from the model the observation and the
    controllers know: calibration error of the DH table, encoder noise, bias and quantisation, an external
    pose tracker, command delay and jitter, speed-loop lag, an acceleration bound, position control
    (servoj) and, in PyBullet, a payload and joint friction and damping. Reward, metrics, success and the
    ``info`` errors always come from the true flange pose. ``help(ur3_gym.realism)`` documents every term,
    its unit, default and the source of its ``"typical"`` figure.

    ## Version History
    * v0: initial release.
"""


_DESCRIPTION = (
    "A UR arm (the UR3 by default; any model of ``ur3_gym.robots.ROBOTS`` with ``robot=``), simulated with "
    "PyBullet or MuJoCo dynamics or exact kinematics, must make its flange (DH frame 6) follow {summary} in "
    "position and orientation: by default {benchmark_text}; with ``randomize=True`` a random one each reset; with "
    '``reset(options={{"reference": poses}})`` the user\'s. The reference is timed: at each control instant it '
    "gives the desired pose and the desired twist. Classical controllers (``ur3_gym.controllers``) and learned "
    "agents act on the same observation and are scored by the same errors. On other robots the fixed reference "
    "is scaled: positions about the shoulder by the ratio of the reaches |a2| + |a3|, the duration by the ratio "
    "of the slowest joint speed limits (``ur3_gym.tasks.base``)."
)


def _indent(text: str, spaces_: int = 4) -> str:
    return "\n".join(" " * spaces_ + line for line in text.splitlines())


def _env_class(task: Task) -> type[UR3TrackingEnv]:
    name = f"UR3{task.env_name}TrackingEnv"
    description = _DESCRIPTION.format(summary=task.summary, benchmark_text=task.benchmark_text)
    doc = f"Track {task.summary} with a UR arm's flange (``{task.env_id}``)." + _ENV_DOC.format(
        description=textwrap.fill(description, width=114, initial_indent="    ", subsequent_indent="    "),
        obs_size=OBS_SIZE,
        obs_table=_indent(markdown_table()),
        max_steps=tracking.MAX_EPISODE_STEPS,
        arg_table=_indent(env_options.markdown_table()),
    )
    return type(name, (UR3TrackingEnv,), {"task": task, "__doc__": doc, "__module__": __name__})


# env id -> class, one per registered task; each class is also a module attribute (string entry points).
ENV_CLASSES: dict[str, type[UR3TrackingEnv]] = {}
for _task in TASKS.values():
    _cls = _env_class(_task)
    globals()[_cls.__name__] = _cls
    ENV_CLASSES[_task.env_id] = _cls
    __all__.append(_cls.__name__)
