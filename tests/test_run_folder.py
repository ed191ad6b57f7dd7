"""``RunFolder``: a real train.py run folder (a tiny PPO run, a tiny DAgger student) read back, and its errors.

The runs are as small as ``test_training``'s and ``test_imitation``'s: a few hundred steps, one round. Nothing of
``ur3_gym`` but ``ur3_gym.records.run_folder`` reads or writes ``config.yaml`` or ``status.json`` (the source
check below), and importing it loads neither torch nor stable-baselines3.
"""

import ast
import json
import pathlib
import subprocess
import sys

import pytest
import yaml

from ur3_gym.records import RunFolder, checkpoint_steps

PACKAGE = pathlib.Path(__file__).resolve().parent.parent / "ur3_gym"
ENV = "UR3CircleTracking-v0"
TINY_PPO = {"default": {"ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "n_envs": 1, "eval_freq": 128,
                                "checkpoint_freq": 64, "keep_checkpoints": 3,
                                "policy_kwargs": {"net_arch": [16, 16]}}}}  # fmt: skip
# Modules that still name the run folder's files themselves, each for a reason; the list only shrinks.
STILL_NAMING_THE_FILES: dict[str, str] = {}


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    from ur3_gym.training import TrainConfig, train

    root = tmp_path_factory.mktemp("ppo")
    (root / "hp.yaml").write_text(yaml.safe_dump(TINY_PPO))
    train(TrainConfig("ppo", ENV, root / "run", timesteps=256, seed=3, env_kwargs={"sim": "kinematic", "duration": 2.0},
                      config=root / "hp.yaml", progress_bar=False, command="train.py --algo ppo"))  # fmt: skip
    return RunFolder(root / "run")


@pytest.fixture(scope="module")
def student_run(tmp_path_factory):
    from ur3_gym.training.students import ImitationSettings, RunOptions, train_imitation

    tiny = ImitationSettings(n_envs=4, rounds=1, steps_per_round=20, fit_steps=5, batch_size=32, validation_size=2)
    out = tmp_path_factory.mktemp("student") / "run"
    train_imitation("dagger", ENV, out, expert="clik-dls", settings=tiny,
                    run=RunOptions(command="train.py --algo dagger"))
    return RunFolder(out)


def test_an_rl_run_folder_reads_back(ppo_run):
    run = ppo_run
    assert run.is_run() and repr(run) == f"RunFolder({str(run.path)!r})"
    config = run.config
    assert config is run.config  # read once
    assert config == yaml.safe_load(run.config_path.read_text())
    assert (config["algo"], config["env_id"], config["seed"], config["timesteps"]) == ("ppo", ENV, 3, 256)
    status = run.status
    assert status["state"] == "finished" and status["timesteps"] == 256 and status["budget"] == 256
    assert run.budget == run.status_budget == 256
    assert run.versions == config["versions"] and run.versions["ur3_gym"] and "torch_threads" in run.versions
    assert run.final_model.is_file() and run.best_model.is_file() and run.command_path.read_text() == (
        "train.py --algo ppo\n")  # fmt: skip
    steps = [checkpoint_steps(path) for path in run.checkpoints]
    assert steps == sorted(steps) and len(steps) == 3 and steps[-1] == 256  # the newest 3 kept
    assert all(RunFolder.of_model(path).path == run.path for path in (*run.checkpoints, run.best_model))
    curve = run.read_curve()
    assert curve and {"timesteps", "rms_position_error_m", "score"} <= set(curve[0])
    assert int(curve[-1]["timesteps"]) == 256
    with pytest.raises(ValueError, match="has no rounds.csv"):
        run.read_rounds()


def test_a_student_run_folder_reads_back(student_run):
    run = student_run
    config = run.config
    assert (config["algo"], config["expert"], config["model_selection"]) == ("dagger", "clik-dls", "validation")
    assert run.status["state"] == "finished" and run.status_budget is None
    assert run.versions == config["versions"] and "torch" in run.versions
    (row,) = run.read_rounds()
    assert row["round"] == "0" and float(row["validation_median_rms_position_error_m"]) > 0
    assert len(run.read_curve()) >= 1 and run.progress_path.is_file()
    assert run.best_model.is_file() and run.final_model.is_file() and run.checkpoints == []
    with pytest.raises(ValueError, match="has no timesteps: the run has no step budget"):
        run.budget  # noqa: B018


def test_the_model_of_a_run_says_what_it_was_trained_on(ppo_run, tmp_path):
    from ur3_gym.policies.metadata import run_trained_on

    assert run_trained_on(ppo_run.checkpoints[-1]) == run_trained_on(ppo_run.best_model)
    assert run_trained_on(ppo_run.best_model)["sim"] == "kinematic"
    copy = tmp_path / "best_model.zip"
    copy.write_bytes(ppo_run.best_model.read_bytes())
    assert run_trained_on(copy) is None  # a copy outside its run: nothing is known
    (tmp_path / "config.yaml").write_text("[not, a, run]\n")
    assert run_trained_on(copy) is None


def test_a_folder_that_is_not_a_run_says_so(tmp_path):
    empty = RunFolder(tmp_path / "empty")
    assert not empty.is_run() and empty.checkpoints == [] and empty.status_budget is None
    with pytest.raises(ValueError, match=r"is not a train\.py run folder \(no config\.yaml\)"):
        empty.config  # noqa: B018
    with pytest.raises(ValueError, match=r"has no status\.json \(not a train\.py run folder, or not started\)"):
        empty.status  # noqa: B018
    with pytest.raises(ValueError, match=r"has no eval/curve\.csv"):
        empty.read_curve()
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "config.yaml").write_text("algo: [ppo\n")
    (broken / "status.json").write_text("{not json")
    assert RunFolder(broken).is_run()
    with pytest.raises(ValueError, match="config.yaml is not valid YAML"):
        RunFolder(broken).config  # noqa: B018
    with pytest.raises(ValueError, match="status.json is not valid JSON"):
        RunFolder(broken).status  # noqa: B018
    assert RunFolder(broken).status_budget is None
    (broken / "config.yaml").write_text("- a list\n")
    (broken / "status.json").write_text("[1]\n")
    with pytest.raises(ValueError, match="config.yaml holds list, not the settings of a train.py run"):
        RunFolder(broken).config  # noqa: B018
    with pytest.raises(ValueError, match="status.json holds list, not a run's status"):
        RunFolder(broken).status  # noqa: B018


def test_the_writers_write_what_the_readers_read(tmp_path):
    run = RunFolder(tmp_path / "new")
    run.write_config({"algo": "ppo", "env_id": ENV, "timesteps": 100, "versions": {"ur3_gym": "x"}})
    assert list(run.config) == ["algo", "env_id", "timesteps", "versions"]  # the order given
    assert run.budget == 100 and run.versions == {"ur3_gym": "x"}
    run.write_status("running", timesteps=10, wall_time_s=1.26, budget=300)
    status = json.loads(run.status_path.read_text())
    assert list(status) == ["state", "finished", "interrupted", "error", "timesteps", "budget", "resumed_from",
                            "wall_time_s", "updated"]  # fmt: skip
    assert status["wall_time_s"] == 1.3 and not status["finished"] and run.budget == 300
    run.write_status("interrupted", timesteps=20, wall_time_s=2.0, error="Ctrl-C", resumed_from={"timesteps": 10})
    assert run.status["interrupted"] and run.status["error"] == "Ctrl-C" and run.budget == 100
    run.write_config({"algo": "sac"})
    assert run.config == {"algo": "sac"}  # read again after a write
    run.append_command("train.py --algo ppo")
    run.append_command("train.py --resume new")
    assert run.command_path.read_text() == "train.py --algo ppo\ntrain.py --resume new\n"


def _names_a_run_file(path: pathlib.Path) -> bool:
    """Whether the module's code (not its docstrings) names ``config.yaml`` or ``status.json`` as a string."""
    tree = ast.parse(path.read_text())
    docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                  if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                  and node.body and isinstance(node.body[0], ast.Expr)}  # fmt: skip
    return any(isinstance(node, ast.Constant) and node.value in (RunFolder.CONFIG, RunFolder.STATUS)
               and id(node) not in docstrings for node in ast.walk(tree))  # fmt: skip


def test_only_the_run_folder_names_its_files():
    naming = {path.relative_to(PACKAGE).as_posix() for path in PACKAGE.rglob("*.py") if _names_a_run_file(path)}
    assert naming - {"records/run_folder.py"} - set(STILL_NAMING_THE_FILES) == set(), "read them with RunFolder"
    present = {name for name in STILL_NAMING_THE_FILES if (PACKAGE / name).is_file()}
    assert present - naming == set(), "no longer names them: drop it from the list"
    assert _names_a_run_file(PACKAGE / "records" / "run_folder.py")  # the check can fail


def test_the_run_folder_imports_neither_torch_nor_sb3():
    code = ("import sys; from ur3_gym.records import RunFolder; "
            "print(sorted(m for m in ('torch', 'stable_baselines3', 'yaml') if m in sys.modules))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
