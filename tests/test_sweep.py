"""baselines/sweep.py: the grid, and a real two-trial Ray Tune sweep on this machine with a tiny budget."""

import importlib.util
import json
import pathlib

import pytest
import yaml

from ur3_gym.policies.algorithms import saved_residual
from ur3_gym.training.sweep import SweepGrid, grid

REPO = pathlib.Path(__file__).resolve().parent.parent
DLS = "clik-dls:gain=10,damping=0.05"
PPO = {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "n_envs": 1, "eval_freq": 64, "checkpoint_freq": 64,
       "validation_size": 2, "policy_kwargs": {"net_arch": [8]}}  # fmt: skip
TINY = {"default": {"ppo": PPO}}


def _cli():
    spec = importlib.util.spec_from_file_location("sweep_cli", REPO / "baselines" / "sweep.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_grid_names_every_trial_and_checks_it(tmp_path):
    trials = grid(SweepGrid(["ppo", "sac"], ["UR3LineTracking-v0"], ["kinematic", "pybullet"], ["none", DLS], [0, 1]),
                  tmp_path)  # fmt: skip
    assert len(trials) == 16 and len({t.out for t in trials}) == 16
    assert trials[0].name == "ppo_UR3LineTracking-v0_kinematic_pure_s0"
    assert trials[3].name == "ppo_UR3LineTracking-v0_kinematic_res-clik-dls-gain-10-damping-0.05-x0.1_s1"
    assert all(pathlib.Path(t.out).is_absolute() and pathlib.Path(t.config).is_absolute() for t in trials)
    for args, match in ((["a2c"], "algo"), (["ppo"], "not registered")):
        with pytest.raises(ValueError, match=match):
            grid(SweepGrid(args, ["UR3LineTracking-v0" if match == "algo" else "UR3Lin-v0"], ["kinematic"],
                           ["none"], [0]), tmp_path)  # fmt: skip
    with pytest.raises(ValueError, match="Did you mean clik-dls"):
        grid(SweepGrid(["ppo"], ["UR3LineTracking-v0"], ["kinematic"], ["clik-dsl"], [0]), tmp_path)
    with pytest.raises(ValueError, match="repeats"):
        grid(SweepGrid(["ppo"], ["UR3LineTracking-v0"], ["kinematic"], ["none"], [0, 0]), tmp_path)
    assert _cli().main(["--algo", "ppo", "--seeds", "0", "--dry-run", "--out", str(tmp_path)]) == 0


@pytest.fixture
def local_ray():
    ray = pytest.importorskip("ray", reason='Ray Tune is not installed (pip install "ur3-gym[sweep]")')
    pytest.importorskip("ray.tune", reason='Ray Tune is not installed (pip install "ur3-gym[sweep]")')
    yield
    ray.shutdown()  # the sweep started a local instance in this process


def test_two_trial_sweep_runs_locally(local_ray, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # local, whatever the shell says
    config = tmp_path / "hp.yaml"
    config.write_text(yaml.safe_dump(TINY))
    out = tmp_path / "sweep"
    argv = ["--algo", "ppo", "--env", "UR3CircleTracking-v0", "--sim", "kinematic", "--residual", "none", DLS,
            "--seeds", "0", "--timesteps", "64", "--config", str(config), "--env-kwargs", "duration=1.0",
            "randomize=true", "--out", str(out), "--num-cpus", "2"]  # fmt: skip
    assert _cli().main(argv) == 0
    summary = json.loads((out / "sweep.json").read_text())
    assert [t["state"] for t in summary["trials"]] == ["finished", "finished"]
    pure, residual = (pathlib.Path(t["out"]) for t in summary["trials"])
    for run in (pure, residual):
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        assert cfg["timesteps"] == 64 and cfg["env_kwargs"]["randomize"] is True
        assert cfg["model_selection"] == "validation" and (run / "best_model.zip").is_file()
    assert saved_residual(pure / "final_model.zip") is None
    assert saved_residual(residual / "final_model.zip") == {"base": DLS, "scale": 0.1}
    assert all(t["best_selection_rms_position_error_m"] > 0 for t in summary["trials"])
    # Rerunning skips the finished runs: their models are not touched.
    stamp = (pure / "final_model.zip").stat().st_mtime_ns
    assert _cli().main(argv) == 0
    assert (pure / "final_model.zip").stat().st_mtime_ns == stamp
    assert "wrote" in capsys.readouterr().out


def test_sweep_json_keeps_the_trials_of_earlier_sweeps(tmp_path):
    from ur3_gym.training.sweep import _write_summary

    path = tmp_path / "sweep.json"
    _write_summary(path, None, [{"name": "a", "state": "finished"}, {"name": "b", "state": "failed"}])
    _write_summary(path, None, [{"name": "b", "state": "finished"}, {"name": "c", "state": "finished"}])
    trials = json.loads(path.read_text())["trials"]
    assert [(t["name"], t["state"]) for t in trials] == [("a", "finished"), ("b", "finished"), ("c", "finished")]
