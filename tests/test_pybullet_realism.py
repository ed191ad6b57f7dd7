"""The PyBullet side of the realism terms: the true DH table as PyBullet's geometry, payload, friction, damping.

Each test holds PyBullet to a computation of its own: the true table's forward kinematics
(``ur3_gym.kinematics``), the payload's gravity torque about each joint axis from those frames, Newton's law
for one joint turned by a saturated motor against friction or damping, and, in the envs, the kinematic
backend under the same calibration error.
"""

import copy
import dataclasses
import glob
import math
import os
import tempfile
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ur3_gym  # noqa: F401 (registers the env ids)
from ur3_gym import kinematics as kin
from ur3_gym.controllers import AnalyticIK
from ur3_gym.realism import Realism, perturbed_table
from ur3_gym.robots import DH_BASE_IN_BASE_LINK, ROBOTS, UR3_SPEC
from ur3_gym.robots.urdf import build_urdf
from ur3_gym.sim.bullet import BulletSim

G = 9.81  # BulletWorld's gravity [m/s^2]
HOME = UR3_SPEC.home_q_array  # shoulder lifted, elbow up, tool pointing down (wrist 3's axis vertical)
# Poses above the floor and clear of self-contact (checked in the tests that use them).
POSES = np.array([
    HOME,
    [0.3, -1.2, 1.0, -1.4, -1.5, 0.2],
    [0.4, -1.1, 1.3, -0.9, 1.2, 0.5],
    [-1.0, -0.8, 0.6, -2.0, 0.7, 1.0],
])
QD = np.array([0.5, -0.4, 0.6, -0.8, 0.9, 1.0])  # within every motor's effort in POSES[1] (tests/test_robots.py)
# A calibration error far above the typical preset's (0.5 mm, 0.5 mm, 1 mrad, 1 mrad), so that an arm left at its
# nominal geometry misses the true FK by millimetres, not by the 1e-7 m tolerance.
BIG_ERROR_STD = np.array([5e-3, 5e-3, 2e-2, 2e-2])


def _random_table(spec, rng, std=BIG_ERROR_STD):
    return perturbed_table(spec.dh, rng.standard_normal((6, 4)) * std)


def _tool0_in_dh_base(sim) -> np.ndarray:
    """PyBullet's flange pose (tool0 is in base_link; the DH base is Rz(pi) of it, its own inverse)."""
    return DH_BASE_IN_BASE_LINK @ sim.world.link_pose("tool0")


# --------------------------------------------------------------------------------------------------
# The true DH table
# --------------------------------------------------------------------------------------------------


def test_build_urdf_generalises_without_changing_the_packaged_files():
    for spec in ROBOTS.values():
        packaged = open(spec.urdf_path).read()
        assert build_urdf(spec) == packaged
        assert build_urdf(spec, spec.dh) == packaged
        # Same columns, another name (perturbed by zero): the same arm, the same file.
        assert build_urdf(spec, perturbed_table(spec.dh, np.zeros((6, 4)))) == packaged
    text = build_urdf(UR3_SPEC, _random_table(UR3_SPEC, np.random.default_rng(0)))
    assert text != build_urdf(UR3_SPEC) and "the DH table a=(" in text
    with pytest.raises(ValueError, match="payload_mass"):
        build_urdf(UR3_SPEC, payload_mass=-1.0)
    with pytest.raises(ValueError, match="payload_com"):
        build_urdf(UR3_SPEC, payload_mass=1.0, payload_com=(0.0, 0.1))


@pytest.mark.parametrize("model", ["ur3", "ur5e", "ur10e"])
def test_true_table_is_pybullets_geometry(model):
    spec = ROBOTS[model]
    rng = np.random.default_rng(1)
    sim, packaged = BulletSim(spec), BulletSim(spec)
    try:
        bodies = sim.world.body_count()
        # Two tables in a row in the same world: a reload that served the first again (PyBullet caches URDF
        # files by name) would miss the second's FK by millimetres.
        for _ in range(2):
            dh = _random_table(spec, rng)
            assert any(abs(o) > 1e-3 for o in dh.offset) and not np.allclose(dh.alpha, spec.dh.alpha, atol=1e-3)
            sim.set_true_table(dh)
            assert sim.true_dh == dh and sim.world.body_count() == bodies  # the old arm is gone
            for q in rng.uniform(-math.pi, math.pi, (5, 6)):
                sim.reset(q)
                T = _tool0_in_dh_base(sim)
                expected = kin.fk(q, dh)
                np.testing.assert_allclose(T[:3, 3], expected[:3, 3], rtol=0, atol=1e-7)
                assert kin.orientation_error_angle(T[:3, :3], expected[:3, :3]) < 1e-6
                assert np.linalg.norm(T[:3, 3] - kin.fk(q, spec.dh)[:3, 3]) > 1e-4  # the table is felt
        # Back to the nominal table: the packaged URDF's arm again.
        sim.set_true_table(spec.dh)
        for q in rng.uniform(-math.pi, math.pi, (3, 6)):
            sim.reset(q)
            packaged.reset(q)
            np.testing.assert_allclose(sim.world.link_pose("tool0"), packaged.world.link_pose("tool0"), atol=1e-12)
    finally:
        sim.close()
        packaged.close()


def test_true_table_carries_the_links_inertials_on_its_frames():
    # Centre of mass and inertia tensor of every link, from the spec's figures on the true table's DH frames,
    # against what PyBullet loaded: the inertials turn with the offsets and twists.
    dh = _random_table(UR3_SPEC, np.random.default_rng(2))
    sim = BulletSim()
    try:
        sim.set_true_table(dh)
        c, robot = sim.world.client, sim.world.bodies["robot"]
        q = POSES[2]
        sim.reset(q)
        frames = DH_BASE_IN_BASE_LINK @ kin.frames(q, dh)  # in base_link, PyBullet's world
        for i, j in enumerate(sim.world.joint_ids):
            state = c.getLinkState(robot, j, computeForwardKinematics=True)
            np.testing.assert_allclose(state[0], (frames[i + 1] @ [*UR3_SPEC.coms[i], 1.0])[:3], atol=1e-7)
            R = frames[i + 1][:3, :3]
            expected = R @ np.asarray(UR3_SPEC.inertias[i]) @ R.T
            R_com = np.reshape(c.getMatrixFromQuaternion(state[1]), (3, 3))
            loaded = R_com @ np.diag(c.getDynamicsInfo(robot, j)[2]) @ R_com.T
            # The URDF's 6 significant digits and PyBullet's diagonalisation.
            np.testing.assert_allclose(loaded, expected, rtol=0, atol=1e-5 * np.abs(expected).max())
    finally:
        sim.close()


def test_reload_keeps_the_joints_the_motors_and_the_markers():
    sim = BulletSim()
    try:
        sim.show_reference(path=np.array([[0.3, 0.0, 0.2], [0.3, 0.1, 0.2]]), target=np.array([0.3, 0.0, 0.2]))
        bodies = sim.world.body_count()
        sim.reset(POSES[1])
        sim.set_joint_velocities(QD)
        sim.step()
        q, qd = sim.joint_state()
        sim.set_true_table(_random_table(UR3_SPEC, np.random.default_rng(3)))
        np.testing.assert_allclose(sim.joint_state()[0], q, atol=1e-12)
        np.testing.assert_allclose(sim.joint_state()[1], qd, atol=1e-12)
        assert sim.world.body_count() == bodies  # floor, arm, path, target
        assert {"floor", "robot", "path", "target"} <= set(sim.world.bodies)
        sim.step()  # the new arm's motors carry the command: one more period at QD
        np.testing.assert_allclose(sim.joint_state()[0] - q, QD * sim.dt, rtol=0.02)
        assert sim.self_contacts() == []  # the collision set-up came back (floor filtered, no false contact)
        # The temporary URDF is removed once read.
        assert not glob.glob(os.path.join(tempfile.gettempdir(), f"ur3_gym-{os.getpid()}-*.urdf"))
    finally:
        sim.close()


def test_reload_time_per_reset():
    sim = BulletSim()
    rng = np.random.default_rng(4)
    try:
        times = []
        for _ in range(20):
            dh = _random_table(UR3_SPEC, rng, std=np.array([0.5e-3, 0.5e-3, 1e-3, 1e-3]))  # the typical draw
            start = time.process_time()
            sim.set_true_table(dh)
            times.append(time.process_time() - start)
        median = float(np.median(times))
        print(f"reload: median {median * 1e3:.2f} ms CPU, min {min(times) * 1e3:.2f} ms")
        # A reset's budget: an episode of the line task is 400 PyBullet steps of ~0.3 ms, ~120 ms.
        assert median < 0.05
    finally:
        sim.close()


def test_custom_urdf_refuses_what_needs_a_generated_one(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(build_urdf(UR3_SPEC))
    sim = BulletSim(urdf_path=str(path))
    try:
        sim.set_true_table(UR3_SPEC.dh)  # its own table: nothing to do
        with pytest.raises(ValueError, match="custom URDF"):
            sim.set_true_table(_random_table(UR3_SPEC, np.random.default_rng(5)))
    finally:
        sim.close()
    with pytest.raises(ValueError, match="payload"):
        BulletSim(urdf_path=str(path), realism=Realism(payload_mass=1.0))


# --------------------------------------------------------------------------------------------------
# Payload, friction, damping
# --------------------------------------------------------------------------------------------------


def _held_torques(sim, q):
    """The motors' torques holding the arm still at ``q`` after one control period, and where it is then."""
    sim.reset(q)
    sim.set_joint_velocities(np.zeros(6))
    sim.step()
    return sim.motor_torques(), sim.joint_state()[0]


def test_payload_adds_its_gravity_torque_about_each_joint():
    mass, com = 0.8, np.array([0.03, -0.02, 0.06])
    bare, loaded = BulletSim(), BulletSim(realism=Realism(payload_mass=mass, payload_com=tuple(com)))
    try:
        for q in POSES:
            tau_bare, _ = _held_torques(bare, q)
            tau, q_now = _held_torques(loaded, q)
            assert loaded.self_contacts() == []
            frames = kin.frames(q_now, UR3_SPEC.dh)
            r = (frames[6] @ [*com, 1.0])[:3]  # the payload's centre of mass, DH base (gravity along its -z too)
            # The motor holds the payload's weight: tau_j = z_{j-1} . ((r - p_{j-1}) x (m g e_z)).
            expected = [frames[j][:3, 2] @ np.cross(r - frames[j][:3, 3], [0.0, 0.0, mass * G]) for j in range(6)]
            assert np.abs(expected).max() > 1.0  # a load that a wrong frame or sign would get wrong by far
            np.testing.assert_allclose(tau - tau_bare, expected, rtol=0, atol=5e-3)
    finally:
        bare.close()
        loaded.close()


def _moving_torques(realism):
    sim = BulletSim(realism=realism)
    try:
        sim.reset(POSES[1])
        sim.set_joint_velocities(QD)
        sim.step(2)
        rows = []
        for _ in range(3):  # three substeps at the commanded speeds
            sim.step(1)
            rows.append((sim.motor_torques(), sim.joint_state()[1]))
        return rows
    finally:
        sim.close()


@pytest.mark.parametrize("term", ["friction", "damping"])
def test_motors_overcome_friction_and_damping_at_the_commanded_speed(term):
    value = {"friction": 0.7, "damping": 0.9}[term]
    bare = _moving_torques(None)
    rows = _moving_torques(Realism(**{f"joint_{term}": value}))
    for (tau, qd), (tau_bare, _) in zip(rows, bare, strict=True):
        np.testing.assert_allclose(qd, QD, rtol=0.01)  # the motors still deliver the commanded speeds
        load = value * np.sign(QD) if term == "friction" else value * qd
        np.testing.assert_allclose(tau - tau_bare, load, rtol=0, atol=2e-3 * value)


def test_friction_does_nothing_to_a_joint_held_still():
    bare = BulletSim()
    rough = BulletSim(realism=Realism(joint_friction=2.0))
    try:
        for q in POSES[1:3]:
            tau_bare, q_bare = _held_torques(bare, q)
            tau, q_rough = _held_torques(rough, q)
            np.testing.assert_allclose(tau, tau_bare, atol=1e-9)
            np.testing.assert_allclose(q_rough, q_bare, atol=1e-12)
    finally:
        bare.close()
        rough.close()


def _weak_wrist_spec(effort: float):
    """The UR3 with a weak wrist-3 motor, so that it saturates; its URDF stays the UR3's (spec.urdf_name)."""
    return dataclasses.replace(UR3_SPEC, effort=(*UR3_SPEC.effort[:5], effort))


@pytest.mark.parametrize("term", ["none", "friction", "damping"])
def test_saturated_wrist_obeys_newton(term):
    # Wrist 3 with its axis vertical (home pose: no gravity torque), a payload off its axis for inertia, and a
    # 0.5 Nm motor commanded beyond what it reaches in the time: the motor gives its whole effort E, the
    # other motors hold their joints, so I dv/dt = E - friction, or E - damping * v (PyBullet's damping uses
    # the speed at the start of each step: v_{k+1} = v_k + h (E - c v_k) / I).
    effort, mass, com = 0.5, 1.0, (0.1, 0.05, 0.02)
    value = {"none": 0.0, "friction": 0.2, "damping": 0.3}[term]
    realism = Realism(payload_mass=mass, payload_com=com, **({f"joint_{term}": value} if value else {}))
    sim = BulletSim(_weak_wrist_spec(effort), realism=realism)
    try:
        inertia = UR3_SPEC.inertias[5][2][2] + mass * (com[0] ** 2 + com[1] ** 2)  # about the wrist-3 axis
        sim.reset(HOME)
        command = np.zeros(6)
        command[5] = UR3_SPEC.qd_max[5]
        sim.set_joint_velocities(command)
        h, v, speeds, expected = sim.time_step, 0.0, [], []
        for _ in range(30):
            sim.step(1)
            v += h * (effort - (value if term == "friction" else value * v if term == "damping" else 0.0)) / inertia
            speeds.append(sim.joint_state()[1][5])
            expected.append(v)
        assert abs(sim.motor_torques()[5] - effort) < 1e-6  # saturated throughout
        assert expected[-1] < command[5]
        np.testing.assert_allclose(speeds, expected, rtol=0.01)
        np.testing.assert_allclose(sim.joint_state()[1][:5], 0.0, atol=1e-3)  # the others held still
    finally:
        sim.close()


def test_saturated_damping_settles_at_effort_over_damping():
    # The shoulder pan (56 Nm) commanded at its 3.14 rad/s limit against 40 Nm s/rad: it settles at 56 / 40.
    damping = 40.0
    sim = BulletSim(realism=Realism(joint_damping=damping))
    try:
        sim.reset(POSES[1])
        command = np.zeros(6)
        command[0] = UR3_SPEC.qd_max[0]
        sim.set_joint_velocities(command)
        for _ in range(25):
            sim.step()
        assert sim.joint_state()[1][0] == pytest.approx(UR3_SPEC.effort[0] / damping, rel=0.01)
    finally:
        sim.close()


def test_friction_that_no_motor_can_overcome_is_refused():
    with pytest.raises(ValueError, match="joint_friction"):
        BulletSim(realism=Realism(joint_friction=12.0))  # the UR3's wrists give 12 Nm
    BulletSim(realism=Realism(joint_friction=11.9)).close()


# --------------------------------------------------------------------------------------------------
# The envs
# --------------------------------------------------------------------------------------------------


def test_typical_preset_runs_in_pybullet_and_passes_the_checker():
    env = gym.make("UR3LineTracking-v0", sim="pybullet", realism="typical", duration=1.0)
    try:
        check_env(env.unwrapped)
        inner = env.unwrapped
        tables = []
        for seed in (0, 1):
            env.reset(seed=seed)
            for _ in range(3):
                _, _, _, _, info = env.step(env.action_space.sample())
            dh = inner.core.true_dh[0]
            tables.append(dh)
            # Each episode's calibration draw is PyBullet's geometry.
            np.testing.assert_allclose(_tool0_in_dh_base(inner.sim), kin.fk(info["q"], dh), atol=1e-7)
        assert tables[0] != tables[1]
    finally:
        env.close()


def _ik_episode(sim: str, error: np.ndarray, steps: int = 40):
    # The task's own duration: a shorter one speeds the line up beyond the joints' limits.
    env = gym.make("UR3LineTracking-v0", sim=sim, realism={"dh_error": error})
    try:
        controller = AnalyticIK(UR3_SPEC, env.unwrapped.dt)  # the nominal model, as every controller
        obs, _ = env.reset(seed=7)
        rows = []
        for _ in range(steps):
            obs, _, _, _, info = env.step(controller.predict(obs)[0])
            rows.append(info)
        true_dh = env.unwrapped.core.true_dh[0]
        geometry = _tool0_in_dh_base(env.unwrapped.sim) if sim == "pybullet" else None
        return rows, true_dh, geometry
    finally:
        env.close()


def test_fixed_dh_error_pybullet_tracks_as_the_kinematic_backend():
    error = np.zeros((6, 4))
    error[:, 0], error[:, 1], error[:, 2], error[:, 3] = 1e-3, -0.5e-3, 2e-3, -1e-3
    error[::2] *= -1
    kinematic, dh_k, _ = _ik_episode("kinematic", error)
    bullet, dh_b, T_bullet = _ik_episode("pybullet", error)
    nominal = UR3_SPEC.dh
    assert dh_k == dh_b == perturbed_table(nominal, error)
    # Kinematic backend: exact, the true FK of the joints against the desired pose.
    for info in kinematic:
        p_true = kin.fk(info["q"], dh_k)[:3, 3]
        assert info["position_error"] == pytest.approx(np.linalg.norm(p_true - info["desired_pose"][:3, 3]), abs=1e-12)
    errors_k = np.array([info["position_error"] for info in kinematic])
    errors_b = np.array([info["position_error"] for info in bullet])
    # The nominal IK misses by the calibration error (millimetres), not by the ideal 3e-8 mm...
    assert errors_k[1:].min() > 5e-4
    # ... and PyBullet, whose geometry is the true table, misses by as much: only its motors' dynamics differ.
    np.testing.assert_allclose(T_bullet, kin.fk(bullet[-1]["q"], dh_b), atol=1e-7)
    print(f"position error, kinematic {errors_k.mean() * 1e3:.3f} mm, PyBullet {errors_b.mean() * 1e3:.3f} mm, "
          f"worst difference {np.abs(errors_b - errors_k).max() * 1e3:.3f} mm")
    np.testing.assert_allclose(errors_b, errors_k, rtol=0, atol=3e-3)


def test_copy_of_a_pybullet_env_keeps_the_true_geometry():
    error = np.full((6, 4), 2e-3)
    env = gym.make("UR3LineTracking-v0", sim="pybullet", realism={"dh_error": error}, duration=1.0)
    try:
        env.reset(seed=0)
        env.step(np.zeros(6, dtype=np.float32))
        twin = copy.deepcopy(env.unwrapped)
        try:
            dh = env.unwrapped.core.true_dh[0]
            np.testing.assert_allclose(_tool0_in_dh_base(twin.sim), kin.fk(twin.core.q[0], dh), atol=1e-7)
        finally:
            twin.close()
    finally:
        env.close()


def test_pybullet_only_terms_in_the_envs():
    terms = {"payload_mass": 0.5, "payload_com": (0.0, 0.0, 0.05), "joint_friction": 0.5, "joint_damping": 0.1}
    env = gym.make("UR3LineTracking-v0", sim="pybullet", realism=terms, duration=1.0)
    try:
        env.reset(seed=0)
        for _ in range(3):
            _, reward, _, _, info = env.step(np.zeros(6, dtype=np.float32))
        assert np.isfinite(reward) and info["position_error"] < 0.05
        assert env.unwrapped.sim.world.joint_friction == 0.5 and env.unwrapped.sim.payload_mass == 0.5
    finally:
        env.close()
    with pytest.raises(ValueError, match="payload_mass"):
        gym.make("UR3LineTracking-v0", sim="kinematic", realism={"payload_mass": 0.5})
    with pytest.raises(ValueError, match="joint_friction"):
        gym.make("UR3LineTracking-v0", sim="pybullet", realism={"joint_friction": 20.0})
