"""The kinematic backend: no dynamics; the joints integrate the commanded velocities exactly.

The report's Simulink setting. Pure numpy; PyBullet is used only to render (a ``BulletRenderer`` of a world
with the arm alone), created on the first ``render()`` or ``show_reference()``. The envs' core moves a batch of
kinematic envs as arrays through ``ArrayMotion`` (the backend's ``batched`` capability); ``KinematicSim`` steps
one env by itself and draws it.
"""

from __future__ import annotations

import numpy as np

from ur3_gym.robots import UR3_SPEC, RobotSpec
from ur3_gym.sim.base import Simulator
from ur3_gym.sim.quiet import import_pybullet_quietly

__all__ = ["ArrayMotion", "KinematicSim"]


class ArrayMotion:
    """The kinematic backend's motion of N envs at once, as arrays: what the envs' core calls each period.

    The same two calls as a ``Simulator``'s ``drive`` and ``follow``, on (N, 6) arrays: the joints integrate the
    commanded speeds exactly (the report's setting), or move as the realism's command pipeline moves them.
    """

    @staticmethod
    def drive(q: np.ndarray, qd: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Joints ``q`` (N, 6) [rad] after ``dt`` seconds at the commanded speeds ``qd`` (N, 6) [rad/s]."""
        return q + qd * dt, qd

    @staticmethod
    def follow(motion, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The joints after one period of the command pipeline ``motion`` (``advance(t)``, ``q``, ``qd``)."""
        motion.advance(dt)
        return motion.q.copy(), motion.qd.copy()


class KinematicSim(Simulator):
    """Exact integration of commanded joint velocities: ``q <- q + qd * dt``; no dynamics, no contacts.

    ``self_contacts()`` is always empty: this backend has no geometry (joint limits are still checked by the
    environments), and its arm keeps the model's DH table (``set_true_table`` takes no other: the envs' core
    computes a calibration error's true kinematics of a batched backend itself). PyBullet is loaded only to draw
    (``render()``, ``show_reference()``): the model's URDF, ``spec.urdf_path``, at the current joints.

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

    def step(self, substeps: int | None = None) -> None:  # noqa: D102
        steps = self.substeps if substeps is None else substeps
        self._q = self._q + self._qd * (self.time_step * steps)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:  # noqa: D102
        return self._q.copy(), self._qd.copy()

    def get_state(self) -> dict[str, np.ndarray]:  # noqa: D102
        return {"q": self._q.copy(), "qd": self._qd.copy(), "qd_command": self._qd.copy()}

    def set_state(self, state: dict) -> None:
        """Restore a state from ``get_state()``; the joints move at ``qd_command`` (here, also the velocity)."""
        q, _, qd_command = self._state_arrays(state)
        self._q, self._qd = q.copy(), qd_command.copy()

    def self_contacts(self) -> list[tuple[str, str]]:  # noqa: D102
        return []

    def _drawing_world(self):
        """The PyBullet world that shows the arm (no physics is stepped in it), made on first use."""
        if self._world is None:
            # The renderer needs PyBullet, which the backend's preparation does not import: quietly here.
            import_pybullet_quietly()
            from ur3_gym.sim.bullet import BulletWorld

            self._world = BulletWorld(self.spec.urdf_path, gui=self._gui, self_collision=False)
        return self._world

    def _make_renderer(self):
        world = self._drawing_world()  # first: it imports PyBullet quietly
        from ur3_gym.sim.bullet import BulletRenderer

        return BulletRenderer(world, self._view_scale())

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:
        """An RGB frame of the arm at the current joints, (height, width, 3) uint8."""
        renderer = self.renderer
        renderer.world.reset_joints(self._q, self._qd)
        return renderer.render(width, height)

    def close(self) -> None:  # noqa: D102
        self._close_renderer()
        if self._world is not None:
            self._world.close()
            self._world = None
