"""One thread policy for torch: the variable, else one thread, in every entry point, recorded in the result files."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import torch

import ur3_gym
from ur3_gym.names import versions
from ur3_gym.threads import TORCH_THREADS_VARIABLE, set_torch_threads, torch_threads, torch_threads_set

ENV = "UR3LineTracking-v0"
ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_the_count_is_the_variable_else_one(monkeypatch):
    monkeypatch.delenv(TORCH_THREADS_VARIABLE, raising=False)
    assert torch_threads() == 1
    monkeypatch.setenv(TORCH_THREADS_VARIABLE, "3")
    assert torch_threads() == 3 and versions()["torch_threads"] == 3
    for bad in ("0", "two", "-1", "1.5"):
        monkeypatch.setenv(TORCH_THREADS_VARIABLE, bad)
        with pytest.raises(ValueError, match=f"{TORCH_THREADS_VARIABLE}: expected an integer >= 1, got '{bad}'"):
            torch_threads()
    with pytest.raises(ValueError, match="expected an integer >= 1, got 0"):
        set_torch_threads(0)


def test_a_block_sets_the_count_and_gives_the_callers_back(monkeypatch):
    monkeypatch.setenv(TORCH_THREADS_VARIABLE, "1")
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with torch_threads_set() as count:
            assert count == 1 and torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


class _ThreadProbe:
    """A policy that records torch's thread count at every step (and holds the arm still)."""

    def __init__(self):
        self.seen = set()

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.seen.add(torch.get_num_threads())
        return np.zeros(np.shape(obs)[:-1] + (6,), dtype=np.float32), state


def test_evaluate_policy_runs_the_policy_on_the_asked_threads_and_records_them(monkeypatch):
    monkeypatch.setenv(TORCH_THREADS_VARIABLE, "1")
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        probe = _ThreadProbe()
        record = ur3_gym.evaluate_policy(probe, ENV, suite="validation", suite_size=2)
        assert probe.seen == {1}
        assert torch.get_num_threads() == 2  # the caller's own count is back
    finally:
        torch.set_num_threads(before)
    assert record["statistics"]["n"] == 2


def test_evaluate_py_records_the_variable_in_its_versions_block(tmp_path):
    out = tmp_path / "eval"
    env = {**os.environ, TORCH_THREADS_VARIABLE: "2"}
    cmd = [sys.executable, "baselines/evaluate.py", "--env", ENV, "--sim", "kinematic", "--policy", "clik-pinv",
           "--no-plots", "--out", str(out)]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
    assert run.returncode == 0, run.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["suite"]["versions"]["torch_threads"] == 2

