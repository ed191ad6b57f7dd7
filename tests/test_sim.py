"""The simulated UR3 is the kinematic model: geometry, limits, velocity control, isolation, rendering, packaging."""

import math
import os
import pathlib
import subprocess
import sys

import numpy as np
import pybullet
import pytest

from ur3_gym import kinematics as kin
from ur3_gym.robots import DH_BASE_IN_BASE_LINK
from ur3_gym.sim import UR3_URDF, BulletSim, KinematicSim, make_sim
from ur3_gym.urdf import build_urdf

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


def test_packaged_urdf_is_generated_from_the_model():
    assert pathlib.Path(UR3_URDF).read_text() == build_urdf()


def test_pybullet_flange_equals_fk(bullet):
    rng = np.random.default_rng(0)
    rz_pi = np.diag([-1.0, -1.0, 1.0, 1.0])
    np.testing.assert_array_equal(DH_BASE_IN_BASE_LINK, rz_pi)  # the documented base transform (ROS's)
    worst_p = worst_r = 0.0
    for q in rng.uniform(-math.pi, math.pi, (200, 6)):
        bullet.reset(q)
        T_world = bullet.world.link_pose("tool0")
        T_expected = rz_pi @ kin.fk(q)
        worst_p = max(worst_p, np.linalg.norm(T_world[:3, 3] - T_expected[:3, 3]))
        worst_r = max(worst_r, kin.orientation_error_angle(T_world[:3, :3], T_expected[:3, :3]))
    assert worst_p <= 1e-6
    assert worst_r <= 1e-6


def test_loaded_body_carries_published_limits(bullet):
    # UR_FACTS.md: +-360 deg, elbow +-180 deg; 180, 180, 180, 360, 360, 360 deg/s; 56, 56, 28, 12, 12, 12 Nm.
    info = bullet.world.joint_info
    assert [j["name"] for j in info] == [
        "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"
    ]  # fmt: skip
    np.testing.assert_allclose([j["lower"] for j in info], np.array([-360, -360, -180, -360, -360, -360]) * DEG)
    np.testing.assert_allclose([j["upper"] for j in info], np.array([360, 360, 180, 360, 360, 360]) * DEG)
    np.testing.assert_allclose([j["velocity"] for j in info], np.array([180, 180, 180, 360, 360, 360]) * DEG)
    np.testing.assert_allclose([j["effort"] for j in info], [56, 56, 28, 12, 12, 12])
    client, robot = bullet.world.client, bullet.world.bodies["robot"]
    masses = [client.getDynamicsInfo(robot, j)[0] for j in bullet.world.joint_ids]
    np.testing.assert_allclose(masses, [2.0, 3.42, 1.26, 0.8, 0.8, 0.35])


Q0 = np.array([0.3, -1.2, 1.0, -1.4, -1.5, 0.2])
QD = np.array([0.5, -0.4, 0.6, -0.8, 0.9, 1.0])


def _hold_velocity(sim, seconds=1.0):
    sim.reset(Q0)
    sim.set_joint_velocities(QD)
    for _ in range(round(seconds / sim.dt)):
        sim.step()
    return sim.joint_state()[0] - Q0


def test_pybullet_velocity_command_moves_joints_by_commanded_angle(bullet):
    moved = _hold_velocity(bullet)
    np.testing.assert_allclose(moved, QD * 1.0, rtol=0.01)


def test_kinematic_velocity_command_is_exact(kinematic):
    moved = _hold_velocity(kinematic)
    np.testing.assert_allclose(moved, QD * 1.0, rtol=0, atol=1e-13)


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
    print(f"RSS growth over cycles 100..499: {growth_mib:.2f} MiB")
    assert growth_mib < 16


def test_closed_simulator_raises_clearly(bullet):
    bullet.close()
    with pytest.raises(RuntimeError, match="closed"):
        bullet.joint_state()


@pytest.mark.parametrize("backend", ["pybullet", "kinematic"])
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
        make_sim("mujoco")
    with pytest.raises(ValueError, match="substeps"):
        KinematicSim(substeps=0)


def test_self_contact_query(bullet):
    bullet.reset(Q0)
    assert bullet.self_contacts() == []
    # Elbow folded back (q3 = 175 deg) and the arm pointing down: the forearm meets the shoulder or base.
    folded = np.array([0.0, -math.pi / 2, 175 * DEG, 0.0, 0.0, 0.0])
    bullet.reset(folded)
    assert bullet.self_contacts() != []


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
        "import ur3_gym, ur3_gym.sim as s, pathlib, sys; "
        "assert pathlib.Path(ur3_gym.__file__).is_relative_to(pathlib.Path(sys.argv[1])), ur3_gym.__file__; "
        "sim = s.BulletSim(urdf_path=ur3_gym.UR3_URDF); sim.reset([0]*6); print(ur3_gym.UR3_URDF); sim.close()"
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run(
        [sys.executable, "-c", script, str(target)], cwd=elsewhere, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert str(target) in out.stdout
