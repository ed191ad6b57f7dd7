"""Classical controllers on the benchmark and their control laws (the evaluation itself: test_evaluation.py)."""

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym  # noqa: F401
from ur3_gym import controllers
from ur3_gym import kinematics as kin
from ur3_gym.controllers import CLIK, AdaptiveDLS, AnalyticIK, adaptive_dls_velocities
from ur3_gym.env.observation import OBS_SIZE, obs_slice
from ur3_gym.evaluation import EvaluationConfig, evaluate, parse_policy_spec, run_episode
from ur3_gym.policies.residual import ResidualPolicy
from ur3_gym.robots import ROBOTS, UR3_SPEC, resolve_robot


@pytest.fixture(scope="module")
def kinematic_records():
    return {
        (r["env_id"], r["policy"]): r
        for r in evaluate(
            EvaluationConfig(
                policies=["analytic-ik", "clik-pinv:gain=10", "clik-transpose:gain=10",
                          "clik-dls:gain=10,damping=0.05"],
                sims=("kinematic",),
                out=None,
                progress=False,
            )
        )  # fmt: skip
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
    np.testing.assert_allclose(ctrl.velocities(batch), [ctrl.joint_velocities(o) for o in batch],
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
            EvaluationConfig(
                env_ids=ur3_gym.ENV_IDS[1:],
                policies=["clik-pinv:gain=10", "clik-dls:gain=10,damping=0.05", "clik-adaptive-dls"],
                sims=("kinematic",),
                out=None,
                progress=False,
            )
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


# ------------------------------------------------------------------------------------------- the registry

REGISTRY_SPECS = {
    "analytic-ik": (AnalyticIK, {}),
    "clik-pinv:gain=10": (CLIK, {"method": "pinv", "gain": 10.0}),
    "clik-transpose:gain=1": (CLIK, {"method": "transpose", "gain": 1.0}),
    "clik-dls:gain=10,damping=0.05": (CLIK, {"method": "dls", "gain": 10.0, "damping": 0.05}),
    "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05": (AdaptiveDLS, {"gain": 10.0, "damping": 0.05, "eps": 0.05}),
}


def _settings(ctrl, keys):
    """The attributes ``keys`` of a controller (its scalar gain as a float), to compare with what was asked for."""
    return {k: float(ctrl.gain[0]) if k == "gain" else getattr(ctrl, k) if k != "robot" else ctrl.robot.name
            for k in keys}  # fmt: skip


@pytest.mark.parametrize("spec", REGISTRY_SPECS)
def test_make_builds_each_builtin_for_a_single_a_wrapped_and_the_vector_env(spec):
    cls, args = REGISTRY_SPECS[spec]
    # A non-default robot and control frequency, so that a controller configured with the defaults is caught.
    single = gym.make("UR3CircleTracking-v0", sim="kinematic", robot="ur5e", control_freq=50.0)
    wrapped = gym.wrappers.ClipAction(gym.make("UR3CircleTracking-v0", sim="kinematic", robot="ur5e",
                                               control_freq=50.0))  # fmt: skip
    vector = gym.make_vec("UR3CircleTracking-v0", 3, vectorization_mode="vector_entry_point", sim="kinematic",
                          robot="ur5e", control_freq=50.0)  # fmt: skip
    try:
        obs, _ = single.reset(seed=2)
        batch, _ = vector.reset(seed=2)
        expected = {"robot": "UR5e", "control_period": 0.02, "control_mode": "velocity", **args}
        # The same law, built by hand, is the independent reference for the actions.
        by_hand = cls(**args, robot=ROBOTS["ur5e"], control_period=0.02)
        for env in (single, wrapped, vector):
            ctrl = controllers.make(spec, env)
            assert type(ctrl) is cls
            assert _settings(ctrl, expected) == expected
            assert ctrl.robot is single.unwrapped.robot
            np.testing.assert_array_equal(ctrl.predict(obs)[0], by_hand.predict(obs)[0])
            np.testing.assert_array_equal(ctrl.predict(batch)[0], by_hand.predict(batch)[0])
        # Without an env: from a robot (name or RobotSpec) and a control period.
        for robot in ("ur5e", ROBOTS["ur5e"]):
            ctrl = controllers.make(spec, robot=robot, control_period=0.02)
            assert _settings(ctrl, expected) == expected
    finally:
        single.close()
        wrapped.close()
        vector.close()


def test_make_and_parse_controller_spec_refuse_bad_input():
    with pytest.raises(ValueError, match="unknown controller 'clik-dsl'.*Did you mean clik-dls"):
        controllers.make("clik-dsl", robot="ur3", control_period=0.04)
    with pytest.raises(ValueError, match=r"key in \['gain'\], got 'damping=2'"):
        controllers.parse_controller_spec("clik-pinv:damping=2")
    with pytest.raises(ValueError, match="expected a number for gain, got 'ten'"):
        controllers.parse_controller_spec("clik-pinv:gain=ten")
    with pytest.raises(ValueError, match="gain: expected finite K >= 0"):  # the constructor's own check
        controllers.make("clik-pinv:gain=-1", robot="ur3", control_period=0.04)
    env = gym.make("UR3LineTracking-v0", sim="kinematic")
    try:
        with pytest.raises(ValueError, match="not both"):
            controllers.make("analytic-ik", env, robot="ur3")
        with pytest.raises(ValueError, match="not both"):
            controllers.make("analytic-ik", env, control_mode="position")
    finally:
        env.close()
    with pytest.raises(ValueError, match="expected an env, or robot and control_period"):
        controllers.make("analytic-ik", robot="ur3")
    with pytest.raises(TypeError, match="expected a ur3_gym tracking env"):
        controllers.make("analytic-ik", gym.make("CartPole-v1"))
    # The evaluation's controllers are the registry's: each of its names parses as a spec of the controllers' kind.
    from ur3_gym.policies.specs import POLICY_KINDS, policy_kind

    kinds = {name: policy_kind(parse_policy_spec(name)) for name in controllers.BUILTIN_CONTROLLERS}
    assert set(kinds.values()) == {POLICY_KINDS["controller"]} and "mpc" in kinds
    assert parse_policy_spec("clik-dls:gain=3").args == controllers.parse_controller_spec("clik-dls:gain=3").args


def test_control_mode_is_stored_and_leaves_the_action_as_it_is():
    rng = np.random.default_rng(6)
    obs = _generic_obs(rng)
    for spec in REGISTRY_SPECS:
        velocity = controllers.make(spec, robot="ur3", control_period=0.04)
        position = controllers.make(spec, robot="ur3", control_period=0.04, control_mode="position")
        assert (velocity.control_mode, position.control_mode) == ("velocity", "position")
        # In position mode the env moves the joints by a * qd_max * dt in the period: the same q_dot * dt.
        np.testing.assert_array_equal(position.predict(obs)[0], velocity.predict(obs)[0])
    with pytest.raises(ValueError, match=r"control_mode: expected one of \['velocity', 'position'\], got 'torque'"):
        AnalyticIK(control_mode="torque")


def test_robot_is_a_name_or_a_robot_spec_everywhere():
    assert AnalyticIK(robot="ur5e").robot is ROBOTS["ur5e"]
    assert CLIK("dls", robot="UR10").robot is ROBOTS["ur10"]
    assert AdaptiveDLS(robot=ROBOTS["ur16e"]).robot is ROBOTS["ur16e"]
    assert resolve_robot("ur3e") is ROBOTS["ur3e"] and resolve_robot(UR3_SPEC) is UR3_SPEC
    with pytest.raises(ValueError, match=r"robot: expected one of \[.*'ur5e'.*\], got 'ur6'"):
        AnalyticIK(robot="ur6")
    with pytest.raises(TypeError, match="robot: expected a model name .* or a RobotSpec, got int 5"):
        resolve_robot(5)
    # The name's robot drives its own arm: the analytic IK tracks the UR5e env exactly.
    env = gym.make("UR3CircleTracking-v0", sim="kinematic", robot="ur5e")
    try:
        ctrl = AnalyticIK(robot="ur5e", control_period=env.unwrapped.dt)
        obs, _ = env.reset(seed=0)
        for _ in range(10):
            obs, _, _, _, info = env.step(ctrl.predict(obs)[0])
        assert info["position_error"] < 1e-6
    finally:
        env.close()


def test_a_controller_of_another_robot_is_refused_by_the_evaluation():
    env = gym.make("UR3CircleTracking-v0", sim="kinematic", robot="ur10")
    try:
        with pytest.raises(ValueError, match="built for the robot UR3, but the env simulates the UR10"):
            run_episode(env, CLIK("dls", control_period=env.unwrapped.dt), seed=0)
        # A residual policy carries its base's robot.
        residual = ResidualPolicy(AnalyticIK(), AnalyticIK(robot="ur5"), 0.1)
        with pytest.raises(ValueError, match="built for the robot UR5, but the env simulates the UR10"):
            run_episode(env, residual, seed=0)
        # Same name, other model: refused too.
        tweaked = dataclasses.replace(ROBOTS["ur10"], qd_max=(1.0,) * 6)
        with pytest.raises(ValueError, match="UR10, another model than the env's of that name"):
            controllers.check_robot(AnalyticIK(robot=tweaked), env)
        # Built from the env (or for its robot): accepted, and the episode runs.
        for ctrl in (controllers.make("analytic-ik", env), AnalyticIK(robot="ur10", control_period=0.04)):
            episode = run_episode(env, ctrl, seed=0)
            assert episode.position_error.max() < 1e-6
    finally:
        env.close()
