"""Imitation: students (ur3_gym.imitation.learners), experts and the privileged teacher (teachers), train.py."""

import pathlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

import ur3_gym  # noqa: F401
from ur3_gym import controllers, suites
from ur3_gym.controllers import DelayCompensatedCLIK
from ur3_gym.env.observation import obs_slice
from ur3_gym.imitation.learners import DAggerConfig, FitConfig, LabelCollector, dagger, fit, training_loss
from ur3_gym.imitation.teachers import ControllerExpert, PrivilegedTeacher, jacobian_tables, make_expert
from ur3_gym.policies.algorithms import saved_algorithm
from ur3_gym.policies.io import History
from ur3_gym.policies.specs import make_policy, parse_policy_spec, policy_env_kwargs
from ur3_gym.policies.students import BC, DAgger, StudentPolicy, make_student, normalisation
from ur3_gym.robots import UR3_SPEC

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = "UR3CircleTracking-v0"


def _venv(n, **kwargs):
    return gym.make_vec(ENV, num_envs=n, vectorization_mode="vector_entry_point", sim="kinematic", randomize=True,
                        autoreset_mode="SameStep", **kwargs)  # fmt: skip


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_bc_fits_a_fixed_batch_of_expert_labels_below_1e6_and_its_zip_predicts_the_same(tmp_path):
    venv = _venv(16)
    expert = make_expert("clik-adaptive-dls:gain=10,damping=0.05,eps=0.05", venv)
    X, Y, _ = LabelCollector(venv, expert, seed=3).collect(16)  # 256 states of the expert's own episodes
    # tolerance: float64 labels stored as float32
    np.testing.assert_allclose(Y, controllers.make("clik-adaptive-dls", venv).predict(X)[0], atol=1e-6)
    mean, scale = normalisation(X)
    model = make_student("bc", mean=mean, scale=scale, seed=0)
    before = training_loss(model, X, Y)
    loss = fit(model, X, Y, FitConfig(steps=1500, batch_size=256, learning_rate=3e-3, final_learning_rate=1e-5))
    assert loss < 1e-6 and loss < before / 1000, (before, loss)
    path = tmp_path / "bc.zip"
    model.save(path)
    assert saved_algorithm(path) == "bc"
    reloaded = BC.load(path, device="cpu")
    np.testing.assert_array_equal(reloaded.predict(X, deterministic=True)[0], model.predict(X, deterministic=True)[0])
    policy = make_policy(parse_policy_spec(f"bc:{path}"), gym.make(ENV, sim="kinematic"))
    np.testing.assert_array_equal(policy.predict(X, deterministic=True)[0], model.predict(X, deterministic=True)[0])
    with pytest.raises(ValueError, match="saved by BC"):
        parse_policy_spec(f"ppo:{path}")
    with pytest.raises(ValueError, match="saved by BC"):
        parse_policy_spec(f"dagger:{path}")
    with pytest.raises(NotImplementedError, match="regression"):
        model.learn(10)


@pytest.mark.parametrize("spec", ["clik-adaptive-dls", "analytic-ik"])
def test_dagger_aggregates_the_experts_labels_of_the_states_the_student_visits(spec):
    venv = _venv(8)
    collector = LabelCollector(venv, make_expert(spec, venv), seed=0)
    model = make_student("dagger", seed=0)
    config = DAggerConfig(rounds=3, steps_per_round=40, beta_decay=0.5, fit=FitConfig(steps=20, batch_size=64))
    X, Y, records = dagger(collector, model, config)
    assert len(X) == len(Y) == 3 * 40 * 8 and [r["beta"] for r in records] == [1.0, 0.5, 0.25]
    assert records[0]["expert_fraction"] == 1.0 and records[2]["expert_fraction"] < 0.5
    # The labels are the controller's own actions on every stored state, the student's states included.
    reference = controllers.make(spec, venv)
    labels = np.stack([reference.predict(x)[0] for x in X])
    np.testing.assert_allclose(Y, labels, atol=2e-6)  # tolerance: float64 labels stored as float32
    # The student drove: its rounds visit states the expert's own episodes never reach (larger errors).
    err = np.linalg.norm(X[:, obs_slice("position_error")], axis=1)
    assert err[-320:].mean() > 10 * err[:320].mean()


def test_stateful_expert_is_called_once_per_step_and_models_the_commands_the_arm_received():
    delay = 0.012
    venv = _venv(4, realism={"action_delay": delay})
    expert = make_expert(f"clik-delay-compensated:delay={delay}", venv)
    assert isinstance(expert, ControllerExpert) and isinstance(expert.controller, DelayCompensatedCLIK)
    twin = controllers.make(f"clik-delay-compensated:delay={delay}", venv)
    obs, _ = venv.reset(seed=0)
    start = np.ones(4, dtype=bool)
    rng = np.random.default_rng(0)
    for _ in range(30):
        label = expert.act(obs, start)
        np.testing.assert_array_equal(label, twin.predict(obs, episode_start=start)[0])
        sent = np.clip(label + 0.1 * rng.standard_normal(label.shape), -1, 1).astype(np.float32)  # not the label
        expert.executed(sent)
        twin.executed(sent)  # the twin told the same
        np.testing.assert_allclose(expert.controller.pending_commands[:, 0], sent * twin.robot.qd_max_array)
        obs, _, term, trunc, _ = venv.step(sent)
        start = term | trunc


def test_jacobian_tables_is_the_kinematics_jacobian_for_each_rows_table():
    rng = np.random.default_rng(1)
    q = rng.uniform(-3, 3, (5, 6))
    from ur3_gym import kinematics as kin
    from ur3_gym.realism import perturbed_table

    tables = [perturbed_table(kin.UR3, rng.normal(0, 1e-2, (6, 4))) for _ in range(5)]
    d, a, alpha, off = (np.array([getattr(t, c) for t in tables]) for c in ("d", "a", "alpha", "offset"))
    T, J = jacobian_tables(q, d, a, alpha, off)
    for i, t in enumerate(tables):
        np.testing.assert_allclose(T[i], kin.fk(q[i], t), atol=1e-12)
        np.testing.assert_allclose(J[i], kin.jacobian(q[i], t), atol=1e-12)


def _suite_rms(spec, realism, n=12, seed=1_000_000):
    env = gym.make(ENV, sim="kinematic")
    refs = suites.suite_for_env(env, "test", n).poses
    venv = _venv(n, realism=realism)
    expert = make_expert(spec, venv)
    obs, _ = venv.reset(seed=seed, options={"reference": list(refs)})
    start, active = np.ones(n, dtype=bool), np.ones(n, dtype=bool)
    sq, steps = np.zeros(n), np.zeros(n)
    while active.any():
        action = expert.act(obs, start, venv.unwrapped.privileged() if expert.privileged else None)
        obs, _, term, trunc, info = venv.step(action)
        expert.executed(action)
        done = term | trunc
        err = np.where(done, info["final_info"]["position_error"] if done.any() else 0, info["position_error"])
        sq[active] += err[active] ** 2
        steps[active] += 1
        active &= ~done
        start = done
    return np.sqrt(sq / steps)


def test_privileged_teacher_reads_the_truth_and_beats_the_controllers_that_cannot():
    with pytest.raises(ValueError, match="truth"):
        PrivilegedTeacher(UR3_SPEC, 0.04).act(np.zeros((1, 39)), np.ones(1, bool))
    # On the ideal arm, one-step horizon: the dead-beat IK (the analytic IK's tracking).
    ideal = _suite_rms("privileged-clik:horizon=1", "ideal")
    assert np.median(ideal) < 1e-7
    # Under the typical realism it knows the calibration, the true joints and the delay and lag.
    teacher = _suite_rms("privileged-clik", "typical")
    best_classical = min(np.median(_suite_rms(s, "typical")) for s in ("clik-pinv:gain=10", "clik-adaptive-dls",
                                                                          "clik-delay-compensated:delay=0.012"))
    assert np.median(teacher) < 0.5 * best_classical, (np.median(teacher), best_classical)


def test_frame_stack_student_loads_as_a_policy_that_keeps_its_history(tmp_path):
    model = make_student("dagger", frame_stack=3, seed=0)
    path = tmp_path / "s.zip"
    model.save(path)
    assert saved_algorithm(path) == "dagger"
    env = gym.make(ENV, sim="kinematic")
    policy = make_policy(parse_policy_spec(f"dagger:{path}"), env)
    assert isinstance(policy, StudentPolicy) and isinstance(policy.model, DAgger)
    obs0, _ = env.reset(seed=0)
    a0, _ = policy.predict(obs0, episode_start=np.array([True]))
    np.testing.assert_array_equal(a0, model.predict(np.tile(obs0, 3), deterministic=True)[0])
    obs1, *_ = env.step(a0)
    a1, _ = policy.predict(obs1, episode_start=np.array([False]))
    np.testing.assert_array_equal(a1, model.predict(np.concatenate([obs0, obs0, obs1]), deterministic=True)[0])
    stack = History(2)
    first = stack.push(np.stack([obs0, obs1]))  # row 0 at phase 0 starts afresh by itself
    np.testing.assert_array_equal(first, np.stack([np.tile(obs0, 2), np.tile(obs1, 2)]))


def test_a_student_with_command_history_remembers_the_actions_it_took(tmp_path):
    model = make_student("dagger", frame_stack=2, seed=0, command_history=2)
    assert model.observation_space.shape == (2 * 39 + 2 * 6,) and model.frame_stack == 2
    assert model.command_history == 2
    path = tmp_path / "s.zip"
    model.save(path)
    env = gym.make(ENV, sim="kinematic")
    policy = make_policy(parse_policy_spec(f"dagger:{path}"), env)
    assert isinstance(policy, StudentPolicy) and policy.model.command_history == 2  # saved with the model
    obs0, _ = env.reset(seed=0)
    a0, _ = policy.predict(obs0, episode_start=np.array([True]))
    no_command = np.zeros(12, np.float32)
    np.testing.assert_array_equal(a0, model.predict(np.concatenate([obs0, obs0, no_command]), deterministic=True)[0])
    obs1, *_ = env.step(a0)
    a1, _ = policy.predict(obs1, episode_start=np.array([False]))
    first = np.concatenate([np.zeros(6, np.float32), np.clip(a0, -1, 1)])  # oldest first, newest last
    np.testing.assert_array_equal(a1, model.predict(np.concatenate([obs0, obs1, first]), deterministic=True)[0])
    obs2, *_ = env.step(a1)
    a2, _ = policy.predict(obs2, episode_start=np.array([False]))
    both = np.concatenate([np.clip(a0, -1, 1), np.clip(a1, -1, 1)])
    np.testing.assert_array_equal(a2, model.predict(np.concatenate([obs1, obs2, both]), deterministic=True)[0])
    # A new episode forgets the commands of the last one.
    obs, _ = env.reset(seed=1)
    again, _ = policy.predict(obs, episode_start=np.array([True]))
    np.testing.assert_array_equal(again, model.predict(np.concatenate([obs, obs, no_command]), deterministic=True)[0])
    with pytest.raises(ValueError, match="command_history: expected an integer >= 0, got -1"):
        make_student("dagger", command_history=-1)


def test_a_student_of_the_preview_reads_every_frames_previewed_poses(tmp_path):
    from ur3_gym.env.observation import observation_size, training_scale

    k = 3
    model = make_student("dagger", frame_stack=2, seed=0, command_history=1, preview_steps=k)
    width = observation_size(k)
    assert width == 39 + 7 * k and model.observation_space.shape == (2 * width + 6,)
    assert (model.frame_stack, model.command_history, model.preview_steps) == (2, 1, k)
    # The features: every entry scaled by its field's training scale (the previewed poses' included), then the
    # sines and cosines of each frame's joints, read at their own offsets (not 39 apart).
    features = model.policy.features_extractor
    obs = np.random.default_rng(0).normal(size=(4, 2 * width + 6)).astype(np.float32)
    out = features(torch.as_tensor(obs)).numpy()
    scale = np.concatenate([np.tile(training_scale(k), 2), np.ones(6)])
    np.testing.assert_allclose(out[:, :2 * width + 6], obs / scale, rtol=1e-4)
    q = np.concatenate([obs[:, obs_slice("q")], obs[:, width + obs_slice("q").start:width + obs_slice("q").stop]], 1)
    np.testing.assert_allclose(out[:, 2 * width + 6:], np.concatenate([np.sin(q), np.cos(q)], 1), rtol=1e-4,
                               atol=1e-6)  # fmt: skip
    # Saved, it asks the evaluation for its preview and acts on the env's whole observation.
    path = tmp_path / "s.zip"
    model.save(path)
    spec = parse_policy_spec(f"dagger:{path}")
    assert policy_env_kwargs(spec) == {"preview_steps": k}
    env = gym.make(ENV, sim="kinematic", preview_steps=k)
    policy = make_policy(spec, env)
    obs0, _ = env.reset(seed=0)
    a0, _ = policy.predict(obs0, episode_start=np.array([True]))
    expected = model.predict(np.concatenate([obs0, obs0, np.zeros(6, np.float32)]), deterministic=True)[0]
    np.testing.assert_array_equal(a0, expected)
    with pytest.raises(ValueError, match=r"student observes shape \(\d+,\), the environment gives \(39,\)"):
        make_policy(spec, gym.make(ENV, sim="kinematic"))
    with pytest.raises(ValueError, match="preview_steps: expected an integer >= 0, got -1"):
        make_student("dagger", preview_steps=-1)


def test_a_dagger_run_of_the_mpc_builds_its_envs_with_the_preview_the_mpc_reads(tmp_path):
    from ur3_gym.training.students import ImitationSettings, train_imitation

    tiny = ImitationSettings(n_envs=4, rounds=1, steps_per_round=20, fit_steps=5, batch_size=32, validation_size=2)
    path = train_imitation("dagger", ENV, tmp_path / "run", expert="mpc:horizon=4", settings=tiny)
    cfg = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert cfg["env_kwargs"]["preview_steps"] == 4  # the expert's declared option, recorded with the run
    assert policy_env_kwargs(parse_policy_spec(f"dagger:{path}")) == {"preview_steps": 4}
    # A preview shorter than the MPC's horizon is refused, naming the option, before anything trains.
    with pytest.raises(ValueError, match="preview_steps=2: expert 'mpc:horizon=4' reads 4 previewed poses"):
        train_imitation("dagger", ENV, tmp_path / "short", expert="mpc:horizon=4", settings=tiny,
                        env_kwargs={"preview_steps": 2})  # fmt: skip
    assert not (tmp_path / "short").exists()


def test_the_label_collector_gives_the_student_the_actions_the_envs_executed():
    venv = gym.make_vec(ENV, num_envs=3, vectorization_mode="vector_entry_point", autoreset_mode="SameStep",
                        sim="kinematic")  # fmt: skip
    collector = LabelCollector(venv, make_expert("clik-adaptive-dls", venv), frame_stack=1, command_history=1)
    X, Y, _ = collector.collect(4)  # the expert acts everywhere, with the default noise-free labels
    X, Y = X.reshape(4, 3, -1), Y.reshape(4, 3, 6)
    np.testing.assert_array_equal(X[0, :, -6:], 0.0)  # nothing executed before an episode's first step
    np.testing.assert_array_equal(X[1:, :, -6:], np.clip(Y[:-1], -1, 1))  # the step before's executed action
    venv.close()


def test_train_py_dagger_run_folder_and_evaluate(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "train.py", "--algo", "dagger", "--env", ENV, "--sim", "kinematic", "--expert",
           "clik-adaptive-dls", "--n-envs", "8", "--rounds", "2", "--fit-steps", "30", "--batch-size", "64",
           "--validation-size", "4", "--frame-stack", "2", "--command-history", "2", "--out", str(out)]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    for name in ("config.yaml", "command.txt", "status.json", "rounds.csv", "eval/curve.csv", "best_model.zip",
                 "final_model.zip"):  # fmt: skip
        assert (out / name).is_file(), name
    assert "evaluate with:" in run.stdout and "dagger:" in run.stdout
    assert saved_algorithm(out / "best_model.zip") == "dagger"
    ev = subprocess.run([sys.executable, "baselines/evaluate.py", "--env", ENV, "--sim", "kinematic", "--policy",
                         f"dagger:{out / 'best_model.zip'}", "--suite", "test", "--suite-size", "2", "--no-plots",
                         "--out", str(tmp_path / "ev")], capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    assert ev.returncode == 0, ev.stderr
    bad = subprocess.run([*cmd[:-2], "--residual", "clik-dls", "--out", str(tmp_path / "x")], capture_output=True,
                         text=True, cwd=ROOT)  # fmt: skip
    assert bad.returncode == 2 and "--residual" in bad.stderr and not (tmp_path / "x").exists()
    both = subprocess.run([*cmd[:-2], "--dataset", "ur3/none-v0", "--out", str(tmp_path / "y")],
                          capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    # DAgger takes no dataset (the table of flags refuses it); BC takes an expert or a dataset, not both.
    assert both.returncode == 2 and "--dataset: not a setting of --algo dagger (only of --algo bc)" in both.stderr
    bc = [*cmd[:-2], "--dataset", "ur3/none-v0", "--out", str(tmp_path / "z")]
    both = subprocess.run([bc[0], bc[1], "--algo", "bc", *bc[4:]], capture_output=True, text=True, cwd=ROOT)
    assert both.returncode == 2 and "exactly one" in both.stderr, both.stderr


def test_a_student_of_the_singularities_trains_near_them_and_is_chosen_on_near_singular_validation(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "train.py", "--algo", "dagger", "--env", "UR3LineTracking-v0", "--sim", "kinematic",
           "--env-kwargs", "reference_distribution=near-singular", "--expert", "clik-pinv", "--n-envs", "2",
           "--rounds", "1", "--fit-steps", "10", "--batch-size", "16", "--validation-suite",
           "near-singular-validation", "--validation-size", "2", "--out", str(out)]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["env_kwargs"]["reference_distribution"] == "near-singular"
    assert config["imitation"]["validation_suite"] == "near-singular-validation"
    # The curve scores the near-singular validation references: the first round's median against evaluate()'s.
    from ur3_gym.evaluation import EvaluationConfig, evaluate

    (record,) = evaluate(EvaluationConfig(["UR3LineTracking-v0"], [f"dagger:{out / 'best_model.zip'}"],
                                          sims=("kinematic",), suites=("near-singular-validation",), suite_size=2,
                                          plots=False))  # fmt: skip
    curve = (out / "eval" / "curve.csv").read_text().splitlines()
    median = float(curve[1].split(",")[curve[0].split(",").index("rms_position_error_m")])
    assert median == pytest.approx(record["statistics"]["rms_position_error_m"]["median"], rel=1e-4)
    hint = run.stdout.split("evaluate with: ")[1]
    assert "--suite near-singular-test" in hint and "reference_distribution" not in hint
    bad = subprocess.run([*cmd[:-4], "--validation-size", "51", "--out", str(tmp_path / "x")], capture_output=True,
                         text=True, cwd=ROOT)  # fmt: skip
    assert bad.returncode == 2 and "--validation-size: expected 1..50" in bad.stderr


def test_the_privileged_teacher_scores_through_evaluate_as_in_its_own_episodes():
    # A privileged policy reads its env's truth: the evaluation must play it in that env, episode by episode (on
    # the batched path its env would never step and it would steer by an arm standing still).
    from ur3_gym.evaluation import EvaluationConfig, evaluate
    from ur3_gym.imitation.teachers import privileged_policy
    from ur3_gym.policies.rollout import episode_metrics, run_episode

    env_id, kwargs = "UR3CircleTracking-v0", {"sim": "kinematic", "realism": "typical"}
    spec = "python:ur3_gym.imitation.teachers:privileged_policy:horizon=2"
    (record,) = evaluate(EvaluationConfig([env_id], [spec], sims=("kinematic",), suites=("test",), suite_size=2, seed=7,
                                          env_kwargs={"realism": "typical"}, plots=False))  # fmt: skip
    env = gym.make(env_id, **kwargs)
    held = suites.suite_for_env(env, "test", 2)
    alone = [episode_metrics(run_episode(env, privileged_policy(env, horizon=2), 7 + i, {"reference": poses}), env)
             ["rms_position_error_m"] for i, poses in enumerate(held.poses)]  # fmt: skip
    assert record["statistics"]["rms_position_error_m"]["mean"] == pytest.approx(np.mean(alone), rel=1e-9)
    assert np.mean(alone) < 1e-3  # the reachable ceiling: well under a millimetre on the realistic arm


# ------------------------------------------------------------------------------------ datasets of held-out suites


def _require(module: str):
    """``module``, or a skip without the clients extra (under CI, which installs it, a missing one fails)."""
    import importlib
    import os

    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        return importlib.import_module(module)
    return pytest.importorskip(module, reason='the clients extra: pip install -e ".[clients]"')


@pytest.mark.parametrize("where, warned", [({"suite": "test", "suite_size": 2}, "test"),
                                           ({"suite": "validation", "suite_size": 2}, "validation"),
                                           ({"count": 2}, None)])  # fmt: skip
def test_bc_on_a_dataset_of_a_held_out_suite_warns_and_its_run_records_it(where, warned, tmp_path, monkeypatch):
    import warnings

    _require("minari")
    _require("jax")  # minari[create]: DataCollector's episode buffers
    from ur3_gym.imitation.datasets import DatasetEpisodes, HeldOutDataWarning, collect_dataset
    from ur3_gym.training.students import ImitationSettings, train_imitation

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    dataset = "ur3/circle-pinv-held-out-v0"
    collect_dataset(ENV, lambda env: controllers.make("clik-pinv:gain=10", env), dataset,
                    policy_spec="clik-pinv:gain=10", env_kwargs={"sim": "kinematic"}, episodes=DatasetEpisodes(**where))
    tiny = ImitationSettings(fit_steps=2, batch_size=16, net_arch=(8,), validation_size=2, dataset=dataset)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        train_imitation("bc", ENV, tmp_path / "run", settings=tiny)
    lines = [str(w.message) for w in caught if issubclass(w.category, HeldOutDataWarning)]
    config = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    if warned is None:
        assert lines == [] and config["dataset_held_out"] is None
        return
    assert len(lines) == 1 and "\n" not in lines[0], lines
    assert f"the {warned} suite" in lines[0] and dataset in lines[0] and "--episodes" in lines[0]
    assert config["dataset_held_out"] == lines[0] and config["dataset_record"]["suite"] == warned
    # Chosen on another validation suite, a validation dataset leaks nothing: no line.
    if warned == "validation":
        other = ImitationSettings(**{**vars(tiny), "validation_suite": "near-singular-validation"})
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            train_imitation("bc", ENV, tmp_path / "run2", settings=other)
        assert not [w for w in caught if issubclass(w.category, HeldOutDataWarning)]
