"""The examples of bringing your own agent run, and each agent enters the leaderboard with the records the Python
API gives it: an skrl agent (python:), a plain torch policy (torchscript: and onnx: files), a plugin controller."""

import importlib
import json
import os
import pathlib
import subprocess
import sys

import pytest

import ur3_gym

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = "UR3LineTracking-v0"
K = 3  # test references: a small budget, the protocol's seeds and statistics


def _submit(spec: str, name: str, tmp_path) -> dict:
    """leaderboard.py --submit in a fresh process (the command line a user runs), from the repository root."""
    out = tmp_path / "submissions" / name
    proc = subprocess.run([sys.executable, "baselines/leaderboard.py", "--submit", spec, "--name", name, "--track",
                           "ideal", "--env", ENV, "--size", str(K), "--out", str(out)], capture_output=True,
                          text=True, cwd=ROOT, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert f"**{name}**" in proc.stdout  # placed among the published rows
    return json.loads((out / "submission.json").read_text())


def _evaluate_cli(spec: str, tmp_path) -> dict:
    """evaluate.py on the test suite in a fresh process, from the repository root: the record of ``summary.json``."""
    out = tmp_path / "evaluations" / spec.partition(":")[0]
    proc = subprocess.run([sys.executable, "baselines/evaluate.py", "--env", ENV, "--sim", "kinematic", "--suite",
                           "test", "--suite-size", str(K), "--policy", spec, "--no-plots", "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "summary.json").read_text())["records"][0]


def _same_record(a: dict, b: dict, rel=1e-12) -> None:
    for stat in ("median", "iqm", "mean"):
        assert a["statistics"]["rms_position_error_m"][stat] == pytest.approx(
            b["statistics"]["rms_position_error_m"][stat], rel=rel)
    assert a["statistics"]["success_rate"] == b["statistics"]["success_rate"]


def _same_as_api(submission: dict, policy, label=None, rel=1e-12):
    record = ur3_gym.evaluate_policy(policy, ENV, suite_size=K, label=label)
    row = submission["rows"][0]
    for stat in ("median", "iqm", "mean"):
        assert row["all"]["rms_position_error_m"][stat] == pytest.approx(
            record["statistics"]["rms_position_error_m"][stat], rel=rel)
    assert row["all"]["success_rate"] == record["statistics"]["success_rate"]
    assert row["near_singular"]["n"] == record["near_singular"]["n"]


def test_an_skrl_agent_is_scored_through_python_and_submitted(tmp_path, monkeypatch):
    if os.environ.get("CI", "").lower() not in ("1", "true", "yes"):
        pytest.importorskip("skrl", reason='the clients extra: pip install -e ".[clients]"')
    from examples import skrl_ppo

    weights = skrl_ppo.train(256, tmp_path / "skrl_policy.pt", n_envs=8)
    spec = f"python:examples.skrl_ppo:make_policy:path={weights}"
    submission = _submit(spec, "skrl-ppo", tmp_path)
    import gymnasium as gym

    env = gym.make(ENV, sim="kinematic")
    policy = skrl_ppo.make_policy(env, str(weights))
    env.close()
    _same_as_api(submission, policy, label="skrl")
    _same_record(_evaluate_cli(spec, tmp_path), ur3_gym.evaluate_policy(policy, ENV, suite_size=K, label="skrl"))
    monkeypatch.chdir(ROOT)
    assert ur3_gym.evaluate_policy(spec, ENV, suite_size=K)["policy"] == spec


def test_a_plain_torch_policy_is_scored_from_its_files_and_submitted(tmp_path):
    import numpy as np
    import torch

    from examples import torch_policy_file
    from ur3_gym.policies.exported import load_network

    model = torch_policy_file.fit_policy(steps=50)
    script, onnx_file = torch_policy_file.save(model, tmp_path / "policies")
    # The files hold the module: the same actions on 1,000 observations (onnxruntime's kernels to float32 rounding).
    obs = np.random.default_rng(0).normal(0.0, 0.5, (1000, 39)).astype(np.float32)
    with torch.no_grad():
        expected = model(torch.as_tensor(obs)).numpy()
    for path, kind in ((script, "torchscript"), (onnx_file, "onnx")):
        np.testing.assert_allclose(load_network(path, kind).predict(obs)[0], expected, rtol=1e-4, atol=1e-6)
    for spec in (f"torchscript:{script}", f"onnx:{onnx_file}"):
        submission = _submit(spec, spec.partition(":")[0], tmp_path)
        _same_as_api(submission, spec)  # the file scored through the Python API: the same records
        _same_record(_evaluate_cli(spec, tmp_path), ur3_gym.evaluate_policy(spec, ENV, suite_size=K))
    # The torch module itself, handed over by a python: factory, as the Python API scores the module object.
    spec = f"python:examples.torch_policy_file:load_module:path={script}"
    module = torch.jit.load(str(script)).eval()
    _same_record(_evaluate_cli(spec, tmp_path), ur3_gym.evaluate_policy(module, ENV, suite_size=K, label="module"))


def test_a_plugin_controller_is_submitted_as_a_spec(tmp_path):
    site = tmp_path / "site" / "pd_plugin-1.0.dist-info"
    site.mkdir(parents=True)
    (site / "METADATA").write_text("Metadata-Version: 2.1\nName: pd-plugin\nVersion: 1.0\n")
    (site / "entry_points.txt").write_text("[ur3_gym.controllers]\npd-clik = examples.plugin_controller:register\n")
    os.environ["PYTHONPATH"] = f"{site.parent}{os.pathsep}{ROOT}"
    try:
        submission = _submit("pd-clik:gain=10", "pd-clik", tmp_path)
    finally:
        del os.environ["PYTHONPATH"]
    importlib.import_module("examples.plugin_controller")
    _same_as_api(submission, "pd-clik:gain=10")
    os.environ["PYTHONPATH"] = f"{site.parent}{os.pathsep}{ROOT}"
    try:
        _same_record(_evaluate_cli("pd-clik:gain=10", tmp_path), ur3_gym.evaluate_policy("pd-clik:gain=10", ENV,
                                                                                         suite_size=K))  # fmt: skip
    finally:
        del os.environ["PYTHONPATH"]
    assert submission["spec"] == "pd-clik:gain=10" and submission["seeds"] == {"ideal": 0}


def test_a_submission_reproduces_and_a_changed_one_does_not(tmp_path):
    from ur3_gym.leaderboard import BoardPaths, SubmissionScope, check, cli, submit

    sub = submit("clik-pinv:gain=10", "pinv", tmp_path / "s", SubmissionScope(("ideal",), (ENV,), K), progress=False)
    assert check(tmp_path / "s" / "submission.json", tmp_path / "again") == (True, 0.0)
    sub["rows"][0]["all"]["rms_position_error_m"]["median"] *= 1.01
    (tmp_path / "s" / "submission.json").write_text(json.dumps(sub))
    ok, worst = check(tmp_path / "s" / "submission.json", tmp_path / "again2")
    assert not ok and worst == pytest.approx(0.01 / 1.01, rel=1e-6)
    published = ROOT / "baselines" / "results" / "leaderboard"
    board = (published / "leaderboard.json").read_bytes()
    paths = BoardPaths(published, ROOT / "baselines" / "models", ROOT / "baselines" / "RESULTS.md")
    cli.main(paths, ["--submissions", str(tmp_path / "s")])  # the report places it; the published files stay
    assert (published / "leaderboard.json").read_bytes() == board
