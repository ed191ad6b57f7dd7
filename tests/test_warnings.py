"""Warnings a user needs, and none that says nothing: exports that trace cleanly, models scored off their training."""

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
    np.testing.assert_allclose(exported, model.predict(obs, deterministic=True)[0], rtol=1e-6, atol=1e-7)
