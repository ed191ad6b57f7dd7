"""The MuJoCo backend: the loaded model against the published figures and the kinematics, servos, realism terms.

The env-level checks (checkers, determinism across processes, copies, rendering through the env, self-collision
through the env) run on every registered backend in tests/test_envs.py and tests/test_env_copies.py.
"""

import math
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

# The backend's module first: it picks the headless OpenGL (MUJOCO_GL) before MuJoCo is imported.
pytest.importorskip("ur3_gym.sim.mujoco")

from conftest import (  # noqa: E402  (tests/ is on the path: pytest's rootdir-relative import)
    FOLDED,
    MODELS,
    PUBLISHED_EFFORT,
    PUBLISHED_MASS_SUM,
    PUBLISHED_SPEED_DEG,
    Q0,
    QD,
)

from ur3_gym import kinematics as kin  # noqa: E402
from ur3_gym.realism import Realism, perturbed_table  # noqa: E402
from ur3_gym.robots import ROBOTS  # noqa: E402
from ur3_gym.sim.mujoco import ARMATURE_PER_EFFORT, SERVO_GAIN_FRACTION, MujocoSim  # noqa: E402

DEG = math.pi / 180


@pytest.fixture(params=MODELS)
def spec(request):
    return ROBOTS[request.param]


@pytest.fixture
def sim(spec):
    s = MujocoSim(spec)
    yield s
    s.close()


def test_flange_equals_fk(spec, sim):
    rng = np.random.default_rng(0)
    worst_p = worst_r = 0.0
    for q in rng.uniform(-math.pi, math.pi, (200, 6)):
        sim.reset(q)
        T, T_expected = sim.flange_pose(), kin.fk(q, spec.dh)
        worst_p = max(worst_p, np.linalg.norm(T[:3, 3] - T_expected[:3, 3]))
        worst_r = max(worst_r, kin.orientation_error_angle(T[:3, :3], T_expected[:3, :3]))
    print(f"{spec.name}: worst flange error {worst_p:.2e} m, {worst_r:.2e} rad")
    assert worst_p <= 1e-7
    assert worst_r <= 1e-7


def test_model_carries_the_published_figures(spec, sim):
    m, key = sim.model, spec.name.lower()
    # The world body has no mass; the base is welded to it and keeps its own (UR_FACTS.md section 1); the flange
    # body carries the URDF's placeholder 1e-6 kg (an empty payload).
    flange = m.body("tool0").id
    assert m.body_mass[flange] == pytest.approx(1e-6)
    assert m.body_mass.sum() - m.body_mass[flange] == pytest.approx(PUBLISHED_MASS_SUM[key], abs=1e-9)
    np.testing.assert_allclose(m.jnt_range[:6, 1], np.array([360, 360, 180, 360, 360, 360]) * DEG)
    np.testing.assert_allclose(m.jnt_range[:6, 0], -np.array([360, 360, 180, 360, 360, 360]) * DEG)
    np.testing.assert_allclose(m.jnt_actfrcrange[:6, 1], PUBLISHED_EFFORT[key])
    assert m.jnt_actfrclimited[:6].all() and m.jnt_actgravcomp[:6].all()
    np.testing.assert_allclose(m.dof_armature[:6], ARMATURE_PER_EFFORT * np.array(PUBLISHED_EFFORT[key]))
    # The speed limits are the env's to enforce (as with PyBullet); the URDF carries them for both.
    speeds = [float(v) for v in re.findall(r'velocity="([^"]+)"', pathlib.Path(spec.urdf_path).read_text())]
    np.testing.assert_allclose(speeds, np.array(PUBLISHED_SPEED_DEG[key]) * DEG, rtol=1e-12)


def test_velocity_command_moves_joints_by_commanded_angle(spec, sim):
    # The servos hold 0.4..1 rad/s against gravity on every model (gravity compensated within the efforts).
    sim.reset(Q0)
    sim.set_joint_velocities(QD)
    for _ in range(round(1.0 / sim.dt)):
        sim.step()
    moved = sim.joint_state()[0] - Q0
    print(f"{spec.name}: worst relative tracking error {np.max(np.abs(moved - QD) / np.abs(QD)):.2e}")
    np.testing.assert_allclose(moved, QD, rtol=0.01)


def test_self_collision(spec, sim):
    sim.reset(spec.home_q_array)
    sim.step(1)
    assert sim.self_contacts() == []
    sim.reset(FOLDED)
    sim.step(1)
    contacts = sim.self_contacts()
    assert contacts != []
    assert all(a != b for a, b in contacts)


def test_motors_hold_the_arm_still_against_gravity():
    # Zero command, arm stretched out: the servos' gravity compensation holds it (drift below 1 mrad in 1 s).
    sim = MujocoSim()
    try:
        q = np.array([0.0, -0.3, 0.3, -1.0, 0.5, 0.0])
        sim.reset(q)
        for _ in range(25):
            sim.step()
        assert np.abs(sim.joint_state()[0] - q).max() < 1e-3
    finally:
        sim.close()


def test_payload_loads_the_shoulder_by_its_weight_times_its_arm():
    # Arm stretched horizontally (zero pose): a payload adds m g x to the shoulder-lift torque, x its horizontal
    # distance from the shoulder axis (independently: from the DH zero pose, |a2| + |a3| plus the offset).
    q = np.zeros(6)
    torques = []
    for mass in (0.0, 1.5):
        sim = MujocoSim(realism=Realism(payload_mass=mass, payload_com=(0.0, 0.0, 0.0)))
        try:
            sim.reset(q)
            sim.step(1)
            torques.append(sim.motor_torques())
        finally:
            sim.close()
    dh = ROBOTS["ur3"].dh
    arm = abs(dh.a[1]) + abs(dh.a[2])  # flange's horizontal distance from the shoulder-lift axis at q = 0
    assert abs(torques[1][1] - torques[0][1]) == pytest.approx(1.5 * 9.81 * arm, rel=1e-3)


def test_friction_and_damping_are_the_models_fields_and_slow_a_free_joint():
    realism = Realism(joint_friction=1.0, joint_damping=2.0)
    sim = MujocoSim(realism=realism)
    try:
        np.testing.assert_allclose(sim.model.dof_frictionloss[:6], 1.0)
        np.testing.assert_allclose(sim.model.dof_damping[:6], 2.0)
        # Wrist 3 at its effort bound (12 Nm): damping caps its speed at (effort - friction) / damping.
        sim.reset(Q0)
        sim.set_joint_velocities([0, 0, 0, 0, 0, 100.0])
        for _ in range(15):  # 0.6 s: well within the joint's range of 2 pi on either side
            sim.step()
        assert sim.joint_state()[1][5] == pytest.approx((12.0 - 1.0) / 2.0, rel=1e-3)
    finally:
        sim.close()
    with pytest.raises(ValueError, match="joint_friction"):
        MujocoSim(realism=Realism(joint_friction=12.0))


def test_true_table_moves_the_flange_as_the_kinematics_of_that_table():
    spec = ROBOTS["ur3"]
    deviation = np.zeros((6, 4))
    deviation[1, 0] = 0.002  # upper arm 2 mm longer
    true_dh = perturbed_table(spec.dh, deviation)
    sim = MujocoSim(spec)
    try:
        sim.reset(Q0)
        sim.set_true_table(true_dh)
        np.testing.assert_array_equal(sim.joint_state()[0], Q0)
        np.testing.assert_allclose(sim.flange_pose()[:3, 3], kin.fk(Q0, true_dh)[:3, 3], atol=1e-7)
        assert np.linalg.norm(sim.flange_pose()[:3, 3] - kin.fk(Q0, spec.dh)[:3, 3]) > 1e-3
    finally:
        sim.close()


def _circle_rms(sim: str, realism: dict) -> float:
    import gymnasium as gym

    from ur3_gym import controllers

    env = gym.make("UR3CircleTracking-v0", sim=sim, realism=realism, duration=4.0)
    ctrl = controllers.make("clik-adaptive-dls", env)
    obs, _ = env.reset(seed=0)
    errors, done = [], False
    while not done:
        obs, _, terminated, truncated, info = env.step(ctrl.predict(obs)[0])
        errors.append(info["position_error"])
        done = terminated or truncated
    env.close()
    return math.sqrt(np.mean(np.square(errors)))


@pytest.mark.parametrize("pipeline", [{"action_delay": 0.05}, {"velocity_time_constant": 0.03}])
def test_servo_adds_a_first_order_lag_of_its_time_constant_to_the_command_pipeline(pipeline):
    """The delay and lag act substep by substep as on the other backends, behind a servo of time constant tau.

    A saturating servo's gain is SERVO_GAIN_FRACTION * 2 * armature / h, so tau = h (armature + link inertia) /
    (2 SERVO_GAIN_FRACTION armature): h / 1.8 for the rotor alone, at most twice that while the links' inertia at
    a joint is at most its rotor's. The kinematic backend with that much more lag brackets MuJoCo's error.
    """
    h = MujocoSim().time_step
    tau_rotor = h / (2.0 * SERVO_GAIN_FRACTION)
    lag = pipeline.get("velocity_time_constant", 0.0)
    bounds = [_circle_rms("kinematic", {**pipeline, "velocity_time_constant": lag + k * tau_rotor}) for k in (1, 2)]
    mujoco_rms = _circle_rms("mujoco", pipeline)
    print(f"{pipeline}: kinematic with tau {tau_rotor * 1e3:.2f} / {2e3 * tau_rotor:.2f} ms more lag "
          f"{bounds[0] * 1e3:.4f} / {bounds[1] * 1e3:.4f} mm, MuJoCo {mujoco_rms * 1e3:.4f} mm")
    assert bounds[0] < mujoco_rms < bounds[1]


def test_closed_simulator_raises_clearly():
    sim = MujocoSim()
    sim.close()
    sim.close()  # safe twice
    with pytest.raises(RuntimeError, match="closed"):
        sim.joint_state()


def test_missing_engine_is_a_one_line_error_naming_the_extra():
    # A fresh interpreter in which MuJoCo cannot be imported (None in sys.modules blocks the import).
    code = (
        "import sys; sys.modules['mujoco'] = None\n"
        "import gymnasium as gym, ur3_gym\n"
        "try:\n"
        "    gym.make('UR3LineTracking-v0', sim='mujoco')\n"
        "except ImportError as e:\n"
        "    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out.count("\n") == 0
    assert 'pip install "ur3_gym[mujoco]"' in out and "sim='mujoco'" in out


# Run in a fresh interpreter: inside the test session the heap has grown to over a GiB of other tests' arrays, and
# its fragmentation moved RSS by tens of MiB between two readings with no leak at all.
_CYCLES_SCRIPT = """
import ctypes, gc, json, pathlib
import gymnasium as gym, ur3_gym

def rss_mib():
    # Freed memory handed back first (glibc's malloc_trim), so a reading counts what is still held.
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
    for line in pathlib.Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")

readings = {}
for i in range(701):
    env = gym.make("UR3LineTracking-v0", sim="mujoco", render_mode="rgb_array", render_size=(64, 48))
    env.reset(seed=i)
    env.step(env.action_space.sample())
    if i % 50 == 0:
        env.render()
    env.close()
    if i in (200, 250, 300, 600, 650, 700):
        readings[i] = rss_mib()
print(json.dumps(readings))
"""


@pytest.mark.slow
def test_create_close_cycles_do_not_grow():
    # A model, data and renderer kept per cycle would hold well over 32 KiB each: 16 MiB over the 400 cycles between
    # the two windows.  Each window's median, because one reading can jitter by a render buffer (about 13 MiB here).
    import json
    import statistics

    out = subprocess.run([sys.executable, "-c", _CYCLES_SCRIPT], capture_output=True, text=True, check=True).stdout
    readings = {int(k): v for k, v in json.loads(out.strip().splitlines()[-1]).items()}
    early = statistics.median(readings[i] for i in (200, 250, 300))
    late = statistics.median(readings[i] for i in (600, 650, 700))
    growth_mib = late - early
    print(f"RSS growth over cycles 200..700: {growth_mib:.2f} MiB (median RSS {early:.1f} -> {late:.1f} MiB)")
    assert growth_mib < 16
