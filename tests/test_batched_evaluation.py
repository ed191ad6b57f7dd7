"""Batched and parallel evaluation: the same records, rows, step files and plots as the per-episode path.

Real envs, controllers and shipped SB3 models (baselines/models/), no mocks. Floats are compared to rounding
(the vector env follows the single env to about 1e-15, ``ur3_gym.env.vector``; an analytic IK error of 1e-8 m
carries that as 1e-7 of itself), integers, flags and counts exactly; step times are measured, not compared.
"""

import csv
import json
import pathlib

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO, SAC

from ur3_gym import controllers
from ur3_gym.env.observation import obs_slice
from ur3_gym.evaluation import EvaluationConfig, evaluate, main, make_policy, parse_policy_spec
from ur3_gym.evaluation.batched import batch_actions, make_batch_env, row_exact, run_batch, run_policies
from ur3_gym.evaluation.parallel import collect, episode_pool, submit_episodes
from ur3_gym.policies.rollout import run_episode
from ur3_gym.suites import suite_for_env

ROOT = pathlib.Path(__file__).resolve().parent.parent
MODELS = ROOT / "baselines" / "models" / "leaderboard"
ENV = "UR3CircleTracking-v0"
SAC_MODEL = ROOT / "baselines" / "models" / f"sac_{ENV}_kinematic.zip"  # the fixed-reference table's (results.py)
SHORT = {"duration": 2.0}
CLASSICAL = ["analytic-ik", "clik-pinv:gain=10", "clik-transpose:gain=10", "clik-dls:gain=10,damping=0.05",
             "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05", "clik-delay-compensated:delay=0.02"]  # fmt: skip
AGENTS = [f"ppo:{MODELS / f'{ENV}_ppo_pure.zip'}",
          f"ppo:{MODELS / f'{ENV}_ppo_residual_on_clik-adaptive-dls_x0.1.zip'}",
          f"sac:{SAC_MODEL}",
          f"dagger:{MODELS / f'{ENV}_dagger_of_privileged-clik_horizon_1.zip'}"]  # fmt: skip
TIMING = ("mean_step_time_s", "p50_step_time_s", "p95_step_time_s", "p99_step_time_s")
REL, ABS = 1e-6, 1e-12  # rounding: relative, and absolute for errors that are themselves rounding (analytic IK)


def _same(a, b, where: str = "") -> None:
    """``a`` equals ``b`` (nested dicts and lists): floats to rounding, everything else exactly."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            if key not in TIMING:
                _same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert a == pytest.approx(b, rel=REL, abs=ABS), where
    else:
        assert a == b and type(a) is type(b), where


def _csv(path: pathlib.Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def _same_csv(a: pathlib.Path, b: pathlib.Path) -> None:
    ra, rb = _csv(a), _csv(b)
    assert len(ra) == len(rb) and ra[0].keys() == rb[0].keys(), a.name
    for x, y in zip(ra, rb, strict=True):
        for key in x:
            if key in TIMING:
                continue
            try:
                u, v = float(x[key]), float(y[key])
            except ValueError:
                assert x[key] == y[key], (a.name, key)
                continue
            # Printed to 9 digits: a rounding difference may move the last one.
            assert u == pytest.approx(v, rel=1e-8, abs=ABS), (a.name, key)


@pytest.mark.parametrize(
    ("env_kwargs", "specs"),
    [(SHORT, CLASSICAL + AGENTS), ({**SHORT, "realism": "typical"}, CLASSICAL[:5] + AGENTS[:2])],
    ids=["ideal", "realism-typical"],
)
def test_batched_suite_gives_the_per_episode_records_files_and_plots(env_kwargs, specs, tmp_path):
    """``--suite test`` on the kinematic backend: every record, row, step file and plot as episode by episode."""
    common = dict(sims=("kinematic",), suites=("test",), suite_size=4, seed=3, env_kwargs=env_kwargs,
                  progress=False)  # fmt: skip
    batched = evaluate(EvaluationConfig([ENV], specs, out=tmp_path / "batch", **common))
    serial = evaluate(EvaluationConfig([ENV], specs, out=tmp_path / "serial", batch=False, **common))
    _same(batched, serial)
    # The suite's seeds are the per-episode path's (seed + i for reference i), and the records are not trivial.
    rows = _csv(tmp_path / "batch" / "episodes.csv")
    assert [int(r["seed"]) for r in rows[:4]] == [3, 4, 5, 6]
    assert len({r["rms_position_error_m"] for r in rows}) > len(specs)
    assert all(r["statistics"]["n"] == 4 and r["episodes"] == 4 for r in batched)
    assert all(r["mean_step_time_s"] > 0 for r in batched)
    summaries = [json.loads((tmp_path / d / "summary.json").read_text())["suite"] for d in ("batch", "serial")]
    assert (summaries[0]["batch"], summaries[1]["batch"]) == (True, False)
    _same_csv(tmp_path / "batch" / "episodes.csv", tmp_path / "serial" / "episodes.csv")
    steps = sorted(p.name for p in (tmp_path / "batch" / "steps").glob("*.csv"))
    assert len(steps) == len(specs) and steps == sorted(p.name for p in (tmp_path / "serial" / "steps").glob("*.csv"))
    for name in steps:
        _same_csv(tmp_path / "batch" / "steps" / name, tmp_path / "serial" / "steps" / name)
    plots = sorted(p.name for p in (tmp_path / "batch" / "plots").glob("*.png"))
    assert len(plots) == len(specs) + 3  # each policy's, the comparison, the distribution, per reference
    for name in plots:
        assert (tmp_path / "batch" / "plots" / name).read_bytes() == (tmp_path / "serial" / "plots" / name).read_bytes()


def test_pybullet_workers_give_the_serial_records(tmp_path):
    """PyBullet episodes in 2 worker processes: the records and rows of a run in this process, bit for bit."""
    common = dict(sims=("pybullet",), suites=("test", "fixed"), suite_size=3, episodes=2, env_kwargs=SHORT,
                  progress=False)  # fmt: skip
    specs = ["clik-dls:gain=10,damping=0.05", AGENTS[1]]
    parallel = evaluate(EvaluationConfig([ENV], specs, out=tmp_path / "parallel", workers=2, **common))
    serial = evaluate(EvaluationConfig([ENV], specs, out=tmp_path / "serial", workers=1, **common))
    strip = [{k: v for k, v in r.items() if k not in TIMING} for r in parallel]
    assert strip == [{k: v for k, v in r.items() if k not in TIMING} for r in serial]
    assert [r["episodes"] for r in parallel] == [3, 2, 3, 2]
    suites = [json.loads((tmp_path / d / "summary.json").read_text())["suite"] for d in ("parallel", "serial")]
    assert (suites[0]["workers"], suites[1]["workers"]) == (2, 1)
    a, b = _csv(tmp_path / "parallel" / "episodes.csv"), _csv(tmp_path / "serial" / "episodes.csv")
    assert [{k: v for k, v in r.items() if k not in TIMING} for r in a] == [
        {k: v for k, v in r.items() if k not in TIMING} for r in b]  # fmt: skip
    for name in (p.name for p in (tmp_path / "serial" / "steps").glob("*.csv")):
        serial_steps = (tmp_path / "serial" / "steps" / name).read_text()
        assert (tmp_path / "parallel" / "steps" / name).read_text() == serial_steps


def test_a_worker_error_reaches_the_caller():
    """An env error in a worker process (a reference of no rigid poses) is raised here, with its message."""
    spec = parse_policy_spec("clik-dls")
    env = gym.make(ENV, sim="pybullet", **SHORT)
    good = suite_for_env(env, "test", 1).poses[0]
    plan = [(0, {"reference": good}, 0, {}), (1, {"reference": np.zeros((51, 4, 4))}, 1, {})]
    with episode_pool(2) as pool:
        with pytest.raises(ValueError, match="reference"):
            collect(submit_episodes(pool, 2, ENV, {"sim": "pybullet", **SHORT}, spec, plan))
        # The pool still works after a task failed: the good chunk alone.
        (ep,) = collect(submit_episodes(pool, 2, ENV, {"sim": "pybullet", **SHORT}, spec, plan[:1]))
    here = run_episode(env, make_policy(spec, env), 0, {"reference": good})
    np.testing.assert_array_equal(ep.q, here.q)


def test_sb3_networks_act_on_a_batch_row_by_row_exactly():
    """``row_exact``: a batch's actions are the single-observation ones bit for bit; the patch is undone."""
    rng = np.random.default_rng(0)
    obs = (0.3 * rng.normal(size=(37, 39))).astype(np.float32)
    for cls, path in ((PPO, MODELS / f"{ENV}_ppo_pure.zip"), (SAC, SAC_MODEL)):
        model = cls.load(path, device="cpu")
        single = np.stack([model.predict(o, deterministic=True)[0] for o in obs])
        plain = model.predict(obs, deterministic=True)[0]
        with row_exact(model):
            exact = model.predict(obs, deterministic=True)[0]
        np.testing.assert_array_equal(exact, single)
        assert not np.array_equal(plain, single)  # what the patch is for: BLAS sums a batch in another order
        linears = [m for m in model.policy.modules() if type(m).__name__ == "Linear"]
        assert linears and all("forward" not in vars(m) for m in linears)


def test_batched_analytic_ik_holds_the_unreachable_rows_still():
    """The analytic IK on a batch: the per-observation law, unreachable poses at zero velocity and counted."""
    env = gym.make(ENV, sim="kinematic")
    obs = np.stack([env.reset(seed=s)[0] for s in range(8)])
    obs[[1, 6], obs_slice("desired_position")] = [2.0, 0.0, 0.0]  # 2 m away: out of the UR3's reach
    batch_ctrl, single_ctrl = controllers.make("analytic-ik", env), controllers.make("analytic-ik", env)
    batched = batch_actions(batch_ctrl, obs, np.ones(8, dtype=bool))
    single = np.stack([single_ctrl.predict(o)[0] for o in obs])
    np.testing.assert_allclose(batched, single, atol=1e-6)
    assert not batched[[1, 6]].any() and batched[[0, 2]].any()
    assert batch_ctrl.unreachable_steps == single_ctrl.unreachable_steps == 2


def test_run_policies_is_run_batch_of_each_policy():
    """P policies in one vector env of P x N envs: each policy's episodes as its own batch gives them."""
    env = gym.make(ENV, sim="kinematic", **SHORT)
    poses = suite_for_env(env, "test", 3).poses
    specs = ["clik-dls:gain=10,damping=0.05", "clik-transpose:gain=10"]
    together = run_policies(make_batch_env(ENV, 6, SHORT), [make_policy(parse_policy_spec(s), env) for s in specs],
                            poses, 5)  # fmt: skip
    for spec, eps in zip(specs, together, strict=True):
        twin = make_policy(parse_policy_spec(spec), env)
        alone = run_batch(make_batch_env(ENV, 3, SHORT), make_policy(parse_policy_spec(spec), env), poses, [5, 6, 7],
                          timing_policy=twin)  # fmt: skip
        # Timed on the twin: one single-observation call a step, every running episode's step time.
        assert np.all(alone[0].step_time > 0) and np.array_equal(alone[0].step_time, alone[2].step_time)
        one = run_episode(env, make_policy(parse_policy_spec(spec), env), 6, {"reference": poses[1]})
        for a, b in zip(eps, alone, strict=True):
            np.testing.assert_array_equal(a.position_error, b.position_error)
        np.testing.assert_allclose(eps[1].q, one.q, rtol=0, atol=1e-12)
    assert not np.array_equal(together[0][0].q, together[1][0].q)


def test_run_batch_input_errors():
    env = gym.make(ENV, sim="kinematic", **SHORT)
    poses = suite_for_env(env, "test", 2).poses
    policy = controllers.make("clik-dls", env)
    with pytest.raises(ValueError, match="poses: expected"):
        run_batch(make_batch_env(ENV, 3, SHORT), policy, poses, 0)
    with pytest.raises(ValueError, match="seed: expected an int or 2 seeds"):
        run_batch(make_batch_env(ENV, 2, SHORT), policy, poses, [1, 2, 3])
    with pytest.raises(ValueError, match="robot"):
        run_batch(make_batch_env(ENV, 2, SHORT), controllers.make("clik-dls", robot="ur5"), poses, 0)


def test_workers_and_no_batch_options(tmp_path, capsys):
    with pytest.raises(ValueError, match="workers: expected a whole number"):
        evaluate(EvaluationConfig([ENV], ["clik-dls"], sims=("pybullet",), workers=0, out=None))
    with pytest.raises(SystemExit) as exit_:
        main(["--workers", "0", "--out", str(tmp_path / "x")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: argument --workers: expected an integer >= 1")
    out = tmp_path / "nobatch"
    assert main(["--env", ENV, "--sim", "kinematic", "--policy", "clik-dls", "--suite", "test", "--suite-size", "2",
                 "--env-kwargs", "duration=2", "--no-batch", "--no-plots", "--out", str(out)]) == 0  # fmt: skip
    assert json.loads((out / "summary.json").read_text())["suite"]["batch"] is False
