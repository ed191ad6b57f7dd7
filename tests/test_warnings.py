"""Warnings a user needs, and none that says nothing: exports that trace cleanly, models scored off their training."""

import pathlib
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

from ur3_gym.env.observation import OBS_SIZE
from ur3_gym.policies.exported import _deterministic_module, export_model, load_network
from ur3_gym.policies.students import StudentFeatures, make_student

# ---------------------------------------------------------------------------------- exporting a student, quietly


@pytest.mark.parametrize("trig", [True, False])
def test_the_student_features_trace_without_a_tracer_warning(trig):
    space = gym.spaces.Box(-np.inf, np.inf, (2 * OBS_SIZE + 6,), np.float32)
    features = StudentFeatures(space, trig=trig, commands=1)
    x = torch.as_tensor(np.random.default_rng(0).normal(size=(4, space.shape[0])), dtype=torch.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error", torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", category=DeprecationWarning)  # torch's notice that jit is deprecated
        traced = torch.jit.trace(features, x[:1])
    torch.testing.assert_close(traced(x), features(x), rtol=0, atol=0)  # the same runtime: the same numbers
    assert traced(x).shape == (4, space.shape[0] + (24 if trig else 0))


def test_exporting_a_student_to_torchscript_warns_nothing_and_acts_as_its_model(tmp_path):
    model = make_student("bc", frame_stack=2, seed=0, command_history=1)
    model.save(tmp_path / "bc.zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning, a TracerWarning or another, fails the export
        export_model(tmp_path / "bc.zip", tmp_path / "bc.pt")
        network = load_network(tmp_path / "bc.pt", "torchscript")
    obs = np.random.default_rng(1).normal(size=(7, network.observation_space.shape[0])).astype(np.float32)
    exported = network.predict(obs)[0]
    with torch.no_grad():
        eager = _deterministic_module(model)(torch.as_tensor(obs)).numpy()
    np.testing.assert_array_equal(exported, eager)  # the traced graph is the module's arithmetic
    np.testing.assert_allclose(exported, model.predict(obs, deterministic=True)[0], rtol=1e-4, atol=1e-7)


# ------------------------------------------------------------------------ a model scored off its training conditions

ENV = "UR3LineTracking-v0"
ROOT = pathlib.Path(__file__).resolve().parent.parent
TINY = {"default": {"ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "n_envs": 2, "eval_freq": 128,
                            "checkpoint_freq": 1024, "validation_size": 2,
                            "policy_kwargs": {"net_arch": [8]}}}}  # fmt: skip


@pytest.fixture(scope="module")
def ur3_run(tmp_path_factory):
    """A tiny PPO run folder trained on the UR3, kinematic backend, no realism: its config.yaml says so."""
    import yaml

    from ur3_gym.training import TrainConfig, train

    tmp = tmp_path_factory.mktemp("run")
    (tmp / "hp.yaml").write_text(yaml.safe_dump(TINY))
    train(TrainConfig("ppo", ENV, tmp / "run", timesteps=128, seed=0, config=tmp / "hp.yaml", progress_bar=False,
                      env_kwargs={"sim": "kinematic"}))  # fmt: skip
    return tmp / "run"


def _scored(spec, **kwargs):
    """``evaluate`` on one test reference: the records and the ``EnvMismatchWarning`` lines it gave."""
    from ur3_gym.evaluation import EvaluationConfig, evaluate
    from ur3_gym.policies.specs import EnvMismatchWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        records = evaluate(EvaluationConfig([ENV], [spec], suite_size=1, plots=False,
                                            **{"sims": ("kinematic",), "suites": ("test",), **kwargs}))  # fmt: skip
    return records, [str(w.message) for w in caught if issubclass(w.category, EnvMismatchWarning)]


TRAINED = {"robot": "ur3", "sim": "kinematic", "realism": "ideal"}


@pytest.mark.parametrize("scored, key, value", [({"env_kwargs": {"robot": "ur10"}}, "robot", "ur10"),
                                                ({"env_kwargs": {"realism": "typical"}}, "realism", "typical"),
                                                ({"sims": ("pybullet",)}, "sim", "pybullet")])  # fmt: skip
def test_a_model_scored_on_another_robot_backend_or_realism_says_so_and_the_record_keeps_both(ur3_run, scored, key,
                                                                                              value):  # fmt: skip
    spec = f"ppo:{ur3_run / 'best_model.zip'}"
    (record,), lines = _scored(spec, **scored)
    assert len(lines) == 1 and "\n" not in lines[0], lines
    assert spec in lines[0] and f"trained with {key}={TRAINED[key]}" in lines[0] and f"with {key}={value}" in lines[0]
    assert record["trained_on"] == TRAINED and record["scored_on"] == {**TRAINED, key: value}


def test_a_model_scored_as_it_was_trained_says_nothing_once_per_task_and_a_copy_still_knows(ur3_run, tmp_path):
    import shutil

    spec = f"ppo:{ur3_run / 'best_model.zip'}"
    records, lines = _scored(spec)
    assert lines == [] and records[0]["trained_on"] == records[0]["scored_on"] == TRAINED
    records, lines = _scored(spec, suites=("test", "validation"), env_kwargs={"robot": "ur10"})
    assert len(records) == 2 and len(lines) == 1  # one line for the model on the task, not one a suite
    shutil.copy(ur3_run / "best_model.zip", tmp_path / "copy.zip")  # out of its run folder: the zip says
    (record,), lines = _scored(f"ppo:{tmp_path / 'copy.zip'}", env_kwargs={"robot": "ur10"})
    assert len(lines) == 1 and "robot=ur10" in lines[0] and record["trained_on"] == TRAINED
    # A zip saved before models carried it (the shipped ones), out of any run: nothing is known, nothing said.
    shipped = ROOT / "baselines" / "models" / "leaderboard" / f"{ENV}_ppo_pure.zip"
    (record,), lines = _scored(f"ppo:{shipped}", env_kwargs={"robot": "ur10"})
    assert lines == [] and "trained_on" not in record


def test_an_exported_model_carries_its_training_conditions_away_from_its_run(ur3_run, tmp_path):
    out = export_model(ur3_run / "best_model.zip", tmp_path / "ppo.pt")
    assert load_network(out, "torchscript").metadata["trained_on"] == TRAINED
    (record,), lines = _scored(f"torchscript:{out}", env_kwargs={"robot": "ur10"})
    assert len(lines) == 1 and "robot=ur10" in lines[0] and record["trained_on"] == TRAINED


def test_realisms_are_compared_by_value():
    from ur3_gym.policies.specs import env_mismatch, mismatch_line
    from ur3_gym.realism import PRESETS

    typical = PRESETS["typical"].as_dict()
    assert env_mismatch({**TRAINED, "realism": "typical"}, {**TRAINED, "realism": typical}) == []
    assert env_mismatch({**TRAINED, "realism": None}, TRAINED) == []  # None is no realism: the ideal arm
    changed = {**typical, "joint_noise_std": 0.0}
    assert env_mismatch({**TRAINED, "realism": "typical"}, {**TRAINED, "realism": changed}) == ["realism"]
    assert mismatch_line("m", ENV, TRAINED, TRAINED) is None
    # A modified preset records itself as "typical+" with every field (env_conditions): compared by its fields.
    from ur3_gym.policies.specs import env_conditions
    from ur3_gym.realism import resolve_realism

    slow = env_conditions({**TRAINED, "realism": resolve_realism({"preset": "typical", "action_delay": 0.02})})
    assert slow["realism"]["preset"] == "typical+"
    assert env_mismatch(slow, slow) == [] and env_mismatch({**TRAINED, "realism": "typical"}, slow) == ["realism"]
