"""The physics backends of the envs, found in one registry: ``BACKENDS`` (name -> ``Backend``).

Owns the ``Simulator`` interface (``base``) and one module per backend: ``kinematic`` (exact integration of
the commanded speeds, batched by the envs' core), ``bullet`` (PyBullet dynamics) and ``mujoco`` (MuJoCo
dynamics). What a backend can do is stated as capabilities on its ``Backend`` entry, and code outside this
package asks those, never the backend's name. An entry also names its per-process preparation
(``Backend.prepare``: what a process does once before the backend's first simulator, such as importing PyBullet
without its banner): ``simulator_class`` runs it, and a process's entry point runs it first (``prepare()``, every
backend). May import ``kinematics`` and ``robots`` only. Adding a backend: its module, and one entry here.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from ur3_gym.robots import UR3_SPEC
from ur3_gym.sim.base import Renderer, Simulator

__all__ = ["BACKENDS", "BATCHED_BACKEND", "DEFAULT_BACKEND", "SIMS", "UR3_URDF", "Backend", "Renderer", "Simulator",
           "backend", "backend_of", "make_sim", "prepare"]

UR3_URDF = UR3_SPEC.urdf_path


@dataclass(frozen=True)
class Backend:
    """A physics backend of the envs and what it can do.

    Attributes:
        name: The ``sim`` option's value.
        simulator: ``"module:Class"`` of its ``Simulator``, imported on first use (an engine is loaded only
            when an env asks for it).
        motion: ``"module:Class"`` of its array motion (``drive`` and ``follow`` on (N, 6) arrays, as
            ``Simulator``'s) when the envs' core moves N envs of it as arrays (``batched``), else None.
        dynamics: It simulates dynamics (gravity, motors within the published efforts, contacts); else the
            joints follow the commanded speeds exactly.
        payload_and_friction: It takes the realism terms of the arm's dynamics (payload mass and centre of
            mass, joint friction, joint damping).
        vector_mode: How ``gym.make_vec`` runs several envs of it by default ("native" or "subproc").
        distribution: The package that provides the engine, or None.
        extra: The extra of ur3_gym that installs it (named in the error when it is missing), or None for a
            required dependency.
        description: One line for the docs and the options table.
        preparation: ``"module:function"`` of its per-process preparation (``prepare``), or None for none. The
            function must be cheap to call again (it runs before every simulator is made), and must not import
            an optional engine (the entry points prepare every backend).
    """

    name: str
    simulator: str
    motion: str | None
    dynamics: bool
    payload_and_friction: bool
    vector_mode: str
    distribution: str | None
    extra: str | None
    description: str
    preparation: str | None = None

    @property
    def batched(self) -> bool:
        """Whether the envs' core moves N envs of it as arrays through ``array_motion`` (else each has a simulator).

        The native vector env, batched suites and the imitation students' collection run on such a backend.
        """
        return self.motion is not None

    def prepare(self) -> None:
        """Prepare this process for the backend's envs: its per-process set-up, done once (later calls are free).

        PyBullet's imports the engine with the process's stderr on the null device, which keeps the banner its C
        code prints at import (``pybullet build time ...``) off a command's output. ``simulator_class`` runs it,
        so that every process that makes a simulator (a command, a training's or an evaluation's worker) is
        prepared; an entry point runs it first, before its threads, since while it lasts (once, at the import) the
        stderr of every thread goes to the null device.
        """
        if self.preparation is not None:
            self._load(self.preparation)()

    def simulator_class(self) -> type[Simulator]:
        """The backend's ``Simulator`` class (the process prepared, and its module imported, now)."""
        self.prepare()
        return self._load(self.simulator)

    def array_motion(self):
        """The motion of N envs of a batched backend as arrays (``drive``, ``follow``), for the envs' core.

        Raises:
            ValueError: The backend is not batched (each env has its own simulator).
        """
        if not self.batched:
            raise ValueError(f"sim={self.name!r} is not batched: each env steps its own simulator")
        return self._load(self.motion)()

    def _load(self, target: str):
        module, _, name = target.partition(":")
        try:
            return getattr(importlib.import_module(module), name)
        except ModuleNotFoundError as error:
            if self.extra is None or error.name != self.distribution:
                raise
            raise ImportError(f"sim={self.name!r} needs {self.distribution}, which is not installed: pip install "
                              f"\"ur3_gym[{self.extra}]\" (the \"all\" extra has it too)") from None


BACKENDS: dict[str, Backend] = {
    "pybullet": Backend("pybullet", "ur3_gym.sim.bullet:BulletSim", motion=None, dynamics=True,
                        payload_and_friction=True, vector_mode="subproc", distribution="pybullet", extra=None,
                        description="dynamics with gravity, velocity motors within the published efforts",
                        preparation="ur3_gym.sim.quiet:import_pybullet_quietly"),
    "kinematic": Backend("kinematic", "ur3_gym.sim.kinematic:KinematicSim",
                         motion="ur3_gym.sim.kinematic:ArrayMotion", dynamics=False,
                         payload_and_friction=False, vector_mode="native", distribution=None, extra=None,
                         description="exact integration of the commanded joint speeds"),
    "mujoco": Backend("mujoco", "ur3_gym.sim.mujoco:MujocoSim", motion=None, dynamics=True,
                      payload_and_friction=True, vector_mode="subproc", distribution="mujoco", extra="mujoco",
                      description="MuJoCo dynamics with gravity, velocity servos within the published efforts"),
}  # fmt: skip
SIMS: tuple[str, ...] = tuple(BACKENDS)
DEFAULT_BACKEND = "pybullet"  # the envs' default sim (the v0 ids were released with it)
# The backend of the batched paths (the native vector env, batched suites, the students' collection): the first
# registered backend that the core integrates as arrays.
BATCHED_BACKEND = next(name for name, entry in BACKENDS.items() if entry.batched)


def backend(name: str) -> Backend:
    """The registry entry of backend ``name``.

    Raises:
        ValueError: Not a registered backend (the message lists them).
    """
    if name not in BACKENDS:
        raise ValueError(f"sim: expected one of {list(BACKENDS)}, got {name!r}")
    return BACKENDS[name]


def backend_of(env_kwargs: dict) -> Backend:
    """The backend that env keyword arguments ``env_kwargs`` ask for (``sim``, default ``DEFAULT_BACKEND``)."""
    return backend(env_kwargs.get("sim", DEFAULT_BACKEND))


def make_sim(name: str, **kwargs) -> Simulator:
    """Create the simulator of backend ``name`` with its constructor's ``kwargs``."""
    return backend(name).simulator_class()(**kwargs)


def prepare(names=None) -> None:
    """Prepare this process for the envs of the backends ``names`` (a name or names; default: every backend).

    Each entry's ``Backend.prepare``, in the order given: what a process's entry point (a command, a worker's
    env factory) runs first.

    Raises:
        ValueError: A name that is not a registered backend.
    """
    names = SIMS if names is None else (names,) if isinstance(names, str) else names
    for name in names:
        backend(name).prepare()
