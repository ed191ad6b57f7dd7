"""Bringing your own agent: policy objects, python:/onnx:/torchscript: specs, plugins, export, bad input.

Every path is checked against an independent reference: the same law scored as a built-in controller or as the
model zip it was exported from, on the same test references.
"""

import json
import pathlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

import ur3_gym
from ur3_gym import controllers
from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.evaluation.cli import main as evaluate_main
from ur3_gym.policies.exported import export_model, load_network
from ur3_gym.policies.user import PolicyActionError, PolicyFailure, UserPolicy, batched

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = "UR3CircleTracking-v0"
MODELS = ROOT / "baselines" / "models"
SUITE = {"env_ids": [ENV], "sims": ("kinematic",), "suites": ("test",), "suite_size": 6, "out": None,
         "progress": False}  # fmt: skip


def _median(record) -> float:
    return record["statistics"]["rms_position_error_m"]["median"]


def _rms(record) -> list:
    return [record["statistics"]["rms_position_error_m"][k] for k in ("median", "iqm", "mean")]


@pytest.fixture(scope="module")
def reference_controller():
    env = gym.make(ENV, sim="kinematic")
    yield controllers.make("clik-pinv:gain=10", env)
    env.close()


# ---------------------------------------------------------------------------------- policies as Python objects


def test_every_kind_of_object_scores_as_the_law_it_wraps(reference_controller):
    ctrl = reference_controller

    class SB3Like:
        label = "sb3-like"

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return ctrl.predict(observation)[0], state

    def plain(observation):
        return ctrl.predict(observation)[0]

    policies = ["clik-pinv:gain=10", SB3Like(), ("plain", plain), ("batched", batched(plain))]
    records = evaluate(EvaluationConfig(policies=policies, **SUITE))
    assert [r["policy"] for r in records] == ["clik-pinv:gain=10", "sb3-like", "plain", "batched"]
    for r in records[1:]:
        assert _rms(r) == pytest.approx(_rms(records[0]), rel=1e-12)
        assert r["near_singular"]["n"] + r["infeasible"]["n"] == r["hard"]["n"]  # the subsets are in the record


def test_a_torch_module_is_called_on_float32_tensors_without_gradients():
    seen = []

    class Still(torch.nn.Module):
        def forward(self, x):
            seen.append((x.dtype, x.requires_grad, torch.is_grad_enabled(), tuple(x.shape)))
            return torch.zeros(len(x), 6)

    record = ur3_gym.evaluate_policy(Still(), ENV, suite_size=3)
    assert record["policy"] == "Still" and record["statistics"]["success_rate"]["value"] == 0.0
    dtype, requires_grad, grad, shape = seen[0]
    assert dtype == torch.float32 and not requires_grad and not grad
    assert shape == (3, 39)  # batched: every reference's observation in one call


def test_a_stateful_policy_is_reset_at_each_episode_start_and_plays_its_episodes_in_turn(reference_controller):
    class Counting:
        def __init__(self):
            self.resets, self.calls = 0, []

        def reset(self):
            self.resets += 1

        def __call__(self, observation):
            self.calls.append(np.shape(observation))
            return reference_controller.predict(observation)[0]

    policy = Counting()
    record = ur3_gym.evaluate_policy(policy, ENV, suite_size=4, label="counting")
    assert policy.resets == 4 and set(policy.calls) == {(39,)}  # one episode at a time, one observation a call
    assert _median(record) == pytest.approx(_median(ur3_gym.evaluate_policy("clik-pinv:gain=10", ENV, suite_size=4)),
                                            rel=1e-12)  # fmt: skip


def test_evaluate_policy_writes_nothing_unless_asked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ur3_gym.evaluate_policy("analytic-ik", ENV, suite_size=2)
    assert list(tmp_path.iterdir()) == []
    ur3_gym.evaluate_policy("analytic-ik", ENV, suite_size=2, out=tmp_path / "out")
    assert (tmp_path / "out" / "summary.json").is_file()


# ------------------------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "action, words",
    [(np.zeros(5), "action of shape (5,), expected (6,)"), (np.array(["a"] * 6), "dtype <U1"),
     (np.full(6, np.nan), "non-finite action at step 0")],
)  # fmt: skip
def test_a_wrong_action_names_the_policy_and_what_was_expected(action, words):
    with pytest.raises(PolicyActionError) as err:
        ur3_gym.evaluate_policy(lambda obs: action, ENV, suite_size=2, label="broken")
    assert "policy 'broken'" in str(err.value) and words in str(err.value)
    assert "suite test" in str(err.value)  # and where


def test_a_policy_that_raises_is_named_with_its_episode():
    def fails(observation):
        raise ZeroDivisionError("oops")

    with pytest.raises(PolicyFailure, match=r"policy 'fails' raised ZeroDivisionError: oops .*suite test"):
        ur3_gym.evaluate_policy(fails, ENV, suite_size=2, label="fails")
    with pytest.raises(TypeError, match="expected an object with predict"):
        UserPolicy(42, "number")


# ------------------------------------------------------------------------------------------------- python: specs


def test_python_spec_imports_a_factory_and_scores_as_the_same_policy(tmp_path, monkeypatch):
    (tmp_path / "my_agents.py").write_text(
        "from ur3_gym import controllers\n"
        "def make(env, gain=1.0):\n"
        "    ctrl = controllers.make(f'clik-pinv:gain={gain}', env)\n"
        "    return lambda obs: ctrl.predict(obs)[0]\n"
    )
    monkeypatch.chdir(tmp_path)  # importable from the current folder, as with python -m
    records = evaluate(EvaluationConfig(policies=["python:my_agents:make:gain=10", "clik-pinv:gain=10"], **SUITE))
    assert _rms(records[0]) == pytest.approx(_rms(records[1]), rel=1e-12)


@pytest.mark.parametrize(
    "spec, words",
    [("python:no_such_agents:make", "cannot import 'no_such_agents'"),
     ("python:json:dumpz", "module 'json' has no attribute 'dumpz'. Did you mean dump, dumps"),
     ("python:json", "expected python:package.module:attribute")],
)  # fmt: skip
def test_bad_python_specs_are_one_error_line(spec, words, capsys, tmp_path):
    assert evaluate_main(["--env", ENV, "--sim", "kinematic", "--policy", spec, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "o").exists()


def test_a_raising_policy_on_the_command_line_exits_1_and_leaves_out_as_it_was(tmp_path, monkeypatch, capsys):
    (tmp_path / "bad_agent.py").write_text("def make(env):\n    return lambda obs: 1 / 0\n")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    argv = ["--env", ENV, "--sim", "kinematic", "--suite", "test", "--suite-size", "2", "--policy",
            "python:bad_agent:make", "--out", str(out), "--overwrite"]  # fmt: skip
    assert evaluate_main(argv) == 1
    err = capsys.readouterr().err
    assert "policy 'python:bad_agent:make' raised ZeroDivisionError" in err and err.count("\n") == 1
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


# ---------------------------------------------------------------------------------------------------- plugins


def test_a_registered_controller_is_a_spec_like_the_built_in_ones():
    from examples import plugin_controller  # registers pd-clik

    assert "pd-clik" in controllers.BUILTIN_CONTROLLERS
    # pd-clik with a full feed-forward is the pseudo-inverse CLIK: the same law, the same records.
    records = evaluate(EvaluationConfig(policies=["pd-clik:gain=10,feedforward=1", "clik-pinv:gain=10"], **SUITE))
    assert _rms(records[0]) == pytest.approx(_rms(records[1]), rel=1e-9)
    with pytest.raises(ValueError, match="already a controller"):
        controllers.register("pd-clik", plugin_controller.PDClik)
    with pytest.raises(ValueError, match="expected arguments key=value with key in"):
        evaluate(EvaluationConfig(policies=["pd-clik:horizon=3"], **SUITE))


def test_an_installed_packages_entry_point_makes_its_controller_a_spec(tmp_path):
    # A distribution's metadata on sys.path, as pip installs it: its ur3_gym.controllers entry point registers.
    site = tmp_path / "site"
    (site / "pd_plugin-1.0.dist-info").mkdir(parents=True)
    meta = site / "pd_plugin-1.0.dist-info"
    (meta / "METADATA").write_text("Metadata-Version: 2.1\nName: pd-plugin\nVersion: 1.0\n")
    (site / "pd_plugin-1.0.dist-info" / "entry_points.txt").write_text(
        "[ur3_gym.controllers]\npd-clik = examples.plugin_controller:register\n"
    )
    env = {"PYTHONPATH": f"{site}:{ROOT}", "PATH": "/usr/bin:/bin"}
    argv = [sys.executable, str(ROOT / "baselines" / "evaluate.py"), "--env", ENV, "--sim", "kinematic", "--suite",
            "test", "--suite-size", "2", "--policy", "pd-clik:gain=10", "--no-plots", "--out", str(tmp_path / "out")]
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "| pd-clik:gain=10 |" in proc.stdout


# ------------------------------------------------------------------------------------- export, onnx:, torchscript:

EXPORTED = [
    ("ppo", MODELS / "leaderboard" / f"{ENV}_ppo_pure.zip"),
    ("ppo", MODELS / "leaderboard" / f"{ENV}_ppo_residual_on_clik-adaptive-dls_x0.1.zip"),
    ("dagger", MODELS / "leaderboard" / f"{ENV}_dagger_of_privileged-clik_horizon_1.zip"),
    ("sac", MODELS / f"sac_{ENV}_kinematic.zip"),
]


@pytest.fixture(scope="module")
def td3_zip(tmp_path_factory):
    from ur3_gym.training import TrainConfig, train

    out = tmp_path_factory.mktemp("td3") / "run"
    config = out.parent / "hp.yaml"
    config.write_text("default:\n  td3:\n    learning_starts: 64\n    batch_size: 32\n    buffer_size: 2000\n"
                      "    eval_freq: 128\n    checkpoint_freq: 128\n    policy_kwargs: {net_arch: [16]}\n")
    train(TrainConfig("td3", ENV, out, timesteps=128, env_kwargs={"sim": "kinematic", "duration": 1.0}, config=config,
                      progress_bar=False))  # fmt: skip
    return out / "final_model.zip"


@pytest.mark.parametrize("suffix", [".onnx", ".pt"])
@pytest.mark.parametrize("index", range(len(EXPORTED) + 1), ids=["ppo", "residual", "dagger", "sac", "td3"])
def test_an_exported_model_acts_and_scores_as_its_zip(index, suffix, td3_zip, tmp_path):
    from ur3_gym.policies.specs import make_policy, parse_policy_spec

    algo, zip_path = EXPORTED[index] if index < len(EXPORTED) else ("td3", td3_zip)
    out = export_model(zip_path, tmp_path / f"policy{suffix}")
    kind = {".onnx": "onnx", ".pt": "torchscript"}[suffix]
    assert load_network(out, kind).metadata["algorithm"] == algo
    # 1,000 observations of the env's own states (random references, random joints): the same actions.
    env = gym.make(ENV, sim="kinematic", randomize=True)
    try:
        zipped = make_policy(parse_policy_spec(f"{algo}:{zip_path}"), env)
        exported = make_policy(parse_policy_spec(f"{kind}:{out}"), env)
        rng = np.random.default_rng(0)
        obs = []
        for episode in range(10):
            o, _ = env.reset(seed=episode)
            for _ in range(100):
                obs.append(o)
                o, *_ = env.step(rng.uniform(-0.3, 0.3, 6).astype(np.float32))
        obs = np.array(obs)
        starts = [np.array([k % 100 == 0]) for k in range(len(obs))]
        pairs = list(zip(obs, starts, strict=True))
        a, b = (np.stack([p.predict(o, episode_start=s, deterministic=True)[0] for o, s in pairs])
                for p in (zipped, exported))
        assert len(obs) == 1000
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-5)
    finally:
        env.close()
    records = evaluate(EvaluationConfig(policies=[f"{algo}:{zip_path}", f"{kind}:{out}"], **SUITE))
    # TorchScript runs torch's own float32 kernels (the same records); onnxruntime's sum in another order (actions
    # ~1e-7 apart), which the closed loop carries into the errors at 1e-6 to 1e-5 (measured: at most 1.7e-5 here).
    assert _rms(records[1]) == pytest.approx(_rms(records[0]), rel=1e-6 if kind == "torchscript" else 1e-4)


def test_export_refuses_what_it_cannot_write(tmp_path, capsys):
    from ur3_gym.policies.cli import main as export_main

    assert export_main([str(EXPORTED[0][1]), str(tmp_path / "policy.pkl")]) == 2
    assert "expected a file name ending in .onnx or .pt" in capsys.readouterr().err
    assert export_main([str(tmp_path / "none.zip"), str(tmp_path / "policy.onnx")]) == 2
    assert "does not exist" in capsys.readouterr().err
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not onnx")
    assert evaluate_main(["--env", ENV, "--sim", "kinematic", "--policy", f"onnx:{bad}", "--out",
                          str(tmp_path / "o")]) == 2  # fmt: skip
    assert "not an ONNX model" in capsys.readouterr().err


def test_an_onnx_file_from_elsewhere_needs_no_metadata(tmp_path):
    import onnx

    algo, zip_path = EXPORTED[3]  # SAC on the raw observation: a network and nothing else
    out = export_model(zip_path, tmp_path / "policy.onnx")
    graph = onnx.load(str(out))
    del graph.metadata_props[:]  # as another tool writes it: a network (N, 39) -> (N, 6) and nothing else
    onnx.save(graph, str(out))
    network = load_network(out, "onnx")
    assert network.metadata == {} and network.observation_space.shape == (39,)
    records = evaluate(EvaluationConfig(policies=[f"onnx:{out}", f"{algo}:{zip_path}"], **SUITE))
    assert _rms(records[0]) == pytest.approx(_rms(records[1]), rel=1e-4)  # onnxruntime's kernels, as above
    json.dumps(records[0]["statistics"])  # a plain record


# ----------------------------------------------------------------------------- what a policy returns, not an action

NOT_ACTIONS = [((np.zeros(6), None), "a tuple of 2 items"), ([np.zeros(3), np.zeros(3)], "a list of 2 items"),
               ({"action": np.zeros(6)}, "a dict with keys ['action']"), ("zeros", "a str ('zeros')"),
               (None, "returned None")]  # fmt: skip


@pytest.mark.parametrize("value, words", NOT_ACTIONS)
@pytest.mark.parametrize("batch", [False, True])
def test_a_policy_returning_no_array_gets_one_line_saying_what_it_returned_and_what_is_expected(value, words, batch):
    fn = (lambda obs: value) if not batch else batched(lambda obs: value)
    with pytest.raises(PolicyActionError) as err:
        ur3_gym.evaluate_policy(fn, ENV, suite_size=2, label="mine")
    text = str(err.value)
    assert "\n" not in text and "setting an array element" not in text
    assert "policy 'mine'" in text and words in text
    assert f"expected an action array of shape {(2, 6) if batch else (6,)}" in text, text


def test_a_python_spec_returning_no_array_is_named_on_the_command_line(tmp_path, monkeypatch, capsys):
    (tmp_path / "tuple_agent.py").write_text("import numpy as np\ndef make(env):\n"
                                             "    return lambda obs: (np.zeros(6), None)\n")  # fmt: skip
    monkeypatch.chdir(tmp_path)
    argv = ["--env", ENV, "--sim", "kinematic", "--suite", "test", "--suite-size", "2", "--policy",
            "python:tuple_agent:make", "--out", str(tmp_path / "out")]  # fmt: skip
    assert evaluate_main(argv) == 2  # bad input, as a wrong shape is
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "policy 'python:tuple_agent:make'" in err, err
    assert "a tuple of 2 items (an ndarray of shape (6,) and dtype float64, None)" in err
    assert "expected an action array of shape (6,)" in err


def test_an_action_state_pair_is_refused_from_a_callable_and_read_from_predict(reference_controller):
    def law(obs):
        return reference_controller.predict(obs)[0]

    with pytest.raises(PolicyActionError, match=r"an \(action, state\) pair is what SB3's predict returns"):
        ur3_gym.evaluate_policy(lambda obs: (law(obs), np.ones(6)), ENV, suite_size=2, label="pair")

    class Predicts:  # SB3's shape: the pair from predict, a state that is an array of 6 too (never the action)
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return law(observation), np.full(6, 1e3)

    records = evaluate(EvaluationConfig(policies=[("predicts", Predicts()), ("law", law)], **SUITE))
    assert _rms(records[0]) == pytest.approx(_rms(records[1]), rel=1e-12)


def test_sequences_of_numbers_are_actions(reference_controller):
    def law(obs):
        return reference_controller.predict(obs)[0]

    kinds = [("array", law), ("list", lambda obs: law(obs).tolist()), ("tuple", lambda obs: tuple(law(obs))),
             ("0-d tensors", lambda obs: list(torch.as_tensor(law(obs)))),
             ("a tensor that needs grad", lambda obs: torch.as_tensor(law(obs)).requires_grad_()),
             ("nested lists", batched(lambda obs: [list(law(o)) for o in obs])),
             ("a list of row arrays", batched(lambda obs: [law(o) for o in obs])),
             ("a tuple of row tensors", batched(lambda obs: tuple(torch.as_tensor(law(o)) for o in obs)))]  # fmt: skip
    records = evaluate(EvaluationConfig(policies=kinds, **SUITE))
    for record in records[1:]:
        # tolerance: one float64 controller's actions in other containers, the same floats through torch
        assert _rms(record) == pytest.approx(_rms(records[0]), rel=1e-12), record["policy"]
