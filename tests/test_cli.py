"""Both command lines, run as a user runs them: one ``error:`` line per failure, no traceback, no PyBullet banner."""

import json
import os
import pathlib
import subprocess
import sys

import pytest
import yaml

from ur3_gym.sim import SIMS

REPO = pathlib.Path(__file__).resolve().parent.parent
EVALUATE = str(REPO / "baselines" / "evaluate.py")
TRAIN = str(REPO / "train.py")
PPO_MODEL = str(REPO / "baselines" / "models" / "ppo_UR3CircleTracking-v0_kinematic.zip")
TINY = {"default": {"ppo": {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "n_envs": 1, "eval_freq": 64,
                            "checkpoint_freq": 64, "policy_kwargs": {"net_arch": [8]}}}}  # fmt: skip


def _run(script: str, *args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, script, *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def _assert_one_error_line(proc: subprocess.CompletedProcess, *words: str) -> str:
    assert proc.returncode in (1, 2), (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "Traceback" not in proc.stderr and "Error: " not in lines[0]
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def _config(tmp_path, data, name="hp.yaml") -> str:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return str(path)


@pytest.fixture
def corrupt_zip(tmp_path):
    path = tmp_path / "model.zip"
    path.write_bytes(b"PK but not really a zip")
    return str(path)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--policy", f"sac:{PPO_MODEL}"], ["saved by PPO, not SAC", "use ppo:"]),
        (["--env-kwargs", "bogus=1"], ["no argument 'bogus'", "expected one of"]),
        (["--env-kwargs", "randomiz=true"], ["Did you mean randomize"]),
        (["--env-kwargs", "randomize=maybe"], ["randomize=maybe", "expected bool"]),
        (["--env-kwargs", "duration=long"], ["duration=long", "expected float or None"]),
        (["--episodes", "0"], ["--episodes", "expected an integer >= 1"]),
        (["--sim", "pybullet", "--env-kwargs", "sim=kinematic"], ["--sim pybullet and --env-kwargs sim=kinematic"]),
        (["--env-kwargs", "sim=kinematc"], ["Did you mean kinematic"]),
        (["--env", "UR3LineTrackin-v0"], ["Did you mean UR3LineTracking-v0"]),
        (["--reference", "no_such.npy"], ["--reference", "no such file"]),
    ],
)
def test_evaluate_errors(args, words, tmp_path):
    _assert_one_error_line(_run(EVALUATE, *args, "--out", str(tmp_path / "out")), *words)
    assert not (tmp_path / "out").exists()


def test_evaluate_corrupt_zip_has_one_prefix(corrupt_zip, tmp_path):
    _assert_one_error_line(_run(EVALUATE, "--policy", f"ppo:{corrupt_zip}", "--out", str(tmp_path / "o")), "zip")


def test_evaluate_bad_reference_file(tmp_path):
    import numpy as np

    path = tmp_path / "ref.npy"
    np.save(path, np.zeros((10, 3, 3)))
    _assert_one_error_line(_run(EVALUATE, "--reference", str(path), "--out", str(tmp_path / "o")), "(10, 3, 3)")


@pytest.mark.parametrize(
    ("config", "args", "words"),
    [
        (None, ["--env-kwargs", "bogus=1"], ["no argument 'bogus'"]),
        (None, ["--config", "missing.yaml"], ["missing.yaml", "no such file"]),
        ("default:\n  ppo:\n    gamma: 0.9\n   n_steps: 3\n", [], ["line 4"]),
        (None, ["--n-envs", "0"], ["--n-envs", "expected an integer >= 1"]),
        (None, ["--timesteps", "0"], ["--timesteps", "expected an integer >= 1"]),
        ({"default": {"ppo": {"learnin_rate": 0.001}}}, [], ["default.ppo.learnin_rate", "Did you mean learning_rate"]),
        ({"default": {"ppo": {}}, "UR3LineTracking-v0": {"ppo": {"policy_kwargs": {"net_arc": [8]}}}}, [],
         ["UR3LineTracking-v0.ppo.policy_kwargs.net_arc", "Did you mean net_arch"]),
        ({"default": {"ppo": {"learning_rate": "fast"}}}, [], ["learning_rate", "expected float", "'fast'"]),
        ({"default": {"n_steps": 64}}, [], ["default.n_steps", "algorithm level is missing"]),
        (None, ["--algo", "ppp"], ["Did you mean ppo"]),
        (None, ["--sim", "kinematic", "--env-kwargs", "sim=pybullet"],
         ["--sim kinematic and --env-kwargs sim=pybullet"]),
        # PyBullet's default is subprocess envs: the bound must be one line here too, not a broken pipe.
        (None, ["--env-kwargs", "duration=1e9"], ["duration: expected at most 100000 control steps"]),
        (None, ["--sim", "kinematic", "--env-kwargs", "duration=1e6"], ["duration: expected at most 100000"]),
    ],
)  # fmt: skip
def test_train_errors(config, args, words, tmp_path):
    extra = ["--config", _config(tmp_path, config)] if config is not None else []
    out = tmp_path / "run"
    _assert_one_error_line(_run(TRAIN, *extra, *args, "--out", str(out), cwd=tmp_path), *words)
    assert not out.exists()


def test_train_native_vec(tmp_path):
    config = _config(tmp_path, TINY)
    # PyBullet (the default backend) is not batched: one line, no folder.
    proc = _run(TRAIN, "--vec", "native", "--timesteps", "64", "--config", config, "--out", str(tmp_path / "p"))
    _assert_one_error_line(proc, "--vec native", "kinematic backend only")
    assert not (tmp_path / "p").exists()
    run = tmp_path / "k"
    proc = _run(TRAIN, "--vec", "native", "--sim", "kinematic", "--n-envs", "4", "--env-kwargs", "duration=1.0",
                "--timesteps", "256", "--config", config, "--out", str(run), "--no-progress")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert json.loads((run / "status.json").read_text())["state"] == "finished"
    assert yaml.safe_load((run / "config.yaml").read_text())["vec"] == "native"


def test_train_prints_no_banner_and_a_working_evaluate_command(tmp_path):
    run = tmp_path / "run"
    config = _config(tmp_path, TINY)
    proc = _run(TRAIN, "--env", "UR3CircleTracking-v0", "--sim", "pybullet", "--env-kwargs", "duration=0.4",
                "--timesteps", "64", "--config", config, "--out", str(run), "--no-progress")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    for stream in (proc.stdout, proc.stderr):
        assert "pybullet build time" not in stream and "argv[0]=" not in stream
    command = proc.stdout.split("evaluate with: ")[1].strip()
    assert "--sim pybullet" in command and "--env-kwargs duration=0.4" in command
    assert json.loads((run / "status.json").read_text())["state"] == "finished"


def test_evaluate_prints_no_banner(tmp_path):
    proc = _run(EVALUATE, "--env", "UR3CircleTracking-v0", "--policy", "analytic-ik", "--policy", f"ppo:{PPO_MODEL}",
                "--env-kwargs", "duration=0.4", "--out", str(tmp_path / "o"), "--no-plots")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    for stream in (proc.stdout, proc.stderr):
        assert "pybullet build time" not in stream and "argv[0]=" not in stream
    assert proc.stdout.startswith("### UR3CircleTracking-v0, pybullet backend")


_RENDER = """
import gymnasium as gym
import ur3_gym

for sim in ur3_gym.sim.SIMS:
    env = gym.make("UR3CircleTracking-v0", sim=sim, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    print(sim, frame.shape, int(frame.std() > 0))
    env.close()
"""


def test_rgb_array_envs_print_nothing_on_stdout():
    # A plain script, not a ur3_gym command: the banner must not reach fd 1 in any process. Through a pipe C's
    # stdio is fully buffered, so a banner would surface at exit: the whole stdout is checked, not its start.
    proc = subprocess.run([sys.executable, "-c", _RENDER], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "argv[0]" not in proc.stdout and "argv[0]" not in proc.stderr
    assert proc.stdout.splitlines() == [f"{sim} (360, 480, 3) 1" for sim in SIMS]


def test_evaluate_realism_flag(tmp_path):
    out = tmp_path / "real"
    proc = _run("baselines/evaluate.py", "--env", "UR3CircleTracking-v0", "--sim", "kinematic", "--policy",
                "clik-adaptive-dls", "--realism", "typical,action_delay=0.02", "--no-plots", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert "typical,action_delay=0.02" in json.dumps(summary)
    ideal = tmp_path / "ideal"
    proc = _run("baselines/evaluate.py", "--env", "UR3CircleTracking-v0", "--sim", "kinematic", "--policy",
                "clik-adaptive-dls", "--no-plots", "--out", str(ideal))
    rms = [json.loads((d / "summary.json").read_text()) for d in (out, ideal)]
    assert json.dumps(rms[0]) != json.dumps(rms[1])
    for args, words in (
        (["--realism", "typcal"], ["--realism", "typical"]),
        (["--realism", "typical", "--env-kwargs", "realism=ideal"], ["--realism", "twice"]),
        (["--realism", "action_delay=-1"], ["action_delay"]),
    ):
        proc = _run("baselines/evaluate.py", "--sim", "kinematic", "--out", str(tmp_path / "x"), *args)
        _assert_one_error_line(proc, *words)


def test_train_realism_flag(tmp_path):
    import yaml as _yaml

    out = tmp_path / "run"
    proc = _run("train.py", "--algo", "ppo", "--env", "UR3CircleTracking-v0", "--sim", "kinematic", "--realism",
                "typical", "--timesteps", "256", "--n-envs", "1", "--vec", "dummy", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    cfg = _yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["env_kwargs"]["realism"] == "typical"
    proc = _run("train.py", "--sim", "kinematic", "--realism", "typo", "--out", str(tmp_path / "x"))
    _assert_one_error_line(proc, "--realism", "typical")


# ------------------------------------------------------------------ which flags each algorithm takes (train.py)

# A value for every flag of the table (argv after the flag).
_FLAG_VALUES = {
    "timesteps": ["64"], "vec": ["dummy"], "residual": ["clik-dls"], "residual_scale": ["0.1"],
    "config": ["ur3_gym/configs/hyperparams.yaml"], "variant": ["precision"], "hp": ["gamma=0.9"],
    "resume": ["runs/none"], "no_progress": [], "expert": ["analytic-ik"], "dataset": ["ur3/none-v0"],
    "rounds": ["2"], "steps_per_round": ["8"], "beta_decay": ["0.5"], "action_noise": ["0.01"], "takeover": ["0.01"],
    "fit_steps": ["10"], "batch_size": ["8"], "learning_rate": ["0.001"], "huber": ["0"],
    "final_learning_rate": ["0.0001"], "net_arch": ["8"], "activation": ["relu"], "frame_stack": ["2"],
    "command_history": ["2"], "validation_size": ["4"], "validation_suite": ["near-singular-validation"],
    "adaptation_weight": ["0.001"], "privileged_inputs": [],
}  # fmt: skip
_ALGOS = ("ppo", "sac", "td3", "bc", "dagger")


def _table_cells():
    from ur3_gym.training.cli import FLAG_FAMILIES

    return [(dest, algo) for dest in FLAG_FAMILIES for algo in _ALGOS]


def test_the_flag_table_covers_every_algorithm_specific_flag():
    from ur3_gym.training.cli import FLAG_FAMILIES, build_parser

    assert set(_FLAG_VALUES) == set(FLAG_FAMILIES)
    dests = {a.dest for a in build_parser()._actions if a.option_strings} - {"help"}
    common = {"algo", "env", "sim", "env_kwargs", "realism", "seed", "n_envs", "out", "overwrite"}
    assert dests - common == set(FLAG_FAMILIES)  # every other flag has its row


@pytest.mark.parametrize("dest, algo", _table_cells())
def test_every_cell_of_the_flag_table(dest, algo, capsys, tmp_path):
    from ur3_gym.training.cli import FLAG_FAMILIES, _given, build_parser, check_flags, main

    flag = next(a.option_strings[0] for a in build_parser()._actions if a.dest == dest)
    argv = ["--algo", algo, flag, *_FLAG_VALUES[dest]]
    family = "rl" if algo in ("ppo", "sac", "td3") else algo
    if family in FLAG_FAMILIES[dest]:
        check_flags(algo, _given(argv))  # taken: no refusal from the table
    else:
        assert main([*argv, "--out", str(tmp_path / "run")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"error: {flag}: not a setting of --algo {algo}"), err
        assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------ one convention for lists on every command line


def _load_script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "baselines" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(REPO / "baselines"))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(REPO / "baselines"))
    return module


def _parsers():
    from ur3_gym.evaluation.cli import build_parser as evaluate_parser
    from ur3_gym.leaderboard.cli import build_parser as leaderboard_parser
    from ur3_gym.training.cli import build_parser as train_parser

    yield "evaluate.py", evaluate_parser()
    yield "train.py", train_parser()
    for name in ("collect", "sweep"):
        yield f"{name}.py", _load_script(name).build_parser()
    yield "leaderboard.py", leaderboard_parser(("runs/a", "runs/b"))  # baselines/leaderboard.py's, its sweeps aside


def _two_values(action) -> list[str]:
    if action.choices:
        return [str(c) for c in list(action.choices)[:2]] * (2 if len(action.choices) == 1 else 1)
    if action.type is int:
        return ["1", "2"]
    if action.type is float:
        return ["0.5", "0.25"]
    return ["a=1", "b=2"] if "KEY" in str(action.metavar) else ["first", "second"]


def _list_flags():
    from ur3_gym.cliutil import ListAction

    cells = []
    for prog, parser in _parsers():
        for action in parser._actions:
            if action.nargs in ("+", "*") or isinstance(action, ListAction):
                cells.append((prog, action.option_strings[0]))
    return cells


def test_every_command_line_has_list_flags_to_check():
    progs = {prog for prog, _ in _list_flags()}
    assert progs == {"evaluate.py", "train.py", "collect.py", "sweep.py", "leaderboard.py"}
    assert ("evaluate.py", "--env") in _list_flags() and ("leaderboard.py", "--sim") in _list_flags()


@pytest.mark.parametrize("prog, flag", _list_flags())
def test_a_list_flag_takes_its_values_either_way(prog, flag):
    from ur3_gym.cliutil import ListAction

    parser = dict(_parsers())[prog]
    action = next(a for a in parser._actions if flag in a.option_strings)
    assert isinstance(action, ListAction), f"{prog} {flag}: not a ListAction"
    a, b = _two_values(action)
    required = [x for r in parser._actions if r.required and r is not action for x in (r.option_strings[0], "x")]
    for group in parser._mutually_exclusive_groups:  # collect.py: --suite or --episodes
        if group.required:
            one = next(r for r in group._group_actions if r.type is not None)
            required += [one.option_strings[0], "1"]
    together = getattr(parser.parse_args([*required, flag, a, b]), action.dest)
    repeated = getattr(parser.parse_args([*required, flag, a, flag, b]), action.dest)
    converted = [action.type(v) if action.type else v for v in (a, b)]
    assert together == repeated == converted  # the default is replaced, not extended
    assert getattr(parser.parse_args(required), action.dest) == action.default


# ------------------------------------------------------------------ help texts and the README name every policy spec


def _registered_specs() -> list[str]:
    from ur3_gym.controllers import BUILTIN_CONTROLLERS
    from ur3_gym.policies.algorithms import MODEL_ALGORITHMS

    return [*BUILTIN_CONTROLLERS, *(f"{a}:PATH.zip" for a in MODEL_ALGORITHMS)]


@pytest.mark.parametrize("script", [TRAIN, str(REPO / "baselines" / "evaluate.py")], ids=["train", "evaluate"])
def test_help_names_every_registered_policy_spec(script):
    from ur3_gym.imitation.teachers import PRIVILEGED_TEACHERS
    from ur3_gym.policies.algorithms import MODEL_ALGORITHMS

    # A wide terminal: argparse would otherwise wrap a spec at its hyphens.
    proc = subprocess.run([sys.executable, script, "--help"], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "COLUMNS": "100000"})  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    names = _registered_specs() if script.endswith("evaluate.py") else [*_registered_specs()[:-len(MODEL_ALGORITHMS)],
                                                                        *MODEL_ALGORITHMS, *PRIVILEGED_TEACHERS]
    missing = [n for n in names if n not in proc.stdout]
    assert not missing, f"{script} --help does not name {missing}"


def test_readme_names_every_registered_policy_spec_and_the_students_loss():
    readme = (REPO / "README.md").read_text()
    missing = [n for n in _registered_specs() if f"`{n}" not in readme]
    assert not missing, f"README.md does not name {missing}"
    assert "fitted by mean squared error" not in readme and "Huber" in readme
