"""Students that infer the arm: the adaptation target (the episode's hidden parameters) and the student given them.

The targets are what the privileged teacher reads (the true DH table of the calibration draw, the delay),
normalised; a student with memory fits them with a head beside its action and acts without them; a student
given them (the upper bound) acts only where the env's truth is read.
"""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

import ur3_gym  # noqa: F401
from ur3_gym import kinematics as kin
from ur3_gym.imitation.adaptation import (
    PARAMETER_GROUPS,
    PARAMETER_NAMES,
    hidden_parameters,
    informed_student,
    linear_probe,
    r2_by_group,
)
from ur3_gym.imitation.learners import FitConfig, LabelCollector, adaptation_loss, fit
from ur3_gym.imitation.teachers import batch_truth, make_expert
from ur3_gym.policies.exported import export_model, load_network
from ur3_gym.policies.students import IMITATION_ATTRIBUTE, DAgger, make_student, student_policy
from ur3_gym.realism import PRESETS, perturbed_table
from ur3_gym.training.students import ImitationSettings, train_imitation

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ENV = "UR3LineTracking-v0"
TEACHER = "privileged-clik:horizon=2"
REALISTIC = {"sim": "kinematic", "realism": "typical"}
TINY = ImitationSettings(n_envs=4, rounds=2, steps_per_round=20, fit_steps=20, batch_size=32, validation_size=2,
                         frame_stack=2, command_history=2)  # fmt: skip


def _venv(n):
    return gym.make_vec(ENV, num_envs=n, vectorization_mode="vector_entry_point", randomize=True,
                        autoreset_mode="SameStep", **REALISTIC)  # fmt: skip


def test_the_targets_are_the_calibration_draw_over_the_presets_std_and_rebuild_the_true_arm():
    env = gym.make(ENV, **REALISTIC)
    realism = PRESETS["typical"]
    std = np.asarray(realism.dh_error_std)
    seen = []
    for seed in range(3):
        env.reset(seed=seed)
        truth = env.unwrapped.privileged()
        target = hidden_parameters(batch_truth(truth), env.unwrapped.robot.dh)[0]
        assert target.shape == (len(PARAMETER_NAMES),) == (25,)
        # The deviations [a, d, alpha, offset] of joint j, back in metres and radians: the realism's own table of
        # them (perturbed_table) is the env's true arm, whose flange the truth reports.
        deviation = (target[:24].reshape(4, 6) * std[:, None]).T.astype(float)
        table = perturbed_table(env.unwrapped.robot.dh, deviation)
        np.testing.assert_allclose(kin.fk(truth["q"], table), truth["flange"], atol=1e-6)  # float32 targets
        assert target[24] == 0.0  # the delay the teacher models: the middle of the preset's range, every episode
        seen.append(target)
    assert not np.allclose(seen[0], seen[1])  # a new draw each episode
    env.close()


def test_the_targets_of_many_episodes_are_standard_normal_and_a_batch_reads_each_envs_own():
    venv = _venv(64)
    venv.reset(seed=0)
    truth = venv.unwrapped.privileged()
    targets = hidden_parameters(truth, venv.unwrapped.robot.dh)
    assert targets.shape == (64, 25)
    dh = targets[:, :24]
    assert abs(dh.mean()) < 0.1 and 0.9 < dh.std() < 1.1
    for i in (0, 17):
        one = {**truth, "dh": [truth["dh"][i]]}
        np.testing.assert_array_equal(hidden_parameters(one, venv.unwrapped.robot.dh)[0], targets[i])
    venv.close()


def test_a_short_fit_with_the_adaptation_weight_lowers_the_heads_loss_and_leaves_it_without():
    venv = _venv(16)
    collector = LabelCollector(venv, make_expert(TEACHER, venv), frame_stack=2, command_history=2, seed=0,
                               parameters="target")  # fmt: skip
    X, Y, _ = collector.collect(30)
    H = collector.hidden
    assert H.shape == (len(X), 25)
    model = make_student("dagger", frame_stack=2, command_history=2, hidden_parameters=25, seed=0)
    before = adaptation_loss(model, X, H)
    config = FitConfig(steps=300, batch_size=128, learning_rate=3e-3, adaptation_weight=1.0)
    fit(model, X, Y, config, hidden=H)
    after = adaptation_loss(model, X, H)
    assert after < 0.7 * before, (before, after)
    # Weight 0: the head is not trained (nor needed).
    head = model.policy.hidden_head.weight.detach().clone()
    fit(model, X, Y, dataclasses.replace(config, steps=20, adaptation_weight=0.0))
    torch.testing.assert_close(model.policy.hidden_head.weight, head)
    with pytest.raises(ValueError, match="hidden parameters of every sample"):
        fit(model, X, Y, config)
    venv.close()


def test_a_student_trained_with_the_adaptation_target_saves_loads_acts_and_exports_without_the_truth(tmp_path):
    settings = dataclasses.replace(TINY, adaptation_weight=0.01)
    path = train_imitation("dagger", ENV, tmp_path / "run", expert=TEACHER, env_kwargs=REALISTIC, settings=settings)
    config = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert config["imitation"]["adaptation_weight"] == 0.01
    assert "adaptation_loss" in (tmp_path / "run" / "rounds.csv").read_text().splitlines()[0]
    model = DAgger.load(path, device="cpu")
    record = getattr(model, IMITATION_ATTRIBUTE)
    assert record["adaptation"]["weight"] == 0.01 and record["adaptation"]["parameters"] == list(PARAMETER_NAMES)
    assert model.observation_space.shape == (2 * 39 + 2 * 6,) and model.privileged_inputs == 0
    obs = np.random.default_rng(0).normal(size=(8, 90)).astype(np.float32) * 0.1
    action = model.predict(obs, deterministic=True)[0]
    for suffix, kind in ((".pt", "torchscript"), (".onnx", "onnx")):  # the action path alone
        network = load_network(export_model(path, tmp_path / f"s{suffix}"), kind)
        np.testing.assert_allclose(network.predict(obs)[0], action, rtol=1e-4, atol=1e-6)
    env = gym.make(ENV, **REALISTIC)  # it acts from the observations of an env, as any student
    policy, (o, _) = student_policy(model), env.reset(seed=3)
    for _ in range(5):
        a, _ = policy.predict(o, episode_start=None)
        o, *_ = env.step(a)
    env.close()


def test_a_student_given_the_truth_acts_only_where_the_env_gives_it(tmp_path):
    settings = dataclasses.replace(TINY, privileged_inputs=True)
    path = train_imitation("dagger", ENV, tmp_path / "run", expert=TEACHER, env_kwargs=REALISTIC, settings=settings)
    model = DAgger.load(path, device="cpu")
    assert model.privileged_inputs == 25 and model.frame_stack == 2
    with pytest.raises(ValueError, match="informed_student"):
        student_policy(model)
    env = gym.make(ENV, **REALISTIC)
    policy = informed_student(env, model=str(path))
    o, _ = env.reset(seed=4)
    for _ in range(5):
        a, _ = policy.predict(o)
        assert a.shape == (6,)
        o, *_ = env.step(a)
    env.close()


@pytest.mark.parametrize("change, expert, match", [
    ({"frame_stack": 1, "command_history": 0, "adaptation_weight": 0.1}, TEACHER, "memory"),
    ({"adaptation_weight": 0.1}, "clik-dls", "privileged teacher"),
    ({"privileged_inputs": True}, "clik-dls", "privileged teacher"),
    ({"adaptation_weight": 0.1, "privileged_inputs": True}, TEACHER, "nothing to infer"),
    ({"adaptation_weight": -1.0}, TEACHER, ">= 0"),
])  # fmt: skip
def test_the_adaptation_options_are_refused_where_they_cannot_apply(change, expert, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        train_imitation("dagger", ENV, tmp_path / "run", expert=expert, env_kwargs=REALISTIC,
                        settings=dataclasses.replace(TINY, **change))  # fmt: skip
    assert not (tmp_path / "run").exists()  # refused before the folder


def test_the_collector_refuses_hidden_parameters_of_an_expert_that_reads_no_truth():
    venv = _venv(2)
    with pytest.raises(ValueError, match="privileged teacher"):
        LabelCollector(venv, make_expert("clik-dls", venv), parameters="target")
    venv.close()


def test_r2_per_group_and_the_linear_probe():
    rng = np.random.default_rng(0)
    target = np.concatenate([rng.normal(size=(500, 24)), np.zeros((500, 1))], axis=1)
    r2 = r2_by_group(target, target)
    assert r2["delay"] is None and all(r2[g] == 1.0 for g in ("a", "d", "alpha", "offset", "dh"))
    assert set(r2) == {*PARAMETER_GROUPS, "dh"}
    assert abs(r2_by_group(np.zeros_like(target) + target.mean(axis=0), target)["dh"]) < 1e-9
    features = target[:, :24] @ rng.normal(size=(24, 40))  # the targets, linearly mixed
    estimate = linear_probe((features[:400], target[:400]), features[400:], ridges=(1e-9,))
    assert r2_by_group(estimate, target[400:])["dh"] > 0.999


def test_the_ablation_names_each_runs_arm_from_its_config():
    from ur3_gym.leaderboard.adaptation import variant_of

    assert variant_of({"imitation": {"adaptation_weight": 0.0}}) == "no adaptation target"
    assert variant_of({"imitation": {}}) == "no adaptation target"  # a run from before the option
    assert variant_of({"imitation": {"adaptation_weight": 0.001}}) == "adaptation target, weight 0.001"
    assert variant_of({"imitation": {"privileged_inputs": True, "adaptation_weight": 0.0}}) == "true parameters given"
