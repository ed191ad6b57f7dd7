"""The realism terms: each against an independent computation, in the single and the vector env alike."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ur3_gym  # noqa: F401
from ur3_gym import kinematics as kin
from ur3_gym.env.observation import obs_slice
from ur3_gym.realism import PRESETS, CommandPipeline, Realism, parse_realism, resolve_realism
from ur3_gym.robots import get_robot

ID = "UR3LineTracking-v0"
UR3 = get_robot("ur3")
DT = 0.04
Q_OBS = obs_slice("q")
P_OBS = obs_slice("position")
QUAT_OBS = obs_slice("quaternion")


def make(realism, **kwargs):
    return gym.make(ID, sim="kinematic", realism=realism, **kwargs)


def rollout(env, actions, seed=0):
    """True joints (info["q"]) after reset and after each action; the infos and observations."""
    obs, info = env.reset(seed=seed)
    qs, infos, observations = [info["q"].copy()], [info], [obs]
    for a in actions:
        obs, _, terminated, truncated, info = env.step(a)
        qs.append(info["q"].copy())
        infos.append(info)
        observations.append(obs)
        assert not terminated
    return np.array(qs), infos, np.array(observations)


ACTIONS = np.random.default_rng(3).uniform(-0.3, 0.3, (30, 6))


# ---------------------------------------------------------------------------------------------- config


def test_every_term_is_off_by_default_and_presets_resolve():
    assert Realism().is_ideal and PRESETS["ideal"].is_ideal
    typical = resolve_realism("typical")
    assert not typical.is_ideal and typical.draws_calibration and typical.shapes_commands
    assert typical.corrupts_joints and typical.pose_sensor_noise is not None
    # A dict's fields override its preset; the preset's other fields stay.
    custom = resolve_realism({"preset": "typical", "action_delay": 0.0})
    assert custom.action_delay == 0.0 and custom.joint_noise_std == typical.joint_noise_std
    assert parse_realism("typical,action_delay=0.0") == custom
    assert parse_realism("pose_sensor_noise=(1e-4,1e-3),control=position") == Realism(
        pose_sensor_noise=(1e-4, 1e-3), control="position"
    )
    env = make("typical,action_delay=0.0")  # the env takes the command-line form too
    assert env.unwrapped.realism == custom
    env.close()


@pytest.mark.parametrize(
    ("realism", "error", "match"),
    [
        ("typcal", ValueError, "typical"),
        ({"action_dely": 0.1}, ValueError, "action_delay"),
        ({"action_delay": -1}, ValueError, "action_delay"),
        ({"action_delay": "1"}, TypeError, "action_delay"),
        ({"dh_error": np.zeros((6, 3))}, ValueError, "dh_error"),
        ({"control": "torque"}, ValueError, "control"),
        ({"max_joint_acceleration": 0}, ValueError, "max_joint_acceleration"),
        ({"pose_sensor_noise": 0.1}, TypeError, "pose_sensor_noise"),
        (3, TypeError, "realism"),
    ],
)
def test_bad_realism_is_an_error_that_names_the_field(realism, error, match):
    with pytest.raises(error, match=match):
        make(realism)


@pytest.mark.parametrize("field", ["payload_mass", "joint_friction", "joint_damping"])
def test_pybullet_only_terms_are_refused_by_the_kinematic_backend(field):
    with pytest.raises(ValueError, match=field):
        make({field: 0.5})


# ---------------------------------------------------------------------------------------------- calibration


def test_fixed_dh_error_analytic_ik_error_is_the_true_fk_of_the_nominal_ik():
    """With exact sensors the analytic IK puts the joints on the nominal IK of each desired pose, exactly; the
    error the env reports is then the true table's FK of those joints against the reference."""
    from ur3_gym.controllers import AnalyticIK

    error = np.random.default_rng(1).normal(0, [1e-3, 1e-3, 2e-3, 2e-3], (6, 4))
    env = make({"dh_error": error})
    base = env.unwrapped
    ctrl = AnalyticIK(UR3, DT)
    true = kin.DHTable(
        d=np.add(UR3.dh.d, error[:, 1]), a=np.add(UR3.dh.a, error[:, 0]),
        alpha=np.add(UR3.dh.alpha, error[:, 2]), offset=np.add(UR3.dh.offset, error[:, 3]),
    )  # fmt: skip
    obs, info = env.reset(seed=0)
    errors = []
    for _ in range(40):
        obs, _, _, _, info = env.step(ctrl.predict(obs)[0])
        T_des = info["desired_pose"]
        q_nominal = kin.ik_closest(T_des, info["q"], UR3.dh, UR3.q_min_array, UR3.q_max_array)
        np.testing.assert_allclose(info["q"], q_nominal, atol=1e-6)
        expected = np.linalg.norm(T_des[:3, 3] - kin.fk(info["q"], true)[:3, 3])
        assert info["position_error"] == pytest.approx(expected, abs=1e-12)
        errors.append(info["position_error"])
        # The observation knows only the nominal table: its flange pose is the nominal FK of the joints.
        np.testing.assert_allclose(obs[P_OBS], kin.fk(info["q"], UR3.dh)[:3, 3], atol=1e-6)
    assert 1e-4 < np.median(errors) < 2e-2  # millimetres, the calibration error's size, where v0 is 3e-8 m
    assert base.core.true_dh[0] == base.core.true_dh[0]
    env.close()


def test_dh_error_std_draws_a_new_table_each_reset_from_the_env_generator():
    env = make({"dh_error_std": (1e-3, 1e-3, 1e-3, 1e-3)})
    env.reset(seed=4)
    first = env.unwrapped.core.true_dh[0]
    env.reset()
    second = env.unwrapped.core.true_dh[0]
    env.reset(seed=4)
    again = env.unwrapped.core.true_dh[0]
    assert first != second and first == again
    deviation = np.array([np.subtract(getattr(first, c), getattr(UR3.dh, c)) for c in ("a", "d", "alpha", "offset")])
    assert 1e-5 < np.abs(deviation).max() < 6e-3
    env.close()


def test_reward_is_minus_the_true_pose_error():
    error = np.random.default_rng(2).normal(0, 1e-3, (6, 4))
    env = make({"dh_error": error, "joint_noise_std": 1e-3}, orientation_weight=0.3)
    env.reset(seed=1)
    true = env.unwrapped.core.true_dh[0]
    for a in ACTIONS[:10]:
        _, reward, _, _, info = env.step(a)
        T = kin.fk(info["q"], true)
        T_des = info["desired_pose"]
        pos = np.linalg.norm(T_des[:3, 3] - T[:3, 3])
        ori = kin.orientation_error_angle(T_des[:3, :3], T[:3, :3])
        assert reward == pytest.approx(-(pos + 0.3 * ori), abs=1e-10)
        np.testing.assert_allclose(info["actual_pose"], T, atol=1e-12)
    env.close()


# ---------------------------------------------------------------------------------------------- commands


def test_delay_of_one_period_is_the_undelayed_path_of_the_shifted_actions():
    q_delayed, _, _ = rollout(make({"action_delay": DT}), ACTIONS)
    shifted = np.vstack([np.zeros((1, 6)), ACTIONS[:-1]])  # until the first command arrives the joints hold
    q_ideal, _, _ = rollout(make("ideal"), shifted)
    np.testing.assert_allclose(q_delayed, q_ideal, atol=1e-12)


def test_delay_of_one_and_a_half_periods_integrates_piecewise():
    q, _, _ = rollout(make({"action_delay": 1.5 * DT}), ACTIONS)
    speeds = np.vstack([np.zeros((2, 6)), ACTIONS]) * UR3.qd_max_array  # speed of command k - 2 at index k
    for k in range(len(ACTIONS)):  # period k: half under command k - 2, half under command k - 1
        expected = q[k] + 0.5 * DT * (speeds[k] + speeds[k + 1])
        np.testing.assert_allclose(q[k + 1], expected, atol=1e-12)


def test_delay_jitter_never_reorders_commands():
    """Command 0 is late by 0.03 s and command 1 on time: command 1 waits for command 0 (FIFO)."""
    pipe = CommandPipeline(Realism(action_delay=0.0, action_delay_jitter=0.05), 1, DT, UR3.qd_max_array)
    pipe.reset(0, np.zeros(6))
    speeds = []
    for action, jitter in ((0.1, 0.03), (0.2, 0.0), (0.3, 0.0)):
        pipe.send(np.full((1, 6), action), np.array([jitter]))
        pipe.begin_period()
        pipe.advance(DT)
        pipe.end_period()
        speeds.append(pipe.active[0, 0] / UR3.qd_max_array[0])
    # Period 0: command 0 arrives at 0.03 s; command 1 (sent at 0.04 s, due then) cannot overtake it.
    assert speeds == pytest.approx([0.1, 0.2, 0.3])
    dq0 = 0.01 * 0.1 * UR3.qd_max_array[0]  # 0.03 s still, 0.01 s at command 0
    q = 0.0
    pipe2 = CommandPipeline(Realism(action_delay_jitter=0.05), 1, DT, UR3.qd_max_array)
    pipe2.reset(0, np.zeros(6))
    pipe2.send(np.full((1, 6), 0.1), np.array([0.03]))
    pipe2.begin_period()
    pipe2.advance(DT)
    q = pipe2.q[0, 0]
    assert q == pytest.approx(dq0, abs=1e-12)


def test_jitter_draws_are_uniform_in_the_stated_range():
    env = make({"action_delay_jitter": 0.01}, duration=8.0)
    env.reset(seed=0)
    jitter = env.unwrapped.core.draws.delay_jitter[0]
    assert jitter.min() >= 0 and jitter.max() <= 0.01
    assert jitter.mean() == pytest.approx(0.005, abs=3 * 0.01 / math.sqrt(12 * len(jitter)))
    env.close()


def test_speed_lag_is_a_first_order_lag():
    tau = 0.05
    a = np.full((20, 6), 0.2)
    q, _, _ = rollout(make({"velocity_time_constant": tau}), a)
    u = 0.2 * UR3.qd_max_array
    t = np.arange(21)[:, None] * DT
    expected = q[0] + u * (t - tau * (1 - np.exp(-t / tau)))  # q(t) of qd' = (u - qd) / tau from rest
    np.testing.assert_allclose(q, expected, atol=1e-12)


def test_acceleration_bound_ramps_the_speed():
    acc = 3.0
    a = np.full((20, 6), 0.2)
    q, _, _ = rollout(make({"max_joint_acceleration": acc}), a)
    u = 0.2 * UR3.qd_max_array
    t = np.arange(21)[:, None] * DT
    t_ramp = u / acc
    expected = q[0] + np.where(t < t_ramp, 0.5 * acc * t**2, 0.5 * acc * t_ramp**2 + u * (t - t_ramp))
    np.testing.assert_allclose(q, expected, atol=1e-12)


def test_position_control_integrates_the_increments_and_equals_velocity_control_ideally():
    q_pos, _, _ = rollout(make({"control": "position"}), ACTIONS)
    q_vel, _, _ = rollout(make("ideal"), ACTIONS)
    np.testing.assert_allclose(q_pos, q_vel, atol=1e-12)
    expected = q_pos[0] + np.cumsum(ACTIONS * UR3.qd_max_array * DT, axis=0)
    np.testing.assert_allclose(q_pos[1:], expected, atol=1e-12)


def test_position_control_with_lag_keeps_the_targets_and_catches_up():
    """Under lag the joints trail the targets; once the increments stop, they settle on the last target."""
    actions = np.vstack([ACTIONS[:10], np.zeros((40, 6))])
    q, _, _ = rollout(make({"control": "position", "velocity_time_constant": 0.02}), actions)
    target = q[0] + np.sum(ACTIONS[:10] * UR3.qd_max_array * DT, axis=0)
    assert np.abs(q[10] - target).max() > 1e-4  # lagging behind
    np.testing.assert_allclose(q[-1], target, atol=1e-6)


# ---------------------------------------------------------------------------------------------- sensors


def test_joint_noise_and_bias_statistics_match_the_stated_ones():
    sigma, bias_std = 1e-3, 2e-3
    env = make({"joint_noise_std": sigma, "joint_bias_std": bias_std}, duration=8.0)
    biases, residuals = [], []
    for seed in range(40):
        env.reset(seed=seed)
        core = env.unwrapped.core
        readings = []
        for _ in range(50):
            env.step(np.zeros(6))
            readings.append(core.measured_joints()[0] - core.q[0])
        readings = np.array(readings)
        biases.append(readings.mean(axis=0))
        residuals.append(readings - readings.mean(axis=0))
    residuals = np.concatenate(residuals)
    n = residuals.size
    assert residuals.std() == pytest.approx(sigma, rel=4 / math.sqrt(2 * n) + 0.02)  # 50-sample means removed
    biases = np.array(biases)
    assert biases.std() == pytest.approx(bias_std, rel=4 / math.sqrt(2 * biases.size) + 0.05)
    env.close()


def test_encoder_resolution_quantises_the_measured_joints():
    res = 2 * math.pi / 2**12
    env = make({"encoder_resolution": res})
    env.reset(seed=0)
    for a in ACTIONS[:5]:
        env.step(a)
        core = env.unwrapped.core
        measured = core.measured_joints()[0]
        np.testing.assert_allclose(measured / res, np.round(measured / res), atol=1e-9)
        assert np.abs(measured - core.q[0]).max() <= res / 2 + 1e-15
    env.close()


def test_pose_sensor_measures_the_true_pose_with_its_noise():
    sp, so = 1e-3, 5e-3
    env = make({"pose_sensor_noise": (sp, so), "joint_noise_std": 1e-2}, duration=8.0)
    obs, info = env.reset(seed=0)
    dp, angles = [], []
    for _ in range(150):
        obs, _, _, _, info = env.step(np.zeros(6))
        T = info["actual_pose"]
        dp.append(obs[P_OBS] - T[:3, 3])
        Q = obs[QUAT_OBS].astype(float)
        R_seen = kin.rotation_from_quaternion(Q / np.linalg.norm(Q))
        angles.append(kin.orientation_error_angle(R_seen, T[:3, :3]))
    dp = np.array(dp)
    # float32 observation: 6e-8 m of rounding on top of the noise.
    assert dp.std() == pytest.approx(sp, rel=0.15) and abs(dp.mean()) < 4 * sp / math.sqrt(dp.size)
    # The angle of an isotropic 3-D Gaussian rotation vector is Maxwell-distributed: mean 2 sigma sqrt(2 / pi).
    assert np.mean(angles) == pytest.approx(2 * so * math.sqrt(2 / math.pi), rel=0.15)
    env.close()


# ---------------------------------------------------------------------------------------------- both envs

TERMS = {
    "dh_error_std": {"dh_error_std": (1e-3, 1e-3, 2e-3, 1e-3)},
    "joint_noise": {"joint_noise_std": 1e-3, "joint_bias_std": 1e-3},
    "encoder": {"encoder_resolution": 1e-3},
    "pose_sensor": {"pose_sensor_noise": (1e-4, 1e-3)},
    "delay": {"action_delay": 0.05, "action_delay_jitter": 0.02},
    "lag": {"velocity_time_constant": 0.03, "max_joint_acceleration": 5.0},
    "position": {"control": "position", "action_delay": 0.01},
    "typical": "typical",
}


@pytest.mark.parametrize("term", list(TERMS))
def test_vector_env_follows_the_single_env_under_every_term(term):
    n = 3
    kwargs = {"randomize": True, "duration": 1.2, "realism": TERMS[term]}
    venv = gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", sim="kinematic", **kwargs)
    envs = [gym.make(ID, sim="kinematic", **kwargs) for _ in range(n)]
    try:
        vobs, _ = venv.reset(seed=20)
        for i, env in enumerate(envs):
            obs, _ = env.reset(seed=20 + i)
            np.testing.assert_allclose(vobs[i], obs, atol=1e-6)
        rng = np.random.default_rng(0)
        pending = [False] * n
        for _ in range(70):  # 30 steps an episode: autoresets included
            actions = rng.uniform(-0.4, 0.4, (n, 6))
            vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
            for i, env in enumerate(envs):
                if pending[i]:
                    obs, info = env.reset()
                    reward, terminated, truncated = 0.0, False, False
                else:
                    obs, reward, terminated, truncated, info = env.step(actions[i])
                pending[i] = terminated or truncated
                assert (vterm[i], vtrunc[i]) == (terminated, truncated)
                np.testing.assert_allclose(vinfo["q"][i], info["q"], atol=1e-12)
                np.testing.assert_allclose(vobs[i], obs, atol=1e-6, rtol=1e-6)
                assert abs(vrew[i] - reward) <= 1e-10
    finally:
        venv.close()
        for env in envs:
            env.close()


@pytest.mark.parametrize("sim", ur3_gym.sim.SIMS)
def test_check_env_passes_with_the_typical_preset(sim):
    env = gym.make(ID, sim=sim, realism="typical")
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_same_seed_same_episode_under_typical():
    runs = []
    for _ in range(2):
        env = make("typical", randomize=True)
        _, infos, observations = rollout(env, ACTIONS[:20], seed=9)
        runs.append((observations, [i["position_error"] for i in infos]))
        env.close()
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]


@pytest.mark.parametrize(
    "realism", [{"control": "position"}, {"control": "position", "action_delay": 0.05, "velocity_time_constant": 0.03}]
)
def test_pybullet_follows_the_command_pipeline_as_the_kinematic_backend(realism):
    """Delay, lag and position control act in PyBullet substep by substep: the same tracking error to 0.05 mm."""
    from ur3_gym import controllers

    rms = []
    for sim in ("kinematic", "pybullet"):
        env = gym.make("UR3CircleTracking-v0", sim=sim, realism=realism, duration=4.0)
        ctrl = controllers.make("clik-adaptive-dls", env)
        obs, _ = env.reset(seed=0)
        errors, done = [], False
        while not done:
            obs, _, terminated, truncated, info = env.step(ctrl.predict(obs)[0])
            errors.append(info["position_error"])
            done = terminated or truncated
        env.close()
        rms.append(math.sqrt(np.mean(np.square(errors))))
    assert rms[1] == pytest.approx(rms[0], abs=5e-5)
