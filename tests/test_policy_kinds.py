"""The registry of policy kinds: a kind registered from outside the package is a spec like the built-in ones.

Also: one entry per built-in kind, a model file read once to score it (its metadata at parse, its weights at
make, the batched suites' timing copy in memory), and a stored record's spec finding the files its policy wrote.
"""

import os
import pathlib
import re
import zipfile

import numpy as np
import pytest

import ur3_gym
from ur3_gym.env.observation import observation_size
from ur3_gym.policies.specs import (
    POLICY_KINDS,
    PolicyKind,
    PolicySpec,
    parse_policy_spec,
    policy_env_kwargs,
    policy_kind,
    register_policy_kind,
    stored_spec,
    trained_on,
)

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = "UR3CircleTracking-v0"
MODEL = ROOT / "baselines" / "models" / "ppo_UR3CircleTracking-v0_kinematic.zip"


class Constant:
    """The same joint speeds at every step; checks that its env was built with the kind's env options."""

    def __init__(self, value: float, preview_steps: int) -> None:
        self.value, self.size = np.float32(value), observation_size(preview_steps)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        assert obs.shape[-1] == self.size, f"observed {obs.shape[-1]} entries, the kind asked for {self.size}"
        return np.full(obs.shape[:-1] + (6,), self.value, dtype=np.float32), state


def _parse_constant(text: str, prefix: str, rest: str) -> PolicySpec:
    value, _, preview = rest.partition(",preview=")
    try:
        return PolicySpec(text, prefix, {"value": float(value), "preview_steps": int(preview or 0)})
    except ValueError:
        raise ValueError(f"policy {text!r}: expected constant:NUMBER[,preview=K], got {rest!r}") from None


CONSTANT = PolicyKind(
    "constant",
    ("constant",),
    _parse_constant,
    lambda spec, env: Constant(spec.args["value"], spec.args["preview_steps"]),
    forms=("constant:NUMBER[,preview=K]",),
    env_options=lambda spec: {"preview_steps": spec.args["preview_steps"]} if spec.args["preview_steps"] else {},
    runs_torch=False,
)


@pytest.fixture
def constant_kind():
    register_policy_kind(CONSTANT)
    try:
        yield CONSTANT
    finally:
        del POLICY_KINDS[CONSTANT.name]


def _statistics(record: dict) -> dict:
    return {k: record[k] for k in ("statistics", "hard", "near_singular", "infeasible")}


def test_a_kind_registered_outside_the_package_is_scored_as_a_spec(constant_kind):
    spec = parse_policy_spec("constant:0.05,preview=2")
    assert policy_kind(spec) is constant_kind and spec.args == {"value": 0.05, "preview_steps": 2}
    assert policy_env_kwargs(spec) == {"preview_steps": 2} and trained_on(spec) is None
    record = ur3_gym.evaluate_policy("constant:0.05,preview=2", ENV, suite_size=3)
    assert record["policy"] == "constant:0.05,preview=2" and record["env_kwargs"]["preview_steps"] == 2
    # The same actions from an object in the evaluation's own env: the same episodes (the preview only adds
    # observation entries), so the same scores.
    same = ur3_gym.evaluate_policy(lambda obs: np.full(6, 0.05, dtype=np.float32), ENV, suite_size=3, label="c")
    assert _statistics(record) == _statistics(same)
    still = ur3_gym.evaluate_policy("constant:0", ENV, suite_size=3)
    assert _statistics(still) != _statistics(record)


def test_a_registered_kind_is_in_the_unknown_spec_error_and_says_its_own_errors(constant_kind):
    expected = "policy 'constant:x': expected constant:NUMBER[,preview=K], got 'x'"
    with pytest.raises(ValueError, match=re.escape(expected)):
        parse_policy_spec("constant:x")
    with pytest.raises(ValueError, match=re.escape("'constant:NUMBER[,preview=K]'")) as err:
        parse_policy_spec("constnt:1")
    assert "Did you mean" in str(err.value)


def test_the_registry_refuses_a_kind_that_would_shadow_another():
    with pytest.raises(ValueError, match="prefix 'ppo' is the 'sb3' kind's already"):
        register_policy_kind(PolicyKind("mine", ("ppo",), _parse_constant, CONSTANT.make))
    with pytest.raises(ValueError, match="prefix 'clik-dls' is the 'controller' kind's already"):
        register_policy_kind(PolicyKind("mine", ("clik-dls",), _parse_constant, CONSTANT.make))
    with pytest.raises(ValueError, match="'python': already registered"):
        register_policy_kind(PolicyKind("python", ("py",), _parse_constant, CONSTANT.make))
    with pytest.raises(ValueError, match="expected prefixes without ':'"):
        register_policy_kind(PolicyKind("mine", ("a:b",), _parse_constant, CONSTANT.make))
    assert "mine" not in POLICY_KINDS


def test_one_entry_per_built_in_kind_and_each_spec_finds_its_own():
    assert list(POLICY_KINDS) == ["controller", "sb3", "student", "python", "onnx", "torchscript", "object"]
    cases = {"clik-dls:gain=3": "controller", "mpc:horizon=4": "controller", f"ppo:{MODEL}": "sb3",
             "python:examples.skrl_ppo:make_policy": "python"}  # fmt: skip
    for text, kind in cases.items():
        assert policy_kind(parse_policy_spec(text)) is POLICY_KINDS[kind], text
    with pytest.raises(ValueError, match=re.escape("expected one of ['analytic-ik'")) as err:
        parse_policy_spec("nope")
    assert "'ppo:PATH.zip', 'sac:PATH.zip', 'td3:PATH.zip', 'bc:PATH.zip', 'dagger:PATH.zip', " \
           "'python:MODULE:ATTRIBUTE', 'onnx:PATH.onnx', 'torchscript:PATH.pt']" in str(err.value)  # fmt: skip


def test_a_model_file_is_read_once_for_its_metadata_and_once_for_its_weights(monkeypatch):
    opened = []
    real = zipfile.ZipFile.__init__

    def counting(self, file, *args, **kwargs):
        if pathlib.Path(file if isinstance(file, (str, os.PathLike)) else file.name) == MODEL:  # or SB3's file object
            opened.append(file)
        real(self, file, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "__init__", counting)
    spec = parse_policy_spec(f"ppo:{MODEL}")
    assert len(opened) == 1 and spec.metadata is not None
    assert policy_env_kwargs(spec) == {"preview_steps": 0}  # a model of the raw observation (no PolicyIO saved)
    trained_on(spec)
    assert len(opened) == 1  # the env options and the training conditions come from the metadata read at parse
    # Scored on a batched suite, with its timing copy: the weights are read once more, and only once.
    record = ur3_gym.evaluate_policy(spec, ENV, suite_size=2)
    assert len(opened) == 2 and record["statistics"]["n"] == 2


def test_a_stored_records_spec_names_the_files_its_policy_wrote():
    # Read back without its file (a report's replot): a model's slug is the one its live spec wrote files under.
    for text, path in [("ppo:runs/a/best_model.zip", "runs/a/best_model.zip"), ("onnx:out/p.onnx", "out/p.onnx"),
                       ("torchscript:p.pt", "p.pt")]:  # fmt: skip
        live = PolicySpec(text, text.partition(":")[0], {}, pathlib.Path(path))
        assert stored_spec(text).slug == live.slug and stored_spec(text).path == pathlib.Path(path)
    assert stored_spec("clik-dls:gain=10").slug == "clik-dls_gain_10" and stored_spec("clik-dls").path is None
    assert stored_spec("gone:x").path is None  # a kind not registered here: its text is its slug


def test_no_policy_kind_is_told_by_its_name_outside_the_registry():
    found = []
    for path in sorted((ROOT / "ur3_gym").rglob("*.py")):
        if path.relative_to(ROOT).as_posix() == "ur3_gym/policies/specs.py":
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if re.search(r"\bspecs?\.name\s*(==|!=|\bin\b|\bnot in\b)|SB3_ALGORITHMS|BUILTIN_POLICIES", line):
                found.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert found == [], "ask the registry (ur3_gym.policies.specs.policy_kind) instead"
