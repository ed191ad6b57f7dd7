"""Simulators of the arm behind one interface: PyBullet dynamics, or exact kinematic integration.

Both take joint-velocity commands and report joint states and the flange pose in the DH base frame (the frame
of ``ur3_gym.kinematics``), so a controller or an environment never needs to know which one runs.

* ``BulletSim``: the UR3 URDF in PyBullet with gravity; velocity motors bounded by the published efforts.
* ``KinematicSim``: no dynamics; the joints integrate the commanded velocities exactly (the report's Simulink
  setting). Pure numpy; PyBullet is used only to render, created on the first ``render()``.
"""

from __future__ import annotations

import abc
from importlib import resources

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.robots import DH_BASE_IN_BASE_LINK, UR3_SPEC, RobotSpec

__all__ = ["UR3_URDF", "Simulator", "BulletSim", "KinematicSim", "make_sim", "SIM_BACKENDS"]

UR3_URDF = str(resources.files("ur3_gym.assets").joinpath("ur3.urdf"))


class Simulator(abc.ABC):
    """Joint-velocity-controlled arm.

    Args:
        spec: Robot description.
        time_step: Physics time step [s].
        substeps: Physics steps per ``step()``; one ``step()`` lasts ``time_step * substeps`` seconds.
    """

    def __init__(self, spec: RobotSpec, time_step: float, substeps: int) -> None:
        if not time_step > 0 or not np.isfinite(time_step):
            raise ValueError(f"time_step: expected a positive number of seconds, got {time_step}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps: expected a positive integer, got {substeps}")
        self.spec = spec
        self.time_step = float(time_step)
        self.substeps = int(substeps)

    @property
    def dt(self) -> float:
        """Duration of one ``step()`` [s]."""
        return self.time_step * self.substeps

    @staticmethod
    def _joints(x, name: str) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (6,):
            raise ValueError(f"{name}: expected shape (6,), got {x.shape}")
        if not np.isfinite(x).all():
            raise ValueError(f"{name}: expected finite values, got {x.tolist()}")
        return x

    @abc.abstractmethod
    def reset(self, q, qd=None) -> None:
        """Put the arm at joint positions ``q`` [rad] with velocities ``qd`` [rad/s] (default zero)."""

    @abc.abstractmethod
    def set_joint_velocities(self, qd) -> None:
        """Command joint velocities [rad/s], held until the next command."""

    @abc.abstractmethod
    def step(self) -> None:
        """Advance ``dt`` seconds."""

    @abc.abstractmethod
    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions [rad] and velocities [rad/s], each (6,)."""

    def flange_pose(self) -> np.ndarray:
        """Flange pose in the DH base frame, (4, 4): the forward kinematics of the measured joints."""
        return kin.fk(self.joint_state()[0], self.spec.dh)

    @abc.abstractmethod
    def self_contacts(self) -> list[tuple[str, str]]:
        """Pairs of links of the arm that touch each other."""

    @abc.abstractmethod
    def render(self, width: int = 480, height: int = 360) -> np.ndarray:
        """An RGB frame, (height, width, 3) uint8."""

    @abc.abstractmethod
    def show_reference(self, path: np.ndarray | None = None, target: np.ndarray | None = None) -> None:
        """Draw a reference path ((n, 3) points) and/or the current target position ((3,)), DH base frame."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the simulator; safe to call twice."""

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class BulletSim(Simulator):
    """The arm in PyBullet, on a fixed base, with gravity.

    Args:
        spec: Robot description.
        urdf_path: URDF of the arm; default the packaged UR3.
        time_step: Physics time step [s].
        substeps: Physics steps per ``step()``.
        gui: Open the PyBullet GUI (needs a display).
    """

    def __init__(
        self,
        spec: RobotSpec = UR3_SPEC,
        urdf_path: str = UR3_URDF,
        time_step: float = 0.005,
        substeps: int = 8,
        gui: bool = False,
    ) -> None:
        super().__init__(spec, time_step, substeps)
        from ur3_gym.bullet import BulletWorld

        self.world = BulletWorld(urdf_path, gui=gui, time_step=self.time_step)
        self._effort = np.asarray(spec.effort, dtype=float)

    def reset(self, q, qd=None) -> None:  # noqa: D102
        q = self._joints(q, "q")
        qd = np.zeros(6) if qd is None else self._joints(qd, "qd")
        self.world.reset_joints(q, qd)
        self.world.command_velocities(qd, self._effort)

    def set_joint_velocities(self, qd) -> None:  # noqa: D102
        self.world.command_velocities(self._joints(qd, "qd"), self._effort)

    def step(self) -> None:  # noqa: D102
        self.world.step(self.substeps)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:  # noqa: D102
        return self.world.joint_states()

    def simulator_flange_pose(self) -> np.ndarray:
        """Flange pose as PyBullet computes it (``tool0`` link frame), converted to the DH base frame."""
        return DH_BASE_IN_BASE_LINK @ self.world.link_pose("tool0")

    def self_contacts(self) -> list[tuple[str, str]]:  # noqa: D102
        return self.world.self_contacts()

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:  # noqa: D102
        return self.world.render(width, height)

    def show_reference(self, path=None, target=None) -> None:  # noqa: D102
        if path is not None:
            self.world.add_path_beads(np.asarray(path, dtype=float))
        if target is not None:
            self.world.set_target_marker(target)

    def close(self) -> None:  # noqa: D102
        self.world.close()


class KinematicSim(Simulator):
    """Exact integration of commanded joint velocities: ``q <- q + qd * dt``; no dynamics, no contacts.

    ``self_contacts()`` is always empty: this backend has no geometry (joint limits are still checked by the
    environments). PyBullet is loaded only by ``render()``, to draw the arm at the current joints.

    Args:
        spec: Robot description.
        time_step: Integration step [s].
        substeps: Steps per ``step()``; the integration is exact, so only ``time_step * substeps`` matters.
        gui: Show the arm in the PyBullet GUI while rendering.
    """

    def __init__(self, spec: RobotSpec = UR3_SPEC, time_step: float = 0.04, substeps: int = 1, gui: bool = False):
        super().__init__(spec, time_step, substeps)
        self._q = np.zeros(6)
        self._qd = np.zeros(6)
        self._gui = gui
        self._world = None

    def reset(self, q, qd=None) -> None:  # noqa: D102
        self._q = self._joints(q, "q").copy()
        self._qd = np.zeros(6) if qd is None else self._joints(qd, "qd").copy()

    def set_joint_velocities(self, qd) -> None:  # noqa: D102
        self._qd = self._joints(qd, "qd").copy()

    def step(self) -> None:  # noqa: D102
        self._q = self._q + self._qd * self.dt

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:  # noqa: D102
        return self._q.copy(), self._qd.copy()

    def self_contacts(self) -> list[tuple[str, str]]:  # noqa: D102
        return []

    def _render_world(self):
        if self._world is None:
            from ur3_gym.bullet import BulletWorld

            self._world = BulletWorld(UR3_URDF, gui=self._gui, self_collision=False)
        return self._world

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:  # noqa: D102
        world = self._render_world()
        world.reset_joints(self._q, self._qd)
        return world.render(width, height)

    def show_reference(self, path=None, target=None) -> None:  # noqa: D102
        world = self._render_world()
        if path is not None:
            world.add_path_beads(np.asarray(path, dtype=float))
        if target is not None:
            world.set_target_marker(target)

    def close(self) -> None:  # noqa: D102
        if self._world is not None:
            self._world.close()
            self._world = None


SIM_BACKENDS = {"pybullet": BulletSim, "kinematic": KinematicSim}


def make_sim(backend: str, **kwargs) -> Simulator:
    """Create a simulator by backend name ("pybullet" or "kinematic").

    Args:
        backend: Backend name.
        **kwargs: Passed to the backend's constructor.

    Returns:
        The simulator.
    """
    if backend not in SIM_BACKENDS:
        raise ValueError(f"sim: expected one of {sorted(SIM_BACKENDS)}, got {backend!r}")
    return SIM_BACKENDS[backend](**kwargs)
