"""Classical controllers on the benchmark and their control laws (the evaluation itself: test_evaluation.py)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym  # noqa: F401
from ur3_gym import kinematics as kin
from ur3_gym.controllers import CLIK, AnalyticIK
from ur3_gym.evaluation import evaluate
from ur3_gym.observation import OBS_SIZE, obs_slice


@pytest.fixture(scope="module")
def kinematic_records():
    return {
        (r["env_id"], r["policy"]): r
        for r in evaluate(
            policies=["analytic-ik", "clik-pinv:gain=10", "clik-transpose:gain=10", "clik-dls:gain=10,damping=0.05"],
            sims=("kinematic",),
            out=None,
            progress=False,
        )
    }


@pytest.mark.parametrize("env_id", ur3_gym.ENV_IDS)
def test_analytic_ik_tracks_exactly_in_the_kinematic_backend(env_id, kinematic_records):
    r = kinematic_records[(env_id, "analytic-ik")]
    assert r["rms_position_error_m"] <= 1e-6
    assert r["rms_orientation_error_rad"] <= 1e-6
    assert r["saturation_steps"] == 0 and r["success_rate"] == 1.0


@pytest.mark.parametrize("env_id", ur3_gym.ENV_IDS)
def test_pinv_beats_transpose_on_error(env_id, kinematic_records):
    pinv = kinematic_records[(env_id, "clik-pinv:gain=10")]
    transpose = kinematic_records[(env_id, "clik-transpose:gain=10")]
    assert pinv["rms_position_error_m"] < transpose["rms_position_error_m"]


def test_near_singular_line_dls_bounded_where_pinv_saturates(kinematic_records):
    pinv = kinematic_records[("UR3LineTracking-v0", "clik-pinv:gain=10")]
    dls = kinematic_records[("UR3LineTracking-v0", "clik-dls:gain=10,damping=0.05")]
    assert pinv["saturation_steps"] > 0
    assert dls["saturation_steps"] == 0
    assert dls["terminated_episodes"] == 0 and dls["steps"] == 400
    # The line does come close to the wrist singularity (|det J| two orders below the circle's).
    circle = kinematic_records[("UR3CircleTracking-v0", "clik-dls:gain=10,damping=0.05")]
    assert dls["min_manipulability"] < circle["min_manipulability"] / 100


def _generic_obs(rng):
    obs = np.zeros(OBS_SIZE)
    q = np.array([0.3, -1.2, 1.0, -1.4, -1.5, 0.2])
    obs[obs_slice("q")] = q
    obs[obs_slice("desired_linear_velocity")] = rng.normal(scale=0.02, size=3)
    obs[obs_slice("desired_angular_velocity")] = rng.normal(scale=0.02, size=3)
    obs[obs_slice("position_error")] = rng.normal(scale=0.001, size=3)
    obs[obs_slice("orientation_error")] = rng.normal(scale=0.001, size=3)
    T = kin.fk(q)
    obs[obs_slice("desired_position")] = T[:3, 3] + 0.001
    obs[obs_slice("desired_quaternion")] = kin.quaternion_from_rotation(T[:3, :3])
    return obs


def test_control_laws():
    rng = np.random.default_rng(0)
    obs = _generic_obs(rng)
    q = obs[obs_slice("q")]
    J = kin.jacobian(q)
    twist = np.concatenate([obs[obs_slice("desired_linear_velocity")], obs[obs_slice("desired_angular_velocity")]])
    e = np.concatenate([obs[obs_slice("position_error")], obs[obs_slice("orientation_error")]])
    qd_max = np.array([180, 180, 180, 360, 360, 360]) * math.pi / 180
    # pinv: J q_dot = v_d + K e (J is invertible here).
    qd = CLIK("pinv", gain=10).predict(obs)[0] * qd_max
    np.testing.assert_allclose(J @ qd, twist + 10 * e, rtol=1e-5, atol=1e-7)
    # transpose: q_dot = J^T K e.
    qd = CLIK("transpose", gain=1).predict(obs)[0] * qd_max
    np.testing.assert_allclose(qd, J.T @ e, rtol=1e-5, atol=1e-9)
    # dls tends to pinv as lambda -> 0 and shrinks speeds as lambda grows.
    a_pinv = CLIK("pinv", gain=10).predict(obs)[0]
    np.testing.assert_allclose(CLIK("dls", gain=10, damping=1e-6).predict(obs)[0], a_pinv, rtol=1e-4, atol=1e-7)
    assert np.linalg.norm(CLIK("dls", gain=10, damping=0.5).predict(obs)[0]) < np.linalg.norm(a_pinv)
    # Analytic IK: the velocity that reaches the next desired pose's IK in one period.
    ik = AnalyticIK(control_period=0.04)
    T_next = np.eye(4)
    T_next[:3, :3] = kin.rotation_from_quaternion(obs[obs_slice("desired_quaternion")])
    T_next[:3, 3] = obs[obs_slice("desired_position")]
    qd = ik.predict(obs)[0].astype(float) * qd_max
    np.testing.assert_allclose(kin.fk(q + qd * 0.04), T_next, atol=1e-6)


def test_predict_follows_sb3_signature():
    rng = np.random.default_rng(1)
    batch = np.stack([_generic_obs(rng) for _ in range(3)]).astype(np.float32)
    ctrl = CLIK("dls", gain=10, damping=0.05)
    actions, state = ctrl.predict(batch, state="s", episode_start=np.array([True, False, False]), deterministic=True)
    assert actions.shape == (3, 6) and actions.dtype == np.float32 and state == "s"
    assert np.all(np.abs(actions) <= 1)
    np.testing.assert_array_equal(actions[1], ctrl.predict(batch[1])[0])
    with pytest.raises(ValueError, match="observation"):
        ctrl.predict(np.zeros(5))
    with pytest.raises(ValueError, match="method"):
        CLIK("inverse")


def test_controllers_drive_the_env_unchanged():
    env = gym.make("UR3CircleTracking-v0", sim="pybullet")
    try:
        ctrl = CLIK("pinv", gain=10, control_period=env.unwrapped.dt)
        obs, _ = env.reset(seed=0)
        for _ in range(20):
            action, _ = ctrl.predict(obs)
            assert env.action_space.contains(action)
            obs, _, terminated, _, info = env.step(action)
            assert not terminated
        assert info["position_error"] < 1e-3
    finally:
        env.close()
