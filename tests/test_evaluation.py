"""The evaluation: policy specs, the report folder (what it records, all-or-nothing writing), user references."""

import csv
import dataclasses
import json
import pathlib
import zipfile

import numpy as np
import pytest

import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate, main, markdown_table, parse_policy_spec

SHORT = {"duration": 2.0}
PPO_MODEL = pathlib.Path(__file__).resolve().parent.parent / "baselines/models/ppo_UR3CircleTracking-v0_kinematic.zip"


def test_policy_specs():
    spec = parse_policy_spec("clik-dls:gain=3,damping=0.1")
    assert spec.name == "clik-dls" and spec.args == {"gain": 3.0, "damping": 0.1}
    with pytest.raises(ValueError, match="Did you mean clik-pinv"):
        parse_policy_spec("clik-pinvv")
    with pytest.raises(ValueError, match="key in"):
        parse_policy_spec("clik-pinv:damping=2")
    with pytest.raises(ValueError, match="number"):
        parse_policy_spec("clik-pinv:gain=ten")
    with pytest.raises(ValueError, match="does not exist"):
        parse_policy_spec("ppo:/no/such/model.zip")


def test_model_spec_checks_the_algorithm_and_the_file(tmp_path):
    assert parse_policy_spec(f"ppo:{PPO_MODEL}").path.name.endswith(".zip")
    with pytest.raises(ValueError, match="saved by PPO, not SAC; use ppo:"):
        parse_policy_spec(f"sac:{PPO_MODEL}")
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a zip file"):
        parse_policy_spec(f"ppo:{corrupt}")
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(other, "w") as z:
        z.writestr("readme.txt", "hello")
    with pytest.raises(ValueError, match="not a stable-baselines3 model"):
        parse_policy_spec(f"ppo:{other}")


def test_cli_writes_its_folder(tmp_path, capsys):
    out = tmp_path / "eval"
    code = main(
        ["--env", "UR3CircleTracking-v0", "--policy", "analytic-ik", "--policy", "clik-transpose:gain=1",
         "--sim", "kinematic", "--episodes", "2", "--env-kwargs", "duration=2.0", "randomize=True", "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    records = summary["records"]
    assert [r["policy"] for r in records] == ["analytic-ik", "clik-transpose:gain=1"]
    for key in ("env_id", "policy", "rms_position_error_m", "max_position_error_m", "rms_orientation_error_rad",
                "max_orientation_error_rad", "mean_step_time_s"):  # fmt: skip
        assert key in records[0]
    assert records[0]["episodes"] == 2 and records[0]["steps"] == 100
    # The resolved env kwargs (defaults filled in), the suite and the versions are recorded.
    assert records[0]["env_kwargs"]["sim"] == "kinematic" and records[0]["env_kwargs"]["randomize"] is True
    assert records[0]["env_kwargs"]["control_freq"] == 25.0 and records[0]["env_kwargs"]["duration"] == 2.0
    suite = summary["suite"]
    assert suite["seeds"] == [0, 1] and suite["sims"] == ["kinematic"] and suite["episodes"] == 2
    engines = {entry.distribution for entry in ur3_gym.sim.BACKENDS.values() if entry.distribution}
    recorded = {"ur3_gym", "stable-baselines3", "gymnasium", "torch_threads", *engines}
    assert set(suite["versions"]) == recorded >= {"pybullet", "mujoco"}
    assert suite["versions"]["ur3_gym"] == ur3_gym.__version__
    assert len((out / "episodes.csv").read_text().strip().splitlines()) == 1 + 4
    md = (out / "results.md").read_text()
    assert "| analytic-ik |" in md and "randomize=True" in md and "seeds 0..1" in md and "gymnasium" in md
    assert "| analytic-ik |" in capsys.readouterr().out
    pngs = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert len(pngs) == 3 and any("comparison" in p for p in pngs)
    assert (out / "steps" / "UR3CircleTracking-v0_kinematic_analytic-ik.csv").is_file()


def test_cli_rejects_bad_input(capsys, tmp_path):
    assert main(["--env", "UR3LineTrackin-v0", "--out", str(tmp_path / "unused")]) == 2
    assert "Did you mean UR3LineTracking-v0" in capsys.readouterr().err
    assert main(["--sim", "pybullet", "--env-kwargs", "sim=kinematic", "--out", str(tmp_path / "unused")]) == 2
    assert "--sim pybullet and --env-kwargs sim=kinematic" in capsys.readouterr().err


def test_backend_named_either_way_means_the_same(tmp_path):
    common = dict(env_ids=["UR3CircleTracking-v0"], policies=["clik-pinv:gain=10"], out=None, progress=False)
    by_sims = evaluate(EvaluationConfig(sims=("kinematic",), env_kwargs=SHORT, **common))
    by_kwargs = evaluate(EvaluationConfig(env_kwargs={**SHORT, "sim": "kinematic"}, **common))
    assert [r["sim"] for r in by_kwargs] == ["kinematic"]
    assert by_sims[0]["rms_position_error_m"] == by_kwargs[0]["rms_position_error_m"]
    with pytest.raises(ValueError, match="no argument 'bogus'"):
        evaluate(EvaluationConfig(env_kwargs={"bogus": 1}, **common))


def test_rerun_replaces_the_earlier_report_and_a_failure_leaves_it(tmp_path):
    out = tmp_path / "eval"
    (tmp_path / "keep.txt").write_text("not the evaluation's")
    evaluate(EvaluationConfig(["UR3CircleTracking-v0"], ["analytic-ik", "clik-pinv:gain=10"], sims=("kinematic",),
                              env_kwargs=SHORT, out=out, plots=True, progress=False))  # fmt: skip
    assert len(list((out / "plots").glob("*.png"))) == 3 and len(list((out / "steps").glob("*.csv"))) == 2
    (out / "notes.txt").write_text("mine")
    # Re-run with one policy and no plots: nothing of the earlier run stays.
    evaluate(EvaluationConfig(["UR3CircleTracking-v0"], ["analytic-ik"], sims=("kinematic",), env_kwargs=SHORT, out=out,
                              plots=False, progress=False))  # fmt: skip
    assert not (out / "plots").exists() and [p.name for p in (out / "steps").iterdir()] == [
        "UR3CircleTracking-v0_kinematic_analytic-ik.csv"
    ]
    assert (out / "notes.txt").read_text() == "mine"  # files the evaluation does not own stay
    before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    # A failure in the middle (a bad kwarg value reaches the env) leaves the folder as it was, and no litter.
    with pytest.raises(ValueError, match="timing"):
        evaluate(EvaluationConfig(["UR3CircleTracking-v0"], ["analytic-ik"], sims=("kinematic",),
                                  env_kwargs={"timing": "cubic"}, out=out, progress=False))  # fmt: skip
    assert {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval", "keep.txt"]
    # A failed first evaluation leaves no folder at all (no empty plots/ or steps/).
    with pytest.raises(ValueError):
        evaluate(EvaluationConfig(["UR3CircleTracking-v0"], ["analytic-ik"], sims=("kinematic",),
                                  env_kwargs={"timing": "cubic"}, out=tmp_path / "fresh", progress=False))  # fmt: skip
    assert not (tmp_path / "fresh").exists()


def test_markdown_header_names_the_kwargs_and_suite():
    records = evaluate(EvaluationConfig(["UR3LineTracking-v0"], ["analytic-ik"], sims=("kinematic",), env_kwargs=SHORT,
                                        out=None, progress=False))  # fmt: skip
    suite = {"episodes": 1, "seeds": [0, 0], "reference": None, "versions": {"ur3_gym": "9", "pybullet": None}}
    md = markdown_table(records, suite)
    assert md.startswith("Suite: 1 episode(s)") and "pybullet not installed" in md
    assert "env kwargs: sim=kinematic" in md and "duration=2.0" in md
    assert "torch on" not in md.splitlines()[0]  # a suite of old, without the thread count, says nothing of it
    suite["versions"]["torch_threads"] = 2
    assert "one observation at a time (batch size 1), torch on 2 threads." in markdown_table(records, suite)


def test_user_reference_is_tracked(tmp_path):
    import gymnasium as gym

    # The benchmark circle shifted by 2 cm along x: a reference the env would not draw itself.
    env = gym.make("UR3CircleTracking-v0", sim="kinematic", duration=2.0)
    base = env.unwrapped
    t = np.arange(base.n_steps + 1) * base.dt
    poses = base.reference.poses(t).copy()
    env.close()
    poses[:, 0, 3] += 0.02
    path = tmp_path / "ref.npy"
    np.save(path, poses)
    out = tmp_path / "eval"
    argv = ["--env", "UR3CircleTracking-v0", "--policy", "analytic-ik", "--sim", "kinematic",
            "--env-kwargs", "duration=2.0", "--reference", str(path), "--out", str(out), "--no-plots"]  # fmt: skip
    assert main(argv) == 0
    steps = np.genfromtxt(out / "steps" / "UR3CircleTracking-v0_kinematic_analytic-ik.csv", delimiter=",", names=True)
    np.testing.assert_allclose(steps["desired_x"], poses[:, 0, 3], atol=1e-9)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["suite"]["reference"] == str(path)
    assert summary["records"][0]["rms_position_error_m"] < 1e-6


def test_held_out_suites_statistics_tags_and_plots(tmp_path):
    from ur3_gym import suites

    out = tmp_path / "suite"
    env_id = "UR3CircleTracking-v0"
    argv = ["--env", env_id, "--sim", "kinematic", "--policy", "clik-pinv", "--policy", "clik-dls",
            "--suite", "validation", "--suite", "test", "--suite-size", "8", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["suite"]["suites"] == ["validation", "test"] and summary["suite"]["suite_size"] == 8
    assert summary["suite"]["suite_versions"] == {env_id: suites.SUITE_VERSION[env_id]}
    records = {(r["policy"], r["suite"]): r for r in summary["records"]}
    assert len(records) == 4
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    held_out = suites.suite(env_id, "test", size=8)
    for (policy, name), r in records.items():
        mine = [row for row in rows if row["policy"] == policy and row["suite"] == name]
        assert [int(row["reference"]) for row in mine] == list(range(8))
        rms = np.array([float(row["rms_position_error_m"]) for row in mine])
        st = r["statistics"]
        assert st["n"] == 8 and r["episodes"] == 8
        # Independent: numpy's median and the mean of the middle four of eight sorted values.
        assert st["rms_position_error_m"]["median"] == pytest.approx(np.median(rms))
        assert st["rms_position_error_m"]["iqm"] == pytest.approx(np.sort(rms)[2:6].mean())
        lo, hi = st["rms_position_error_m"]["median_ci"]
        assert rms.min() <= lo <= np.median(rms) <= hi <= rms.max()
        success = np.array([row["success"] == "True" for row in mine])
        assert st["success_rate"]["value"] == pytest.approx(success.mean())
        assert st["max_position_error_m"]["worst"] == pytest.approx(
            max(float(row["max_position_error_m"]) for row in mine)
        )
        hard = [row for row in mine if row["hard"] == "True"]
        assert r["hard"]["n"] == len(hard)
        if name == "test":
            assert [row["hard"] == "True" for row in mine] == [t.hard for t in held_out.tags]
            assert float(mine[3]["wrist_deg"]) == pytest.approx(held_out.tags[3].wrist_deg)
    md = (out / "results.md").read_text()
    assert "test suite (8 references" in md and "Hard references" in md and "[" in md
    for name in ("validation", "test"):
        assert (out / "plots" / f"{env_id}_kinematic_{name}_distribution.png").is_file()
        assert (out / "plots" / f"{env_id}_kinematic_{name}_per_reference.png").is_file()
        assert (out / "steps" / f"{env_id}_kinematic_{name}_clik-pinv.csv").is_file()
    # Same seed, same result: a second run gives the same statistics, intervals included.
    again = evaluate(EvaluationConfig([env_id], ["clik-pinv"], sims=("kinematic",), out=None, progress=False,
                                      suites=("test",), suite_size=8))  # fmt: skip
    assert again[0]["statistics"] == records[("clik-pinv", "test")]["statistics"]


def test_suite_episodes_track_the_suite_references():
    from ur3_gym import suites

    env_id = "UR3LineTracking-v0"
    (rec,) = evaluate(EvaluationConfig([env_id], ["analytic-ik"], sims=("kinematic",), out=None, progress=False,
                                       suites=("validation",), suite_size=3))  # fmt: skip
    # The analytic IK tracks any feasible reference exactly: the episodes ran on the suite's own poses.
    feasible = [not t.hard for t in suites.suite(env_id, "validation", 3).tags]
    assert all(feasible) and rec["statistics"]["rms_position_error_m"]["median"] < 1e-6
    assert rec["statistics"]["success_rate"]["value"] == 1.0


def test_default_suite_is_the_fixed_one_and_suite_errors(capsys, tmp_path):
    (rec,) = evaluate(EvaluationConfig(["UR3CircleTracking-v0"], ["clik-pinv"], sims=("kinematic",), out=None,
                                       progress=False))  # fmt: skip
    assert rec["suite"] == "fixed" and "statistics" not in rec
    with pytest.raises(ValueError, match="with --suite fixed only"):
        evaluate(EvaluationConfig(["UR3CircleTracking-v0"], ["clik-pinv"], sims=("kinematic",), out=None,
                                  suites=("test",), reference=np.tile(np.eye(4), (3, 1, 1))))  # fmt: skip
    with pytest.raises(ValueError, match="suite 'train'"):
        evaluate(EvaluationConfig(["UR3CircleTracking-v0"], ["clik-pinv"], sims=("kinematic",), out=None,
                                  suites=("train",)))  # fmt: skip
    with pytest.raises(SystemExit) as exc:
        main(["--suite", "tset", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2 and "invalid choice: 'tset'" in capsys.readouterr().err


def test_bootstrap_intervals():
    from ur3_gym.evaluation.stats import bootstrap_ci, iqm, suite_statistics

    x = np.random.default_rng(0).normal(10.0, 1.0, 400)
    lo, hi = bootstrap_ci(x, np.mean, seed=1)
    se = x.std(ddof=1) / np.sqrt(len(x))  # independent: the normal approximation of the mean's interval
    assert lo == pytest.approx(x.mean() - 1.96 * se, abs=0.3 * se) and hi == pytest.approx(
        x.mean() + 1.96 * se, abs=0.3 * se
    )
    assert bootstrap_ci(x, np.mean, seed=1) == [lo, hi]  # seeded
    assert bootstrap_ci([1.0], np.mean) is None and bootstrap_ci([2.0, 2.0], np.mean) == [2.0, 2.0]
    assert iqm(np.arange(8.0)) == pytest.approx(3.5)
    assert suite_statistics([])["n"] == 0 and suite_statistics([])["success_rate"] is None


def test_unique_slugs_tell_models_of_one_file_name_apart(tmp_path):
    from ur3_gym.evaluation.reports import unique_slugs
    from ur3_gym.policies.specs import PolicySpec

    a, b = tmp_path / "run_a" / "best_model.zip", tmp_path / "run_b" / "best_model.zip"
    specs = [PolicySpec("clik-pinv:gain=10", "clik-pinv", {"gain": 10.0}), PolicySpec(f"ppo:{a}", "ppo", {}, a),
             PolicySpec(f"ppo:{b}", "ppo", {}, b), PolicySpec(f"sac:{a}", "sac", {}, a)]  # fmt: skip
    assert unique_slugs(specs) == ["clik-pinv_gain_10", "ppo_run_a_best_model", "ppo_run_b_best_model",
                                   "sac_best_model"]  # fmt: skip
    twice = [specs[1], specs[1]]  # the same model twice: numbered
    assert unique_slugs(twice) == ["ppo_run_a_best_model_1", "ppo_run_a_best_model_2"]


def test_progress_line_prints_the_tables_statistic(capsys):
    import re

    env_id = "UR3CircleTracking-v0"
    fixed, held_out = evaluate(EvaluationConfig([env_id], ["clik-dls"], sims=("kinematic",), out=None,
                                                suites=("fixed", "test"), suite_size=5))  # fmt: skip
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and "suite=fixed" in lines[0] and "suite=test" in lines[1]
    # The held-out suite's table leads with the median over the references, and so does its progress line.
    median_cell = markdown_table([held_out]).split("| clik-dls | 5 | ")[1].split(" [")[0]
    assert f"median RMS position error {median_cell} mm over 5 references" in lines[1], lines[1]
    pooled = held_out["rms_position_error_m"] * 1e3  # in no column of that table: must not be printed
    assert float(median_cell) != pytest.approx(pooled, rel=1e-3)
    assert not re.search(rf"\b{pooled:.4g}\b", lines[1])
    # The fixed suite's table has the RMS over its episodes, as its line has.
    fixed_cell = markdown_table([fixed]).split("| clik-dls | ")[1].split(" |")[0]
    assert f"RMS position error {fixed_cell} mm over 1 episode(s)" in lines[0], lines[0]


def _one_error(capsys, argv, *words) -> str:
    """Run the command line in-process: exit status 2 and one ``error:`` line, naming ``words``."""
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    # One line: no progress line either, so the check came before any episode ran.
    assert code == 2 and len(err) == 1 and err[0].startswith("error: "), (code, err)
    for word in words:
        assert word in err[0], err[0]
    return err[0]


QUICK = ["--env", "UR3CircleTracking-v0", "--sim", "kinematic", "--policy", "analytic-ik", "--env-kwargs",
         "duration=0.4"]  # fmt: skip


def test_out_is_checked_before_any_work(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    _one_error(capsys, [*QUICK, "--out", str(afile)], "--out", "exists and is not a folder")
    _one_error(capsys, [*QUICK, "--out", str(afile / "sub")], "--out", "is not a folder")
    _one_error(capsys, [*QUICK, "--out", str(tmp_path / ("x" * 300))], "--out", "File name too long")
    if pathlib.Path("/sys").is_dir():  # sysfs takes no new folders, not even from root
        _one_error(capsys, [*QUICK, "--out", "/sys/ur3_gym_eval"], "--out '/sys/ur3_gym_eval'",
                   "cannot write there (")  # fmt: skip
    assert afile.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_out_in_a_read_only_folder(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        try:
            (locked / "probe").mkdir()
        except PermissionError:
            pass
        else:  # root (with CAP_DAC_OVERRIDE) writes into any folder
            pytest.skip("this user writes into read-only folders")
        _one_error(capsys, [*QUICK, "--out", str(locked / "eval")], "--out", "Permission denied")
        _one_error(capsys, [*QUICK, "--out", str(locked)], "--out", "Permission denied")
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o755)


@pytest.mark.parametrize(
    ("markers", "words"),
    [
        (["config.yaml", "status.json"], ["holds a train.py run (config.yaml, status.json)"]),
        (["status.json"], ["holds a train.py run (status.json)"]),
        (["sweep.json"], ["holds a sweep"]),
        (["leaderboard.json"], ["holds a leaderboard"]),
    ],
)
def test_out_refuses_another_tools_folder_unless_overwrite(markers, words, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    for name in markers:
        (run / name).write_text("theirs")
    _one_error(capsys, [*QUICK, "--out", str(run)], "--out", "--overwrite", *words)
    assert sorted(p.name for p in run.iterdir()) == sorted(markers)
    assert main([*QUICK, "--out", str(run), "--overwrite", "--no-plots"]) == 0
    assert all((run / name).read_text() == "theirs" for name in markers)
    assert (run / "summary.json").is_file()
    # A folder of an earlier evaluation is the evaluation's own: no --overwrite needed to redo it.
    assert main([*QUICK, "--out", str(tmp_path / "eval"), "--no-plots"]) == 0
    assert main([*QUICK, "--out", str(tmp_path / "eval"), "--no-plots"]) == 0


class _TouchOnLoad:
    """Unpickling it creates a file: the proof that a loader ran the pickle."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return pathlib.Path.touch, (pathlib.Path(self.marker),)


def test_reference_files_are_read_without_pickle(tmp_path, capsys):
    marker = tmp_path / "pickle_ran"
    path = tmp_path / "ref.npy"
    np.save(path, np.array([_TouchOnLoad(marker)], dtype=object), allow_pickle=True)
    np.load(path, allow_pickle=True)  # the file is a live pickle: loading it that way runs it
    assert marker.exists()
    marker.unlink()
    _one_error(capsys, [*QUICK, "--reference", str(path), "--out", str(tmp_path / "o")], "--reference",
               "holds Python objects (a pickle)")  # fmt: skip
    assert not marker.exists() and not (tmp_path / "o").exists()


def test_bad_reference_files_name_the_option(tmp_path, capsys):
    good = np.tile(np.eye(4), (3, 1, 1))
    cases = {"text.npy": "not a .npy file", "archive.npz": "not a .npy file", "complex.npy": "dtype complex128",
             "bool.npy": "dtype bool", "str.npy": "dtype <U1", "folder.npy": "is a folder",
             "text.npy/x.npy": "cannot reach it (Not a directory)", "x" * 300 + ".npy": "cannot reach it (File name",
             "missing.npy": "no such file", "shape.npy": "(3, 3, 3)"}  # fmt: skip
    (tmp_path / "text.npy").write_text("0 0 0 1\n")
    np.savez(tmp_path / "archive.npz", poses=good)
    np.save(tmp_path / "complex.npy", good + 0j)
    np.save(tmp_path / "bool.npy", good.astype(bool))
    np.save(tmp_path / "str.npy", np.full((3, 4, 4), "a"))
    (tmp_path / "folder.npy").mkdir()
    np.save(tmp_path / "shape.npy", np.zeros((3, 3, 3)))
    for name, words in cases.items():
        path = str(tmp_path / name)
        _one_error(capsys, [*QUICK, "--reference", path, "--out", str(tmp_path / "o")], f"--reference {path!r}",
                   words)  # fmt: skip
    assert not (tmp_path / "o").exists()


@pytest.fixture(scope="module")
def line_episodes():
    """[(label, first episode)] of two controllers on the line, one that tracks (mm) and one that drifts."""
    import gymnasium as gym

    from ur3_gym.policies.rollout import run_episode
    from ur3_gym.policies.specs import make_policy

    env = gym.make("UR3LineTracking-v0", sim="kinematic", duration=2.0)
    try:
        return [(text, run_episode(env, make_policy(parse_policy_spec(text), env), 0))
                for text in ("clik-dls:gain=10,damping=0.05", "clik-transpose:gain=1")]  # fmt: skip
    finally:
        env.close()


def _legends(fig) -> list:
    return [leg for ax in fig.axes if (leg := ax.get_legend()) is not None] + list(fig.legends)


def _assert_legends_outside_the_axes(fig, n_legends: int) -> None:
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = _legends(fig)
    assert len(legends) == n_legends
    figure_box = fig.bbox
    for leg in legends:
        box = leg.get_window_extent(renderer)
        for ax in fig.axes:  # never over a curve: off every axes' plotting area (twin axes included)
            assert not box.overlaps(ax.get_window_extent(renderer)), (leg.get_texts()[0].get_text(), ax)
        # Inside the figure, not cut off at its edge.
        assert figure_box.x0 <= box.x0 and box.x1 <= figure_box.x1 and figure_box.y0 <= box.y0
        assert box.y1 <= figure_box.y1


def test_episode_figure_path_is_equal_aspect_and_legends_are_outside(line_episodes):
    from ur3_gym.evaluation import reports

    for _, ep in line_episodes:
        fig = reports._episode_figure(ep, "title")
        (ax3,) = [ax for ax in fig.axes if ax.name == "3d"]
        spans = np.array([np.ptp(ax3.get_xlim()), np.ptp(ax3.get_ylim()), np.ptp(ax3.get_zlim())])
        # Equal scales: the same data length per unit of the box's side along x, y and z.
        per_unit = spans / np.asarray(ax3.get_box_aspect())
        assert per_unit == pytest.approx(np.full(3, per_unit[0]), rel=1e-9)
        # Every point of both paths is in the cube.
        pts = np.vstack([ep.desired_position, ep.position])
        for k, lim in enumerate((ax3.get_xlim(), ax3.get_ylim(), ax3.get_zlim())):
            assert lim[0] <= pts[:, k].min() and pts[:, k].max() <= lim[1]
        _assert_legends_outside_the_axes(fig, n_legends=2)
        reports.pyplot().close(fig)
    # A path that is flat in one direction does not fill the box in that direction.
    episode = line_episodes[0][1]
    position = episode.desired_position * [1, 1, 0] + [0, 0, 0.2]
    flat = dataclasses.replace(episode, position=position, desired_position=position + [0, 0, 3e-4])  # 0.3 mm in z
    fig = reports._episode_figure(flat, "flat")
    (ax3,) = [ax for ax in fig.axes if ax.name == "3d"]
    assert np.ptp(ax3.get_zlim()) == pytest.approx(np.ptp(ax3.get_xlim())) and np.ptp(ax3.get_zlim()) > 100 * 3e-4
    reports.pyplot().close(fig)


def test_comparison_and_suite_figures_legends_outside_and_labels(line_episodes):
    from ur3_gym.evaluation import reports

    runs = [(f"policy {i}", ep) for i, (_, ep) in enumerate(line_episodes * 6)]  # 12: past the colour cycle
    fig = reports._comparison_figure(runs, "title")
    _assert_legends_outside_the_axes(fig, n_legends=1)
    styles = {(line.get_color(), line.get_linestyle()) for line in fig.axes[0].get_lines()}
    assert len(styles) == 12  # every policy its own colour and line style
    reports.pyplot().close(fig)
    # The suite plots name the policies by their labels, the legend beside the axes.
    specs = [parse_policy_spec("clik-dls"), parse_policy_spec(f"ppo:{PPO_MODEL}")]
    rows = [{"rms_position_error_m": 1e-3 * (i + 1), "hard": i == 0} for i in range(4)]
    figs = reports._suite_figures("E", "kinematic", "test", [(specs[0], rows), (specs[1], rows[::-1])],
                                  labels={f"ppo:{PPO_MODEL}": "PPO pure s0"})  # fmt: skip
    ticks = [t.get_text() for t in figs["distribution"].axes[0].get_xticklabels()]
    assert ticks == ["clik-dls", "PPO pure s0"]
    _assert_legends_outside_the_axes(figs["per_reference"], n_legends=1)
    legend = [t.get_text() for t in figs["per_reference"].axes[0].get_legend().get_texts()]
    assert legend == ["PPO pure s0", "hard reference (lowest policy)"]
    for fig in figs.values():
        reports.pyplot().close(fig)


def test_labels_are_recorded_and_checked(tmp_path):
    common = dict(env_ids=["UR3CircleTracking-v0"], sims=("kinematic",), env_kwargs=SHORT, progress=False)
    evaluate(EvaluationConfig(policies=["analytic-ik", "clik-dls"], labels={"clik-dls": "DLS"}, out=tmp_path / "e",
                              **common))  # fmt: skip
    assert json.loads((tmp_path / "e" / "summary.json").read_text())["suite"]["labels"] == {"clik-dls": "DLS"}
    with pytest.raises(ValueError, match="'clik-pinv' is none of the policies"):
        evaluate(EvaluationConfig(policies=["clik-dls"], labels={"clik-pinv": "x"}, out=None, **common))
    with pytest.raises(ValueError, match="both be shown as 'analytic-ik'"):
        evaluate(EvaluationConfig(policies=["analytic-ik", "clik-dls"], labels={"clik-dls": "analytic-ik"}, out=None,
                                  **common))  # fmt: skip


def test_replot_draws_the_stored_report_again(tmp_path):
    from ur3_gym.evaluation.reports import replot_report

    out = tmp_path / "e"
    # Written without plots: the replot draws them from summary.json, steps/ and episodes.csv alone.
    evaluate(EvaluationConfig(["UR3CircleTracking-v0"], ["analytic-ik", "clik-dls"], sims=("kinematic",),
                              suites=("fixed", "test"), suite_size=2, env_kwargs=SHORT, out=out, plots=False,
                              progress=False))  # fmt: skip
    steps = {p.name: p.read_bytes() for p in (out / "steps").iterdir()}
    (out / "plots").mkdir()
    (out / "plots" / "stale.png").write_bytes(b"")  # plots/ is replaced as a whole
    written = replot_report(out, {"clik-dls": "DLS"})
    stem = "UR3CircleTracking-v0_kinematic"
    expected = [f"{stem}{suite}_{kind}.png" for suite in ("", "_test")
                for kind in ("analytic-ik", "clik-dls", "comparison")]  # fmt: skip
    expected += [f"{stem}_test_distribution.png", f"{stem}_test_per_reference.png"]
    assert sorted(p.name for p in written) == sorted(expected) == sorted(p.name for p in (out / "plots").iterdir())
    assert {p.name: p.read_bytes() for p in (out / "steps").iterdir()} == steps
    assert sorted(p.name for p in out.iterdir()) == ["episodes.csv", "plots", "results.md", "steps", "summary.json"]


def test_help_warns_that_a_model_zip_is_partly_a_pickle():
    from ur3_gym.evaluation import build_parser

    text = " ".join(build_parser().format_help().split())
    assert "a stable-baselines3 zip is partly a pickle" in text and "load only model files you trust" in text
    assert "Reference files (--reference) are read without pickle" in text


@pytest.mark.parametrize("n", [2, 5, 100])
def test_bootstrap_intervals_are_scipys_exactly(n):
    """One set of resamples serves every statistic: the intervals of scipy.stats.bootstrap, bit for bit."""
    from scipy import stats as scipy_stats

    from ur3_gym.evaluation import stats

    rng = np.random.default_rng(n)
    for x in (rng.lognormal(size=n), (np.arange(n) % 2).astype(float)):
        for name, f in (("median", np.median), ("iqm", stats.iqm), ("mean", np.mean)):
            ref = scipy_stats.bootstrap((x,), f, confidence_level=0.95, n_resamples=stats.N_RESAMPLES,
                                        method="percentile", vectorized=True, rng=np.random.default_rng(7))
            ci = ref.confidence_interval
            assert stats.bootstrap_ci(x, f, seed=7) == [float(ci.low), float(ci.high)], name  # fmt: skip
            summary = stats._summary(x, 7)
            assert summary[f"{name}_ci"] == [float(ci.low), float(ci.high)]


def test_evaluate_takes_its_config_object_and_nothing_else():
    import inspect

    kwargs = {"env_ids": ["UR3CircleTracking-v0"], "policies": ["clik-pinv:gain=10"], "sims": ("kinematic",),
              "suites": ("test",), "suite_size": 3, "out": None, "progress": False}  # fmt: skip
    assert list(inspect.signature(evaluate).parameters) == ["config"]  # the config is the signature
    by_keywords = evaluate(EvaluationConfig(**kwargs))
    # The fields in evaluate's old order, positionally; and a config checked already runs the same.
    by_position = evaluate(EvaluationConfig(["UR3CircleTracking-v0"], ["clik-pinv:gain=10"], 1, 0, ("kinematic",),
                                            None, None, True, False, suites=("test",), suite_size=3))  # fmt: skip
    checked = evaluate(EvaluationConfig(**kwargs).checked())
    errors = [r["rms_position_error_m"] for r in by_keywords]
    assert errors == [r["rms_position_error_m"] for r in by_position] == [r["rms_position_error_m"] for r in checked]
    with pytest.raises(TypeError, match=r"evaluate: expected an EvaluationConfig .*, got list"):
        evaluate(["UR3CircleTracking-v0"])
    with pytest.raises(TypeError):  # no keyword beside the config
        evaluate(EvaluationConfig(**kwargs), seed=3)
    with pytest.raises(ValueError, match="suite_size"):
        EvaluationConfig(**{**kwargs, "suite_size": 0}).checked()  # every field checked before any work
