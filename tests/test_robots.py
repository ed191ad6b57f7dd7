"""Every UR model: its published figures, the simulated arm against the kinematics, tracking, collisions, cycles.

The published figures (UR_FACTS.md) and the ROS description's joint origins are written here independently of
``ur3_gym.robots``, so a transcription or frame-conversion slip there fails here.
"""

import math

import numpy as np
import pybullet
import pytest
from conftest import DEG, FOLDED, MODELS, PUBLISHED_EFFORT, PUBLISHED_MASS_SUM, PUBLISHED_SPEED_DEG, Q0, QD

from ur3_gym import kinematics as kin
from ur3_gym.robots import ROBOTS, UR3_SPEC, RobotSpec, get_robot
from ur3_gym.robots.specs import _ROS_INERTIALS
from ur3_gym.sim.bullet import BulletSim
from ur3_gym.sim.kinematic import KinematicSim

# The ROS description's UR3 centres of mass, in its link frames (section 6): the CB3 table the spec uses gives
# them in the DH frames instead, so the two must agree once converted.
ROS_UR3_COMS = [(0.0, 0.0, -0.02), (-0.11365, 0.0, 0.1157), (-0.16325, 0.0, 0.0238), (0.0, -0.01, 0.0),
                (0.0, 0.01, 0.0), (0.0, 0.0, -0.02)]  # fmt: skip

@pytest.fixture(params=MODELS)
def spec(request):
    return ROBOTS[request.param]


@pytest.fixture
def bullet(spec):
    sim = BulletSim(spec)
    yield sim
    sim.close()


# --------------------------------------------------------------------------------------------------
# The descriptions
# --------------------------------------------------------------------------------------------------


def test_every_model_is_described():
    assert sorted(ROBOTS) == sorted(MODELS)
    assert get_robot("UR10e") is ROBOTS["ur10e"]
    with pytest.raises(ValueError, match="expected one of"):
        get_robot("ur7")
    assert len({spec.urdf_name for spec in ROBOTS.values()}) == len(ROBOTS)


def test_published_figures(spec):
    key = spec.name.lower()
    assert spec.dh is kin.PRESETS[key]
    assert spec.base_mass + sum(spec.masses) == pytest.approx(PUBLISHED_MASS_SUM[key], abs=1e-9)
    np.testing.assert_allclose(spec.qd_max, np.array(PUBLISHED_SPEED_DEG[key]) * DEG, rtol=1e-12)
    np.testing.assert_allclose(spec.effort, PUBLISHED_EFFORT[key], rtol=0)  # tolerance: stored data, no arithmetic
    # +-360 deg, elbow +-180 deg; wrist 3 (unlimited on the UR3 and UR3e) kept at +-360 deg.
    np.testing.assert_allclose(spec.q_max, np.array([360, 360, 180, 360, 360, 360]) * DEG, rtol=1e-12)
    np.testing.assert_allclose(spec.q_min, -np.array(spec.q_max), rtol=0)  # tolerance: a negation is exact


def test_ur3_figures_are_unchanged():
    # The stored v0 episodes were recorded with these (UR3 CB3 table, centres of mass in the DH frames).
    assert UR3_SPEC.masses == (2.0, 3.42, 1.26, 0.8, 0.8, 0.35) and UR3_SPEC.base_mass == 2.0
    assert UR3_SPEC.coms == ((0.0, -0.02, 0.0), (0.13, 0.0, 0.1157), (0.05, 0.0, 0.0238), (0.0, 0.0, 0.01),
                             (0.0, 0.0, 0.01), (0.0, 0.0, -0.02))  # fmt: skip
    assert UR3_SPEC.workspace.radius == (0.2, 0.4) and UR3_SPEC.workspace.height == (0.1, 0.4)


def test_ur3_cb3_centres_of_mass_agree_with_the_ros_description():
    dh = UR3_SPEC.dh
    for i, (com_dh, com_ros) in enumerate(zip(UR3_SPEC.coms, ROS_UR3_COMS, strict=True)):
        # DH frame i = ROS link i @ Tx(a_i) @ Rx(alpha_i)
        ca, sa = math.cos(dh.alpha[i]), math.sin(dh.alpha[i])
        rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
        np.testing.assert_allclose(rx @ com_dh + [dh.a[i], 0, 0], com_ros, atol=1e-12)


def _tf(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)):
    """URDF origin: translation, then Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = rz @ ry @ rx
    T[:3, 3] = xyz
    return T


def _ros_link_frames(dh, q):
    """World frames of the ROS description's links, from its joint origins (UR_FACTS.md section 4)."""
    d1, a2, a3, d4, d5, d6 = dh.d[0], dh.a[1], dh.a[2], dh.d[3], dh.d[4], dh.d[5]
    origins = [
        ((0, 0, d1), (0, 0, 0)),
        ((0, 0, 0), (math.pi / 2, 0, 0)),
        ((a2, 0, 0), (0, 0, 0)),
        ((a3, 0, d4), (0, 0, 0)),
        ((0, -d5, 0), (math.pi / 2, 0, 0)),
        ((0, d6, 0), (math.pi / 2, math.pi, math.pi)),
    ]
    W = _tf(rpy=(0, 0, math.pi))  # base_link_inertia: Rz(pi) of base_link
    frames = []
    for (xyz, rpy), qi in zip(origins, q, strict=True):
        W = W @ _tf(xyz, rpy) @ _tf(rpy=(0, 0, qi))
        frames.append(W)
    return frames


@pytest.mark.parametrize("model", sorted(_ROS_INERTIALS))
def test_inertials_in_pybullet_are_the_ros_descriptions(model):
    # The ROS description's inertials placed on its own link frames, against what PyBullet loaded from our URDF.
    spec = ROBOTS[model]
    sim = BulletSim(spec)
    try:
        c, robot = sim.world.client, sim.world.bodies["robot"]
        for q in np.random.default_rng(1).uniform(-3, 3, (3, 6)):
            sim.reset(q)
            for i, (W, (com, rpy, t)) in enumerate(
                zip(_ros_link_frames(spec.dh, q), _ROS_INERTIALS[model], strict=True)
            ):
                state = c.getLinkState(robot, sim.world.joint_ids[i], computeForwardKinematics=True)
                np.testing.assert_allclose(state[0], (W @ [*com, 1.0])[:3], atol=1e-12)  # centre of mass
                R = W[:3, :3] @ _tf(rpy=rpy)[:3, :3]
                tensor = np.array([[t[0], t[1], t[2]], [t[1], t[3], t[4]], [t[2], t[4], t[5]]])
                R_com = np.reshape(c.getMatrixFromQuaternion(state[1]), (3, 3))
                loaded = R_com @ np.diag(c.getDynamicsInfo(robot, sim.world.joint_ids[i])[2]) @ R_com.T
                # 1e-5 relative: the URDF's 6 significant digits and PyBullet's diagonalisation.
                np.testing.assert_allclose(loaded, R @ tensor @ R.T, rtol=0, atol=1e-5 * np.abs(tensor).max())
            masses = [c.getDynamicsInfo(robot, j)[0] for j in sim.world.joint_ids]
            np.testing.assert_allclose(masses, spec.masses, rtol=1e-6)
    finally:
        sim.close()


def test_ur3_inertias_are_solid_cylinders():
    # Kept from v0: solid cylinders of mass m, housing radius r, length L = max(|a|, |d|, 2r) along the longer
    # DH offset; in the ROS link axes: z for the shoulder and the wrists, x for the upper arm and forearm.
    dh = UR3_SPEC.dh
    for i, axis in enumerate([2, 0, 0, 2, 2, 2]):
        m, r = UR3_SPEC.masses[i], UR3_SPEC.link_radii[i]
        length = max(abs(dh.a[i]), abs(dh.d[i]), 2 * r)
        expected = np.full(3, m * (3 * r * r + length * length) / 12)
        expected[axis] = m * r * r / 2
        ca, sa = math.cos(dh.alpha[i]), math.sin(dh.alpha[i])
        rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
        np.testing.assert_allclose(rx @ np.array(UR3_SPEC.inertias[i]) @ rx.T, np.diag(expected), atol=1e-12)


def test_non_physical_inertia_is_refused():
    inertias = list(UR3_SPEC.inertias)
    inertias[2] = ((1.0, 0, 0), (0, 1.0, 0), (0, 0, 3.0))  # I_x + I_y < I_z
    fields = {f: getattr(UR3_SPEC, f) for f in UR3_SPEC.__dataclass_fields__}
    with pytest.raises(ValueError, match=r"inertias\[2\].*physical"):
        RobotSpec(**{**fields, "inertias": tuple(inertias)})


def test_workspace_scales_with_reach_and_is_mostly_reachable_tool_down(spec):
    ratio = spec.reach / UR3_SPEC.reach
    np.testing.assert_allclose(spec.workspace.radius, np.array([0.2, 0.4]) * ratio, rtol=1e-12)
    np.testing.assert_allclose(spec.workspace.height, np.array([0.1, 0.4]) * ratio, rtol=1e-12)
    assert spec.home_q == UR3_SPEC.home_q
    # Scaling the height from the base (not the shoulder) puts the top outer corner of the larger models out of
    # reach with the tool pointing down (the tasks' rejection sampling discards references through it); the
    # bottom half and the inner radii are reachable on every model, the whole of it on the UR3 and UR3e.
    (r_lo, r_hi), (h_lo, h_hi) = spec.workspace.radius, spec.workspace.height
    reachable = {}
    for radius in np.linspace(r_lo, r_hi, 9):
        for height in np.linspace(h_lo, h_hi, 9):
            T = np.diag([1.0, -1.0, -1.0, 1.0])
            T[:3, 3] = [radius, 0.0, height]
            reachable[radius, height] = len(kin.ik(T, spec.dh)) > 0
    fraction = np.mean(list(reachable.values()))
    print(f"{spec.name}: {fraction:.0%} of the workspace grid reachable tool down")
    assert all(ok for (r, h), ok in reachable.items() if h <= 0.5 * (h_lo + h_hi) or r <= 0.75 * r_lo + 0.25 * r_hi)
    assert fraction >= (1.0 if spec.name in ("UR3", "UR3e") else 0.85)
    # Reachable also from the home pose's branch within the limits (how the environments start).
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    T[:3, 3] = [0.5 * (r_lo + r_hi), 0.0, 0.5 * (h_lo + h_hi)]
    kin.ik_closest(T, spec.home_q_array, spec.dh, spec.q_min_array, spec.q_max_array)


# --------------------------------------------------------------------------------------------------
# The simulated arm
# --------------------------------------------------------------------------------------------------


def test_pybullet_flange_equals_fk(spec, bullet):
    rng = np.random.default_rng(0)
    rz_pi = np.diag([-1.0, -1.0, 1.0, 1.0])  # ROS base_link = DH base turned by Rz(pi) (UR_FACTS.md)
    worst_p = worst_r = 0.0
    for q in rng.uniform(-math.pi, math.pi, (200, 6)):
        bullet.reset(q)
        T_world = bullet.world.link_pose("tool0")
        T_expected = rz_pi @ kin.fk(q, spec.dh)
        worst_p = max(worst_p, np.linalg.norm(T_world[:3, 3] - T_expected[:3, 3]))
        worst_r = max(worst_r, kin.orientation_error_angle(T_world[:3, :3], T_expected[:3, :3]))
    print(f"{spec.name}: worst flange error {worst_p:.2e} m, {worst_r:.2e} rad")
    assert worst_p <= 1e-6
    assert worst_r <= 1e-6


def test_loaded_body_carries_the_published_limits(spec, bullet):
    key = spec.name.lower()
    info = bullet.world.joint_info
    assert bullet.urdf_path == spec.urdf_path
    np.testing.assert_allclose([j["velocity"] for j in info], np.array(PUBLISHED_SPEED_DEG[key]) * DEG, rtol=1e-12)
    np.testing.assert_allclose([j["effort"] for j in info], PUBLISHED_EFFORT[key])
    np.testing.assert_allclose([j["upper"] for j in info], np.array([360, 360, 180, 360, 360, 360]) * DEG)
    np.testing.assert_allclose([j["lower"] for j in info], -np.array([360, 360, 180, 360, 360, 360]) * DEG)
    c, robot = bullet.world.client, bullet.world.bodies["robot"]
    # PyBullet gives a fixed base zero mass, so the moving links carry the published sum less the base.
    loaded_mass = sum(c.getDynamicsInfo(robot, j)[0] for j in bullet.world.joint_ids)
    base = 2.0 if key in ("ur3", "ur3e") else 4.0  # UR_FACTS.md section 1
    assert loaded_mass == pytest.approx(PUBLISHED_MASS_SUM[key] - base, abs=1e-6)


def test_kinematic_renderer_loads_the_models_urdf(spec):
    sim = KinematicSim(spec)
    try:
        world = sim._drawing_world()
        np.testing.assert_allclose([j["effort"] for j in world.joint_info], PUBLISHED_EFFORT[spec.name.lower()])
        world.reset_joints(np.zeros(6), np.zeros(6))
        # Zero pose: tool0 at (|a2| + |a3|, d4 + d6, d1 - d5) in base_link (DH stretched along -x, turned by pi).
        dh = spec.dh
        expected = [abs(dh.a[1]) + abs(dh.a[2]), dh.d[3] + dh.d[5], dh.d[0] - dh.d[4]]
        np.testing.assert_allclose(world.link_pose("tool0")[:3, 3], expected, atol=1e-7)
    finally:
        sim.close()


def _hold_velocity(sim, seconds=1.0):
    sim.reset(Q0)
    sim.set_joint_velocities(QD)
    for _ in range(round(seconds / sim.dt)):
        sim.step()
    return sim.joint_state()[0] - Q0


def test_pybullet_velocity_command_moves_joints_by_commanded_angle(spec, bullet):
    # Velocity motors within the published efforts hold 0.4..1 rad/s against gravity on every model: the heaviest
    # (UR10e) needs ~135 Nm of its 330 Nm at the shoulder in this pose.
    moved = _hold_velocity(bullet)
    print(f"{spec.name}: worst relative tracking error {np.max(np.abs(moved - QD) / np.abs(QD)):.2e}")
    np.testing.assert_allclose(moved, QD * 1.0, rtol=0.01)


def test_kinematic_velocity_command_is_exact(spec):
    sim = KinematicSim(spec, time_step=0.04)
    try:
        np.testing.assert_allclose(_hold_velocity(sim), QD * 1.0, rtol=0, atol=1e-12)
    finally:
        sim.close()


def test_self_collision(spec, bullet):
    bullet.reset(spec.home_q_array)
    assert bullet.self_contacts() == []
    bullet.reset(Q0)
    assert bullet.self_contacts() == []
    # Folded onto itself: the forearm and wrist come back down beside the upper arm and shoulder.
    bullet.reset(FOLDED)
    contacts = bullet.self_contacts()
    assert contacts != []
    assert all(a != b for a, b in contacts)


def test_create_close_cycles(spec):
    ids = []
    for _ in range(10):
        sim = BulletSim(spec)
        ids.append(sim.world.client._client)
        sim.reset(spec.home_q_array)
        sim.step()
        sim.close()
        sim.close()  # safe twice
    assert not any(pybullet.getConnectionInfo(physicsClientId=cid)["isConnected"] for cid in set(ids))
