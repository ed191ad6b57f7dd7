"""The simulator backends: base frame, URDFs, isolation, state copies, rendering, bad input, packaging.

Per-model checks (flange against FK, limits, velocity tracking, self-collision, short create/close cycles) are
in tests/test_robots.py.
"""

import math
import os
import pathlib
import pickle
import re
import subprocess
import sys

import numpy as np
import pybullet
import pytest

from ur3_gym import kinematics as kin
from ur3_gym.robots import DH_BASE_IN_BASE_LINK, ROBOTS, UR3_SPEC
from ur3_gym.robots.urdf import ASSETS_DIR, build_urdf
from ur3_gym.sim import SIMS, UR3_URDF, make_sim
from ur3_gym.sim.bullet import BulletSim
from ur3_gym.sim.kinematic import KinematicSim

REPO = pathlib.Path(__file__).resolve().parent.parent
DEG = math.pi / 180


@pytest.fixture
def bullet():
    sim = BulletSim()
    yield sim
    sim.close()


@pytest.fixture
def kinematic():
    sim = KinematicSim(time_step=0.04)
    yield sim
    sim.close()


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _assert_same_urdf(shipped: str, generated: str) -> None:
    """The same text but for the numbers, which agree to 1e-12 relative (1e-15 absolute).

    The generator writes numbers to 17 digits from sines and products that another numpy build may round in the
    last bit, so the shipped files are compared to a tolerance, not byte for byte.
    """
    hint = "regenerate: python -m ur3_gym.robots.urdf"
    assert _NUMBER.sub("#", shipped) == _NUMBER.sub("#", generated), hint
    a = np.array([float(x) for x in _NUMBER.findall(shipped)])
    b = np.array([float(x) for x in _NUMBER.findall(generated)])
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15, err_msg=hint)


def test_packaged_urdfs_are_generated_from_the_models():
    assert UR3_URDF == UR3_SPEC.urdf_path
    for spec in ROBOTS.values():
        _assert_same_urdf(pathlib.Path(spec.urdf_path).read_text(), build_urdf(spec))
    assert sorted(p.name for p in ASSETS_DIR.glob("*.urdf")) == sorted(spec.urdf_name for spec in ROBOTS.values())


def test_base_link_is_the_dh_base_turned_by_pi(bullet):
    # Zero pose, by hand from the UR3's published DH (UR_FACTS.md): in the DH base the arm is stretched along -x,
    # d4 + d6 along -y, the wrist link d5 pointing down, the tool axis along -y. ROS's base_link turns that by
    # Rz(pi): tool0 at (+0.4569, +0.19425, 0.06655) with its z along +y (the ROS description's zero pose).
    bullet.reset(np.zeros(6))
    T = bullet.world.link_pose("tool0")
    np.testing.assert_allclose(T[:3, 3], [0.24365 + 0.21325, 0.11235 + 0.0819, 0.1519 - 0.08535], atol=1e-7)
    np.testing.assert_allclose(T[:3, 2], [0.0, 1.0, 0.0], atol=1e-6)
    # The documented constant maps the DH pose onto it, at any configuration.
    q = np.array([0.4, -1.1, 1.3, -0.9, 1.2, 0.5])
    bullet.reset(q)
    np.testing.assert_allclose(DH_BASE_IN_BASE_LINK @ kin.fk(q), bullet.world.link_pose("tool0"), atol=1e-6)


Q0 = np.array([0.3, -1.2, 1.0, -1.4, -1.5, 0.2])
QD = np.array([0.5, -0.4, 0.6, -0.8, 0.9, 1.0])


def test_two_simulators_are_isolated():
    a, b = BulletSim(), BulletSim()
    try:
        assert a.world.client._client != b.world.client._client
        assert a.world.body_count() == b.world.body_count() == 2  # floor + arm each
        a.show_reference(target=np.array([0.2, 0.1, 0.3]))
        assert a.world.body_count() == 3 and b.world.body_count() == 2
        a.reset(Q0)
        b.reset(np.zeros(6))
        a.step()
        np.testing.assert_allclose(b.joint_state()[0], np.zeros(6), atol=1e-12)
        assert np.abs(a.joint_state()[0] - Q0).max() < 0.1
    finally:
        a.close()
        b.close()


def _rss_kib():
    for line in pathlib.Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


@pytest.mark.slow
def test_create_close_cycles_leave_nothing_open():
    ids, rss = [], []
    for i in range(500):
        sim = BulletSim()
        ids.append(sim.world.client._client)
        sim.close()
        sim.close()  # safe twice
        if i in (100, 499):
            rss.append(_rss_kib())
    assert not any(pybullet.getConnectionInfo(physicsClientId=cid)["isConnected"] for cid in set(ids))
    growth_mib = (rss[1] - rss[0]) / 1024
    print(f"RSS growth over cycles 100..499: {growth_mib:.2f} MiB (RSS {rss[0] / 1024:.1f} -> {rss[1] / 1024:.1f} MiB)")
    assert growth_mib < 16


def test_closed_simulator_raises_clearly(bullet):
    bullet.close()
    with pytest.raises(RuntimeError, match="closed"):
        bullet.joint_state()


@pytest.mark.parametrize("backend", SIMS)
def test_rgb_frame_shows_the_arm(backend):
    sim = make_sim(backend)
    try:
        sim.reset(Q0)
        sim.show_reference(path=np.array([[0.3, 0.0, 0.2], [0.3, 0.1, 0.2], [0.3, 0.2, 0.2]]), target=[0.3, 0.1, 0.2])
        frame = sim.render(160, 120)
        assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
        assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50
        # The arm's light-blue housings: blue well above red.
        blue = (frame[..., 2].astype(int) - frame[..., 0].astype(int)) > 60
        assert blue.sum() > 100
        # The arm's pose shows: a different configuration changes the frame.
        sim.reset(np.zeros(6))
        assert np.abs(sim.render(160, 120).astype(int) - frame).sum() > 1000
    finally:
        sim.close()


def test_bad_input_raises(bullet, kinematic):
    with pytest.raises(ValueError, match=r"expected shape \(6,\)"):
        bullet.reset(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        kinematic.set_joint_velocities([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="expected one of"):
        make_sim("gazebo")
    with pytest.raises(ValueError, match="substeps"):
        KinematicSim(substeps=0)


@pytest.mark.parametrize("backend", SIMS)
@pytest.mark.parametrize("model", ["ur3", "ur10e"])
def test_state_copy_continues_bit_identically(backend, model):
    kwargs = {"spec": ROBOTS[model], "time_step": 0.005, "substeps": 8}
    original, copy = make_sim(backend, **kwargs), make_sim(backend, **kwargs)
    try:
        original.reset(Q0)
        original.set_joint_velocities(QD)
        for _ in range(10):
            original.step()
        state = pickle.loads(pickle.dumps(original.get_state()))  # the envs pickle it
        assert sorted(state) == ["q", "qd", "qd_command"]
        np.testing.assert_array_equal(state["qd_command"], QD)
        copy.set_state(state)
        for k in range(60):
            command = QD * math.sin(0.2 * k)
            for sim in (original, copy):
                sim.set_joint_velocities(command)
                sim.step()
            q_a, qd_a = original.joint_state()
            q_b, qd_b = copy.joint_state()
            np.testing.assert_array_equal(q_a, q_b)
            np.testing.assert_array_equal(qd_a, qd_b)
    finally:
        original.close()
        copy.close()


def test_state_copy_checks_its_input(kinematic):
    with pytest.raises(ValueError, match="missing"):
        kinematic.set_state({"q": np.zeros(6)})
    with pytest.raises(ValueError, match="expected shape"):
        kinematic.set_state({"q": np.zeros(5), "qd": np.zeros(6), "qd_command": np.zeros(6)})


def test_every_subpackage_is_in_the_wheel_list():
    tomllib = pytest.importorskip("tomllib")
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "ur3_gym").rglob("__init__.py")}
    assert found <= listed, f"add {sorted(found - listed)} to [tool.setuptools] packages in pyproject.toml"


@pytest.mark.slow
def test_wheel_carries_the_urdf(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(REPO)],
        check=True,
        capture_output=True,
    )
    wheel = next(dist.glob("ur3_gym-*.whl"))
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        check=True,
        capture_output=True,
    )
    script = (
        "import ur3_gym, ur3_gym.sim.bullet as s, ur3_gym.kinematics as k, ur3_gym.robots as r, pathlib, sys; "
        "assert pathlib.Path(ur3_gym.__file__).is_relative_to(pathlib.Path(sys.argv[1])), ur3_gym.__file__; "
        "assert pathlib.Path(k.__file__).is_relative_to(pathlib.Path(sys.argv[1])), k.__file__; "
        "sims = [s.BulletSim(spec) for spec in r.ROBOTS.values()]; [sim.reset([0]*6) for sim in sims]; "
        "print(ur3_gym.UR3_URDF); [sim.close() for sim in sims]; "
        "sim = s.BulletSim(urdf_path=ur3_gym.UR3_URDF); sim.reset([0]*6); sim.close()"
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run(
        [sys.executable, "-c", script, str(target)], cwd=elsewhere, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert str(target) in out.stdout


# ------------------------------------------------------------------ backends as plugins: one registry, capabilities


def _backend_name_comparisons(path: pathlib.Path) -> list[str]:
    """Comparisons of a value with a backend's name in ``path`` (``sim == "pybullet"``, ``sim in ("kinematic",)``)."""
    import ast

    from ur3_gym.sim import BACKENDS

    def names_in(node) -> bool:
        if isinstance(node, ast.Constant):
            return node.value in BACKENDS
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            return any(names_in(e) for e in node.elts)
        return False

    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Compare) and any(names_in(n) for n in (node.left, *node.comparators)):
            found.append(f"{path}:{node.lineno}")
    return found


def test_no_code_outside_the_sim_package_compares_a_backend_name(tmp_path):
    # Code asks a backend's capabilities (ur3_gym.sim.backend(name).batched, ...), never its name, so that a new
    # backend is one module and one registry entry.
    files = [p for folder in ("ur3_gym", "baselines", "benchmarks") for p in sorted((REPO / folder).rglob("*.py"))]
    files = [p for p in files if not p.is_relative_to(REPO / "ur3_gym" / "sim")]
    assert len(files) > 60
    found = [hit for p in files for hit in _backend_name_comparisons(p)]
    assert found == [], f"backend names compared outside ur3_gym.sim: {found}"
    # The scan sees such a comparison where one is.
    probe = tmp_path / "probe.py"
    probe.write_text('if sim == "kinematic" or sim in ("pybullet",):\n    pass\n')
    assert len(_backend_name_comparisons(probe)) == 2


def test_the_registry_states_each_backends_capabilities():
    from ur3_gym.sim import BACKENDS, BATCHED_BACKEND, DEFAULT_BACKEND, SIMS, Simulator, backend

    assert SIMS == tuple(BACKENDS) and DEFAULT_BACKEND in BACKENDS and backend(BATCHED_BACKEND).batched
    for name, entry in BACKENDS.items():
        assert entry.name == name and issubclass(entry.simulator_class(), Simulator)
        assert entry.vector_mode in ("native", "subproc") and (entry.vector_mode == "native") == entry.batched
        # A batched backend's core moves its envs through the array motion; another's through its simulator.
        assert (entry.motion is not None) == entry.batched
    # The capabilities say what the two backends are: exact kinematics, batched; PyBullet's dynamics, per process.
    assert backend("kinematic").batched and not backend("kinematic").dynamics
    assert backend("pybullet").dynamics and backend("pybullet").payload_and_friction
    with pytest.raises(ValueError, match=r"sim: expected one of \['pybullet', 'kinematic', 'mujoco'\], got 'mujoko'"):
        backend("mujoko")


def test_the_kinematic_array_motion_moves_each_env_as_its_simulator_does():
    """The batched motion of N envs equals N kinematic simulators stepped one by one: exact integration."""
    from ur3_gym.sim import backend

    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-2, 2, (4, 6)), rng.uniform(-1, 1, (4, 6))
    motion = backend("kinematic").array_motion()
    q_next, qd_next = motion.drive(q, qd, 0.04)
    for i in range(4):
        sim = KinematicSim(time_step=0.01, substeps=4)
        sim.reset(q[i])
        sim.set_joint_velocities(qd[i])
        sim.step()
        np.testing.assert_allclose(sim.joint_state()[0], q_next[i], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(qd_next[i], qd[i])
    with pytest.raises(ValueError, match="sim='pybullet' is not batched"):
        backend("pybullet").array_motion()
