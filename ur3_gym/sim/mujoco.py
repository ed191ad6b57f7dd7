"""The MuJoCo backend (``MujocoSim``) and its renderer (``MujocoRenderer``): the one module that imports MuJoCo.

The arm is the URDF that ``ur3_gym.robots.urdf`` generates (the packaged file, or the document of a payload or
of another DH table), loaded by MuJoCo's own URDF parser and completed with ``mujoco.MjSpec``: the floor, one
velocity servo per joint within the published effort, the realism terms of the arm's dynamics, and the
integrator. What maps to which MuJoCo field, and why: ``docs/design.md``, section ``ur3_gym.sim.mujoco``.

Headless rendering needs an OpenGL context without a display. Unless ``MUJOCO_GL`` is set already, this module
picks EGL where ``libEGL`` is installed, else OSMesa where ``libOSMesa`` is, before MuJoCo is imported (MuJoCo
reads the variable once, at import).
"""

from __future__ import annotations

import ctypes.util
import os

import numpy as np

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    for _library, _gl in (("EGL", "egl"), ("OSMesa", "osmesa")):
        if ctypes.util.find_library(_library):
            os.environ["MUJOCO_GL"] = _gl
            break

import mujoco  # noqa: E402  (after MUJOCO_GL: MuJoCo reads it at import)

from ur3_gym.robots import DH_BASE_IN_BASE_LINK, UR3_SPEC, RobotSpec  # noqa: E402
from ur3_gym.robots.urdf import same_geometry  # noqa: E402
from ur3_gym.sim.base import Renderer, Simulator  # noqa: E402

__all__ = ["ARMATURE_PER_EFFORT", "SERVO_GAIN_FRACTION", "MujocoRenderer", "MujocoSim", "build_model"]

# The motors' rotor inertia reflected at each joint (MuJoCo's armature) [kg m^2], per newton metre of the joint's
# published effort: an assumption (a motor's rotor grows with its torque; behind a harmonic drive of ratio ~100 a
# UR wrist's small motor reflects ~0.1 kg m^2), not a published figure. MuJoCo needs it: a force-limited servo is
# integrated explicitly while it saturates (the implicit integrator linearises only unclamped forces), which is
# stable for a gain kv < 2 I / h only; without a rotor, wrist 3 (I ~ 2e-4 kg m^2) would allow no useful gain. The
# servo's time constant is then about h / 1.8 on every joint, and a motor alone accelerates at most 120 rad/s^2.
ARMATURE_PER_EFFORT = 1.0 / 120.0
# The servos' gain, as a fraction of the stability bound 2 armature / h of a saturated servo (h the time step).
SERVO_GAIN_FRACTION = 0.9
# Offscreen framebuffer: the largest render() frame.
_MAX_FRAME = (1920, 1080)
_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
           "wrist_3_joint")


def _compiler_extension(urdf_text: str) -> str:
    """The URDF with MuJoCo's ``<mujoco>`` extension: keep ``tool0`` (the flange) and the visual shapes.

    MuJoCo's URDF defaults fuse bodies joined by fixed joints (the flange frame would vanish into wrist 3) and
    drop the visual shapes (the arm would render as its collision shapes only).
    """
    start = urdf_text.find("<robot")
    if start < 0:
        raise ValueError("MujocoSim: expected a URDF document with a <robot> element")
    end = urdf_text.index(">", start) + 1
    extension = '\n  <mujoco><compiler fusestatic="false" discardvisual="false"/></mujoco>'
    return urdf_text[:end] + extension + urdf_text[end:]


def build_model(spec: RobotSpec, urdf_text: str, time_step: float, gravity: float = 9.81,
                joint_damping: float = 0.0, joint_friction: float = 0.0) -> mujoco.MjModel:
    """The MuJoCo model of an arm's URDF: floor, velocity servos, realism terms, implicit integration.

    Args:
        spec: Robot description (the joints' efforts size the servos).
        urdf_text: The arm's URDF document (``ur3_gym.robots.urdf.build_urdf``).
        time_step: Physics time step [s].
        gravity: Gravity along -z [m/s^2].
        joint_damping: Viscous damping of every joint [Nm s/rad]: MuJoCo's ``dof_damping``.
        joint_friction: Coulomb friction of every joint [Nm]: MuJoCo's ``dof_frictionloss``.

    Returns:
        The compiled model: world body 0, the URDF's links as bodies (``tool0`` kept), one velocity actuator
        per joint in the order of ``ur3_gym.kinematics``.
    """
    mj = mujoco.MjSpec.from_string(_compiler_extension(urdf_text))
    mj.option.timestep = time_step
    mj.option.gravity = [0.0, 0.0, -gravity]
    # Implicit in the velocity terms: the unsaturated servos' damping and the joints' damping.
    mj.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    mj.visual.global_.offwidth, mj.visual.global_.offheight = _MAX_FRAME
    # The floor at the base's foot (the base is welded to the world: MuJoCo never collides the two).
    mj.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2.0, 2.0, 0.01], rgba=[0.9, 0.9, 0.9, 1.0])
    mj.worldbody.add_light(pos=[0.0, 0.0, 3.0 * spec.reach / UR3_SPEC.reach + 1.0], dir=[0.0, 0.0, -1.0],
                           diffuse=[0.6, 0.6, 0.6])
    # Adjacent links never collide (their housings overlap at the joint), as PyBullet's EXCLUDE_PARENT. MuJoCo's
    # own parent filter misses the first pair: the base is welded to the world, and contacts with the world's
    # bodies are kept (the floor).
    for body in mj.bodies:
        parent = body.parent
        if parent is not None and parent.name not in ("", "world") and body.name != "world":
            mj.add_exclude(bodyname1=parent.name, bodyname2=body.name)
        if body.name != "world":
            body.gravcomp = 1.0  # the controller's gravity compensation (payload included), applied by the motors
    joints = [j.name for j in mj.joints]
    if joints != list(_JOINTS):
        raise ValueError(f"MujocoSim: expected the URDF joints {list(_JOINTS)}, got {joints}")
    for joint, effort in zip(mj.joints, spec.effort, strict=True):
        joint.armature = ARMATURE_PER_EFFORT * effort
        kv = SERVO_GAIN_FRACTION * 2.0 * joint.armature / time_step
        # The motor's torque is the servo's plus the gravity compensation, within the published effort.
        joint.actgravcomp = True
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrcrange = [-effort, effort]
        servo = mj.add_actuator(name=f"{joint.name}_servo", target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        servo.set_to_velocity(kv=kv)
    model = mj.compile()
    # On the compiled model: its fields are the same across MuJoCo releases (the spec's joint damping changed shape).
    model.dof_damping[:] = joint_damping
    model.dof_frictionloss[:] = joint_friction
    return model


class MujocoRenderer(Renderer):
    """Draws a MuJoCo arm: offscreen frames from a camera that frames it, and MuJoCo's passive viewer with ``gui``.

    It reads the simulator's model and data and never steps them (a frame runs ``mj_forward``, MuJoCo's positions
    of the current state); the reference path and the target are spheres added to each frame's scene. The
    OpenGL context is made on the first frame and again for a frame of another size; ``load`` follows a model
    that the simulator rebuilt (``set_true_table``), keeping the markers.

    Args:
        model: The simulator's ``mujoco.MjModel``.
        data: Its ``mujoco.MjData``.
        gui: Show the arm in MuJoCo's passive viewer at each frame (needs a display).
        view_scale: Camera distance and look-at height relative to the UR3's framing (the arm's reach over the
            UR3's).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, gui: bool = False, view_scale: float = 1.0):
        self.model, self.data = model, data
        self.gui = bool(gui)
        self.view_scale = float(view_scale)
        self._offscreen_renderer: mujoco.Renderer | None = None
        self._viewer = None
        self._path = np.zeros((0, 3))
        self._target: np.ndarray | None = None

    def load(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Draw a new model and data from now on (the contexts of the old one released, the markers kept)."""
        self.close()
        self.model, self.data = model, data

    def show_reference(self, path: np.ndarray | None = None, target: np.ndarray | None = None) -> None:
        """Draw a reference path ((n, 3) points) and/or the current target ((3,)), DH base frame, in render()."""
        R = DH_BASE_IN_BASE_LINK[:3, :3]
        if path is not None:
            self._path = np.asarray(path, dtype=float).reshape(-1, 3) @ R.T
        if target is not None:
            self._target = R @ np.asarray(target, dtype=float).reshape(3)

    def _camera(self) -> mujoco.MjvCamera:
        scale = self.view_scale
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = [0.0, 0.0, 0.25 * scale]
        camera.distance = 1.05 * scale
        camera.azimuth = -135.0
        camera.elevation = -25.0
        return camera

    @staticmethod
    def _add_spheres(scene, points: np.ndarray, radius: float, rgba) -> None:
        eye = np.eye(3).reshape(-1)
        size = np.array([radius, 0.0, 0.0])
        rgba = np.asarray(rgba, dtype=np.float32)
        for p in points[: max(0, scene.maxgeom - scene.ngeom)]:
            mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, size, p, eye, rgba)
            scene.ngeom += 1

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:
        """An RGB frame (offscreen OpenGL: EGL or OSMesa headless) from a camera that frames the arm.

        Raises:
            RuntimeError: No OpenGL context could be made (the message names ``MUJOCO_GL=egl`` and ``osmesa``).
            ValueError: A frame larger than the offscreen buffer (1920 x 1080).
        """
        if not (0 < width <= _MAX_FRAME[0] and 0 < height <= _MAX_FRAME[1]):
            raise ValueError(f"render: expected a frame of at most {_MAX_FRAME[0]} x {_MAX_FRAME[1]} pixels, got "
                             f"{width} x {height}")
        if self.gui:
            self._sync_viewer()
        renderer = self._offscreen(width, height)
        mujoco.mj_forward(self.model, self.data)
        renderer.update_scene(self.data, camera=self._camera())
        scene = renderer.scene
        self._add_spheres(scene, self._path, 0.004, (0.9, 0.2, 0.2, 1.0))
        if self._target is not None:
            self._add_spheres(scene, self._target[None], 0.012, (0.1, 0.8, 0.2, 0.8))
        return renderer.render().copy()

    def _offscreen(self, width: int, height: int) -> mujoco.Renderer:
        current = self._offscreen_renderer
        if current is not None and (current.width, current.height) == (width, height):
            return current
        self._close_offscreen()
        try:
            self._offscreen_renderer = mujoco.Renderer(self.model, height, width)
        except Exception as error:  # MuJoCo raises several kinds here (ImportError, RuntimeError, GL errors)
            raise RuntimeError(
                f"MujocoSim.render: MuJoCo could not open an offscreen OpenGL context (MUJOCO_GL="
                f"{os.environ.get('MUJOCO_GL', '(unset)')!r}): {error}. Headless, it needs MUJOCO_GL=egl with EGL "
                "installed (Debian: libegl1) or MUJOCO_GL=osmesa with OSMesa (libosmesa6), set before MuJoCo is "
                "first imported in the process (ur3_gym sets it when it imports MuJoCo first)"
            ) from error
        return self._offscreen_renderer

    def _sync_viewer(self) -> None:
        if self._viewer is None:
            if not os.environ.get("DISPLAY"):
                raise RuntimeError("MujocoSim: gui=True needs a display ($DISPLAY is not set); use gui=False")
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
        self._viewer.sync()

    def _close_offscreen(self) -> None:
        if self._offscreen_renderer is not None:
            self._offscreen_renderer.close()
            self._offscreen_renderer = None

    def close(self) -> None:
        """Release the offscreen context and the viewer; safe to call twice."""
        self._close_offscreen()
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


class MujocoSim(Simulator):
    """The arm in MuJoCo, on a fixed base, with gravity and a velocity servo on every joint.

    Each joint's motor applies a velocity servo's ``kv (command - speed)`` plus the gravity compensation of the
    links beyond it, within the joint's published effort (``ARMATURE_PER_EFFORT`` and ``SERVO_GAIN_FRACTION``
    set kv and say why: MuJoCo's servo is a stiff damper, not PyBullet's velocity constraint). The terms of the arm's
    dynamics of ``realism`` (``ur3_gym.realism.Realism``) map to MuJoCo's model: ``payload_mass`` at
    ``payload_com`` as the inertial of the URDF's ``tool0`` body (the URDF generated with the payload, as for
    PyBullet), ``joint_friction`` as every joint's ``frictionloss`` (dry friction, solved as a constraint),
    ``joint_damping`` as its ``damping`` (viscous, integrated implicitly). A true DH table other than the
    model's (``set_true_table``) rebuilds the model from the URDF generated for it.

    Args:
        spec: Robot description.
        urdf_path: URDF of the arm; default (None) the model's packaged URDF, ``spec.urdf_path``. A custom file
            cannot take a payload or another DH table (those URDFs are generated from ``spec``).
        time_step: Physics time step [s].
        substeps: Physics steps per ``step()``.
        gui: Show the arm in MuJoCo's passive viewer while rendering (needs a display).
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
        self.gui = bool(gui)
        self._closed = False
        self._load(self._urdf_text(spec.dh) if self.payload_mass > 0 else self._file_text())

    # ---------------------------------------------------------------------------------------------- model

    def _file_text(self) -> str:
        with open(self.urdf_path) as f:
            return f.read()

    def _load(self, urdf_text: str) -> None:
        """Build the model and data of a URDF document (the renderer, if made, follows the new model)."""
        self.model = build_model(self.spec, urdf_text, self.time_step, joint_damping=self.joint_damping,
                                 joint_friction=self.joint_friction)
        self.data = mujoco.MjData(self.model)
        self._qpos = self.model.jnt_qposadr[: len(_JOINTS)].copy()
        self._qvel = self.model.jnt_dofadr[: len(_JOINTS)].copy()
        self._flange = self.model.body("tool0").id
        self._body_names = [self.model.body(b).name for b in range(self.model.nbody)]
        if self._renderer is not None:
            self._renderer.load(self.model, self.data)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("MujocoSim: the simulator is closed")

    # ---------------------------------------------------------------------------------------------- state

    def reset(self, q, qd=None) -> None:  # noqa: D102
        self._check_open()
        q = self._joints(q, "q")
        qd = np.zeros(6) if qd is None else self._joints(qd, "qd")
        self._teleport(q, qd)
        self.data.ctrl[:] = qd

    def _teleport(self, q: np.ndarray, qd: np.ndarray) -> None:
        d = self.data
        mujoco.mj_resetData(self.model, d)  # time, warm start, forces: a fresh start
        d.qpos[self._qpos] = q
        d.qvel[self._qvel] = qd
        mujoco.mj_forward(self.model, d)

    def set_joint_velocities(self, qd) -> None:  # noqa: D102
        self._check_open()
        self.data.ctrl[:] = self._joints(qd, "qd")

    def step(self, substeps: int | None = None) -> None:
        """Advance ``substeps`` physics steps (default: ``self.substeps``, one control period)."""
        self._check_open()
        mujoco.mj_step(self.model, self.data, nstep=self.substeps if substeps is None else substeps)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:  # noqa: D102
        self._check_open()
        return self.data.qpos[self._qpos].copy(), self.data.qvel[self._qvel].copy()

    def get_state(self) -> dict[str, np.ndarray]:  # noqa: D102
        q, qd = self.joint_state()
        return {"q": q, "qd": qd, "qd_command": self.data.ctrl.copy()}

    def set_state(self, state: dict) -> None:
        """Restore a state from ``get_state()``: joints at ``q`` with ``qd``, servos on ``qd_command``.

        The constraint solver's warm start is not part of the joint state: with a constraint active (a contact,
        a joint limit, dry friction) a restored copy follows the original to round-off, not bit for bit.
        """
        self._check_open()
        q, qd, qd_command = self._state_arrays(state)
        self._teleport(q, qd)
        self.data.ctrl[:] = qd_command

    def _load_true_table(self, dh) -> None:
        """Rebuild the model from the URDF of ``dh``, keeping the joint positions, velocities and servo commands.

        The links' masses and inertias stay the spec's, on the DH frames of ``dh``; the payload, friction and
        damping stay.
        """
        q, qd = self.joint_state()
        command = self.data.ctrl.copy()
        same = same_geometry(dh, self.spec.dh) and self.payload_mass == 0
        self._load(self._file_text() if same else self._urdf_text(dh))
        self._teleport(q, qd)
        self.data.ctrl[:] = command

    def motor_torques(self) -> np.ndarray:
        """The torques the joints' motors applied in the last physics step [Nm], (6,): servo plus gravity compensation.

        Friction and damping are not in it: they are loads the motor works against.
        """
        self._check_open()
        return self.data.qfrc_actuator[self._qvel].copy()

    def flange_pose(self) -> np.ndarray:
        """The flange pose (``tool0``) in the DH base frame, 4x4, from MuJoCo's own kinematics."""
        self._check_open()
        mujoco.mj_kinematics(self.model, self.data)
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self._flange].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self._flange]
        return DH_BASE_IN_BASE_LINK @ T

    def self_contacts(self) -> list[tuple[str, str]]:
        """Pairs of links of the arm that touch each other, from MuJoCo's contacts of the last step."""
        self._check_open()
        d, body_of, names = self.data, self.model.geom_bodyid, self._body_names
        pairs = set()
        for i in range(d.ncon):
            a, b = body_of[d.contact.geom1[i]], body_of[d.contact.geom2[i]]
            if a != 0 and b != 0:  # body 0 is the world (the floor)
                pairs.add(tuple(sorted((names[a], names[b]))))
        return sorted(pairs)

    # ---------------------------------------------------------------------------------------------- drawing

    def _make_renderer(self) -> MujocoRenderer:
        self._check_open()
        return MujocoRenderer(self.model, self.data, self.gui, self._view_scale())

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:
        """An RGB frame (offscreen OpenGL: EGL or OSMesa headless) from a camera that frames the arm.

        Raises:
            RuntimeError: No OpenGL context could be made (the message names ``MUJOCO_GL=egl`` and ``osmesa``),
                or the simulator is closed.
            ValueError: A frame larger than the offscreen buffer (1920 x 1080).
        """
        self._check_open()
        return super().render(width, height)

    def close(self) -> None:
        """Release the renderer and viewer; safe to call twice."""
        if not self._closed:
            self._close_renderer()
            self._closed = True
