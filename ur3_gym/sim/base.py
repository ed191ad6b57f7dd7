"""The ``Simulator`` interface: what every physics backend of the envs does, whichever engine runs it.

A simulator takes joint-velocity commands and reports joint states and the flange pose in the DH base frame
(the frame of ``ur3_gym.kinematics``), so a controller or an environment never needs to know which one runs.
``get_state()`` / ``set_state()`` copy a simulator: a new one built with the same constructor arguments and
given the state continues as the original does (the environments' deepcopy and pickle use it).
"""

from __future__ import annotations

import abc

import numpy as np

from ur3_gym.robots import UR3_SPEC, RobotSpec

__all__ = ["Simulator"]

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
