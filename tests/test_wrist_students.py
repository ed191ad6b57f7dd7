"""Students near the wrist singularity: the nominal steps they read (``StudentFeatures``' ``kinematics``).

A student of the privileged teacher on near-singular wrist references drifted off at 150-300 mm (median RMS)
where its teacher tracks at 0.15 mm: its MLP did not learn the teacher's ``J(q)^-1 e`` over the configurations
of those references (whatever the joints' encoding, the loss, the labels' scaling, the takeover or the width).
Given each frame's nominal damped least-squares steps, it tracks them within millimetres after a short fit.
"""

import csv
import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

import ur3_gym  # noqa: F401
from ur3_gym import kinematics as kin
from ur3_gym.env.observation import obs_slice
from ur3_gym.imitation.teachers import jacobian_tables
from ur3_gym.policies.exported import export_model, load_network
from ur3_gym.policies.students import (
    DAgger,
    StudentFeatures,
    kinematic_scale,
    make_student,
    nominal_kinematics,
)
from ur3_gym.robots import UR3_SPEC
from ur3_gym.training.students import ImitationSettings, train_imitation

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ENV = "UR3LineTracking-v0"  # its near-singular references pass 0.5 to 3 deg from the wrist singularity
TEACHER = "privileged-clik:horizon=2,eps=0.01,damping=0.01"  # the near-singular students' teacher
DT = 0.04


def _states(n=64, seed=0, **kwargs):
    """Observations of near-singular line references, the arm a few steps off its start (random commands)."""
    env = gym.make_vec(ENV, num_envs=n, vectorization_mode="vector_entry_point", sim="kinematic", randomize=True,
                       reference_distribution="near-singular", **kwargs)  # fmt: skip
    try:
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(3):
            obs, *_ = env.step(rng.uniform(-0.05, 0.05, (n, 6)).astype(np.float32))
        return obs
    finally:
        env.close()


def test_the_nominal_steps_are_the_damped_least_squares_steps_of_the_nominal_jacobian():
    obs = _states()
    kinematics = nominal_kinematics(UR3_SPEC, DT)
    space = gym.spaces.Box(-np.inf, np.inf, (obs.shape[1],), np.float32)
    steps = StudentFeatures(space, kinematics=kinematics).steps(torch.as_tensor(obs)).numpy()
    q, n, dh = obs[:, obs_slice("q")].astype(float), len(obs), UR3_SPEC.dh
    _, J = jacobian_tables(q, *(np.tile(np.asarray(getattr(dh, c)), (n, 1)) for c in ("d", "a", "alpha", "offset")))
    Q = obs[:, obs_slice("quaternion")].astype(float)
    Q_next = obs[:, obs_slice("desired_quaternion")].astype(float)
    e = np.concatenate([obs[:, obs_slice("desired_position")] - obs[:, obs_slice("position")],
                        2 * kin.quaternion_error(Q_next / np.linalg.norm(Q_next, axis=1, keepdims=True),
                                                 Q / np.linalg.norm(Q, axis=1, keepdims=True))], axis=1)  # fmt: skip
    twist = np.concatenate([obs[:, obs_slice("desired_linear_velocity")],
                            obs[:, obs_slice("desired_angular_velocity")]], axis=1)  # fmt: skip
    A = np.transpose(J, (0, 2, 1)) @ J + 0.01**2 * np.eye(6)
    qd_max = UR3_SPEC.qd_max_array
    for u, units, got in ((e, DT * qd_max, steps[:, :6]), (twist, qd_max, steps[:, 6:])):
        want = np.linalg.solve(A, np.einsum("nji,nj->ni", J, u)[..., None])[..., 0] / units
        np.testing.assert_allclose(got, np.clip(want, -5, 5), rtol=1e-4, atol=1e-6)
    assert np.abs(steps).max() > 0.01  # states off their path: the steps are not all zero


def test_a_student_with_nominal_steps_saves_loads_and_exports_as_its_model(tmp_path):
    obs = np.concatenate([_states(8), _states(8, seed=1), np.zeros((8, 12), np.float32)], axis=1)
    kinematics = nominal_kinematics(UR3_SPEC, DT)
    kinematics["scale"] = kinematic_scale(obs, kinematics, commands=2)
    assert len(kinematics["scale"]) == 24 and min(kinematics["scale"]) >= 0.01
    model = make_student("dagger", frame_stack=2, command_history=2, seed=0, kinematics=kinematics)
    assert model.policy.features_extractor.features_dim == obs.shape[1] + 24 + 24
    model.save(tmp_path / "s.zip")
    action = model.predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(DAgger.load(tmp_path / "s.zip").predict(obs, deterministic=True)[0], action)
    for suffix, kind in ((".pt", "torchscript"), (".onnx", "onnx")):  # ONNX: the unrolled Cholesky solve
        network = load_network(export_model(tmp_path / "s.zip", tmp_path / f"s{suffix}"), kind)
        np.testing.assert_allclose(network.predict(obs)[0], action, rtol=1e-4, atol=1e-6)


def test_a_student_without_kinematics_reads_what_it_read_before():
    space = gym.spaces.Box(-np.inf, np.inf, (39,), np.float32)
    assert StudentFeatures(space).features_dim == 39 + 12
    assert "kinematics" not in make_student("dagger").policy_kwargs["features_extractor_kwargs"]


# The budget of the regression test below: 32 envs, 3 DAgger rounds of one episode each, 2,000 gradient steps a
# round, on the realistic arm (typical realism), the best round on 10 near-singular validation references (about
# 35 s on one core). Measured, seeds 0 / 1 / 2: a validation median of 4.9 / 1.7 / 4.0 mm with the nominal steps;
# 125 / 121 / 158 mm without them (kinematic_features=False: the students before them).
SMALL = ImitationSettings(n_envs=32, rounds=3, fit_steps=2000, frame_stack=2, command_history=2, validation_size=10,
                          validation_suite="near-singular-validation")  # fmt: skip
BOUND_M = 0.020


def _best_validation_median(run_dir) -> float:
    with (run_dir / "eval" / "curve.csv").open() as f:
        return min(float(row["rms_position_error_m"]) for row in csv.DictReader(f))


def test_a_student_fitted_briefly_on_near_singular_wrist_references_tracks_them(tmp_path):
    # The near-singular students' recipe (baselines/imitation_runs.sh), on a budget of seconds.
    env_kwargs = {"sim": "kinematic", "realism": "typical", "reference_distribution": "near-singular"}
    train_imitation("dagger", ENV, tmp_path / "run", expert=TEACHER, seed=0, env_kwargs=env_kwargs,
                    settings=dataclasses.replace(SMALL))  # fmt: skip
    median = _best_validation_median(tmp_path / "run")
    assert median < BOUND_M, f"validation median RMS {median * 1e3:.1f} mm"
