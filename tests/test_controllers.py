"""Classical controllers on the benchmark and their control laws (the evaluation itself: test_evaluation.py)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym  # noqa: F401
from ur3_gym import kinematics as kin
from ur3_gym.controllers import CLIK, AdaptiveDLS, AnalyticIK, adaptive_dls_velocities
from ur3_gym.evaluation import evaluate
from ur3_gym.observation import OBS_SIZE, obs_slice
from ur3_gym.robots import UR3_SPEC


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


def _obs_at(q, rng):
    obs = _generic_obs(rng)
    obs[obs_slice("q")] = q
    return obs


def _u(obs, gain):
    twist = np.concatenate([obs[obs_slice("desired_linear_velocity")], obs[obs_slice("desired_angular_velocity")]])
    return twist + gain * np.concatenate([obs[obs_slice("position_error")], obs[obs_slice("orientation_error")]])


def test_adaptive_dls_is_pinv_far_from_singularities():
    rng = np.random.default_rng(3)
    obs = _obs_at(np.radians([10, -80, 70, -80, -90, 20]), rng).astype(np.float32)
    q = obs[obs_slice("q")].astype(float)
    assert np.linalg.svd(kin.jacobian(q), compute_uv=False).min() > 0.05  # outside the damped region
    qd_max = UR3_SPEC.qd_max_array
    qd = AdaptiveDLS(gain=10, damping=0.05, eps=0.05).joint_velocities(obs.astype(float))
    np.testing.assert_allclose(qd, np.linalg.pinv(kin.jacobian(q)) @ _u(obs.astype(float), 10), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(AdaptiveDLS().predict(obs)[0], CLIK("pinv", gain=10).predict(obs)[0], atol=1e-6)
    assert np.all(np.abs(qd) < qd_max)


@pytest.mark.parametrize("q5", [0.02, 1e-4, 0.0])
def test_adaptive_dls_near_and_at_the_wrist_singularity(q5):
    rng = np.random.default_rng(4)
    q = np.array([0.3, -1.2, 1.1, -1.5, q5, 0.4])
    obs = _obs_at(q, rng)
    J = kin.jacobian(q)
    sv = np.linalg.svd(J, compute_uv=False)
    lam_max, eps = 0.05, 0.05
    assert sv[-1] < eps
    # Independent computation: the DLS normal equations with lambda^2 from the formula.
    lam2 = lam_max**2 * (1 - (sv[-1] / eps) ** 2)
    u = _u(obs, 10)
    expected = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), u)
    qd = AdaptiveDLS(gain=10, damping=lam_max, eps=eps).joint_velocities(obs)
    assert np.isfinite(qd).all()
    np.testing.assert_allclose(qd, expected, rtol=1e-7, atol=1e-10)
    # Bounded: each singular direction is amplified at most 1 / (2 lambda).
    assert np.linalg.norm(qd) <= np.linalg.norm(u) / (2 * np.sqrt(lam2)) + 1e-12
    if q5 == 1e-4:  # the pseudo-inverse blows up near it (at it, pinv drops the zero singular value)
        assert np.linalg.norm(qd) < 1e-2 * np.linalg.norm(np.linalg.pinv(J, rcond=1e-15) @ u)


def test_adaptive_dls_batch_and_bad_input():
    rng = np.random.default_rng(5)
    batch = np.stack([_generic_obs(rng) for _ in range(4)])
    ctrl = AdaptiveDLS(gain=3, damping=0.1, eps=0.2)
    np.testing.assert_allclose(ctrl.batch_joint_velocities(batch), [ctrl.joint_velocities(o) for o in batch],
                               atol=1e-12)  # fmt: skip
    J = kin.jacobian(np.zeros(6))  # a singular configuration (arm stretched, wrist aligned)
    assert np.isfinite(adaptive_dls_velocities(J, np.ones(6), 0.0, 0.05)).all()  # zero damping: pinv's rule
    for kwargs, match in (({"eps": 0}, "eps"), ({"damping": -1}, "damping"), ({"gain": np.nan}, "gain")):
        with pytest.raises(ValueError, match=match):
            AdaptiveDLS(**kwargs)
    assert "eps=0.2" in repr(ctrl)


def test_adaptive_dls_on_the_benchmark():
    recs = {
        (r["env_id"], r["policy"]): r
        for r in evaluate(
            env_ids=ur3_gym.ENV_IDS[1:],
            policies=["clik-pinv:gain=10", "clik-dls:gain=10,damping=0.05", "clik-adaptive-dls"],
            sims=("kinematic",),
            out=None,
            progress=False,
        )
    }
    circle, eight = ur3_gym.ENV_IDS[1:]
    # The circle stays far from every singularity: the adaptive DLS is the pseudo-inverse there, not the DLS.
    assert recs[(circle, "clik-adaptive-dls")]["rms_position_error_m"] == pytest.approx(
        recs[(circle, "clik-pinv:gain=10")]["rms_position_error_m"], rel=1e-6
    )
    # The figure-eight approaches the elbow singularity: damped only there, it beats the constant DLS.
    dls = recs[(eight, "clik-dls:gain=10,damping=0.05")]["rms_position_error_m"]
    assert recs[(eight, "clik-adaptive-dls")]["rms_position_error_m"] < 0.5 * dls
