"""The ``Simulator`` interface: what every physics backend of the envs does, whichever engine runs it.

A simulator takes joint-velocity commands and reports joint states and the flange pose in the DH base frame
(the frame of ``ur3_gym.kinematics``), so a controller or an environment never needs to know which one runs.
``get_state()`` / ``set_state()`` copy a simulator: a new one built with the same constructor arguments and
given the state continues as the original does (the environments' deepcopy and pickle use it). A ``Renderer``
draws it, apart from its physics: the simulator makes one on first use and hands ``render`` and
``show_reference`` to it. The realism terms of the arm's dynamics and the arm's URDF are checked here, once, for
every backend.
"""

from __future__ import annotations

import abc

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.robots import UR3_SPEC, RobotSpec
from ur3_gym.robots.urdf import build_urdf, same_geometry

__all__ = ["Renderer", "Simulator"]

_STATE_KEYS = ("q", "qd", "qd_command")


class Renderer(abc.ABC):
    """What draws a simulator, apart from its physics: RGB frames of the arm with the reference markers.

    A simulator makes its renderer on first use (``Simulator.renderer``) and hands ``render`` and
    ``show_reference`` to it, as Gymnasium's ``MujocoRenderer`` draws a MuJoCo env: the renderer reads the arm's
    state and never steps it, so rendering changes no episode.
    """

    @abc.abstractmethod
    def show_reference(self, path: np.ndarray | None = None, target: np.ndarray | None = None) -> None:
        """Draw a reference path ((n, 3) points, replacing an earlier one) and/or the target ((3,)), DH base frame."""

    @abc.abstractmethod
    def render(self, width: int, height: int) -> np.ndarray:
        """An RGB frame of the arm and the markers, (height, width, 3) uint8."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release what the renderer holds (contexts, windows); safe to call twice."""


class Simulator(abc.ABC):
    """Joint-velocity-controlled arm.

    What the envs call (``ur3_gym.env``), declared here: ``reset``; ``drive`` or ``follow``, one control period
    (defaults built on ``set_joint_velocities``, ``step`` and ``joint_state``); ``self_contacts``;
    ``set_true_table`` (the true DH table of a calibration error); ``get_state`` and ``set_state`` (copies);
    ``show_reference`` and ``render`` (handed to the ``renderer``, made by ``_make_renderer``); ``close``. A
    backend's constructor takes ``spec``, ``time_step``, ``substeps`` and ``gui``, and ``urdf_path`` and
    ``realism`` where it is not batched (the envs' core then steps it): the base checks those two here.

    Args:
        spec: Robot description.
        time_step: Physics time step [s].
        substeps: Physics steps per ``step()``; one ``step()`` lasts ``time_step * substeps`` seconds.
        urdf_path: URDF of the arm; default (None) the model's packaged URDF, ``spec.urdf_path``. A custom file
            cannot take a payload or another DH table (those URDFs are generated from ``spec``).
        realism: The env's ``Realism`` (``ur3_gym.realism``); None (or the ideal preset) for none of its terms.
            Only the terms of the arm's dynamics are read (``payload_mass``, ``payload_com``,
            ``joint_friction``, ``joint_damping``); the core applies the others.

    Raises:
        ValueError: A custom ``urdf_path`` with a payload, or a joint friction that reaches a joint's effort.
    """

    def __init__(self, spec: RobotSpec, time_step: float, substeps: int, urdf_path: str | None = None,
                 realism=None) -> None:
        if not time_step > 0 or not np.isfinite(time_step):
            raise ValueError(f"time_step: expected a positive number of seconds, got {time_step}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps: expected a positive integer, got {substeps}")
        self.spec = spec
        self.time_step = float(time_step)
        self.substeps = int(substeps)
        self.urdf_path = spec.urdf_path if urdf_path is None else str(urdf_path)
        self._custom_urdf = urdf_path is not None and self.urdf_path != spec.urdf_path
        self.payload_mass = 0.0 if realism is None else realism.payload_mass
        self.payload_com = (0.0, 0.0, 0.0) if realism is None else tuple(realism.payload_com)
        if self._custom_urdf and self.payload_mass > 0:
            raise ValueError(f"{type(self).__name__}: a payload needs the URDF generated from the spec; got a custom "
                             f"urdf_path {self.urdf_path!r}")
        self.joint_friction = 0.0 if realism is None else realism.joint_friction
        self.joint_damping = 0.0 if realism is None else realism.joint_damping
        if self.joint_friction >= min(spec.effort):
            raise ValueError(f"realism.joint_friction: expected less than every joint's effort ({spec.name}: "
                             f"{min(spec.effort):g} Nm at the least), got {self.joint_friction:g} Nm: that motor "
                             "could never move its joint")
        self.true_dh = spec.dh  # the arm's geometry: the model's, until set_true_table
        self._renderer: Renderer | None = None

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

    def _urdf_text(self, dh) -> str:
        """The URDF document of the arm with the geometry of ``dh`` and the payload (``ur3_gym.robots.urdf``)."""
        return build_urdf(self.spec, dh, self.payload_mass, self.payload_com)

    # ---------------------------------------------------------------------------------------------- physics

    @abc.abstractmethod
    def reset(self, q, qd=None) -> None:
        """Put the arm at joint positions ``q`` [rad] with velocities ``qd`` [rad/s] (default zero)."""

    @abc.abstractmethod
    def set_joint_velocities(self, qd) -> None:
        """Command joint velocities [rad/s], held until the next command."""

    @abc.abstractmethod
    def step(self, substeps: int | None = None) -> None:
        """Advance ``substeps`` physics steps (default ``self.substeps``: ``dt`` seconds, one control period)."""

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

    def drive(self, q: np.ndarray, qd: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One control period of the env at the commanded speeds ``qd`` (1, 6) [rad/s]; its joints after it.

        The envs' core calls this (or ``follow``) every control period; the joint state ``q`` of the core and
        the period ``dt`` are the simulator's own here (a batched backend's motion uses them).

        Returns:
            The joint positions and velocities, each (1, 6) [rad, rad/s].
        """
        self.set_joint_velocities(qd[0])
        self.step()
        return self._joint_rows()

    def follow(self, motion, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One control period of the env following ``motion``, the realism's command pipeline; its joints after.

        The motors follow the pipeline's motion physics step by physics step (each step's mean speed), so a
        delayed command takes effect at the step it arrives in.

        Args:
            motion: Has ``q`` ((1, 6) joint positions of the commanded motion [rad]) and ``advance(t)``
                (move it to ``t`` seconds into the period), as ``ur3_gym.realism.CommandPipeline``.
            dt: The control period [s].

        Returns:
            The joint positions and velocities, each (1, 6) [rad, rad/s].
        """
        h = self.time_step
        for s in range(self.substeps):
            before = motion.q[0].copy()
            motion.advance(min((s + 1) * h, dt))
            self.set_joint_velocities((motion.q[0] - before) / h)
            self.step(1)
        return self._joint_rows()

    def _joint_rows(self) -> tuple[np.ndarray, np.ndarray]:
        q, qd = self.joint_state()
        return q[None], qd[None]

    @abc.abstractmethod
    def self_contacts(self) -> list[tuple[str, str]]:
        """Pairs of links of the arm that touch each other."""

    def flange_pose(self) -> np.ndarray:
        """The flange pose in the DH base frame, 4x4: here the forward kinematics of ``true_dh`` at the joints.

        A backend with an engine's geometry reports its engine's pose instead.
        """
        return kin.fk(self.joint_state()[0], self.true_dh)

    def set_true_table(self, dh) -> None:
        """Make the simulated arm's geometry the DH table ``dh`` (the true table of a calibration error).

        The envs call it on a backend that is not batched, at each reset with a calibration error and when a
        copy is restored. A table of the current geometry changes nothing; another one is built by the backend
        (``_load_true_table``) from the URDF generated for it, keeping the joint positions, velocities and
        commands.

        Args:
            dh: A ``ur3_gym.kinematics.DHTable`` (any standard-DH table: lengths, twists, joint offsets).

        Raises:
            ValueError: A custom ``urdf_path`` (its URDF cannot be regenerated for another table).
            NotImplementedError: A backend whose arm cannot take another geometry.
        """
        if same_geometry(dh, self.true_dh):
            return
        if self._custom_urdf:
            raise ValueError(f"{type(self).__name__}.set_true_table: the arm was loaded from a custom URDF "
                             f"({self.urdf_path!r}); another DH table needs the URDF generated from the spec")
        self._load_true_table(dh)
        self.true_dh = dh

    def _load_true_table(self, dh) -> None:
        """Rebuild the arm with the geometry of ``dh``, keeping its joint state and commands (``set_true_table``).

        Raises:
            NotImplementedError: Here, the default: the backend keeps the model's geometry.
        """
        raise NotImplementedError(f"{type(self).__name__}: this backend keeps the model's geometry; it cannot take "
                                  "another DH table (a calibration error's true table)")

    # ---------------------------------------------------------------------------------------------- drawing

    @property
    def renderer(self) -> Renderer:
        """The renderer that draws this simulator, made on first use (``_make_renderer``)."""
        if self._renderer is None:
            self._renderer = self._make_renderer()
        return self._renderer

    @abc.abstractmethod
    def _make_renderer(self) -> Renderer:
        """A new renderer of this simulator's arm (``renderer`` keeps it until ``close``)."""

    def show_reference(self, path: np.ndarray | None = None, target: np.ndarray | None = None) -> None:
        """Draw a reference path ((n, 3) points) and/or the current target position ((3,)), DH base frame."""
        self.renderer.show_reference(path, target)

    def render(self, width: int = 480, height: int = 360) -> np.ndarray:
        """An RGB frame, (height, width, 3) uint8, of the arm and the reference markers."""
        return self.renderer.render(width, height)

    def _close_renderer(self) -> None:
        """Release the renderer, if one was made (the backends' ``close`` calls it)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _view_scale(self) -> float:
        """Camera distance relative to the UR3's framing: the model's reach over the UR3's (1.0 for the UR3)."""
        return self.spec.reach / UR3_SPEC.reach

    @abc.abstractmethod
    def close(self) -> None:
        """Release the simulator and its renderer; safe to call twice."""
