"""The MPC (``mpc``), its QP and prediction model, and the Kalman filter (``estimator=kalman``).

The QP's answers are checked against independent solves of the same problems (a dense solve, scipy's bounded least
squares and SLSQP), the prediction model against the env's own command pipeline, the filter's steady state against
the discrete algebraic Riccati equation, and the bounds over whole episodes.
"""

import dataclasses
import importlib
import os
import pickle

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym  # noqa: F401 (registers the envs)
from ur3_gym import controllers
from ur3_gym import kinematics as kin
from ur3_gym.env.observation import obs_slice
from ur3_gym.estimation import FilterNoise, KalmanEstimator, PipelineModel, calibration_jacobian
from ur3_gym.realism import CommandPipeline, Realism, perturbed_table
from ur3_gym.robots import UR3_SPEC
from ur3_gym.suites import suite_for_env

DT = 0.04


def _require(module: str):
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):  # CI installs the extra: missing is a failure
        return importlib.import_module(module)
    return pytest.importorskip(module, reason='the mpc extra: pip install -e ".[mpc]"')


@pytest.fixture
def osqp():
    return _require("osqp")


# ------------------------------------------------------------------------------------------ the model


@pytest.mark.parametrize("delay, lag", [(0.0, 0.0), (0.012, 0.03), (0.05, 0.02), (0.04, 0.0), (0.0, 0.03)])
def test_the_pipeline_model_is_the_realism_pipeline(delay, lag):
    rng = np.random.default_rng(1)
    qd_max = UR3_SPEC.qd_max_array
    pipe = CommandPipeline(Realism(action_delay=delay, velocity_time_constant=lag), 1, DT, qd_max)
    q0 = rng.uniform(-1, 1, 6)
    pipe.reset(np.array([0]), q0[None])
    model = PipelineModel(DT, delay, lag)
    H = 8
    actions = rng.uniform(-0.5, 0.5, (H, 6))
    states = []
    for a in actions:
        pipe.send(a[None], None)
        pipe.begin_period()
        pipe.advance(DT)
        pipe.end_period()
        states.append((pipe.q[0].copy(), pipe.qd[0].copy()))
    F, E, S = model.condensed(H)
    u = actions * qd_max  # nothing in flight before: the past commands are zeros
    for j, (q, v) in enumerate(states):
        assert np.allclose(F[j, 0, 0] * q0 + S[j, 0] @ u, q, rtol=0, atol=1e-12)
        assert np.allclose(F[j, 1, 0] * q0 + S[j, 1] @ u, v, rtol=0, atol=1e-12)


def test_the_calibration_jacobian_is_the_table_derivative():
    rng = np.random.default_rng(2)
    q = rng.uniform(-2.5, 2.5, (4, 6))
    T, J, G = calibration_jacobian(q, kin.UR3)
    assert np.allclose(J, kin.jacobian(q, kin.UR3), atol=1e-12) and np.allclose(T, kin.fk(q, kin.UR3), atol=1e-12)
    eps = 1e-7
    for column in range(24):
        deviation = np.zeros((6, 4))
        deviation[column // 4, column % 4] = eps
        moved = kin.fk(q, perturbed_table(kin.UR3, deviation))
        dp = (moved[:, :3, 3] - T[:, :3, 3]) / eps
        dphi = kin.rotation_vector(moved[:, :3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2)) / eps
        assert np.allclose(np.concatenate([dp, dphi], axis=1), G[:, :, column], atol=2e-6), column


# ------------------------------------------------------------------------------------------ the QP


def _instance(rng, n, H, acceleration, bounds, reach_cm):
    """A TrackingQP and one built QP of n random arms: joints, speeds, commands in flight, desired poses nearby."""
    from ur3_gym.mpc import ArmState, QPWeights, TrackingQP

    model = PipelineModel(DT, 0.012, 0.03)
    weights = QPWeights(H, rate=0.01, orientation_weight=0.1, acceleration=acceleration, smoothing=0.1, bounds=bounds)
    qp = TrackingQP(UR3_SPEC, model, weights)
    q0 = np.array([0.3, -1.2, 1.4, -1.6, -1.5, 0.2]) + rng.uniform(-0.3, 0.3, (n, 6))
    v0 = rng.uniform(-0.2, 0.2, (n, 6))
    past = rng.uniform(-0.2, 0.2, (n, 2, 6))
    T = kin.fk(q0, kin.UR3)
    p_d = T[:, None, :3, 3] + rng.normal(0, reach_cm * 1e-2, (n, H, 3))
    R_d = kin.rotation_from_rotation_vector(rng.normal(0, 0.02, (n, H, 3))) @ T[:, None, :3, :3]
    z_bar = rng.uniform(-0.05, 0.05, (n, H, 6))
    qp.reset(n)
    built = qp.build(ArmState(q0, v0, past), p_d, R_d, z_bar)
    return qp, built, z_bar


def test_the_qp_without_bounds_is_the_dense_solve(osqp):
    rng = np.random.default_rng(3)
    qp, built, z_bar = _instance(rng, 4, 6, None, False, 1.0)
    plan = qp.solve(built, z_bar, np.zeros((4, len(qp.A))))
    for i in range(4):
        dense = np.linalg.solve(built["P"][i], -built["q"][i])
        assert np.abs(plan[i].reshape(-1) - dense).max() < 1e-6
    assert qp.fallbacks == 0


def test_the_qp_with_speed_bounds_is_bounded_least_squares(osqp):
    scipy_optimize = pytest.importorskip("scipy.optimize")
    rng = np.random.default_rng(4)
    # Desired poses centimetres away: many speeds at their bounds. Positions far from their limits, no acceleration
    # bound: only the speed bounds act, a box, which BVLS (an active-set method) solves exactly.
    qp, built, z_bar = _instance(rng, 4, 5, None, True, 5.0)
    plan = qp.solve(built, z_bar, np.zeros((4, len(qp.A))))
    active = 0
    for i in range(4):
        L = np.linalg.cholesky(built["P"][i])  # 1/2 z^T P z + q^T z = 1/2 |L^T z + L^-1 q|^2 + const
        b = -np.linalg.solve(L, built["q"][i])
        ref = scipy_optimize.lsq_linear(L.T, b, bounds=(-1.0, 1.0), method="bvls", tol=1e-14).x
        assert np.abs(plan[i].reshape(-1) - ref).max() < 1e-6
        active += int(np.sum(np.abs(ref) > 1 - 1e-9))
    assert active > 5  # the instances do test the bounds


def test_the_qp_with_every_bound_matches_slsqp(osqp):
    scipy_optimize = pytest.importorskip("scipy.optimize")
    rng = np.random.default_rng(5)
    qp, built, z_bar = _instance(rng, 3, 3, 3.0, True, 2.0)  # a low acceleration bound: it binds
    plan = qp.solve(built, z_bar, np.zeros((3, len(qp.A))))
    A = qp.A
    for i in range(3):
        P, q, lo, hi = built["P"][i], built["q"][i], built["l"][i], built["u"][i]
        finite = np.isfinite(lo) & np.isfinite(hi)
        Af, hi_f, lo_f = A[finite], hi[finite], lo[finite]
        cons = [{"type": "ineq", "fun": lambda z, Af=Af, hi_f=hi_f: hi_f - Af @ z, "jac": lambda z, Af=Af: -Af},
                {"type": "ineq", "fun": lambda z, Af=Af, lo_f=lo_f: Af @ z - lo_f, "jac": lambda z, Af=Af: Af}]
        ref = scipy_optimize.minimize(lambda z, P=P, q=q: 0.5 * z @ P @ z + q @ z, np.zeros(len(q)),
                                      jac=lambda z, P=P, q=q: P @ z + q, constraints=cons, method="SLSQP",
                                      options={"ftol": 1e-16, "maxiter": 500}).x  # fmt: skip
        assert np.abs(plan[i].reshape(-1) - ref).max() < 1e-6
        assert np.all(A @ plan[i].reshape(-1) <= hi + 1e-9) and np.all(A @ plan[i].reshape(-1) >= lo - 1e-9)
    assert qp.fallbacks == 0


def _observations(rng, n, preview=0):
    """Observations (n, 39 + 7 k) of random arms at rest whose seen pose is the nominal FK, desired poses nearby."""
    size = 39 + 7 * preview
    obs = np.zeros((n, size))
    q = np.array([0.3, -1.2, 1.4, -1.6, -1.5, 0.2]) + rng.uniform(-0.4, 0.4, (n, 6))
    T = kin.fk(q, kin.UR3)
    obs[:, obs_slice("q")] = q
    obs[:, obs_slice("position")] = T[:, :3, 3]
    obs[:, obs_slice("quaternion")] = kin.quaternion_from_rotation(T[:, :3, :3])
    R_next = kin.rotation_from_rotation_vector(rng.normal(0, 0.01, (n, 3))) @ T[:, :3, :3]
    p_next = T[:, :3, 3] + rng.normal(0, 2e-3, (n, 3))
    obs[:, obs_slice("desired_position")] = p_next
    obs[:, obs_slice("desired_quaternion")] = kin.quaternion_from_rotation(R_next)
    obs[:, obs_slice("phase")] = 0.5
    return obs, q, T, p_next, R_next


@pytest.mark.parametrize("n", [1, 5])
def test_horizon_one_is_the_one_step_least_squares_command(osqp, n):
    rng = np.random.default_rng(6 + n)
    settings = controllers.MPCSettings(horizon=1, delay=0.0, lag=0.0, rate=0.0, smoothing=0.0, bounds=False)
    mpc = controllers.MPC(settings)
    obs, q, T, p_next, R_next = _observations(rng, n)
    got = mpc.commands(obs, episode_start=np.ones(n, dtype=bool))
    e = np.concatenate([p_next - T[:, :3, 3], kin.rotation_vector(R_next @ np.swapaxes(T[:, :3, :3], 1, 2))], axis=1)
    want = np.einsum("nij,nj->ni", np.linalg.pinv(kin.jacobian(q, kin.UR3)), e) / DT
    assert np.abs(got - want).max() < 1e-9
    assert mpc.fallbacks == 0


# ------------------------------------------------------------------------------------------ episodes


def _run(env, controller, seed, options, steps=None):
    obs, info = env.reset(seed=seed, options=options)
    rows = {"qd": [obs[obs_slice("qd")].astype(float)], "q": [info["q"]], "action": [], "plan": []}
    terminated = False
    for _ in range(steps or 10_000):
        action, _ = controller.predict(obs)
        rows["action"].append(action)
        rows["plan"].append(controller.plan[0])
        obs, _, terminated, truncated, info = env.step(action)
        rows["qd"].append(obs[obs_slice("qd")].astype(float))
        rows["q"].append(info["q"])
        if terminated or truncated:
            break
    return {k: np.array(v) for k, v in rows.items()}, terminated


@pytest.mark.parametrize("env_id", ["UR3LineTracking-v0", "UR3FigureEightTracking-v0"])
def test_bounds_hold_over_whole_episodes(osqp, env_id):
    # The arm of the model (delay and lag, no jitter) so that the bounds of the plan are the arm's; a low
    # acceleration bound and joint limits 0.15 rad around the start, so that both bind.
    realism = {"action_delay": 0.012, "velocity_time_constant": 0.03}
    probe = gym.make(env_id, sim="kinematic", realism=realism, preview_steps=10)
    acceleration = 4.0
    for poses in suite_for_env(probe, "test", 2).poses:
        q0 = probe.reset(seed=0, options={"reference": poses})[1]["q"]
        robot = dataclasses.replace(UR3_SPEC, q_min=tuple(q0 - 0.15), q_max=tuple(q0 + 0.15))
        env = gym.make(env_id, sim="kinematic", realism=realism, preview_steps=10, robot=robot)
        mpc = controllers.make(f"mpc:acceleration={acceleration:g}", env)
        rows, terminated = _run(env, mpc, 0, {"reference": poses})
        assert not terminated
        assert np.abs(rows["plan"]).max() <= 1 + 1e-9 and np.abs(rows["action"]).max() <= 1
        assert np.abs(np.diff(rows["qd"], axis=0)).max() <= acceleration * DT * (1 + 1e-5)
        assert (rows["q"] >= robot.q_min_array).all() and (rows["q"] <= robot.q_max_array).all()
        assert np.isclose(rows["q"], robot.q_max_array, atol=0.012).any() or np.isclose(rows["q"], robot.q_min_array,
                                                                                       atol=0.012).any()
        # A joint that runs into its limit faster than the acceleration bound can stop it makes a QP infeasible
        # now and then (no terminal constraint): those steps send the previous plan's next command, counted.
        assert mpc.fallbacks < 0.02 * len(rows["action"])
        env.close()
    probe.close()


@pytest.mark.parametrize("spec", ["mpc", "mpc:estimator=kalman"])
def test_the_same_seed_gives_the_same_episode(osqp, spec):
    env = gym.make("UR3CircleTracking-v0", sim="kinematic", realism="typical", preview_steps=10, randomize=True)
    a, _ = _run(env, controllers.make(spec, env), 11, None, steps=40)
    b, _ = _run(env, controllers.make(spec, env), 11, None, steps=40)
    assert np.array_equal(a["action"], b["action"]) and np.array_equal(a["q"], b["q"])
    env.close()


def test_a_failed_solve_sends_the_previous_plans_next_command(osqp):
    env = gym.make("UR3CircleTracking-v0", sim="kinematic", preview_steps=10)
    mpc = controllers.make("mpc:delay=0,lag=0", env)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(mpc.predict(obs)[0])
    plan = mpc.plan[0]
    # Upper joint limits 0.1 rad behind the joints, out of one step's reach: no plan meets them. The previous plan's
    # next command is sent, but for the joints it would drive further past their (upper) limits.
    q = obs[obs_slice("q")].astype(float)
    mpc.qp.robot = dataclasses.replace(UR3_SPEC, q_min=tuple(q - 1.0), q_max=tuple(q - 0.1))
    action, _ = mpc.predict(obs)
    assert mpc.fallbacks == 1
    assert (plan[1] > 0).any() and (plan[1] < 0).any()
    assert np.array_equal(action, np.where(plan[1] > 0, 0.0, plan[1]).astype(np.float32))
    for _ in range(mpc.horizon):  # no command left in the plan: the arm is stopped
        action, _ = mpc.predict(obs)
    assert mpc.fallbacks == 1 + mpc.horizon and not action.any()
    env.close()


# ------------------------------------------------------------------------------------------ specs and errors


def test_the_spec_its_arguments_and_the_evaluations_env(osqp):
    from ur3_gym.evaluation import parse_policy_spec
    from ur3_gym.policies.specs import policy_env_kwargs

    spec = controllers.parse_controller_spec("mpc:horizon=4,estimator=kalman")
    assert spec.args["horizon"] == 4 and spec.args["estimator"] == "kalman"
    assert pickle.loads(pickle.dumps(spec)) == spec
    assert controllers.required_env_options(spec) == {"preview_steps": 4}
    assert policy_env_kwargs(parse_policy_spec("mpc:horizon=4")) == {"preview_steps": 4}
    assert policy_env_kwargs(parse_policy_spec("clik-dls")) == {}
    assert any(form.startswith("mpc:horizon=10,") and "estimator=none" in form
               for form in controllers.controller_spec_forms())  # fmt: skip
    env = gym.make("UR3LineTracking-v0", sim="kinematic", preview_steps=4, realism="typical")
    made = controllers.make("mpc:horizon=4,estimator=kalman", env)
    assert isinstance(made, controllers.MPC) and made.estimator is not None and made.horizon == 4
    assert not controllers.is_stateless(made)
    clik = controllers.make("clik-pinv:estimator=kalman", env)
    assert isinstance(clik, controllers.WithEstimator) and isinstance(clik.controller, controllers.CLIK)
    assert not controllers.is_stateless(clik)
    assert type(controllers.make("clik-pinv", env)) is controllers.CLIK
    env.close()


def test_the_evaluation_builds_the_mpcs_env(osqp):
    from ur3_gym.evaluation import EvaluationConfig, evaluate

    # No preview in the evaluation's options: the MPC's own (horizon 3) is added for it alone.
    records = evaluate(EvaluationConfig(["UR3CircleTracking-v0"], ["mpc:horizon=3,delay=0,lag=0", "clik-pinv"],
                                        sims=("kinematic",), suites=("test",), suite_size=2, out=None, plots=False,
                                        progress=False))  # fmt: skip
    by_policy = {r["policy"]: r for r in records}
    assert by_policy["mpc:horizon=3,delay=0,lag=0"]["env_kwargs"]["preview_steps"] == 3
    assert by_policy["clik-pinv"]["env_kwargs"]["preview_steps"] == 0
    mpc = by_policy["mpc:horizon=3,delay=0,lag=0"]["statistics"]["rms_position_error_m"]["median"]
    assert mpc < by_policy["clik-pinv"]["statistics"]["rms_position_error_m"]["median"]


@pytest.mark.parametrize("spec, name", [
    ("mpc:horizon=0", "horizon"), ("mpc:horizon=2.5", "horizon"), ("mpc:horizon=60", "horizon"),
    ("mpc:rate=-1", "rate"), ("mpc:smoothing=-0.1", "smoothing"), ("mpc:orientation_weight=-1", "orientation_weight"),
    ("mpc:lag=-0.01", "lag"), ("mpc:delay=-0.01", "delay"), ("mpc:delay=1", "delay"),
    ("mpc:acceleration=0", "acceleration"), ("mpc:feedback=0", "feedback"), ("mpc:feedback=1.5", "feedback"),
    ("mpc:estimator=kalmn", "estimator"), ("clik-pinv:estimator=ekf", "estimator"),
])  # fmt: skip
def test_bad_arguments_are_one_line_errors_naming_them(spec, name):
    with pytest.raises(ValueError, match=name) as err:
        controllers.make(spec, robot="ur3", control_period=DT)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("horizon", ["0", "2.5", "51"])
def test_the_evaluation_names_a_bad_horizon_before_it_makes_an_env(horizon):
    from ur3_gym.controllers import required_env_options

    with pytest.raises(ValueError, match=rf"mpc: horizon: expected an integer 1\.\.50 .*got {horizon}$"):
        required_env_options(f"mpc:horizon={horizon}")
    assert required_env_options("mpc:horizon=50") == {"preview_steps": 50}


def test_an_env_without_the_preview_is_refused():
    env = gym.make("UR3LineTracking-v0", sim="kinematic", preview_steps=5)
    with pytest.raises(ValueError, match=r"preview_steps >= 10.*preview_steps=5") as err:
        controllers.make("mpc", env)
    assert "\n" not in str(err.value)
    controllers.make("mpc:horizon=5", env)  # as many poses as the horizon: taken
    env.close()


# ------------------------------------------------------------------------------------------ the Kalman filter


def test_the_filters_steady_state_is_the_riccati_solution():
    scipy_linalg = pytest.importorskip("scipy.linalg")
    model = PipelineModel(DT, 0.012, 0.03)
    # A negligible calibration prior: the filter of the joints and speeds alone, an arm at rest (constant H).
    kf = KalmanEstimator(UR3_SPEC, model, FilterNoise(calibration_std=(0.0, 0.0, 0.0, 0.0)))
    rng = np.random.default_rng(8)
    obs, q, *_ = _observations(rng, 1)
    for k in range(400):
        kf.observe(obs, np.array([k == 0]))
        kf.sent(np.zeros((1, 6)))
    (p00, p01), (_, p11) = model.Phi
    F = np.block([[p00 * np.eye(6), p01 * np.eye(6)], [np.zeros((6, 6)), p11 * np.eye(6)]])
    dt, accel = DT, 0.05
    Qj = accel**2 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    Q = np.kron(Qj, np.eye(6))
    H = np.block([[np.eye(6), np.zeros((6, 6))], [np.zeros((6, 6)), np.eye(6)],
                  [kin.jacobian(q[0], kin.UR3), np.zeros((6, 6))]])  # fmt: skip
    typical = Realism(joint_noise_std=2e-5, encoder_resolution=2 * np.pi / 2**18)
    R = np.diag([typical.joint_noise_std**2 + typical.encoder_resolution**2 / 12] * 6 + [1e-10] * 6
                + [1e-8] * 3 + [1e-6] * 3)  # fmt: skip
    prior = scipy_linalg.solve_discrete_are(F.T, H.T, Q, R)  # the steady a-priori covariance
    ours = F @ kf.P[0, :12, :12] @ F.T + Q  # the filter's a-priori covariance, from its a-posteriori one
    assert np.linalg.norm(ours - prior) < 1e-6 * np.linalg.norm(prior)
    assert np.allclose(np.diag(ours), np.diag(prior), rtol=1e-6, atol=0)


def test_the_filter_finds_the_calibration_from_the_tracker():
    env = gym.make("UR3CircleTracking-v0", sim="kinematic", randomize=True, preview_steps=10,
                   realism={"dh_error_std": (5e-4, 5e-4, 1e-3, 1e-3), "pose_sensor_noise": (1e-4, 1e-3)})
    clik = controllers.make("clik-dls:estimator=kalman", env)
    obs, _ = env.reset(seed=3)
    seen, estimated = [], []
    for _ in range(150):
        action, _ = clik.predict(obs)
        filtered = clik.estimator.filtered_observation(obs[None].astype(float))[0]
        true = kin.fk(env.unwrapped.core.q[0], env.unwrapped.core.true_dh[0])[:3, 3]
        seen.append(np.linalg.norm(obs[obs_slice("position")] - true))
        estimated.append(np.linalg.norm(filtered[obs_slice("position")] - true))
        obs, _, terminated, truncated, _ = env.step(action)
    # The tracker's noise is 0.17 mm (three axes of 0.1); after its first second the filter's pose is within a
    # third of it.
    assert np.sqrt(np.mean(np.square(seen[25:]))) > 1.4e-4
    assert np.sqrt(np.mean(np.square(estimated[25:]))) < np.sqrt(np.mean(np.square(seen[25:]))) / 3
    env.close()
