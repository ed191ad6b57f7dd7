"""The simulator contract: what the envs call is declared on ``Simulator``, and every registered backend keeps it.

The contract's parts: the methods the envs call (declared on the base class, implemented or inherited by each
backend), the constructor's arguments, the realism and payload checks (the base class's, one for all), the
renderer (drawing apart from the physics) and each backend's per-process preparation (PyBullet's banner).
"""

import ast
import inspect
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from ur3_gym import kinematics as kin
from ur3_gym.realism import Realism, perturbed_table
from ur3_gym.robots import UR3_SPEC
from ur3_gym.sim import BACKENDS, SIMS, Renderer, Simulator, backend, make_sim, prepare

REPO = pathlib.Path(__file__).resolve().parent.parent
Q0 = np.array([0.3, -1.2, 1.0, -1.4, -1.5, 0.2])
QD = np.array([0.5, -0.4, 0.6, -0.8, 0.9, 1.0])
# The backends that step their own arm (the envs' core hands them the control periods and the true tables).
OWN_ARM = [name for name, entry in BACKENDS.items() if not entry.batched]
BATCHED = [name for name, entry in BACKENDS.items() if entry.batched]
# What the envs call on a simulator (ur3_gym/env: the single env, its core, the native vector env's renderers).
CONTRACT = {"reset", "drive", "follow", "self_contacts", "set_true_table", "get_state", "set_state", "show_reference",
            "render", "close"}  # fmt: skip


def _calls_on_a_simulator(path: pathlib.Path) -> set[str]:
    """Methods called on ``self.sim``, ``self.motion`` (the core's simulator or array motion) or ``renderer``."""

    def is_simulator(node) -> bool:
        if isinstance(node, ast.Attribute):
            return isinstance(node.value, ast.Name) and node.value.id == "self" and node.attr in ("sim", "motion")
        return isinstance(node, ast.Name) and node.id == "renderer"

    return {node.func.attr for node in ast.walk(ast.parse(path.read_text(), str(path)))
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and is_simulator(node.func.value)}


def test_every_method_the_envs_call_is_declared_on_the_simulator():
    found = set().union(*(_calls_on_a_simulator(p) for p in sorted((REPO / "ur3_gym" / "env").glob("*.py"))))
    assert {"set_true_table", "drive", "follow", "render", "get_state"} <= found  # the scan is not blind
    assert found <= CONTRACT, f"the envs call {sorted(found - CONTRACT)} on a simulator: declare it on Simulator"
    undeclared = [name for name in CONTRACT if not callable(getattr(Simulator, name, None))]
    assert undeclared == []


@pytest.mark.parametrize("name", SIMS)
def test_every_backend_implements_the_contract(name):
    cls = backend(name).simulator_class()
    assert issubclass(cls, Simulator) and not inspect.isabstract(cls), sorted(getattr(cls, "__abstractmethods__", ()))
    assert all(callable(getattr(cls, method)) for method in CONTRACT)
    parameters = inspect.signature(cls).parameters
    assert {"spec", "time_step", "substeps", "gui"} <= set(parameters)
    if name in OWN_ARM:  # the core steps it and hands it the realism and the true tables
        assert {"urdf_path", "realism"} <= set(parameters)
        assert cls._load_true_table is not Simulator._load_true_table, "set_true_table needs _load_true_table"
    else:  # the core moves its envs as arrays: the motion has the simulator's two calls
        motion = backend(name).array_motion()
        assert callable(motion.drive) and callable(motion.follow)


def _table():
    deviation = np.zeros((6, 4))
    deviation[1, 0] = 0.002  # upper arm 2 mm longer
    deviation[3, 1] = -0.001  # wrist 1 offset 1 mm shorter
    return perturbed_table(UR3_SPEC.dh, deviation)


@pytest.mark.parametrize("name", OWN_ARM)
def test_set_true_table_moves_the_flange_and_keeps_the_state(name):
    true_dh = _table()
    sim = make_sim(name, realism=Realism(payload_mass=0.5))
    try:
        sim.reset(Q0)
        sim.set_joint_velocities(QD)
        state = sim.get_state()
        sim.set_true_table(true_dh)
        assert sim.true_dh is true_dh
        for key, value in sim.get_state().items():
            np.testing.assert_array_equal(value, state[key])
        np.testing.assert_allclose(sim.flange_pose()[:3, 3], kin.fk(Q0, true_dh)[:3, 3], atol=1e-6)
        assert np.linalg.norm(sim.flange_pose()[:3, 3] - kin.fk(Q0, UR3_SPEC.dh)[:3, 3]) > 1e-3
        sim.set_true_table(perturbed_table(UR3_SPEC.dh, np.zeros((6, 4))))  # the model's geometry again
        np.testing.assert_allclose(sim.flange_pose()[:3, 3], kin.fk(Q0, UR3_SPEC.dh)[:3, 3], atol=1e-6)
        sim.step()  # the arm moves on at its command
        assert np.abs(sim.joint_state()[0] - Q0).max() > 1e-3
    finally:
        sim.close()


@pytest.mark.parametrize("name", BATCHED)
def test_a_batched_backends_simulator_keeps_the_models_geometry(name):
    sim = make_sim(name)
    try:
        sim.reset(Q0)
        sim.set_true_table(UR3_SPEC.dh)  # its own table: nothing to do
        np.testing.assert_allclose(sim.flange_pose(), kin.fk(Q0, UR3_SPEC.dh))
        with pytest.raises(NotImplementedError, match=type(sim).__name__):
            sim.set_true_table(_table())
    finally:
        sim.close()


@pytest.mark.parametrize("name", OWN_ARM)
def test_the_realism_and_payload_checks_are_one_for_every_backend(name, tmp_path):
    cls = backend(name).simulator_class()
    custom = tmp_path / "arm.urdf"
    custom.write_text(pathlib.Path(UR3_SPEC.urdf_path).read_text())
    with pytest.raises(ValueError, match=f"^{cls.__name__}: a payload needs the URDF generated from the spec"):
        cls(urdf_path=str(custom), realism=Realism(payload_mass=0.5))
    with pytest.raises(ValueError, match=r"^realism.joint_friction: expected less than every joint's effort \(UR3"):
        cls(realism=Realism(joint_friction=12.0))
    sim = cls(urdf_path=str(custom))
    try:
        sim.set_true_table(UR3_SPEC.dh)  # its own table: nothing to do
        with pytest.raises(ValueError, match=f"^{cls.__name__}.set_true_table: the arm was loaded from a custom URDF"):
            sim.set_true_table(_table())
    finally:
        sim.close()


@pytest.mark.parametrize("name", SIMS)
def test_the_renderer_draws_apart_from_the_physics(name):
    drawn, alone = make_sim(name), make_sim(name)
    try:
        for sim in (drawn, alone):
            sim.reset(Q0)
            sim.set_joint_velocities(QD)
        assert isinstance(drawn.renderer, Renderer) and drawn.renderer is drawn.renderer  # made once
        drawn.show_reference(path=np.array([[0.3, 0.0, 0.2], [0.3, 0.1, 0.2]]), target=[0.3, 0.1, 0.2])
        for _ in range(3):
            for sim in (drawn, alone):
                sim.step()
            assert drawn.render(64, 48).shape == (48, 64, 3)
        # Drawing moved nothing: the drawn arm and the other are bit for bit the same.
        for a, b in zip(drawn.joint_state(), alone.joint_state(), strict=True):
            np.testing.assert_array_equal(a, b)
        drawn.close()
        assert drawn._renderer is None  # closed with the simulator
    finally:
        drawn.close()
        alone.close()


def test_the_preparation_is_the_registrys():
    assert backend("pybullet").preparation is not None
    with pytest.raises(ValueError, match="expected one of"):
        prepare("gazebo")
    # Only ur3_gym.sim knows what a preparation does: no module outside it names PyBullet's quiet import.
    outside = [p for p in sorted((REPO / "ur3_gym").rglob("*.py")) if not p.is_relative_to(REPO / "ur3_gym" / "sim")]
    assert [str(p) for p in outside if "pybullet_quietly" in p.read_text() or "sim.quiet" in p.read_text()] == []


_NO_BANNER = """
import gymnasium as gym
import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate

env = gym.make("UR3LineTracking-v0", sim="kinematic", render_mode="rgb_array", render_size=(32, 24))
env.reset(seed=0)
env.render()  # the kinematic backend draws with PyBullet
env.close()
for workers in (2, 1):  # its worker processes, then this process
    evaluate(EvaluationConfig(["UR3LineTracking-v0"], ["analytic-ik"], episodes=2, sims=("pybullet",),
                              env_kwargs={"duration": 0.4}, out=None, plots=False, progress=False, workers=workers))
print("done")
"""


def test_no_process_prints_the_pybullet_banner():
    # A plain script, not a command line: the backends' preparation runs where their simulators are made, in this
    # process and in the evaluation's worker processes.
    out = subprocess.run([sys.executable, "-c", _NO_BANNER], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "done"
    assert "build time" not in out.stderr and "build time" not in out.stdout
