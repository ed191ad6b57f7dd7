"""The one module that imports PyBullet.

``BulletWorld`` owns one ``BulletClient`` (DIRECT by default, GUI when asked), the floor and the arm, a
name -> body-id map, and a ``close()`` that is safe to call twice. ``BulletSim`` (in ``ur3_gym.sim``) and the
renderer of the kinematic backend talk to it, never to pybullet directly.
"""

from __future__ import annotations

import functools
import os

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from ur3_gym.robots import DH_BASE_IN_BASE_LINK

__all__ = ["BulletWorld"]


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
        urdf_path: URDF of the arm.
        gui: Open the GUI (needs a display) instead of the headless DIRECT mode.
        time_step: Physics time step [s].
        gravity: Gravity along -z [m/s^2].
        self_collision: Load the arm with self-collision between non-adjacent links enabled.
        view_scale: Camera distance and target height of ``render()`` relative to the UR3's framing (the arm's
            reach over the UR3's).
    """

    def __init__(
        self,
        urdf_path: str,
        gui: bool = False,
        time_step: float = 1.0 / 240.0,
        gravity: float = 9.81,
        self_collision: bool = True,
        view_scale: float = 1.0,
    ) -> None:
        if gui and not os.environ.get("DISPLAY"):
            raise RuntimeError("BulletWorld: gui=True needs a display ($DISPLAY is not set); use gui=False")
        self._client: BulletClient | None = _QuietClient(pybullet.GUI if gui else pybullet.DIRECT)
        self.gui = gui
        self.view_scale = float(view_scale)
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
        flags = c.URDF_USE_INERTIA_FROM_FILE
        if self_collision:
            flags |= c.URDF_USE_SELF_COLLISION | c.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        self.bodies["robot"] = c.loadURDF(urdf_path, useFixedBase=True, flags=flags)
        robot = self.bodies["robot"]
        # The base stands on the floor: that contact is the mounting, not a collision.
        c.setCollisionFilterPair(self.bodies["floor"], robot, -1, -1, 0)
        self.joint_ids: list[int] = []
        self.link_ids: dict[str, int] = {}
        self.joint_info: list[dict] = []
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
        # The per-step calls, bound once: BulletClient's __getattr__ builds a partial on every call (about 4 %
        # of a step).
        cid = c._client
        self._step_once = functools.partial(pybullet.stepSimulation, physicsClientId=cid)
        self._get_joint_states = functools.partial(pybullet.getJointStates, physicsClientId=cid)
        self._set_motors = functools.partial(pybullet.setJointMotorControlArray, physicsClientId=cid)
        self._detect = functools.partial(pybullet.performCollisionDetection, physicsClientId=cid)
        self._contacts = functools.partial(pybullet.getContactPoints, physicsClientId=cid)
        # link index -> name, for the contact pairs (-1 is the base)
        self._link_names = {v: k for k, v in self.link_ids.items()} | {-1: "base_link"}
        # Velocity motors replace PyBullet's default ones; no joint damping, so the motors alone act.
        for j in self.joint_ids:
            c.changeDynamics(robot, j, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)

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
        """Velocity motors on every joint, each limited to its effort."""
        self._check_open()
        self._set_motors(
            self.bodies["robot"],
            self.joint_ids,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=np.asarray(qd, dtype=float).tolist(),  # tolist: one C call, not six float()s
            forces=np.asarray(max_force, dtype=float).tolist(),
        )

    def step(self, substeps: int) -> None:
        """Advance the physics ``substeps`` time steps."""
        self._check_open()
        for _ in range(substeps):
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

    # ---------------------------------------------------------------------------------------------- drawing

    def set_target_marker(self, position_dh: np.ndarray, radius: float = 0.012) -> None:
        """Place (or move) a green sphere at the current target, given in the DH base frame."""
        c = self.client
        p = (DH_BASE_IN_BASE_LINK[:3, :3] @ np.asarray(position_dh)).tolist()
        if "target" not in self.bodies:
            visual = c.createVisualShape(c.GEOM_SPHERE, radius=radius, rgbaColor=[0.1, 0.8, 0.2, 0.8])
            self.bodies["target"] = c.createMultiBody(0, -1, visual, basePosition=p)
        else:
            c.resetBasePositionAndOrientation(self.bodies["target"], p, [0, 0, 0, 1])

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:
        """An RGB frame (TinyRenderer, headless) from a camera that frames the arm and its workspace."""
        c = self.client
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
        c = self.client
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
        old = self.bodies.pop("path", None)
        if old is not None:
            c.removeBody(old)
        self.bodies["path"] = body

    def close(self) -> None:
        """Disconnect; safe to call twice."""
        if self._client is not None:
            self._client.disconnect()
            self._client = None
