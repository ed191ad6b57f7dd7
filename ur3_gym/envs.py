"""Gymnasium environments: track a Cartesian reference with a UR arm's flange.

The environment joins separate parts: the simulator (``ur3_gym.sim``: joints in, joint states out), the task
(``ur3_gym.tasks``: which references), the robot (``ur3_gym.robots``) and the task logic written once for one
env and for a batch (``ur3_gym.tracking``: observation, reward, success, termination, start state).
Controllers read only the observation.

One env class per registered task is generated here (``UR3LineTrackingEnv``, ...); ``ENV_CLASSES`` maps the
env ids to them. No code branches on a task's name.
"""

from __future__ import annotations

import math
import os
import textwrap
import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ur3_gym import tracking
from ur3_gym import trajectories as traj
from ur3_gym.observation import OBS_LAYOUT, OBS_SIZE, markdown_table, obs_slice, observation_bounds
from ur3_gym.robots import get_robot
from ur3_gym.sim import make_sim
from ur3_gym.tasks import TASKS, Task

__all__ = ["OBS_LAYOUT", "OBS_SIZE", "UR3TrackingEnv", "ENV_CLASSES", "obs_slice"]


def _check_arguments(sim, render_mode, control_freq, orientation_weight, init_noise, timing, modes) -> None:
    if sim not in ("pybullet", "kinematic"):
        raise ValueError(f"sim: expected 'pybullet' or 'kinematic', got {sim!r}")
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode: expected None or one of {modes}, got {render_mode!r}")
    if not (np.isfinite(control_freq) and control_freq > 0):
        raise ValueError(f"control_freq: expected a positive frequency in Hz, got {control_freq}")
    for name, value in (("orientation_weight", orientation_weight), ("init_noise", init_noise)):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name}: expected a finite number >= 0, got {value}")
    if timing not in traj.TIMING_LAWS:
        raise ValueError(f"timing: expected one of {sorted(traj.TIMING_LAWS)}, got {timing!r}")


def configure_tracking(
    env,
    render_modes,
    *,
    sim,
    render_mode,
    randomize,
    control_freq,
    duration,
    timing,
    orientation_weight,
    init_noise,
    robot,
    physics_time_step,
    success_position_threshold,
    success_orientation_threshold,
    render_size,
) -> None:
    """Check the arguments shared by the single and the vector env and set the settings both derive from them.

    Sets ``robot``, ``render_mode``, ``randomize``, ``control_freq``, ``dt``, ``timing``, ``orientation_weight``,
    ``init_noise``, the success thresholds, ``render_size``, ``duration``, ``_default_n_steps`` and
    ``_fixed_reference`` (the task's, sized for the robot) on ``env``, whose class sets ``task``.
    ``physics_time_step`` is checked where the PyBullet simulator is built.

    Raises:
        ValueError: A bad argument, with what was expected.
    """
    _check_arguments(sim, render_mode, control_freq, orientation_weight, init_noise, timing, render_modes)
    env.robot = get_robot(robot)
    env.render_mode = render_mode
    env.randomize = bool(randomize)
    env.control_freq = float(control_freq)
    env.dt = 1.0 / env.control_freq
    env.timing = timing
    env.orientation_weight = float(orientation_weight)
    env.init_noise = float(init_noise)
    env.success_position_threshold = float(success_position_threshold)
    env.success_orientation_threshold = float(success_orientation_threshold)
    env.render_size = tuple(render_size)
    env.duration = float(env.task.duration_for(env.robot) if duration is None else duration)
    env._default_n_steps = episode_steps(env.duration, env.control_freq)
    env._fixed_reference = env.task.fixed_reference(env.robot, env.duration, env.timing)


def episode_steps(duration: float, control_freq: float) -> int:
    """Number of control steps of a reference of ``duration`` seconds, checked against the bound.

    Raises:
        ValueError: ``duration`` not positive, or longer than ``tracking.MAX_EPISODE_STEPS`` steps.
    """
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration: expected a positive number of seconds, got {duration}")
    n_steps = max(1, round(duration * control_freq))
    if n_steps > tracking.MAX_EPISODE_STEPS:
        raise ValueError(
            f"duration: expected at most {tracking.MAX_EPISODE_STEPS} control steps "
            f"({tracking.MAX_EPISODE_STEPS / control_freq:g} s at {control_freq:g} Hz), got {duration} s "
            f"({n_steps} steps)"
        )
    return n_steps


class UR3TrackingEnv(gym.Env):
    """Track a Cartesian reference with a UR arm's flange by commanding joint velocities.

    Shared implementation of the generated per-task classes (``UR3LineTrackingEnv``, ...); see their
    docstrings for the spaces, reward and arguments.

    Args:
        sim: "pybullet" (dynamics) or "kinematic" (exact integration of the commanded speeds).
        render_mode: None, "rgb_array" or "human".
        randomize: Draw a new random reference from ``np_random`` at each reset instead of the fixed one.
        control_freq: Control frequency [Hz].
        duration: Length of the reference [s]; None for the task's default on this robot.
        timing: Timing law of the reference ("quintic", "trapezoidal", "linear").
        orientation_weight: Weight w of the orientation error in the reward [m/rad].
        init_noise: Half-width of the uniform perturbation of the initial joints [rad].
        robot: Robot model name (a key of ``ur3_gym.robots.ROBOTS``).
        physics_time_step: PyBullet time step [s]; the control period must be a multiple of it.
        success_position_threshold: Position error [m] under which a step counts as on track.
        success_orientation_threshold: Orientation error [rad] under which a step counts as on track.
        render_size: (width, height) of ``rgb_array`` frames.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 25}

    task: Task | None = None  # set by the generated subclasses

    def __init__(
        self,
        sim: str = "pybullet",
        render_mode: str | None = None,
        randomize: bool = False,
        control_freq: float = 25.0,
        duration: float | None = None,
        timing: str = "quintic",
        orientation_weight: float = 0.1,
        init_noise: float = 0.0,
        robot: str = "ur3",
        physics_time_step: float = 0.005,
        success_position_threshold: float = 0.005,
        success_orientation_threshold: float = math.radians(5.0),
        render_size: tuple[int, int] = (480, 360),
    ) -> None:
        if self.task is None:
            raise TypeError("UR3TrackingEnv is abstract: make a registered id (ur3_gym.ENV_IDS)")
        self._init_kwargs = {
            "sim": sim,
            "render_mode": render_mode,
            "randomize": randomize,
            "control_freq": control_freq,
            "duration": duration,
            "timing": timing,
            "orientation_weight": orientation_weight,
            "init_noise": init_noise,
            "robot": robot,
            "physics_time_step": physics_time_step,
            "success_position_threshold": success_position_threshold,
            "success_orientation_threshold": success_orientation_threshold,
            "render_size": render_size,
        }
        configure_tracking(self, self.metadata["render_modes"], **self._init_kwargs)
        self.sim_backend = sim
        # Per-instance copy: never mutate the class-level dict.
        self.metadata = {**type(self).metadata, "render_fps": self.control_freq}
        self.n_steps = self._default_n_steps
        self.sim = self._make_sim(physics_time_step)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        low, high = observation_bounds(self.robot)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)

        self._dh = self.robot.dh
        self._qd_max = self.robot.qd_max_array
        self._q_min = self.robot.q_min_array
        self._q_max = self.robot.q_max_array
        self.reference: traj.Reference | None = self._fixed_reference
        self._fixed_table: tracking.ReferenceTable | None = None
        self._table: tracking.ReferenceTable | None = None
        self._k = 0
        self._reference_drawn = False

    def _make_sim(self, physics_time_step: float):
        gui = self.render_mode == "human"
        if gui and not os.environ.get("DISPLAY"):
            # Headless machines (CI, servers) still run a human-mode env, e.g. under gymnasium's checker.
            gym.logger.warn("render_mode='human' needs a display ($DISPLAY is not set): no window will open")
            gui = False
        if self.sim_backend == "kinematic":
            return make_sim("kinematic", spec=self.robot, time_step=self.dt, substeps=1, gui=gui)
        substeps = round(self.dt / physics_time_step)
        if substeps < 1 or abs(substeps * physics_time_step - self.dt) > 1e-9:
            raise ValueError(
                f"physics_time_step: the control period {self.dt} s must be a whole multiple of it, "
                f"got {physics_time_step} s"
            )
        return make_sim("pybullet", spec=self.robot, time_step=physics_time_step, substeps=substeps, gui=gui)

    # ---------------------------------------------------------------------------------------------- reference

    def _reference_table(self, options: dict | None) -> tracking.ReferenceTable:
        """The reference of the next episode: the user's (``options["reference"]``), a random or the fixed one."""
        user = (options or {}).get("reference")
        if user is not None:
            self.reference = None
            return tracking.user_reference_table(user, self._default_n_steps, self.dt, self._dh)
        if self.randomize:
            self.reference = self.task.random_reference(self.np_random, self.robot, self.duration, self.timing)
            return tracking.tabulate_reference(self.reference, self._default_n_steps, self.dt)
        if self._fixed_table is None:  # the fixed reference's table is built once
            self._fixed_table = tracking.tabulate_reference(self._fixed_reference, self._default_n_steps, self.dt)
        self.reference = self._fixed_reference
        return self._fixed_table

    # ---------------------------------------------------------------------------------------------- gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode on the reference's first pose; see the class docstring.

        Args:
            seed: Seed of ``np_random``.
            options: ``{"reference": poses}`` tracks a user reference this episode: an array
                (n_steps + 1, 4, 4) of desired flange poses in the DH base frame at the control instants (the
                episode lasts n_steps), or a callable t -> (4, 4) sampled at the env's control instants.
                It is checked against the workspace like the built-in references.

        Returns:
            ``(observation, info)``.
        """
        super().reset(seed=seed)
        self._table = self._reference_table(options)
        self.n_steps = self._table.n_steps
        q0 = tracking.start_joints(self._table.T[0], self.robot, self.np_random, self.init_noise)
        self.sim.reset(q0)
        self._k = 0
        self._reference_drawn = False
        obs, info = self._observe(clipped=0)
        if self.render_mode == "human":
            self._render_human()
        return obs, info

    def step(self, action):
        """Apply normalised joint velocities for one control period; see the class docstring."""
        if self._table is None:
            raise RuntimeError("step() called before reset(): call reset() first")
        a = np.asarray(action, dtype=float)
        if a.shape != (6,):
            raise ValueError(f"action: expected shape (6,), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action: expected finite values in [-1, 1], got {a.tolist()}")
        if self._k >= self.n_steps:
            raise RuntimeError("step() called after the episode ended; call reset()")
        clipped = int(np.count_nonzero((a > 1.0) | (a < -1.0)))
        if clipped:
            a = np.clip(a, -1.0, 1.0)
        self.sim.set_joint_velocities(a * self._qd_max)
        self.sim.step()
        self._k += 1
        obs, info = self._observe(clipped)
        terminated = info["joint_limit_violation"] or bool(info["self_collision"])
        truncated = self._k >= self.n_steps and not terminated
        reward = tracking.reward(info["position_error"], info["orientation_error"], self.orientation_weight)
        if self.render_mode == "human":
            self._render_human()
        return obs, reward, terminated, truncated, info

    def _observe(self, clipped: int):
        k, table = self._k, self._table
        nxt = min(k + 1, self.n_steps)
        q, qd = self.sim.joint_state()
        obs, pos_err, ori_err, T = tracking.observe(
            q, qd, (table.p[k], table.Q[k], table.twist[k]), (table.p[nxt], table.Q[nxt]), k / self.n_steps, self._dh
        )
        info = {
            "time": k * self.dt,
            "position_error": pos_err,
            "orientation_error": ori_err,
            "desired_pose": table.T[k].copy(),
            "actual_pose": T,
            "action_clipped": clipped,
            "joint_limit_violation": bool(tracking.joint_limit_violation(q, self._q_min, self._q_max)),
            "self_collision": self.sim.self_contacts() if k > 0 else [],
            "is_success": bool(
                tracking.success(
                    pos_err, ori_err, self.success_position_threshold, self.success_orientation_threshold
                )
            ),
        }
        return obs, info

    # ---------------------------------------------------------------------------------------------- copies

    def __getstate__(self) -> dict:
        """Constructor arguments and the episode state: a copy builds its own simulator from them."""
        return {
            "init_kwargs": self._init_kwargs,
            "sim": self.sim.get_state(),
            "episode": {
                "_table": self._table,
                "n_steps": self.n_steps,
                "_k": self._k,
                "reference": self.reference,
                "_fixed_table": self._fixed_table,
            },
            "np_random": None if self._np_random is None else self._np_random.bit_generator.state,
            "np_random_seed": self._np_random_seed,
        }

    def __setstate__(self, state: dict) -> None:
        """Rebuild the env from its arguments (a new simulator) and put it in the saved state."""
        self.__init__(**state["init_kwargs"])
        self.__dict__.update(state["episode"])
        self.sim.set_state(state["sim"])
        if state["np_random"] is not None:
            rng = np.random.Generator(np.random.PCG64())
            rng.bit_generator.state = state["np_random"]
            self._np_random = rng
        self._np_random_seed = state["np_random_seed"]

    # ---------------------------------------------------------------------------------------------- render

    def _show_reference(self) -> None:
        if self._table is None:
            return
        if not self._reference_drawn:
            self.sim.show_reference(path=self._table.p[:: max(1, self.n_steps // 100)])
            self._reference_drawn = True
        self.sim.show_reference(target=self._table.p[min(self._k, self.n_steps)])

    def _render_human(self) -> None:
        self._show_reference()
        if self.sim_backend == "kinematic":
            self.sim.render(*self.render_size)  # moves the arm in the GUI
        time.sleep(self.dt)

    def render(self):
        """An (H, W, 3) uint8 frame with the reference path and the current target, in ``rgb_array`` mode."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        self._show_reference()
        if self.render_mode == "rgb_array":
            return self.sim.render(*self.render_size)
        return None

    def close(self) -> None:
        """Close the simulator; safe to call twice."""
        self.sim.close()


_ENV_DOC = """

    ## Description
{description}

    ## Action Space
    ``Box(-1, 1, (6,), float32)``: joint velocities normalised by the robot's speed limits
    (``RobotSpec.qd_max``; on the UR3 pi rad/s for joints 0-2 and 2 pi rad/s for the wrists, on the UR5
    pi rad/s for all). Values outside [-1, 1] are clipped (counted in ``info["action_clipped"]``); NaN or inf
    raise ValueError.

    ## Observation Space
    ``Box(({obs_size},), float32)``, defined by the table ``ur3_gym.observation.OBS_FIELDS`` (bounds, training
    scales). Frames: the DH base frame of ``ur3_gym.kinematics`` (ROS ``base_link`` turned by Rz(pi));
    quaternions (w, x, y, z).

{obs_table}

    The desired twist is the mean over the coming period (the finite difference of the desired poses),
    so that a discrete-time controller's feedforward moves exactly onto the next desired pose.

    ## Rewards
    ``r = -(|e_p| + w * e_o)`` after each step, with ``|e_p|`` the position error [m], ``e_o`` the angle [rad]
    of the rotation between desired and actual orientation (from the quaternion error) and ``w`` =
    ``orientation_weight``. ``info`` carries ``position_error`` [m], ``orientation_error`` [rad],
    ``desired_pose`` and ``actual_pose`` (4x4), ``time`` [s], ``action_clipped``, ``joint_limit_violation``,
    ``self_collision`` (pairs of links in contact) and ``is_success`` (both errors under the thresholds).

    ## Starting State
    The joints of the analytic-IK solution of the reference's first pose nearest the robot's home pose
    ``RobotSpec.home_q`` = (0, -90, 90, -90, -90, 0) deg (shoulder lifted, elbow up, wrist down), within the
    joint limits, plus a uniform perturbation of +-``init_noise`` rad per joint; zero joint velocities.

    ## Episode End
    * Truncation: the end of the reference, after ``round(duration * control_freq)`` steps (at most
      ``ur3_gym.tracking.MAX_EPISODE_STEPS`` = {max_steps}), or n_steps for a user reference of n_steps + 1 poses.
    * Termination: a joint outside its position limits (``info["joint_limit_violation"]``), or, in the
      PyBullet backend, two links of the arm in contact (``info["self_collision"]``).

    ## Arguments
    | Argument | Default | Description |
    |---|---|---|
    | `sim` | `"pybullet"` | `"pybullet"`: dynamics, motors within the efforts; `"kinematic"`: exact integration |
    | `render_mode` | `None` | `None`, `"rgb_array"` (headless TinyRenderer frames) or `"human"` (PyBullet GUI) |
    | `randomize` | `False` | `False`: the fixed benchmark reference; `True`: a random one from `np_random` each reset |
    | `control_freq` | `25.0` | control frequency [Hz] (0.04 s per step, as panda-gym) |
    | `duration` | `None` | length of the reference [s]; `None`: {default_duration} s on the UR3 (x speed ratio) |
    | `timing` | `"quintic"` | timing law: `"quintic"`, `"trapezoidal"` or `"linear"` |
    | `orientation_weight` | `0.1` | weight w of the orientation error in the reward [m/rad] |
    | `init_noise` | `0.0` | half-width of the uniform initial joint perturbation [rad] |
    | `robot` | `"ur3"` | robot model (a key of `ur3_gym.robots.ROBOTS`) |
    | `physics_time_step` | `0.005` | PyBullet time step [s]; the control period must be a whole multiple |
    | `success_position_threshold` | `0.005` | position error [m] under which a step is on track |
    | `success_orientation_threshold` | `0.08726646259971647` | orientation error [rad] (5 deg) for on track |
    | `render_size` | `(480, 360)` | width and height of `rgb_array` frames |

    ## Version History
    * v0: initial release.
"""


_DESCRIPTION = (
    "A UR arm (the UR3 by default; any model of ``ur3_gym.robots.ROBOTS`` with ``robot=``), simulated with "
    "PyBullet dynamics or exact kinematics, must make its flange (DH frame 6) follow {summary} in position and "
    "orientation: by default {benchmark_text}; with ``randomize=True`` a random one each reset; with "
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
        default_duration=task.default_duration,
    )
    return type(name, (UR3TrackingEnv,), {"task": task, "__doc__": doc, "__module__": __name__})


# env id -> class, one per registered task; each class is also a module attribute (string entry points).
ENV_CLASSES: dict[str, type[UR3TrackingEnv]] = {}
for _task in TASKS.values():
    _cls = _env_class(_task)
    globals()[_cls.__name__] = _cls
    ENV_CLASSES[_task.env_id] = _cls
    __all__.append(_cls.__name__)
