"""Gymnasium environments: track a Cartesian line or circle with the UR3's flange.

The environment joins three separate parts: the simulator (``ur3_gym.sim``: joints in, joint states out),
the reference (``ur3_gym.trajectories``: desired pose and twist against time) and the kinematics
(``ur3_gym.kinematics``: flange pose and errors). Controllers read only the observation.
"""

from __future__ import annotations

import math
import os
import time

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ur3_gym import kinematics as kin
from ur3_gym import trajectories as traj
from ur3_gym.observation import OBS_LAYOUT, OBS_SIZE, obs_slice
from ur3_gym.robots import ROBOTS, RobotSpec
from ur3_gym.sim import make_sim

__all__ = ["OBS_LAYOUT", "OBS_SIZE", "UR3TrackingEnv", "UR3LineTrackingEnv", "UR3CircleTrackingEnv", "obs_slice"]


def _obs_bounds(spec: RobotSpec) -> tuple[np.ndarray, np.ndarray]:
    high = np.empty(OBS_SIZE)
    bounds = {
        "q": 4 * math.pi,  # beyond the +-2 pi limits: a violation ends the episode one step later at most
        "qd": 4 * spec.qd_max_array,  # PyBullet may overshoot the commanded speed briefly
        "position": 1.5,
        "quaternion": 1.0,
        "desired_position": 1.5,
        "desired_quaternion": 1.0,
        "desired_linear_velocity": 10.0,
        "desired_angular_velocity": 50.0,
        "position_error": 3.0,
        "orientation_error": 1.0,
        "phase": 1.0,
    }
    for name, value in bounds.items():
        high[obs_slice(name)] = value
    low = -high
    low[obs_slice("phase")] = 0.0
    return low.astype(np.float32), high.astype(np.float32)


def _rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis * angle) of (N, 3, 3) rotations, angles in [0, pi]."""
    Q = kin.quaternion_from_rotation(R)
    n = np.linalg.norm(Q[:, 1:], axis=-1)
    angle = 2.0 * np.arctan2(n, Q[:, 0])
    scale = np.where(n > 1e-15, angle / np.where(n > 1e-15, n, 1.0), 2.0)  # small-angle limit: 2 eps
    return Q[:, 1:] * scale[:, None]


class UR3TrackingEnv(gym.Env):
    """Track a Cartesian reference with the UR3 flange by commanding joint velocities.

    Shared implementation of ``UR3LineTrackingEnv`` and ``UR3CircleTrackingEnv``; see their docstrings.

    Args:
        sim: "pybullet" (dynamics) or "kinematic" (exact integration of the commanded speeds).
        render_mode: None, "rgb_array" or "human".
        randomize: Draw a new random reference from ``np_random`` at each reset instead of the fixed one.
        control_freq: Control frequency [Hz].
        duration: Length of the reference [s]; None for the task's default.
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

    task: str | None = None  # "line" or "circle": set by the subclasses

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
        if self.task not in ("line", "circle"):
            raise TypeError("UR3TrackingEnv is abstract: use UR3LineTrackingEnv or UR3CircleTrackingEnv")
        if sim not in ("pybullet", "kinematic"):
            raise ValueError(f"sim: expected 'pybullet' or 'kinematic', got {sim!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        if robot not in ROBOTS:
            raise ValueError(f"robot: expected one of {sorted(ROBOTS)}, got {robot!r}")
        if not (np.isfinite(control_freq) and control_freq > 0):
            raise ValueError(f"control_freq: expected a positive frequency in Hz, got {control_freq}")
        for name, value in (("orientation_weight", orientation_weight), ("init_noise", init_noise)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {value}")
        if timing not in traj.TIMING_LAWS:
            raise ValueError(f"timing: expected one of {sorted(traj.TIMING_LAWS)}, got {timing!r}")
        self.sim_backend = sim
        self.render_mode = render_mode
        self.randomize = bool(randomize)
        self.control_freq = float(control_freq)
        self.dt = 1.0 / self.control_freq
        self.timing = timing
        self.orientation_weight = float(orientation_weight)
        self.init_noise = float(init_noise)
        self.robot = ROBOTS[robot]
        self.success_position_threshold = float(success_position_threshold)
        self.success_orientation_threshold = float(success_orientation_threshold)
        self.render_size = tuple(render_size)
        # Per-instance copy: never mutate the class-level dict.
        self.metadata = {**type(self).metadata, "render_fps": self.control_freq}

        default = traj.BENCHMARK_LINE if self.task == "line" else traj.BENCHMARK_CIRCLE
        self.duration = float(default["duration"] if duration is None else duration)
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration: expected a positive number of seconds, got {duration}")
        self.n_steps = max(1, round(self.duration * self.control_freq))
        self._fixed_reference = self._make_fixed_reference()

        gui = render_mode == "human"
        if gui and not os.environ.get("DISPLAY"):
            # Headless machines (CI, servers) still run a human-mode env, e.g. under gymnasium's checker.
            gym.logger.warn("render_mode='human' needs a display ($DISPLAY is not set): no window will open")
            gui = False
        if sim == "pybullet":
            substeps = round(self.dt / physics_time_step)
            if substeps < 1 or abs(substeps * physics_time_step - self.dt) > 1e-9:
                raise ValueError(
                    f"physics_time_step: the control period {self.dt} s must be a whole multiple of it, "
                    f"got {physics_time_step} s"
                )
            self.sim = make_sim("pybullet", spec=self.robot, time_step=physics_time_step, substeps=substeps, gui=gui)
        else:
            self.sim = make_sim("kinematic", spec=self.robot, time_step=self.dt, substeps=1, gui=gui)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        low, high = _obs_bounds(self.robot)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)

        self._dh = self.robot.dh
        self._qd_max = self.robot.qd_max_array
        self._q_min = self.robot.q_min_array
        self._q_max = self.robot.q_max_array
        self.reference: traj.Reference = self._fixed_reference
        self._k = 0
        self._reference_drawn = False
        self._T_d: np.ndarray | None = None

    # ---------------------------------------------------------------------------------------------- reference

    def _make_fixed_reference(self) -> traj.Reference:
        if self.task == "line":
            return traj.benchmark_line(self.duration, self.timing, self.robot.dh)
        return traj.benchmark_circle(self.duration, self.timing, self.robot.dh)

    def _draw_reference(self) -> traj.Reference:
        draw = traj.random_line if self.task == "line" else traj.random_circle
        return draw(self.np_random, self.duration, self.timing, self.robot.dh)

    def _tabulate_reference(self) -> None:
        """Desired poses at every control instant and the mean twists between them, computed once per reset."""
        t = np.arange(self.n_steps + 1) * self.dt
        T = self.reference.poses(t)
        p, R = T[:, :3, 3], T[:, :3, :3]
        self._T_d = T
        self._p_d = p
        self._Q_d = kin.quaternion_from_rotation(R)
        twist = np.zeros((self.n_steps + 1, 6))  # the last instant has no next period: zero twist
        twist[:-1, :3] = np.diff(p, axis=0) / self.dt
        twist[:-1, 3:] = _rotation_log(R[1:] @ np.swapaxes(R[:-1], 1, 2)) / self.dt
        self._twist_d = twist

    # ---------------------------------------------------------------------------------------------- gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode on the reference's first pose; see the class docstring."""
        super().reset(seed=seed)
        if self.randomize:
            self.reference = self._draw_reference()
            self._tabulate_reference()
        elif self._T_d is None:  # the fixed reference's table is built once
            self._tabulate_reference()
        q0 = kin.ik_closest(self._T_d[0], traj.HOME_Q, self._dh, self._q_min, self._q_max)
        if self.init_noise > 0:
            q0 = np.clip(q0 + self.np_random.uniform(-self.init_noise, self.init_noise, 6), self._q_min, self._q_max)
        self.sim.reset(q0)
        self._k = 0
        self._reference_drawn = False
        obs, info = self._observe(clipped=0)
        if self.render_mode == "human":
            self._render_human()
        return obs, info

    def step(self, action):
        """Apply normalised joint velocities for one control period; see the class docstring."""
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
        reward = -(info["position_error"] + self.orientation_weight * info["orientation_error"])
        if self.render_mode == "human":
            self._render_human()
        return obs, reward, terminated, truncated, info

    def _observe(self, clipped: int):
        k = self._k
        nxt = min(k + 1, self.n_steps)
        q, qd = self.sim.joint_state()
        T, Q = kin.fk_with_quaternion(q, self._dh)
        p = T[:3, 3]
        e_p = self._p_d[k] - p
        e_o = kin.quaternion_error(self._Q_d[k], Q)
        # |e_o| = sin(theta / 2) (the error quaternion's scalar part is kept >= 0).
        ori_err = 2.0 * math.asin(min(1.0, math.sqrt(float(e_o @ e_o))))
        pos_err = math.sqrt(float(e_p @ e_p))
        obs = np.concatenate(
            (q, qd, p, Q, self._p_d[nxt], self._Q_d[nxt], self._twist_d[k], e_p, e_o, (k / self.n_steps,)),
            dtype=np.float32,
        )
        limit = bool(((q < self._q_min) | (q > self._q_max)).any())
        contacts = self.sim.self_contacts() if k > 0 else []
        info = {
            "time": k * self.dt,
            "position_error": pos_err,
            "orientation_error": ori_err,
            "desired_pose": self._T_d[k].copy(),
            "actual_pose": T,
            "action_clipped": clipped,
            "joint_limit_violation": limit,
            "self_collision": contacts,
            "is_success": pos_err <= self.success_position_threshold and ori_err <= self.success_orientation_threshold,
        }
        return obs, info

    # ---------------------------------------------------------------------------------------------- render

    def _show_reference(self) -> None:
        if not self._reference_drawn:
            self.sim.show_reference(path=self._p_d[:: max(1, self.n_steps // 100)])
            self._reference_drawn = True
        self.sim.show_reference(target=self._p_d[min(self._k, self.n_steps)])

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
    A UR3 arm ({backend_note}) must make its flange (the tool flange, DH frame 6) follow {task_text}
    in position and orientation. The reference is timed: at each control instant it gives the desired
    pose and the desired twist. Classical controllers (``ur3_gym.controllers``) and learned agents act on
    the same observation and are scored by the same errors.

    ## Action Space
    ``Box(-1, 1, (6,), float32)``: joint velocities normalised by the UR3 speed limits.

    | Index | Action | Unit | Scale |
    |---|---|---|---|
    | 0-2 | shoulder pan, shoulder lift, elbow velocity | rad/s | x pi (180 deg/s) |
    | 3-5 | wrist 1, 2, 3 velocity | rad/s | x 2 pi (360 deg/s) |

    Values outside [-1, 1] are clipped (counted in ``info["action_clipped"]``); NaN or inf raise ValueError.

    ## Observation Space
    ``Box((39,), float32)``; the fields and slices are in ``ur3_gym.envs.OBS_LAYOUT``. Frames: the DH base
    frame of ``ur3_gym.kinematics`` (ROS ``base_link`` turned by Rz(pi)); quaternions (w, x, y, z).

    | Index | Observation | Unit |
    |---|---|---|
    | 0-5 | joint positions q | rad |
    | 6-11 | joint velocities | rad/s |
    | 12-14 | flange position | m |
    | 15-18 | flange orientation quaternion | - |
    | 19-21 | desired position at the next control instant | m |
    | 22-25 | desired orientation quaternion at the next control instant | - |
    | 26-28 | desired linear velocity: mean over the next control period | m/s |
    | 29-31 | desired angular velocity: mean over the next control period | rad/s |
    | 32-34 | position error: desired position now minus flange position | m |
    | 35-37 | orientation error: quaternion error (Chiaverini & Siciliano) of desired now vs flange | - |
    | 38 | phase: time / duration | - |

    The desired twist is the mean over the coming period (the finite difference of the desired poses),
    so that a discrete-time controller's feedforward moves exactly onto the next desired pose.

    ## Rewards
    ``r = -(|e_p| + w * e_o)`` after each step, with ``|e_p|`` the position error [m], ``e_o`` the angle [rad]
    of the rotation between desired and actual orientation (from the quaternion error) and ``w`` =
    ``orientation_weight``. ``info`` carries ``position_error`` [m], ``orientation_error`` [rad],
    ``desired_pose`` and ``actual_pose`` (4x4), ``time`` [s], ``action_clipped``, ``joint_limit_violation``,
    ``self_collision`` (pairs of links in contact) and ``is_success`` (both errors under the thresholds).

    ## Starting State
    The joints of the analytic-IK solution of the reference's first pose nearest ``ur3_gym.trajectories.HOME_Q``
    = (0, -90, 90, -90, -90, 0) deg (shoulder lifted, elbow up, wrist down), within the joint limits, plus a
    uniform perturbation of +-``init_noise`` rad per joint; zero joint velocities.

    ## Episode End
    * Truncation: the end of the reference, after ``round(duration * control_freq)`` steps.
    * Termination: a joint outside its position limits (``info["joint_limit_violation"]``), or, in the
      PyBullet backend, two links of the arm in contact (``info["self_collision"]``).

    ## Arguments
    | Argument | Default | Description |
    |---|---|---|
    | `sim` | `"pybullet"` | `"pybullet"`: dynamics, motors within the efforts; `"kinematic"`: exact integration |
    | `render_mode` | `None` | `None`, `"rgb_array"` (headless TinyRenderer frames) or `"human"` (PyBullet GUI) |
    | `randomize` | `False` | `False`: the fixed benchmark reference; `True`: a random one from `np_random` each reset |
    | `control_freq` | `25.0` | control frequency [Hz] (0.04 s per step, as panda-gym) |
    | `duration` | `None` | length of the reference [s]; `None`: {default_duration} s |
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


class UR3LineTrackingEnv(UR3TrackingEnv):
    """Track a straight line with the UR3 flange (``UR3LineTracking-v0``)."""

    task = "line"


class UR3CircleTrackingEnv(UR3TrackingEnv):
    """Track a circle with the UR3 flange (``UR3CircleTracking-v0``)."""

    task = "circle"


UR3LineTrackingEnv.__doc__ += _ENV_DOC.format(
    backend_note="PyBullet dynamics or exact kinematics",
    task_text=(
        "a straight line: by default the fixed benchmark line of ``ur3_gym.trajectories.BENCHMARK_LINE``, "
        "0.26 m at constant orientation, which passes within 1 degree of the wrist singularity"
    ),
    default_duration=traj.BENCHMARK_LINE["duration"],
)
UR3CircleTrackingEnv.__doc__ += _ENV_DOC.format(
    backend_note="PyBullet dynamics or exact kinematics",
    task_text=(
        "a circle: by default the fixed benchmark circle of ``ur3_gym.trajectories.BENCHMARK_CIRCLE``, "
        "radius 0.08 m, horizontal, tool pointing down, well inside the workspace"
    ),
    default_duration=traj.BENCHMARK_CIRCLE["duration"],
)
