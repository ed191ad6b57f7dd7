"""Simulators of the arm behind one interface: PyBullet dynamics, or exact kinematic integration.

Both take joint-velocity commands and report joint states and the flange pose in the DH base frame (the frame
of ``ur3_gym.kinematics``), so a controller or an environment never needs to know which one runs.

* ``BulletSim``: the model's URDF (``spec.urdf_path``) in PyBullet with gravity; velocity motors bounded by the
  published efforts. With ``realism`` terms it carries a payload, joint friction and damping, and its geometry
  can be another DH table (``set_true_table``): the URDF is then generated from the spec (``ur3_gym.urdf``).
* ``KinematicSim``: no dynamics; the joints integrate the commanded velocities exactly (the report's Simulink
  setting). Pure numpy; PyBullet is used only to render, created on the first ``render()`` or
  ``show_reference()``.

``get_state()`` / ``set_state()`` copy a simulator: a new one built with the same constructor arguments and
given the state continues as the original does (the environments' deepcopy and pickle use it).
"""

from __future__ import annotations

import abc

import numpy as np

from ur3_gym.robots import UR3_SPEC, RobotSpec

__all__ = ["UR3_URDF", "Simulator", "BulletSim", "KinematicSim", "make_sim", "SIM_BACKENDS"]

UR3_URDF = UR3_SPEC.urdf_path
_STATE_KEYS = ("q", "qd", "qd_command")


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

    @abc.abstractmethod
    def get_state(self) -> dict[str, np.ndarray]:
        """The simulator's state: ``{"q", "qd", "qd_command"}``, each a (6,) copy [rad, rad/s, rad/s].

        ``set_state`` of a simulator built with the same constructor arguments puts it in this state.
        """

    @abc.abstractmethod
    def set_state(self, state: dict) -> None:
        """Restore a state from ``get_state()`` (joint positions, velocities and the commanded velocities)."""

    @classmethod
    def _state_arrays(cls, state: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``q, qd, qd_command`` of a state dict, checked."""
        missing = [k for k in _STATE_KEYS if k not in state]
        if missing:
            raise ValueError(f"state: expected the keys {list(_STATE_KEYS)}, missing {missing}")
        q, qd, qd_command = (cls._joints(state[k], f"state[{k!r}]") for k in _STATE_KEYS)
        return q, qd, qd_command

    @abc.abstractmethod
    def self_contacts(self) -> list[tuple[str, str]]:
        """Pairs of links of the arm that touch each other."""

    @abc.abstractmethod
    def render(self, width: int = 480, height: int = 360) -> np.ndarray:
        """An RGB frame, (height, width, 3) uint8."""

    @abc.abstractmethod
    def _drawing_world(self):
        """The ``BulletWorld`` that renders this simulator and carries the reference markers."""

    def show_reference(self, path: np.ndarray | None = None, target: np.ndarray | None = None) -> None:
        """Draw a reference path ((n, 3) points) and/or the current target position ((3,)), DH base frame."""
        world = self._drawing_world()
        if path is not None:
            world.add_path_beads(np.asarray(path, dtype=float))
        if target is not None:
            world.set_target_marker(target)

    @abc.abstractmethod
    def close(self) -> None:
        """Release the simulator; safe to call twice."""

    def _view_scale(self) -> float:
        """Camera distance relative to the UR3's framing: the model's reach over the UR3's (1.0 for the UR3)."""
        return self.spec.reach / UR3_SPEC.reach


class BulletSim(Simulator):
    """The arm in PyBullet, on a fixed base, with gravity.

    The PyBullet-only terms of ``realism`` (``ur3_gym.realism.Realism``) act here:

    * ``payload_mass`` at ``payload_com`` (flange frame): a point mass rigidly attached at the flange, written as
      the inertial of the URDF's ``tool0`` link. A link of the multibody is exactly rigid and moves the arm's
      centre of mass where it should, whereas a separate body held by a fixed constraint is solved softly and
      iteratively, and ``changeDynamics`` can change the last link's mass but not its centre of mass.
    * ``joint_friction`` and ``joint_damping`` on every joint: loads the velocity motors work against
      (``ur3_gym.bullet`` explains both and why).

    A true DH table other than the model's (``set_true_table``) reloads the arm from a URDF generated for it.

    Args:
        spec: Robot description.
        urdf_path: URDF of the arm; default (None) the model's packaged URDF, ``spec.urdf_path``. A custom file
            cannot take a payload or another DH table (those URDFs are generated from ``spec``).
        time_step: Physics time step [s].
        substeps: Physics steps per ``step()``.
        gui: Open the PyBullet GUI (needs a display).
        realism: The env's ``Realism``; None (or the ideal preset) for none of its terms. Only the PyBullet-only
            fields are read here; the core applies the others.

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
        super().__init__(spec, time_step, substeps)
        from ur3_gym.bullet import BulletWorld

        self.urdf_path = spec.urdf_path if urdf_path is None else str(urdf_path)
        self._custom_urdf = urdf_path is not None and self.urdf_path != spec.urdf_path
        self.payload_mass = 0.0 if realism is None else realism.payload_mass
        self.payload_com = (0.0, 0.0, 0.0) if realism is None else tuple(realism.payload_com)
        if self._custom_urdf and self.payload_mass > 0:
            raise ValueError("BulletSim: a payload needs the URDF generated from the spec; got a custom urdf_path "
                             f"{self.urdf_path!r}")
        friction = 0.0 if realism is None else realism.joint_friction
        if friction >= min(spec.effort):
            raise ValueError(f"realism.joint_friction: expected less than every joint's effort ({spec.name}: "
                             f"{min(spec.effort):g} Nm at the least), got {friction:g} Nm: that motor could never "
                             "move its joint")
        self.true_dh = spec.dh
        self.world = BulletWorld(
            None if self.payload_mass > 0 else self.urdf_path,
            gui=gui,
            time_step=self.time_step,
            view_scale=self._view_scale(),
            urdf_text=self._urdf_text(spec.dh) if self.payload_mass > 0 else None,
            joint_damping=0.0 if realism is None else realism.joint_damping,
            joint_friction=friction,
        )
        self._effort = np.asarray(spec.effort, dtype=float)
        self._qd_command = np.zeros(6)

    def _urdf_text(self, dh) -> str:
        from ur3_gym.urdf import build_urdf

        return build_urdf(self.spec, dh, self.payload_mass, self.payload_com)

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

    def set_true_table(self, dh) -> None:
        """Make the simulated arm's geometry the DH table ``dh`` (the true table of a calibration error).

        The arm is reloaded from the URDF of ``dh`` (the links' masses and inertias stay the spec's, on the DH
        frames of ``dh``; the payload, friction and damping stay), keeping its joint positions, velocities and
        motor commands; a table equal to the current one changes nothing. A reload costs a few milliseconds
        (PyBullet building the shapes), once per reset at most in the envs.

        Args:
            dh: A ``ur3_gym.kinematics.DHTable`` (any standard-DH table: lengths, twists, joint offsets).

        Raises:
            ValueError: A custom ``urdf_path`` (its URDF cannot be regenerated for another table).
        """
        from ur3_gym.urdf import same_geometry

        if same_geometry(dh, self.true_dh):
            return
        if self._custom_urdf:
            raise ValueError(f"BulletSim.set_true_table: the arm was loaded from a custom URDF ({self.urdf_path!r}); "
                             "another DH table needs the URDF generated from the spec")
        q, qd = self.world.joint_states()
        if same_geometry(dh, self.spec.dh) and self.payload_mass == 0:
            self.world.load_robot(urdf_path=self.urdf_path)  # the packaged file: no document to write
        else:
            self.world.load_robot(urdf_text=self._urdf_text(dh))
        self.true_dh = dh
        self.world.reset_joints(q, qd)
        self._command(self._qd_command)

    def motor_torques(self) -> np.ndarray:
        """The torques the joints' velocity motors applied in the last physics step [Nm], (6,)."""
        return self.world.motor_torques()

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:  # noqa: D102
        return self.world.joint_states()

    def self_contacts(self) -> list[tuple[str, str]]:  # noqa: D102
        return self.world.self_contacts()

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:  # noqa: D102
        return self.world.render(width, height)

    def _drawing_world(self):
        return self.world

    def close(self) -> None:  # noqa: D102
        self.world.close()


class KinematicSim(Simulator):
    """Exact integration of commanded joint velocities: ``q <- q + qd * dt``; no dynamics, no contacts.

    ``self_contacts()`` is always empty: this backend has no geometry (joint limits are still checked by the
    environments). PyBullet is loaded only to draw (``render()``, ``show_reference()``): the model's URDF,
    ``spec.urdf_path``, at the current joints.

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

    def get_state(self) -> dict[str, np.ndarray]:  # noqa: D102
        return {"q": self._q.copy(), "qd": self._qd.copy(), "qd_command": self._qd.copy()}

    def set_state(self, state: dict) -> None:
        """Restore a state from ``get_state()``; the joints move at ``qd_command`` (here, also the velocity)."""
        q, _, qd_command = self._state_arrays(state)
        self._q, self._qd = q.copy(), qd_command.copy()

    def self_contacts(self) -> list[tuple[str, str]]:  # noqa: D102
        return []

    def _drawing_world(self):
        if self._world is None:
            from ur3_gym.bullet import BulletWorld

            self._world = BulletWorld(
                self.spec.urdf_path, gui=self._gui, self_collision=False, view_scale=self._view_scale()
            )
        return self._world

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:  # noqa: D102
        world = self._drawing_world()
        world.reset_joints(self._q, self._qd)
        return world.render(width, height)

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
