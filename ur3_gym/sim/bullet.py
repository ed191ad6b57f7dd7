"""The PyBullet backend (``BulletSim``), ``BulletWorld`` and ``BulletRenderer``: the one module that imports PyBullet.

The design behind it: ``docs/design.md``, section ``ur3_gym.sim.bullet``.
"""

from __future__ import annotations

import functools
import itertools
import os
import tempfile

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from ur3_gym.robots import DH_BASE_IN_BASE_LINK, UR3_SPEC, RobotSpec
from ur3_gym.robots.urdf import same_geometry
from ur3_gym.sim.base import Renderer, Simulator

__all__ = ["BulletRenderer", "BulletSim", "BulletWorld"]

# A per-process serial for the temporary URDF files (unique with the process id, across every world).
_TEMP_SERIAL = itertools.count()


class _QuietClient(BulletClient):
    """A ``BulletClient`` that connects without an ``options`` string, so that PyBullet prints nothing.

    ``BulletClient`` always passes ``options=""`` to ``pybullet.connect``; PyBullet's C code then splits the
    string into an argv and ``printf``s each entry, so every client printed ``argv[0]=`` to the process's
    stdout (fd 1, through C's buffered stdio, where ``contextlib.redirect_stdout`` cannot reach it: in a pipe it
    even surfaced at exit, after the program's own output). ``pybullet.connect(mode)`` with no options skips that
    branch, so nothing reaches fd 1 in any process, with no file descriptor juggling (which would also swallow
    other threads' output while it lasted). The attributes set are those ``BulletClient.__init__`` sets.
    """

    def __init__(self, connection_mode: int) -> None:
        self._shapes = {}
        self._pid = os.getpid()
        self._client = pybullet.connect(connection_mode)
        if self._client < 0:
            raise RuntimeError(f"BulletWorld: pybullet.connect({connection_mode}) failed")


class BulletWorld:
    """A PyBullet client with the floor and one UR arm on a fixed base.

    Args:
        urdf_path: URDF file of the arm; or None with ``urdf_text``.
        gui: Open the GUI (needs a display) instead of the headless DIRECT mode.
        time_step: Physics time step [s].
        gravity: Gravity along -z [m/s^2].
        self_collision: Load the arm with self-collision between non-adjacent links enabled.
        urdf_text: The arm's URDF document instead of a file (see ``load_robot``).
        joint_damping: Viscous damping of every joint [Nm s/rad] (module docstring).
        joint_friction: Coulomb friction of every joint [Nm] (module docstring).
    """

    def __init__(
        self,
        urdf_path: str | None,
        gui: bool = False,
        time_step: float = 1.0 / 240.0,
        gravity: float = 9.81,
        self_collision: bool = True,
        urdf_text: str | None = None,
        joint_damping: float = 0.0,
        joint_friction: float = 0.0,
    ) -> None:
        if gui and not os.environ.get("DISPLAY"):
            raise RuntimeError("BulletWorld: gui=True needs a display ($DISPLAY is not set); use gui=False")
        if (urdf_path is None) == (urdf_text is None):
            raise ValueError("BulletWorld: expected one of urdf_path and urdf_text")
        for name, value in (("joint_damping", joint_damping), ("joint_friction", joint_friction)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"BulletWorld: {name}: expected a finite number >= 0, got {value}")
        self._client: BulletClient | None = _QuietClient(pybullet.GUI if gui else pybullet.DIRECT)
        self.gui = gui
        self.time_step = float(time_step)
        self.joint_damping = float(joint_damping)
        self.joint_friction = float(joint_friction)
        c = self._client
        if gui:
            c.configureDebugVisualizer(c.COV_ENABLE_GUI, 0)
        c.setTimeStep(time_step)
        c.setGravity(0.0, 0.0, -gravity)
        self.bodies: dict[str, int] = {}
        floor_shape = c.createCollisionShape(c.GEOM_PLANE)
        # A thin box as the floor's visual: TinyRenderer has no plane visual.
        floor_visual = c.createVisualShape(
            c.GEOM_BOX, halfExtents=[2.0, 2.0, 0.001], visualFramePosition=[0, 0, -0.001], rgbaColor=[0.9, 0.9, 0.9, 1]
        )
        self.bodies["floor"] = c.createMultiBody(0, floor_shape, floor_visual)
        self._flags = c.URDF_USE_INERTIA_FROM_FILE
        if self_collision:
            self._flags |= c.URDF_USE_SELF_COLLISION | c.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        self._friction_torques: list[float] | None = None  # per joint, against the command; None without friction
        # This world's temporary URDF file: one name for every load, so that PyBullet's cache of graphics
        # shapes (keyed by file name) serves them all; the file's contents are read afresh each time.
        self._urdf_temp = os.path.join(tempfile.gettempdir(), f"ur3_gym-{os.getpid()}-{next(_TEMP_SERIAL)}.urdf")
        self.joint_ids: list[int] = []
        self.link_ids: dict[str, int] = {}
        self.joint_info: list[dict] = []
        # Bound once: BulletClient's __getattr__ builds a partial on every call (about 4 % of a step).
        cid = c._client
        self._step_once = functools.partial(pybullet.stepSimulation, physicsClientId=cid)
        self._get_joint_states = functools.partial(pybullet.getJointStates, physicsClientId=cid)
        self._set_motors = functools.partial(pybullet.setJointMotorControlArray, physicsClientId=cid)
        self._detect = functools.partial(pybullet.performCollisionDetection, physicsClientId=cid)
        self._contacts = functools.partial(pybullet.getContactPoints, physicsClientId=cid)
        self.load_robot(urdf_path, urdf_text)

    def load_robot(self, urdf_path: str | None = None, urdf_text: str | None = None) -> None:
        """Load the arm from a URDF file or document, replacing the arm loaded before (if any).

        The floor, the markers and the collision filter stay; the new arm gets the joint set-up of this world
        (damping, friction) and starts at zero joints with PyBullet's default motors: set its joints and
        motors afterwards. A document is written to this world's temporary file (``tempfile.gettempdir()``,
        named by the process and a serial), removed once PyBullet has read it; PyBullet's file cache is off for
        that load, since it keys files by name: it would serve the previous document again.

        Args:
            urdf_path: A URDF file.
            urdf_text: A URDF document (exactly one of the two).
        """
        if (urdf_path is None) == (urdf_text is None):
            raise ValueError("BulletWorld.load_robot: expected one of urdf_path and urdf_text")
        c = self.client
        old = self.bodies.pop("robot", None)
        if old is not None:
            c.removeBody(old)
        if urdf_text is None:
            robot = c.loadURDF(urdf_path, useFixedBase=True, flags=self._flags)
        else:
            path = self._urdf_temp
            with open(path, "w") as f:
                f.write(urdf_text)
            # Headless, the graphics shapes of the GUI are unused: caching them by file name saves about 40 % of
            # a load (TinyRenderer, which draws render(), converts the shapes of every load itself). In the GUI
            # they would be the first load's, so there every load converts its own.
            flags = self._flags if self.gui else self._flags | c.URDF_ENABLE_CACHED_GRAPHICS_SHAPES
            try:
                c.setPhysicsEngineParameter(enableFileCaching=0)
                robot = c.loadURDF(path, useFixedBase=True, flags=flags)
            finally:
                c.setPhysicsEngineParameter(enableFileCaching=1)
                os.remove(path)
        self.bodies["robot"] = robot
        # The base stands on the floor: that contact is the mounting, not a collision.
        c.setCollisionFilterPair(self.bodies["floor"], robot, -1, -1, 0)
        self.joint_ids = []
        self.link_ids = {}
        self.joint_info = []
        for j in range(c.getNumJoints(robot)):
            info = c.getJointInfo(robot, j)
            self.link_ids[info[12].decode()] = j
            if info[2] == c.JOINT_REVOLUTE:
                self.joint_ids.append(j)
                self.joint_info.append(
                    {
                        "name": info[1].decode(),
                        "lower": info[8],
                        "upper": info[9],
                        "effort": info[10],
                        "velocity": info[11],
                    }
                )
        # link index -> name, for the contact pairs (-1 is the base)
        self._link_names = {v: k for k, v in self.link_ids.items()} | {-1: "base_link"}
        # Velocity motors replace PyBullet's default ones; no link damping, and the joints' damping is the
        # realism term (0 by default, so the motors alone act).
        for j in self.joint_ids:
            c.changeDynamics(robot, j, linearDamping=0.0, angularDamping=0.0, jointDamping=self.joint_damping)
        self._friction_torques = [0.0] * len(self.joint_ids) if self.joint_friction > 0 else None

    def _check_open(self) -> None:
        if self._client is None:
            raise RuntimeError("BulletWorld: the simulator is closed")

    @property
    def client(self) -> BulletClient:
        """The live client; raises once closed."""
        if self._client is None:
            raise RuntimeError("BulletWorld: the simulator is closed")
        return self._client

    # ---------------------------------------------------------------------------------------------- state

    def reset_joints(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Teleport the arm's joints to ``q`` with velocities ``qd`` (no dynamics)."""
        c, robot = self.client, self.bodies["robot"]
        for j, qi, qdi in zip(self.joint_ids, q, qd, strict=True):
            c.resetJointState(robot, j, float(qi), float(qdi))

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions [rad] and velocities [rad/s], each (6,)."""
        self._check_open()
        states = self._get_joint_states(self.bodies["robot"], self.joint_ids)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def command_velocities(self, qd: np.ndarray, max_force: np.ndarray) -> None:
        """Velocity motors on every joint, each limited to its effort; the friction turns against the command."""
        self._check_open()
        qd = np.asarray(qd, dtype=float)
        self._set_motors(
            self.bodies["robot"],
            self.joint_ids,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=qd.tolist(),  # tolist: one C call, not six float()s
            forces=np.asarray(max_force, dtype=float).tolist(),
        )
        if self._friction_torques is not None:
            self._friction_torques = (-self.joint_friction * np.sign(qd)).tolist()

    def motor_torques(self) -> np.ndarray:
        """The torque each joint's velocity motor applied in the last physics step [Nm], (6,).

        Friction and damping are not in it: they are loads the motor works against (its torque grows by them).
        """
        self._check_open()
        return np.array([s[3] for s in self._get_joint_states(self.bodies["robot"], self.joint_ids)])

    def step(self, substeps: int) -> None:
        """Advance the physics ``substeps`` time steps."""
        self._check_open()
        if self._friction_torques is None:
            for _ in range(substeps):
                self._step_once()
            return
        robot, joints, torques = self.bodies["robot"], self.joint_ids, self._friction_torques
        for _ in range(substeps):
            # A TORQUE_CONTROL torque lasts one physics step: applied before each.
            self._set_motors(robot, joints, pybullet.TORQUE_CONTROL, forces=torques)
            self._step_once()

    def link_pose(self, link: str) -> np.ndarray:
        """World pose of a URDF link frame (not its centre of mass) as a 4x4 matrix."""
        c = self.client
        state = c.getLinkState(self.bodies["robot"], self.link_ids[link], computeForwardKinematics=True)
        T = np.eye(4)
        T[:3, :3] = np.reshape(c.getMatrixFromQuaternion(state[5]), (3, 3))
        T[:3, 3] = state[4]
        return T

    def self_contacts(self) -> list[tuple[str, str]]:
        """Pairs of robot links in contact with each other."""
        self._check_open()
        robot = self.bodies["robot"]
        self._detect()
        names = self._link_names
        pairs = {tuple(sorted((names[p[3]], names[p[4]]))) for p in self._contacts(bodyA=robot, bodyB=robot)}
        return sorted(pairs)

    def body_count(self) -> int:
        """Number of bodies in this client's world."""
        return self.client.getNumBodies()

    def close(self) -> None:
        """Disconnect; safe to call twice."""
        if self._client is not None:
            self._client.disconnect()
            self._client = None


class BulletRenderer(Renderer):
    """Draws a ``BulletWorld``: TinyRenderer frames (headless) from a camera that frames the arm and its workspace.

    The reference markers are bodies of the world (``bodies["path"]``, ``bodies["target"]``: no collision shape,
    so the physics never meets them), which the GUI shows too; the world's owner closes the world, and the
    markers with it.

    Args:
        world: The world to draw.
        view_scale: Camera distance and target height relative to the UR3's framing (the arm's reach over the
            UR3's).
    """

    def __init__(self, world: BulletWorld, view_scale: float = 1.0) -> None:
        self.world = world
        self.view_scale = float(view_scale)

    def show_reference(self, path: np.ndarray | None = None, target: np.ndarray | None = None) -> None:
        """Draw a reference path ((n, 3) points) and/or the current target position ((3,)), DH base frame."""
        if path is not None:
            self.add_path_beads(np.asarray(path, dtype=float))
        if target is not None:
            self.set_target_marker(target)

    def set_target_marker(self, position_dh: np.ndarray, radius: float = 0.012) -> None:
        """Place (or move) a green sphere at the current target, given in the DH base frame."""
        world = self.world
        c = world.client
        p = (DH_BASE_IN_BASE_LINK[:3, :3] @ np.asarray(position_dh)).tolist()
        if "target" not in world.bodies:
            visual = c.createVisualShape(c.GEOM_SPHERE, radius=radius, rgbaColor=[0.1, 0.8, 0.2, 0.8])
            world.bodies["target"] = c.createMultiBody(0, -1, visual, basePosition=p)
        else:
            c.resetBasePositionAndOrientation(world.bodies["target"], p, [0, 0, 0, 1])

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:
        """An RGB frame (TinyRenderer, headless) from a camera that frames the arm and its workspace."""
        c = self.world.client
        view = c.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[0.0, 0.0, 0.25 * self.view_scale],
            distance=1.05 * self.view_scale,
            yaw=45.0,
            pitch=-25.0,
            roll=0.0,
            upAxisIndex=2,
        )
        proj = c.computeProjectionMatrixFOV(
            fov=50.0, aspect=width / height, nearVal=0.05 * self.view_scale, farVal=5.0 * self.view_scale
        )
        _, _, rgba, _, _ = c.getCameraImage(width, height, view, proj, renderer=c.ER_TINY_RENDERER)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def add_path_beads(self, points_dh: np.ndarray, radius: float = 0.004, colour=(0.9, 0.2, 0.2, 1.0)) -> None:
        """Small spheres along a path given in the DH base frame, replacing any earlier path.

        Beads rather than debug lines: TinyRenderer (the headless ``rgb_array`` renderer) does not draw lines.
        """
        world = self.world
        c = world.client
        visual = c.createVisualShape(c.GEOM_SPHERE, radius=radius, rgbaColor=list(colour))
        positions = (points_dh @ DH_BASE_IN_BASE_LINK[:3, :3].T).tolist()
        # One multibody carrying every bead as a fixed link: a single body instead of hundreds.
        n = len(positions)
        body = c.createMultiBody(
            baseMass=0,
            baseVisualShapeIndex=-1,
            linkMasses=[0] * n,
            linkCollisionShapeIndices=[-1] * n,
            linkVisualShapeIndices=[visual] * n,
            linkPositions=positions,
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[[0, 0, 0]] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=[0] * n,
            linkJointTypes=[c.JOINT_FIXED] * n,
            linkJointAxis=[[0, 0, 1]] * n,
        )
        old = world.bodies.pop("path", None)
        if old is not None:
            c.removeBody(old)
        world.bodies["path"] = body

    def close(self) -> None:
        """Nothing to release: the markers are the world's bodies, closed with it by the world's owner."""


class BulletSim(Simulator):
    """The arm in PyBullet, on a fixed base, with gravity.

    The terms of the arm's dynamics of ``realism`` (``ur3_gym.realism.Realism``) act here:

    * ``payload_mass`` at ``payload_com`` (flange frame): a point mass rigidly attached at the flange, written as
      the inertial of the URDF's ``tool0`` link. A link of the multibody is exactly rigid and moves the arm's
      centre of mass where it should, whereas a separate body held by a fixed constraint is solved softly and
      iteratively, and ``changeDynamics`` can change the last link's mass but not its centre of mass.
    * ``joint_friction`` and ``joint_damping`` on every joint: loads the velocity motors work against
      (``ur3_gym.sim.bullet`` explains both and why).

    A true DH table other than the model's (``set_true_table``) reloads the arm from a URDF generated for it.

    Args:
        spec: Robot description.
        urdf_path: URDF of the arm; default (None) the model's packaged URDF, ``spec.urdf_path``. A custom file
            cannot take a payload or another DH table (those URDFs are generated from ``spec``).
        time_step: Physics time step [s].
        substeps: Physics steps per ``step()``.
        gui: Open the PyBullet GUI (needs a display).
        realism: The env's ``Realism``; None (or the ideal preset) for none of its terms. Only the fields of the
            arm's dynamics are read here; the core applies the others.

    Raises:
        ValueError: A custom ``urdf_path`` with a payload, or a joint friction that reaches a joint's effort.
    """

    def __init__(
        self,
        spec: RobotSpec = UR3_SPEC,
        urdf_path: str | None = None,
        time_step: float = 0.005,
        substeps: int = 8,
        gui: bool = False,
        realism=None,
    ) -> None:
        super().__init__(spec, time_step, substeps, urdf_path, realism)
        self.world = BulletWorld(
            None if self.payload_mass > 0 else self.urdf_path,
            gui=gui,
            time_step=self.time_step,
            urdf_text=self._urdf_text(spec.dh) if self.payload_mass > 0 else None,
            joint_damping=self.joint_damping,
            joint_friction=self.joint_friction,
        )
        self._effort = np.asarray(spec.effort, dtype=float)
        self._qd_command = np.zeros(6)

    def reset(self, q, qd=None) -> None:  # noqa: D102
        q = self._joints(q, "q")
        qd = np.zeros(6) if qd is None else self._joints(qd, "qd")
        self.world.reset_joints(q, qd)
        self._command(qd)

    def _command(self, qd: np.ndarray) -> None:
        self.world.command_velocities(qd, self._effort)
        self._qd_command = qd.copy()

    def set_joint_velocities(self, qd) -> None:  # noqa: D102
        self._command(self._joints(qd, "qd"))

    def get_state(self) -> dict[str, np.ndarray]:  # noqa: D102
        q, qd = self.world.joint_states()
        return {"q": q, "qd": qd, "qd_command": self._qd_command.copy()}

    def set_state(self, state: dict) -> None:
        """Restore a state from ``get_state()``: joints teleported to ``q`` with ``qd``, motors on ``qd_command``.

        PyBullet's solver state (its warm start) is not part of the joint state: a restored copy stepped with
        the same commands follows the original to round-off, not bit for bit (``tests/test_sim.py`` measures it).
        """
        q, qd, qd_command = self._state_arrays(state)
        self.world.reset_joints(q, qd)
        self._command(qd_command)

    def step(self, substeps: int | None = None) -> None:
        """Advance ``substeps`` physics steps (default: ``self.substeps``, one control period)."""
        self.world.step(self.substeps if substeps is None else substeps)

    def _load_true_table(self, dh) -> None:
        """Reload the arm from the URDF of ``dh``, keeping its joint positions, velocities and motor commands.

        The links' masses and inertias stay the spec's, on the DH frames of ``dh``; the payload, friction and
        damping stay. A reload costs a few milliseconds (PyBullet building the shapes), once per reset at most
        in the envs.
        """
        q, qd = self.world.joint_states()
        if same_geometry(dh, self.spec.dh) and self.payload_mass == 0:
            self.world.load_robot(urdf_path=self.urdf_path)  # the packaged file: no document to write
        else:
            self.world.load_robot(urdf_text=self._urdf_text(dh))
        self.world.reset_joints(q, qd)
        self._command(self._qd_command)

    def motor_torques(self) -> np.ndarray:
        """The torques the joints' velocity motors applied in the last physics step [Nm], (6,)."""
        return self.world.motor_torques()

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:  # noqa: D102
        return self.world.joint_states()

    def self_contacts(self) -> list[tuple[str, str]]:  # noqa: D102
        return self.world.self_contacts()

    def flange_pose(self) -> np.ndarray:
        """The flange pose (``tool0``) in the DH base frame, 4x4, from PyBullet's own kinematics."""
        return DH_BASE_IN_BASE_LINK @ self.world.link_pose("tool0")

    def _make_renderer(self) -> BulletRenderer:
        return BulletRenderer(self.world, self._view_scale())

    def close(self) -> None:  # noqa: D102
        self._close_renderer()
        self.world.close()
