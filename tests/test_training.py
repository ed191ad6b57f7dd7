"""train.py: real SB3 training for a few hundred steps, saving, scoring, SIGINT, resume, config handling."""

import json
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import yaml

from ur3_gym.evaluation import evaluate
from ur3_gym.training import load_config, main, train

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
    final = train(algo, "UR3CircleTracking-v0", run, timesteps=300, seed=1, env_kwargs=KINEMATIC_SHORT,
                  config=small_config, progress_bar=False)  # fmt: skip
    assert final.is_file() and (run / "best_model.zip").is_file()
    resolved = yaml.safe_load((run / "config.yaml").read_text())
    assert resolved["algo"] == algo and resolved["seed"] == 1 and resolved["env_kwargs"] == KINEMATIC_SHORT
    assert "train.py" in (run / "command.txt").read_text() or "pytest" in (run / "command.txt").read_text()
    assert json.loads((run / "status.json").read_text())["finished"] is True
    assert list((run / "checkpoints").glob(f"{algo}_*_steps.zip"))
    assert list((run / "tb").rglob("events.out.tfevents.*"))
    curve = (run / "eval" / "curve.csv").read_text().splitlines()
    assert curve[0].startswith("timesteps,rms_position_error_m") and len(curve) >= 3
    # The saved model is scored by the evaluation beside a built-in controller, in one summary.
    out = tmp_path / f"eval_{algo}"
    records = evaluate(["UR3CircleTracking-v0"], [f"{algo}:{final}", "clik-pinv:gain=10"], sims=("kinematic",),
                       env_kwargs={"duration": 2.0}, out=out, plots=False, progress=False)  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    assert [r["policy"] for r in summary] == [f"{algo}:{final}", "clik-pinv:gain=10"]
    # An untrained agent may end early on a joint limit; it is scored all the same.
    assert 0 < records[0]["steps"] <= 50 and records[0]["rms_position_error_m"] > 0


def test_tensorboard_has_tracking_metrics(small_config, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "tb"
    train("ppo", "UR3LineTracking-v0", run, timesteps=512, env_kwargs=KINEMATIC_SHORT, config=small_config,
          progress_bar=False)  # fmt: skip
    acc = EventAccumulator(str(next((run / "tb").rglob("events.out.tfevents.*"))))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"tracking/position_error_m", "tracking/orientation_error_rad", "eval/rms_position_error_m"} <= tags
    assert "rollout/ep_rew_mean" in tags or "train/loss" in tags


def test_resume_continues_from_checkpoint(small_config, tmp_path):
    run = tmp_path / "resume"
    train("ppo", "UR3CircleTracking-v0", run, timesteps=256, env_kwargs=KINEMATIC_SHORT, config=small_config,
          progress_bar=False)  # fmt: skip
    first = json.loads((run / "status.json").read_text())["timesteps"]
    train("ppo", "UR3CircleTracking-v0", run, timesteps=256, env_kwargs=KINEMATIC_SHORT, config=small_config,
          resume=run, progress_bar=False)  # fmt: skip
    assert json.loads((run / "status.json").read_text())["timesteps"] >= first + 256


def test_sigint_saves_a_loadable_model(tmp_path):
    run = tmp_path / "sigint"
    cmd = [sys.executable, str(REPO / "train.py"), "--algo", "sac", "--env", "UR3LineTracking-v0",
           "--env-kwargs", "sim=kinematic", "--timesteps", "1000000", "--out", str(run), "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 120
    while not list((run / "tb").rglob("events.out.tfevents.*")) and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(2.0)  # well into learn()
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    status = json.loads((run / "status.json").read_text())
    assert status["interrupted"] is True and 0 < status["timesteps"] < 1_000_000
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
        train("ppo", "UR3LineTracking-v0", tmp_path / "x", timesteps=10, config=act, env_kwargs=KINEMATIC_SHORT)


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
