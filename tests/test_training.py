"""train.py: real SB3 training for a few hundred steps, saving, scoring, SIGINT, resume, config handling."""

import dataclasses
import hashlib
import json
import math
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.training import TrainConfig, load_config, main, train
from ur3_gym.training.run import run_budget, saved_timesteps

REPO = pathlib.Path(__file__).resolve().parent.parent

SMALL = {
    "default": {
        "ppo": {
            "n_steps": 64,
            "batch_size": 64,
            "n_epochs": 2,
            "n_envs": 1,
            "eval_freq": 128,
            "checkpoint_freq": 128,
            "policy_kwargs": {"net_arch": [32, 32], "activation_fn": "tanh"},
        },  # fmt: skip
        "sac": {
            "learning_starts": 64,
            "batch_size": 32,
            "buffer_size": 2000,
            "eval_freq": 128,
            "checkpoint_freq": 128,
            "policy_kwargs": {"net_arch": [32, 32]},
        },  # fmt: skip
        "td3": {
            "learning_starts": 64,
            "batch_size": 32,
            "buffer_size": 2000,
            "eval_freq": 128,
            "checkpoint_freq": 128,
            "action_noise_std": 0.1,
            "policy_kwargs": {"net_arch": [32, 32]},
        },  # fmt: skip
    },
    "UR3CircleTracking-v0": {"ppo": {"gamma": 0.9}},
}
KINEMATIC_SHORT = {"sim": "kinematic", "duration": 2.0}


@pytest.fixture
def small_config(tmp_path):
    path = tmp_path / "hp.yaml"
    path.write_text(yaml.safe_dump(SMALL))
    return path


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_smoke_train_save_and_score(algo, small_config, tmp_path):
    run = tmp_path / algo
    final = train(TrainConfig(algo, "UR3CircleTracking-v0", run, timesteps=300, seed=1, env_kwargs=KINEMATIC_SHORT,
                              config=small_config, progress_bar=False, command=f"train.py --algo {algo}"))  # fmt: skip
    assert final.is_file() and (run / "best_model.zip").is_file()
    resolved = yaml.safe_load((run / "config.yaml").read_text())
    assert resolved["algo"] == algo and resolved["seed"] == 1 and resolved["env_kwargs"] == KINEMATIC_SHORT
    assert (run / "command.txt").read_text() == f"train.py --algo {algo}\n"
    status = json.loads((run / "status.json").read_text())
    assert status["finished"] is True and status["state"] == "finished" and status["error"] is None
    assert list((run / "checkpoints").glob(f"{algo}_*_steps.zip"))
    assert list((run / "tb").rglob("events.out.tfevents.*"))
    curve = (run / "eval" / "curve.csv").read_text().splitlines()
    assert curve[0].startswith("timesteps,rms_position_error_m") and len(curve) >= 3
    # The saved model is scored by the evaluation beside a built-in controller, in one summary.
    out = tmp_path / f"eval_{algo}"
    records = evaluate(EvaluationConfig(["UR3CircleTracking-v0"], [f"{algo}:{final}", "clik-pinv:gain=10"],
                                        sims=("kinematic",), env_kwargs={"duration": 2.0}, out=out, plots=False,
                                        progress=False))  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())["records"]
    assert [r["policy"] for r in summary] == [f"{algo}:{final}", "clik-pinv:gain=10"]
    # An untrained agent may end early on a joint limit; it is scored all the same.
    assert 0 < records[0]["steps"] <= 50 and records[0]["rms_position_error_m"] > 0


def test_tensorboard_has_tracking_metrics(small_config, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "tb"
    train(TrainConfig("ppo", "UR3LineTracking-v0", run, timesteps=512, env_kwargs=KINEMATIC_SHORT, config=small_config,
                      progress_bar=False))  # fmt: skip
    acc = EventAccumulator(str(next((run / "tb").rglob("events.out.tfevents.*"))))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"tracking/position_error_m", "tracking/orientation_error_rad", "eval/rms_position_error_m"} <= tags
    assert "rollout/ep_rew_mean" in tags or "train/loss" in tags


def test_library_resume_reads_the_run_and_extends_it(small_config, tmp_path):
    run = tmp_path / "resume"
    train(TrainConfig("ppo", "UR3CircleTracking-v0", run, timesteps=256, env_kwargs=KINEMATIC_SHORT,
                      config=small_config, progress_bar=False))  # fmt: skip
    digest = hashlib.sha256((run / "config.yaml").read_bytes()).hexdigest()
    assert json.loads((run / "status.json").read_text())["timesteps"] == 256
    # No env, kwargs, config or seed: they are the run's. timesteps=256 trains 256 more steps.
    train(TrainConfig(resume=run, timesteps=256, progress_bar=False))
    status = json.loads((run / "status.json").read_text())
    assert status["timesteps"] == saved_timesteps(run / "final_model.zip") == 512
    # config.yaml is the run's start, byte for byte; the extended budget is in status.json.
    assert hashlib.sha256((run / "config.yaml").read_bytes()).hexdigest() == digest
    assert status["budget"] == 512 and run_budget(run) == 512
    assert yaml.safe_load((run / "config.yaml").read_text())["timesteps"] == 256
    with pytest.raises(ValueError, match="--algo sac: the run in .* was trained with algorithm ppo"):
        train(TrainConfig("sac", "UR3CircleTracking-v0", resume=run, config=small_config, env_kwargs=KINEMATIC_SHORT))


@pytest.mark.slow
def test_sigint_saves_a_loadable_model(tmp_path):
    run = tmp_path / "sigint"
    cmd = [sys.executable, str(REPO / "train.py"), "--algo", "sac", "--env", "UR3LineTracking-v0",
           "--env-kwargs", "sim=kinematic", "--timesteps", "1000000", "--out", str(run), "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 120
    curve = run / "eval" / "curve.csv"
    # The step-0 evaluation done (its curve row written): learn() is taking steps. Waiting for the TensorBoard
    # file instead (written before that evaluation) let SIGINT land in it on a loaded machine, at 0 steps.
    while not (curve.is_file() and len(curve.read_text().splitlines()) >= 2) and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, out
    status = json.loads((run / "status.json").read_text())
    assert status["interrupted"] is True and status["state"] == "interrupted" and 0 < status["timesteps"] < 1_000_000
    assert "Traceback" not in out and "interrupted: saved" in out
    from stable_baselines3 import SAC

    model = SAC.load(run / "final_model.zip", device="cpu")
    assert model.observation_space.shape == (39,)


def test_config_resolution(small_config):
    hp = load_config(small_config, "UR3CircleTracking-v0", "ppo")
    assert hp["gamma"] == 0.9 and hp["n_steps"] == 64  # env override on top of the default
    assert "gamma" not in load_config(small_config, "UR3LineTracking-v0", "ppo")
    # The committed config resolves for every env and algorithm.
    for env_id in ("UR3LineTracking-v0", "UR3CircleTracking-v0"):
        for algo in ("ppo", "sac", "td3"):
            assert load_config(REPO / "ur3_gym" / "configs" / "hyperparams.yaml", env_id, algo)["n_timesteps"] > 0


def test_native_block_applies_to_the_native_vector_env_only(tmp_path):
    path = tmp_path / "hp.yaml"
    path.write_text(yaml.safe_dump({"default": {"ppo": {"n_steps": 512, "n_envs": 4, "native": {"n_envs": 64}}}}))
    assert load_config(path, "UR3LineTracking-v0", "ppo") == {"n_steps": 512, "n_envs": 4}
    assert load_config(path, "UR3LineTracking-v0", "ppo", vec="native") == {"n_steps": 512, "n_envs": 64}
    path.write_text(yaml.safe_dump({"default": {"ppo": {"native": {"learnin_rate": 1e-3}}}}))
    with pytest.raises(ValueError, match=r"default.ppo.native.learnin_rate: not a PPO hyperparameter.*learning_rate"):
        load_config(path, "UR3LineTracking-v0", "ppo")
    # The committed large-batch block: many envs, short rollouts, large minibatches.
    native = load_config(REPO / "ur3_gym" / "configs" / "hyperparams.yaml", "UR3LineTracking-v0", "ppo", "native")
    assert native["n_envs"] >= 256 and native["n_steps"] <= 32 and native["batch_size"] >= 1024


def test_default_vectorisation_follows_the_backend(small_config, tmp_path):
    train(TrainConfig("ppo", "UR3LineTracking-v0", tmp_path / "k", timesteps=64, config=small_config,
                      env_kwargs=KINEMATIC_SHORT, n_envs=2, progress_bar=False))  # fmt: skip
    assert yaml.safe_load((tmp_path / "k" / "config.yaml").read_text())["vec"] == "native"
    from ur3_gym.training.vec import default_vec

    assert default_vec({"sim": "pybullet"}, 4) == "subproc"
    assert default_vec({}, 1) == "dummy"


def test_config_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"default": {}, "UR3LineTrackin-v0": {}}))
    with pytest.raises(ValueError, match="Did you mean UR3LineTracking-v0"):
        load_config(bad, "UR3LineTracking-v0", "ppo")
    nodefault = tmp_path / "nodefault.yaml"
    nodefault.write_text(yaml.safe_dump({"UR3LineTracking-v0": {}}))
    with pytest.raises(ValueError, match="'default' entry"):
        load_config(nodefault, "UR3LineTracking-v0", "ppo")
    act = tmp_path / "act.yaml"
    act.write_text(yaml.safe_dump({"default": {"ppo": {"policy_kwargs": {"activation_fn": "__import__('os')"}}}}))
    with pytest.raises(ValueError, match="activation_fn"):
        train(TrainConfig("ppo", "UR3LineTracking-v0", tmp_path / "x", timesteps=10, config=act,
                          env_kwargs=KINEMATIC_SHORT))  # fmt: skip


def test_run_settings_are_the_one_table_of_the_run_keys(small_config):
    import dataclasses

    from ur3_gym.training.config import RUN_KEYS, RunSettings

    # The file's run keys are the dataclass's fields, in its order, with its defaults.
    assert list(RUN_KEYS) == [f.name for f in dataclasses.fields(RunSettings)]
    defaults = RunSettings()
    assert (defaults.eval_freq, defaults.checkpoint_freq, defaults.keep_checkpoints) == (10_000, 50_000, 5)
    assert (defaults.n_timesteps, defaults.n_envs, defaults.policy, defaults.selection) == (100_000, 1, "MlpPolicy",
                                                                                            "median")  # fmt: skip
    # Read once from a run's hyperparameters: SB3's arguments left out, YAML's whole numbers made floats where the
    # key is a float, a list of features a tuple.
    hp = load_config(small_config, "UR3LineTracking-v0", "ppo")
    settings = RunSettings.from_hyperparameters({**hp, "reward_scale": 2, "features": ["sincos"], "eval_freq": 64})
    assert settings.reward_scale == 2.0 and isinstance(settings.reward_scale, float)
    assert settings.features == ("sincos",) and settings.eval_freq == 64 and settings.history == 1
    # Each check is the file's: the message names the key, what was expected and what came.
    with pytest.raises(ValueError, match=r"hyperparameters\.eval_freq: expected a positive int, got 0"):
        RunSettings.from_hyperparameters({"eval_freq": 0})
    with pytest.raises(ValueError, match=r"hyperparameters\.selection: expected one of \['median', 'mean'"):
        RunSettings.from_hyperparameters({"selection": "best"})
    with pytest.raises(ValueError, match=r"\.validation_size: expected int, got None"):  # None is "not set" only
        RunSettings.from_hyperparameters({"validation_size": None})


def test_cli_messages(capsys, tmp_path):
    assert main(["--algo", "ppp", "--out", str(tmp_path / "a")]) == 2
    assert "Did you mean ppo" in capsys.readouterr().err
    assert main(["--env", "UR3CircleTrackng-v0", "--out", str(tmp_path / "b")]) == 2
    assert "Did you mean UR3CircleTracking-v0" in capsys.readouterr().err


def test_negative_seed_draws_and_prints(small_config, tmp_path, capsys):
    code = main(["--algo", "ppo", "--env", "UR3CircleTracking-v0", "--env-kwargs", "sim=kinematic", "duration=2.0",
                 "--timesteps", "64", "--seed", "-1", "--config", str(small_config), "--out", str(tmp_path / "r"),
                 "--no-progress"])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    seed = int(printed.split("seed: drew ")[1].split()[0])
    assert yaml.safe_load((tmp_path / "r" / "config.yaml").read_text())["seed"] == seed >= 0


def test_train_py_help_runs():
    out = subprocess.run([sys.executable, str(REPO / "train.py"), "--help"], capture_output=True, text=True, check=True)
    assert "--resume" in out.stdout and "--config" in out.stdout


def test_default_command_is_the_process_command_line(small_config, tmp_path):
    import shlex

    run = tmp_path / "cmd"
    train(TrainConfig("ppo", "UR3LineTracking-v0", run, timesteps=64, env_kwargs=KINEMATIC_SHORT, config=small_config,
                      progress_bar=False))  # fmt: skip
    assert (run / "command.txt").read_text() == shlex.join([sys.executable, *sys.argv]) + "\n"


def test_run_folder_holds_one_run(small_config, tmp_path, capsys):
    run = tmp_path / "one"
    common = ["--algo", "ppo", "--env", "UR3CircleTracking-v0", "--sim", "kinematic", "--env-kwargs", "duration=2.0",
              "--timesteps", "64", "--config", str(small_config), "--no-progress"]  # fmt: skip
    assert main([*common, "--out", str(run)]) == 0
    printed = capsys.readouterr().out
    # The printed evaluate command scores the model on its own task and backend, into the run folder.
    command = printed.split("evaluate with: ")[1].strip()
    assert "--env UR3CircleTracking-v0 --sim kinematic" in command and "--env-kwargs duration=2.0" in command
    assert command.endswith(f"--out {run / 'evaluation'}")
    from ur3_gym.evaluation import main as evaluate_main

    argv = shlex_split_after_script(command)
    assert evaluate_main([*argv, "--no-plots"]) == 0
    assert json.loads((run / "evaluation" / "summary.json").read_text())["records"][0]["sim"] == "kinematic"
    before = (run / "final_model.zip").read_bytes()
    # A second run into the same folder is refused; nothing in it changes.
    assert main([*common, "--out", str(run), "--seed", "5"]) == 2
    assert "already holds files" in capsys.readouterr().err
    assert (run / "final_model.zip").read_bytes() == before
    # --overwrite replaces the whole folder (no stale best model or curve).
    (run / "stale.txt").write_text("old")
    assert main([*common, "--out", str(run), "--seed", "5", "--overwrite"]) == 0
    assert not (run / "stale.txt").exists() and yaml.safe_load((run / "config.yaml").read_text())["seed"] == 5
    # --overwrite never deletes a folder that is not a run folder.
    other = tmp_path / "other"
    other.mkdir()
    (other / "thesis.tex").write_text("x")
    assert main([*common, "--out", str(other), "--overwrite"]) == 2
    assert (other / "thesis.tex").is_file()


def shlex_split_after_script(command: str) -> list[str]:
    import shlex

    argv = shlex.split(command)
    return argv[argv.index("baselines/evaluate.py") + 1 :]


def test_drawn_seed_names_the_folder(small_config, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["--algo", "ppo", "--env", "UR3CircleTracking-v0", "--env-kwargs", "sim=kinematic", "duration=2.0",
                 "--timesteps", "64", "--seed", "-1", "--config", str(small_config), "--no-progress"]) == 0  # fmt: skip
    seed = int(capsys.readouterr().out.split("seed: drew ")[1].split()[0])
    run = tmp_path / "runs" / f"ppo_UR3CircleTracking-v0_s{seed}"
    assert yaml.safe_load((run / "config.yaml").read_text())["seed"] == seed


def test_failed_run_says_so(tmp_path):
    bad = tmp_path / "bad.yaml"
    # Valid names and types, but SB3 refuses the value when it builds the model.
    bad.write_text(yaml.safe_dump({"default": {"ppo": {"n_steps": 1, "batch_size": 64, "n_envs": 1}}}))
    run = tmp_path / "failed"
    with pytest.raises(Exception):  # noqa: B017 - whatever SB3 raises, the folder must say so
        train(TrainConfig("ppo", "UR3LineTracking-v0", run, timesteps=64, config=bad, env_kwargs=KINEMATIC_SHORT))
    status = json.loads((run / "status.json").read_text())
    assert status["state"] == "failed" and status["finished"] is False and status["error"]
    # A bad input is refused before any folder exists.
    with pytest.raises(ValueError, match="Did you mean duration"):
        train(TrainConfig("ppo", "UR3LineTracking-v0", tmp_path / "never", config=bad, env_kwargs={"duratio": 2.0}))
    assert not (tmp_path / "never").exists()


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ({"default": {"ppo": {"learnin_rate": 1e-3}}}, r"default\.ppo\.learnin_rate.*Did you mean learning_rate"),
        ({"default": {"ppo": {}}, "UR3LineTracking-v0": {"ppo": {"gama": 0.9}}}, r"UR3LineTracking-v0\.ppo\.gama"),
        ({"default": {"ppo": {"policy_kwargs": {"net_arc": [8]}}}}, r"policy_kwargs\.net_arc.*Did you mean net_arch"),
        ({"default": {"ppo": {"learning_rate": "fast"}}}, r"learning_rate: expected float.*got 'fast'"),
        ({"default": {"ppo": {"learning_rate": "3e-4"}}}, r"write 3\.0e-4"),
        ({"default": {"ppo": {"n_envs": 0}}}, r"n_envs: expected a positive int"),
        ({"default": {"ppo": {"keep_checkpoints": 0}}}, r"keep_checkpoints: expected a positive int"),
        ({"default": {"n_steps": 64, "gamma": 0.9}}, r"default\.gamma: a hyperparameter where an algorithm is"),
        ({"default": {"ppoo": {}}}, r"Did you mean ppo"),
        ({"default": {"sac": {}}}, r"no ppo entry under default or UR3LineTracking-v0"),
        ({"default": {"ppo": {"policy_kwargs": {"activation_fn": "swish"}}}}, r"activation_fn: expected one of"),
    ],
)
def test_config_checks_every_level(entry, match, tmp_path):
    path = tmp_path / "hp.yaml"
    path.write_text(yaml.safe_dump(entry))
    with pytest.raises(ValueError, match=match):
        load_config(path, "UR3LineTracking-v0", "ppo")


def test_config_file_errors(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        load_config(tmp_path / "missing.yaml", "UR3LineTracking-v0", "ppo")
    broken = tmp_path / "broken.yaml"
    broken.write_text("default:\n  ppo:\n    gamma: [0.9\n")
    with pytest.raises(ValueError, match="line 4"):
        load_config(broken, "UR3LineTracking-v0", "ppo")


def test_training_vec_env_kinds():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from ur3_gym.training import TrainingWrappers, make_training_vec_env

    venv = make_training_vec_env("UR3LineTracking-v0", 2, 0, KINEMATIC_SHORT, vec=None,
                                 wrappers=TrainingWrappers(reward_scale=10.0))
    try:
        assert isinstance(venv, DummyVecEnv) and venv.num_envs == 2
        venv.reset()
        _, rewards, _, infos = venv.step(np.zeros((2, 6), dtype=np.float32))
        assert rewards.shape == (2,) and "position_error" in infos[0]
    finally:
        venv.close()
    with pytest.raises(ValueError, match="expected one of"):
        make_training_vec_env("UR3LineTracking-v0", 1, 0, KINEMATIC_SHORT, vec="threads")
    with pytest.raises(ValueError, match="kinematic backend only"):
        make_training_vec_env("UR3LineTracking-v0", 1, 0, {"duration": 2.0}, vec="native")


# A run that SIGINT stops part-way: 2048 steps of PPO on two native envs of the short circle (rollouts of 128
# steps, a checkpoint every 256, one evaluation every 1024), seed 3: nothing here is a default of train.py.
RESUMABLE = {**SMALL, "default": {**SMALL["default"], "ppo": {**SMALL["default"]["ppo"], "eval_freq": 1024,
                                                               "checkpoint_freq": 256}}}  # fmt: skip
RESUMABLE_ARGS = ["--algo", "ppo", "--env", "UR3CircleTracking-v0", "--sim", "kinematic", "--env-kwargs",
                  "duration=2.0", "--seed", "3", "--n-envs", "2", "--timesteps", "2048", "--no-progress"]  # fmt: skip


def _ignore_sigint() -> None:
    # What a shell without job control does to a command it starts in the background (`train.py ... &`).
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.fixture(scope="module")
def interrupted_run(tmp_path_factory):
    """A train.py process started with SIGINT ignored, sent SIGINT after its first checkpoint.

    Returns:
        The run folder, the exit status and the process's output.
    """
    root = tmp_path_factory.mktemp("interrupted")
    config = root / "hp.yaml"
    config.write_text(yaml.safe_dump(RESUMABLE))
    run = root / "run"
    cmd = [sys.executable, str(REPO / "train.py"), *RESUMABLE_ARGS, "--config", str(config), "--out", str(run)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=root,
                            preexec_fn=_ignore_sigint)  # fmt: skip
    deadline = time.time() + 120
    while not list((run / "checkpoints").glob("*_steps.zip")) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:  # SIGINT ignored: the run goes on; end it so that the test can fail
        proc.kill()
        out, _ = proc.communicate()
    return run, proc.returncode, out


def test_sigint_stops_and_saves_a_run_started_with_sigint_ignored(interrupted_run):
    run, code, out = interrupted_run
    assert code == 130, out
    status = json.loads((run / "status.json").read_text())
    assert status["state"] == "interrupted" and 256 <= status["timesteps"] < 2048
    assert saved_timesteps(run / "final_model.zip") == status["timesteps"]
    assert "Traceback" not in out and f"interrupted: saved {run / 'final_model.zip'}" in out


def _copy_run(src: pathlib.Path, dst: pathlib.Path) -> pathlib.Path:
    shutil.copytree(src, dst)
    return dst


def test_resume_with_no_other_argument_continues_the_run_as_configured(interrupted_run, tmp_path, monkeypatch,
                                                                        capsys):  # fmt: skip
    from stable_baselines3 import PPO

    run = _copy_run(interrupted_run[0], tmp_path / "run")
    monkeypatch.chdir(tmp_path)  # a run of train.py's defaults would land in ./runs
    config = (run / "config.yaml").read_bytes()
    before = saved_timesteps(run / "final_model.zip")
    assert main(["--resume", str(run)]) == 0
    printed = capsys.readouterr().out
    # The run goes on where it stopped, as it was configured: config.yaml is untouched, the model continues
    # to the run's budget with its envs, seed and hyperparameters, in its own folder.
    assert (run / "config.yaml").read_bytes() == config
    model = PPO.load(run / "final_model.zip", device="cpu")
    # SIGINT may have landed inside a rollout: from there PPO goes on by whole rollouts of 128 steps.
    end = before + math.ceil((2048 - before) / 128) * 128
    assert model.num_timesteps == end >= 2048 > before
    assert model.n_envs == 2 and model.n_steps == 64 and model.gamma == 0.9 and model.seed == 3
    status = json.loads((run / "status.json").read_text())
    assert status["state"] == "finished" and status["resumed_from"]["timesteps"] == before
    assert len((run / "command.txt").read_text().splitlines()) == 2  # the first command, then the resume
    assert not (tmp_path / "runs").exists()
    # The printed evaluate command names the run's own task and backend.
    command = printed.split("evaluate with: ")[1].strip()
    assert "--env UR3CircleTracking-v0 --sim kinematic --policy ppo:" in command and "duration=2.0" in command
    # At its budget the run has nothing left to do: --timesteps N trains N more steps, with the same settings
    # accepted when they are the run's (they change nothing).
    assert main(["--resume", str(run)]) == 2
    assert f"the run is at its budget ({end} of 2048 steps)" in capsys.readouterr().err
    same = ["--algo", "ppo", "--env", "UR3CircleTracking-v0", "--sim", "kinematic", "--env-kwargs", "duration=2.0",
            "--seed", "3", "--n-envs", "2", "--vec", "native", "--out", str(run)]  # fmt: skip
    assert main(["--resume", str(run), "--timesteps", "256", *same, "--no-progress"]) == 0
    assert saved_timesteps(run / "final_model.zip") == end + 256
    assert (run / "config.yaml").read_bytes() == config
    assert json.loads((run / "status.json").read_text())["budget"] == end + 256
    # An older checkpoint of a run that went on is refused: two continuations would share one folder.
    oldest = min((run / "checkpoints").glob("*_steps.zip"), key=saved_timesteps)
    assert main(["--resume", str(oldest)]) == 2
    assert f"the run went on to {end + 256} steps" in capsys.readouterr().err


def test_resume_from_the_newest_checkpoint_inside_a_run(interrupted_run, tmp_path, capsys):
    run = _copy_run(interrupted_run[0], tmp_path / "run")
    (run / "final_model.zip").unlink()  # as a run killed outright (SIGKILL, power cut) leaves its folder
    config = (run / "config.yaml").read_bytes()
    newest = max((run / "checkpoints").glob("*_steps.zip"), key=saved_timesteps)
    start = saved_timesteps(newest)
    assert main(["--resume", str(newest), "--no-progress"]) == 0
    assert (run / "config.yaml").read_bytes() == config
    assert saved_timesteps(run / "final_model.zip") == 2048 > start
    assert f"resuming {run} from {newest}" in capsys.readouterr().out


@pytest.mark.parametrize(
    "flag",
    [
        ["--seed", "4"],
        ["--seed", "-1"],
        ["--algo", "sac"],
        ["--env", "UR3LineTracking-v0"],
        ["--sim", "pybullet"],
        ["--env-kwargs", "duration=3.0"],
        ["--env-kwargs", "randomize=true"],
        ["--n-envs", "4"],
        ["--vec", "dummy"],
        ["--residual", "clik-dls:gain=10,damping=0.05"],
        ["--residual-scale", "0.5"],
        ["--config", str(REPO / "ur3_gym" / "configs" / "hyperparams.yaml")],
        ["--out", "elsewhere"],
        ["--overwrite"],
    ],
)
def test_resume_refuses_a_flag_that_would_change_the_run(flag, interrupted_run, capsys):
    run = interrupted_run[0]
    files = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    assert main(["--resume", str(run), *flag]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {flag[0]}") and len(err.splitlines()) == 1, err
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == files  # nothing touched


def test_keep_checkpoints_prunes_and_the_rounded_budget_is_stated(tmp_path, capsys):
    config = tmp_path / "hp.yaml"
    hp = {**SMALL["default"]["ppo"], "checkpoint_freq": 64, "keep_checkpoints": 2}
    config.write_text(yaml.safe_dump({"default": {"ppo": hp}}))
    run = tmp_path / "run"
    assert main(["--env", "UR3LineTracking-v0", "--sim", "kinematic", "--env-kwargs", "duration=2.0", "--timesteps",
                 "500", "--config", str(config), "--out", str(run), "--no-progress"]) == 0  # fmt: skip
    # PPO collects whole rollouts (n_steps 64 x 1 env): 500 steps become 512, and the output says so.
    assert "timesteps: 500 rounds up to 512 (PPO collects whole rollouts of n_steps 64 x n_envs 1" in (
        capsys.readouterr().out
    )
    assert json.loads((run / "status.json").read_text())["timesteps"] == 512
    # Eight checkpoints were written (every 64 steps); the newest two are kept, and the best and final models.
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["ppo_448_steps.zip", "ppo_512_steps.zip"]
    assert (run / "best_model.zip").is_file() and (run / "final_model.zip").is_file()


def test_train_takes_its_config_object_and_nothing_else(small_config, tmp_path):
    config = TrainConfig("ppo", "UR3CircleTracking-v0", tmp_path / "run", timesteps=256, env_kwargs=KINEMATIC_SHORT,
                         config=small_config, progress_bar=False)  # fmt: skip
    final = train(config)
    assert final == tmp_path / "run" / "final_model.zip" and saved_timesteps(final) == 256
    with pytest.raises(TypeError, match="train: expected a TrainConfig .*, got str"):
        train("ppo")
    with pytest.raises(TypeError):  # the config is the signature: no keyword beside it
        train(config, seed=4)
    with pytest.raises(ValueError, match="algo 'ppx'"):  # checked before any folder
        train(dataclasses.replace(config, algo="ppx", out=tmp_path / "other"))
    assert not (tmp_path / "other").exists()


def test_one_activation_table_for_the_agents_and_the_students(tmp_path):
    import torch

    from ur3_gym.policies.algorithms import ACTIVATIONS, activation_class
    from ur3_gym.policies.students import make_student

    # Every name of the table is a torch module, for a PPO config and a student alike (they disagreed before).
    for name in ACTIVATIONS:
        assert issubclass(activation_class(name), torch.nn.Module) and activation_class(name).__name__.lower() == name
    with pytest.raises(ValueError, match=r"activation 'swish': expected one of \['tanh', 'relu', 'elu', 'silu'"):
        activation_class("swish")
    config = tmp_path / "hp.yaml"
    ppo = {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "n_envs": 2,
           "policy_kwargs": {"net_arch": [8], "activation_fn": "silu"}}  # fmt: skip
    config.write_text(yaml.safe_dump({"default": {"ppo": ppo}}))
    run = tmp_path / "run"
    train(TrainConfig("ppo", "UR3LineTracking-v0", run, timesteps=128, config=config, progress_bar=False,
                      env_kwargs={"sim": "kinematic", "duration": 1.0}))  # fmt: skip
    from stable_baselines3 import PPO

    assert PPO.load(run / "final_model.zip").policy.activation_fn is torch.nn.SiLU
    student = make_student("bc", net_arch=(8,), activation="elu")
    assert any(isinstance(m, torch.nn.ELU) for m in student.policy.modules())
