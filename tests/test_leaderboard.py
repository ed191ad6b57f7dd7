"""ur3_gym.leaderboard on real runs: controllers and agents on the test suite, seeds chosen and pooled, goals."""

import csv
import dataclasses
import json
import pathlib
import shutil

import numpy as np
import pytest
import yaml

import ur3_gym
from ur3_gym.evaluation import EvaluationConfig, evaluate
from ur3_gym.leaderboard import BoardPaths, cli, render
from ur3_gym.leaderboard.adding import add_agents, add_submission
from ur3_gym.leaderboard.ceiling import score_ceiling
from ur3_gym.leaderboard.engines import row_spec
from ur3_gym.leaderboard.entries import NEAR_SUITE, entry_key, suite_entries
from ur3_gym.leaderboard.goals import (
    ANCHOR,
    beats_line,
    ceiling_line,
    copy_goal,
    goals,
    precision_goals,
    rtde_line,
    student_goals,
    tasks_met,
    time_to_accuracy,
)
from ur3_gym.leaderboard.near_singular import (
    NEAR_BEGIN,
    NEAR_SELECTION,
    near_singular_agents,
    near_singular_goal,
    near_singular_residual_goal,
    score_near_singular,
)
from ur3_gym.leaderboard.publish import render_all
from ur3_gym.leaderboard.rendering import step_note
from ur3_gym.leaderboard.rows import STEP_KEYS, reference_tags, step_times, wins
from ur3_gym.leaderboard.runs import agent_kind, finished_runs, plot_labels, residual_base, short_kind
from ur3_gym.leaderboard.scoring import SuiteSettings, replot, score
from ur3_gym.leaderboard.shipping import copy_models, models_folder, shipped_runs
from ur3_gym.leaderboard.submissions import SubmissionScope, submit
from ur3_gym.leaderboard.timing import retime
from ur3_gym.leaderboard.tracks import (
    DELAY_COMPENSATED,
    DELAY_COMPENSATED_KALMAN,
    IDEAL,
    IDEAL_MPC,
    REALISTIC,
    TRACKS,
)
from ur3_gym.sim import SIMS
from ur3_gym.training import TrainConfig, train

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = "UR3CircleTracking-v0"
TINY = {"default": {"ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "n_envs": 2, "eval_freq": 128,
                            "checkpoint_freq": 1024, "validation_size": 4,
                            "policy_kwargs": {"net_arch": [16, 16]}}}}  # fmt: skip


# The repository's board: the published rows a submission is placed among.
PUBLISHED = BoardPaths(ROOT / "baselines" / "results" / "leaderboard", ROOT / "baselines" / "models",
                       ROOT / "baselines" / "RESULTS.md")  # fmt: skip


def _main(argv, out=None, models=None):
    """``leaderboard.py ARGV`` on the board of ``out`` and ``models`` (default the published one, read only)."""
    paths = PUBLISHED if out is None else BoardPaths(out, models, out / "RESULTS.md")
    return cli.main(paths, argv)


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("board")
    config = tmp / "hp.yaml"
    config.write_text(yaml.safe_dump(TINY))
    sweep = tmp / "sweep"
    for seed in (0, 1):
        train(TrainConfig("ppo", ENV, sweep / f"pure_s{seed}", timesteps=256, seed=seed, config=config,
                          progress_bar=False, env_kwargs={"sim": "kinematic", "randomize": True}))  # fmt: skip
    _main(["--sweep", str(sweep), "--sim", "kinematic", "--size", "3"], out=tmp / "out", models=tmp / "models")
    return tmp, json.loads((tmp / "out" / "leaderboard.json").read_text())


def test_rows_chosen_seed_and_pooled_seeds(board):
    tmp, data = board
    rows = data["entries"]
    assert {(r["suite"], r["source"]) for r in rows} == {("test", "controller"), ("test", "run")}
    assert all(r["agent"] == r["spec"] for r in rows if r["source"] == "controller")
    assert [r["policy"] for r in rows if r["kind"] == "classical"] == list(IDEAL.classical)
    (chosen,) = [r for r in rows if r["kind"] == "learned"]
    (pooled,) = [r for r in rows if r["kind"] == "learned-pooled"]
    assert pooled["seeds"] == [0, 1] and all(r["all"]["n"] == 3 for r in rows)
    assert chosen["policy"].startswith(f"ppo pure, seed {chosen['seeds'][0]} (chosen on validation")
    # The chosen seed is the one with the lower validation median (from the runs' own curves).
    best = {}
    for seed in (0, 1):
        with (tmp / "sweep" / f"pure_s{seed}" / "eval" / "curve.csv").open() as f:
            best[seed] = min(float(r["rms_position_error_m"]) for r in csv.DictReader(f))
    assert chosen["seeds"] == [min(best, key=best.get)]
    # Its statistics are those of an independent evaluation of its model on the same 3 test references.
    (rec,) = evaluate(EvaluationConfig([ENV], [f"ppo:{tmp / 'sweep' / chosen['run'] / 'best_model.zip'}"],
                                       sims=("kinematic",), suites=("test",), suite_size=3, out=None,
                                       progress=False))  # fmt: skip
    assert chosen["all"]["rms_position_error_m"]["median"] == pytest.approx(
        rec["statistics"]["rms_position_error_m"]["median"], rel=1e-4)  # fmt: skip
    # Pooled: each reference's RMS averaged over the two seeds, then the median over the references.
    with (tmp / "out" / "kinematic" / ENV / "episodes.csv").open() as f:
        eps = [r for r in csv.DictReader(f) if r["policy"].startswith("ppo:")]  # the two seeds
    per_ref = {}
    for r in eps:
        per_ref.setdefault(int(r["reference"]), []).append(float(r["rms_position_error_m"]))
    assert all(len(v) == 2 for v in per_ref.values())
    expected = np.median([np.mean(v) for v in per_ref.values()])
    # tolerance: the same episodes' numbers, two sums
    assert pooled["all"]["rms_position_error_m"]["median"] == pytest.approx(expected, rel=1e-12)
    shipped = tmp / "models" / "leaderboard" / f"{ENV}_ppo_pure.zip"
    assert shipped.is_file() and chosen["model"]["path"] == str(shipped) and len(chosen["model"]["sha256"]) == 64
    # The chosen seed is scored as its shipped file; its run and the pooled entry's runs are named.
    assert chosen["spec"] == f"ppo:{shipped}" and chosen["runs"] == [chosen["run"]]
    assert pooled["runs"] == ["pure_s0", "pure_s1"] and pooled["model"] == chosen["model"]
    assert chosen["versions"]["ur3_gym"] == ur3_gym.__version__
    # What the agent's card needs of each run: its command and its curve, copied beside the board.
    for run in data["runs"]:
        assert run["command"].startswith("python ")  # its command.txt's first line, the interpreter as "python"
        kept = (tmp / "out" / run["curve"]).read_text()
        assert kept == (tmp / "sweep" / run["run"] / "eval" / "curve.csv").read_text()
    # One steps file per policy: the two best_model.zip files do not overwrite each other.
    assert len(list((tmp / "out" / "kinematic" / ENV / "steps").glob("*.csv"))) == len(IDEAL.classical) + 2


def test_render_and_goals(board):
    _, data = board
    # 256 training steps may leave the untrained model the best on validation; render as if chosen later.
    rows = [{**r, "selected_at_timesteps": 128} if r["kind"] == "learned" else r for r in data["entries"]]
    text = "\n".join(render({**data, "entries": rows}))
    assert f"### {ENV}, ideal track, kinematic backend" in text and "goal 1" in text and "goal 3" in text
    assert "pure_s0" in text and "pure_s1" in text  # the runs table
    ik = next(r for r in rows if r["policy"] == "analytic-ik")["all"]["rms_position_error_m"]["median"]
    learned = next(r for r in rows if r["kind"] == "learned")["all"]["rms_position_error_m"]["median"]
    assert f"the best agent's is {learned / ik:.3g} times that" in text


def _stats(median, success, n=10):
    entry = {"median": median, "median_ci": None, "iqm": median, "iqm_ci": None, "mean": median, "mean_ci": None}
    return {"n": n, "rms_position_error_m": entry, "success_rate": {"value": success, "ci": None}}


def _row(policy, kind, median, success, hard_mean, hard_success):
    return {"policy": policy, "kind": kind, "all": _stats(median, success), "hard": _stats(hard_mean, hard_success, 2),
            "mean_step_time_s": 1e-4, "validation_median_rms_position_error_m": median}  # fmt: skip


@pytest.mark.parametrize(
    ("agent", "goal1", "goal2"),
    [((1e-4, 0.96, 0.010, 0.5), "met", "met"), ((3e-4, 0.96, 0.030, 0.5), "not met", "not met"),
     ((1e-4, 0.90, 0.010, 0.0), "not met", "not met")],  # fmt: skip
)
def test_goals_compare_with_the_anchor_and_every_controller(agent, goal1, goal2):
    rows = [
        _row("analytic-ik", "classical", 1e-8, 0.9, 0.050, 0.0),
        _row(ANCHOR, "classical", 2e-4, 0.88, 0.030, 0.0),
        _row("clik-adaptive-dls", "classical", 3e-6, 0.88, 0.020, 0.5),
        _row("ppo pure, seed 0", "learned", *agent),
    ]
    lines = goals(rows)
    assert lines[1].startswith(f"goal 1 (median RMS <= {ANCHOR}'s, success >= 95 %): {goal1}:")
    assert f"): {goal2}: " in lines[2] and "clik-adaptive-dls's" in lines[2]


def test_rescoring_one_task_keeps_the_rows(board, tmp_path):
    tmp, data = board
    out = tmp_path / "out"
    out.mkdir()
    other = {**data["entries"][0], "env_id": "UR3LineTracking-v0"}  # a stored entry of another task
    (out / "leaderboard.json").write_text(json.dumps({**data, "entries": [other]}))
    _main(["--sweep", str(tmp / "sweep"), "--sim", "kinematic", "--size", "3", "--env", ENV], out=out,
          models=tmp_path / "models")  # fmt: skip
    rows = json.loads((out / "leaderboard.json").read_text())["entries"]
    assert rows[0] == other  # the line comes first (registry order) and is kept as stored
    assert [r["policy"] for r in rows[1:]] == [r["policy"] for r in data["entries"]]
    # Every rendering of the board is written with it.
    assert "### UR3CircleTracking-v0, ideal track, kinematic backend" in (out / "RESULTS.md").read_text()


def test_shipped_models_score_on_another_backend_without_the_runs(board, tmp_path):
    # A fresh clone: the stored leaderboard and the shipped models, no run folders.
    tmp, data = board
    out = tmp_path / "out"
    shutil.copytree(tmp / "out" / "kinematic", out / "kinematic")  # the stored evaluations
    (out / "leaderboard.json").write_text(json.dumps(data))
    empty = tmp_path / "no_runs"
    empty.mkdir()
    _main(["--sweep", str(empty), "--sim", "pybullet", "--pybullet-size", "2"], out=out, models=tmp / "models")
    stored = json.loads((out / "leaderboard.json").read_text())
    assert stored["runs"] == data["runs"]  # the runs' records stay: only their shipped seed was scored
    def kinematic_rows(board_data):
        return [r for r in board_data["entries"] if r["sim"] == "kinematic"]

    assert kinematic_rows(stored) == kinematic_rows(data)
    chosen = min(data["runs"], key=lambda r: r["validation_median_rms_position_error_m"])
    agents = [r for r in stored["entries"] if r["sim"] == "pybullet" and r["kind"] != "classical"]
    assert [r["seeds"] for r in agents] == [[chosen["seed"]]]
    assert agents[0]["spec"].endswith(".zip") and (tmp / "models" / "leaderboard").name in agents[0]["spec"]
    # The cross-engine table: the same references on both backends (the first 2), its PyBullet column the rows'.
    engines = json.loads((out / "engines.json").read_text())
    task = engines["tasks"][ENV]
    assert engines["sims"] == [s for s in SIMS if s in ("kinematic", "pybullet")] and task["n"] == 2
    pybullet = {r["policy"]: r["all"]["rms_position_error_m"]["median"] for r in stored["entries"]
                if r["sim"] == "pybullet"}
    # tolerance: the rows' own numbers
    assert {r["policy"]: r["pybullet"]["median"] for r in task["rows"]} == pytest.approx(pybullet, rel=1e-12)
    kinematic = {r["policy"]: r for r in stored["entries"] if r["sim"] == "kinematic"}
    with (out / "kinematic" / ENV / "episodes.csv").open() as f:
        episodes = list(csv.DictReader(f))
    for row in task["rows"]:  # kinematic: the first 2 of its 3 references, by hand from its episodes
        spec = row_spec(kinematic[row["policy"]], [e["policy"] for e in episodes])
        first = [float(e["rms_position_error_m"]) for e in episodes if e["policy"] == spec and int(e["reference"]) < 2]
        # tolerance: the episodes' own numbers
        assert row["kinematic"]["median"] == pytest.approx(np.median(first), rel=1e-12)
    assert "## Across engines" in (out / "RESULTS.md").read_text()


def test_short_kind_drops_the_base_arguments():
    assert short_kind("ppo residual on clik-adaptive-dls:gain=10,damping=0.05,eps=0.05 x0.1") == (
        "ppo residual on clik-adaptive-dls x0.1")  # fmt: skip
    assert short_kind("ppo pure") == "ppo pure"


def test_goals_skip_agents_chosen_at_step_0():
    """A residual agent whose untrained model (its base, exactly) won validation is no learned agent."""
    rows = [
        _row("analytic-ik", "classical", 1e-8, 0.9, 0.050, 0.0),
        _row(ANCHOR, "classical", 2e-4, 0.88, 0.030, 0.0),
        {**_row("ppo residual, seed 0", "learned", 3e-6, 0.88, 0.020, 0.0), "selected_at_timesteps": 0},
        {**_row("ppo pure, seed 1", "learned", 5e-3, 0.3, 0.1, 0.0), "selected_at_timesteps": 500_000},
    ]
    lines = goals(rows)
    assert lines[0].startswith("chosen at step 0") and "ppo residual, seed 0" in lines[0]
    assert lines[1].endswith(": ppo pure, seed 1") and ": not met:" in lines[2]
    rows[3]["selected_at_timesteps"] = 0
    assert goals(rows)[-1].startswith("no learned agent that improved")


def test_copy_models_replaces_old_copies_and_refuses_clashing_names(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "best_model.zip").write_bytes(b"model")
    models = tmp_path / "models"
    models.mkdir()
    (models / "UR3LineTracking-v0_ppo_residual.zip").write_bytes(b"stale")  # a name of an earlier release
    runs = [{"env_id": "UR3LineTracking-v0", "kind": "ppo pure", "path": str(run),
             "validation_median_rms_position_error_m": 1e-3}]  # fmt: skip
    copy_models(runs, models)
    assert sorted(p.name for p in models.iterdir()) == ["UR3LineTracking-v0_ppo_pure.zip"]
    twins = [{**runs[0], "kind": f"ppo residual on clik-dls:gain={g} x0.1"} for g in (1, 10)]
    with pytest.raises(ValueError, match="would both be saved as UR3LineTracking-v0_ppo_residual_on_clik-dls_x0.1"):
        copy_models(twins, models)


def test_the_shipped_model_is_the_chosen_rows_seed_and_reads_back_as_it(tmp_path):
    runs = []
    # Selection on the validation mean: seed 0 has the lower median, seed 1 the lower mean (its chosen row's seed).
    for seed, median, selection in ((0, 1e-3, 5e-3), (1, 2e-3, 3e-3)):
        run = tmp_path / f"s{seed}"
        run.mkdir()
        (run / "best_model.zip").write_bytes(f"seed {seed}".encode())
        runs.append({"env_id": "UR3LineTracking-v0", "kind": "ppo pure", "path": str(run), "seed": seed,
                     "track": "ideal", "validation_median_rms_position_error_m": median,
                     "validation_score": selection})  # fmt: skip
    models = tmp_path / "models"
    copy_models(runs, models_folder(models, "ideal"))
    assert (models_folder(models, "ideal") / "UR3LineTracking-v0_ppo_pure.zip").read_bytes() == b"seed 1"
    assert [r["shipped"] for r in runs] == [False, True]
    (back,) = shipped_runs({"runs": runs}, models, ["ideal"], None)
    assert back["seed"] == 1
    # A board stored before the mark: its files were chosen on the validation median, and read back so.
    legacy = [{k: v for k, v in r.items() if k != "shipped"} for r in runs]
    (back,) = shipped_runs({"runs": legacy}, models, ["ideal"], None)
    assert back["seed"] == 0


def test_wins_count_references_where_the_agent_beats_every_controller():

    def rows(errors, hard=(True, False, False)):
        return [{"reference": str(i), "rms_position_error_m": str(e), "hard": str(h)}
                for i, (e, h) in enumerate(zip(errors, hard, strict=True))]  # fmt: skip

    # Per reference the best controller has 2, 4, 1: the agent is below it on the first (hard) one only.
    counted = wins(rows([1, 5, 2]), [rows([2, 4, 3]), rows([3, 6, 1])])
    assert counted == {"all": 1, "n": 3, "hard": 1, "n_hard": 1}
    assert wins(rows([1, 4, 0.5]), [rows([2, 4, 3])])["all"] == 2  # a tie is no win
    with pytest.raises(ValueError, match="different references"):
        wins(rows([1, 5, 2]), [rows([2, 4, 3])[::-1]])


def test_plots_name_the_agents_short(board):
    tmp, data = board
    folder = tmp / "out" / "kinematic" / ENV
    labels = json.loads((folder / "summary.json").read_text())["suite"]["labels"]
    runs = {r["run"]: r for r in data["runs"]}
    (shipped,) = [r for r in data["runs"] if r["shipped"]]  # the chosen seed, scored as its shipped file
    assert sorted(labels.values()) == ["PPO pure s0", "PPO pure s1"]
    for spec, label in labels.items():  # each label is its own run's
        assert label == f"PPO pure s{runs.get(pathlib.Path(spec).parent.name, shipped)['seed']}"
    # Drawn again from the stored files alone (the sweep's runs need not exist), with the same labels.
    before = sorted(p.name for p in (folder / "plots").iterdir())
    written = replot(tmp / "out")
    assert sorted(p.name for p in written) == before and all(p.stat().st_size > 0 for p in written)


def test_plot_labels_are_algorithm_kind_and_seed():
    dls = "clik-dls:gain=10,damping=0.05"

    def run(kind, seed, algo="ppo"):
        return {"algo": algo, "kind": kind, "seed": seed, "run": f"{algo}_{kind}_{seed}".replace(" ", "-"),
                "path": f"runs/lb/{algo}_{kind}_{seed}".replace(" ", "-")}  # fmt: skip

    runs = [run("ppo pure", 0), run(f"ppo residual on {dls} x0.1", 1), run("sac pure", 0, "sac")]
    assert list(plot_labels(runs).values()) == ["PPO pure s0", "PPO residual s1", "SAC pure s0"]
    assert list(plot_labels(runs)) == [f"{r['algo']}:{r['path']}/best_model.zip" for r in runs]
    # Two residual bases, a PyBullet-trained kind: told apart by the kind's short form, only where needed.
    runs = [run(f"ppo residual on {dls} x0.1", 1), run("ppo residual on clik-pinv:gain=10 x0.1", 1),
            run("ppo pure", 2), run("ppo pure (pybullet-trained)", 2), run("ppo pure", 3)]  # fmt: skip
    assert list(plot_labels(runs).values()) == [
        "PPO residual on clik-dls x0.1 s1", "PPO residual on clik-pinv x0.1 s1", "PPO pure s2",
        "PPO pure (pybullet-trained) s2", "PPO pure s3"]  # fmt: skip
    # The same kind and seed twice (two sweeps' folders): the run's folder says which.
    twins = [run("ppo pure", 0), {**run("ppo pure", 0), "run": "other", "path": "runs/other"}]
    assert list(plot_labels(twins).values()) == ["PPO pure s0 (ppo_ppo-pure_0)", "PPO pure s0 (other)"]


def _flat(rows: list[dict]) -> dict:
    """The leaderboard rows as {path: value}, without the measured step times."""
    out = {}

    def walk(x, path):
        if isinstance(x, dict):
            for k, v in x.items():
                if "step_time" not in k:
                    walk(v, f"{path}.{k}")
        elif isinstance(x, list):
            for i, v in enumerate(x):
                walk(v, f"{path}[{i}]")
        else:
            out[path] = x

    walk(rows, "")
    return out


def test_ray_tasks_batched_and_per_episode_scoring_give_the_same_rows(board, tmp_path):
    """Scoring on Ray (a local instance: one remote task per task, backend and policy), batched (the default)
    and episode by episode: the same leaderboard rows (Ray and batched exactly, per episode to rounding)."""
    ray = pytest.importorskip("ray")
    tmp, _ = board
    runs = finished_runs(tmp / "sweep")
    settings = SuiteSettings(sims=("kinematic",), size=2, progress=False)
    local = score(runs, tmp_path / "local", IDEAL.name, settings)
    serial = score(runs, tmp_path / "serial", IDEAL.name, dataclasses.replace(settings, batch=False))
    try:
        on_ray = score(runs, tmp_path / "ray", IDEAL.name, dataclasses.replace(settings, ray=True))
    finally:
        ray.shutdown()
    assert _flat(on_ray) == _flat(local)
    flat_serial = _flat(serial)
    assert flat_serial.keys() == _flat(local).keys() and len(local) == len(IDEAL.classical) + 2
    for key, value in _flat(local).items():
        if isinstance(value, float):
            assert value == pytest.approx(flat_serial[key], rel=1e-6, abs=1e-12), key
        else:
            assert value == flat_serial[key], key
    # The Ray run wrote the evaluation's files here, as a local one does (the step times aside).
    def episodes(folder):
        with (folder / "kinematic" / ENV / "episodes.csv").open() as f:
            return [{k: v for k, v in r.items() if "step_time" not in k} for r in csv.DictReader(f)]

    assert episodes(tmp_path / "ray") == episodes(tmp_path / "local")
    assert len(episodes(tmp_path / "ray")) == 2 * (len(IDEAL.classical) + 2)


# ------------------------------------------------------------------------------------ tracks and students


@pytest.fixture(scope="module")
def tracks(tmp_path_factory):
    """Tiny students on both tracks and a tiny realistic PPO run, scored by one leaderboard call."""
    from ur3_gym.training.students import ImitationSettings, train_imitation

    tmp = tmp_path_factory.mktemp("tracks")
    tiny = ImitationSettings(n_envs=8, rounds=2, fit_steps=20, batch_size=64, validation_size=4)
    students, rl = tmp / "students", tmp / "rl"
    for seed in (0, 1):
        train_imitation("dagger", ENV, students / f"dagger_s{seed}", expert="privileged-clik:horizon=1", seed=seed,
                        settings=tiny)  # fmt: skip
    train_imitation("dagger", ENV, students / "real_s0", expert="privileged-clik", seed=0, settings=tiny,
                    env_kwargs={"realism": "typical"})  # fmt: skip
    config = tmp / "hp.yaml"
    config.write_text(yaml.safe_dump(TINY))
    train(TrainConfig("ppo", ENV, rl / "real_pure_s0", timesteps=256, seed=0, config=config, progress_bar=False,
                      env_kwargs={"sim": "kinematic", "randomize": True, "realism": "typical"}))  # fmt: skip
    _main(["--sweep", str(students), str(rl), "--sim", "kinematic", "--size", "3"], out=tmp / "out",
          models=tmp / "models")  # fmt: skip
    return tmp, json.loads((tmp / "out" / "leaderboard.json").read_text())


def test_both_tracks_with_students_beside_the_controllers(tracks):
    tmp, data = tracks
    rows = data["entries"]
    ideal = [r for r in rows if r["track"] == "ideal"]
    real = [r for r in rows if r["track"] == "realistic"]
    assert [r["policy"] for r in ideal if r["kind"] == "classical"] == list(IDEAL.classical)
    # The realistic track adds the delay-compensated CLIK told the preset's mean delay (8 ms + 8 ms jitter / 2) and
    # the MPC, each also with the Kalman filter; the ideal track's MPC models no delay.
    assert [r["policy"] for r in real if r["kind"] == "classical"] == list(REALISTIC.classical)
    assert DELAY_COMPENSATED.endswith("delay=0.012")
    (chosen,) = [r for r in ideal if r["kind"] == "student"]
    (pooled,) = [r for r in ideal if r["kind"] == "student-pooled"]
    assert pooled["seeds"] == [0, 1] and chosen["agent"] == "dagger of privileged-clik:horizon=1"
    runs = {r["run"]: r for r in data["runs"]}
    best = min((runs["dagger_s0"], runs["dagger_s1"]), key=lambda r: r["validation_median_rms_position_error_m"])
    assert chosen["seeds"] == [best["seed"]] and chosen["wall_time_s"] == best["wall_time_s"] > 0
    assert {r["kind"] for r in real} == {"classical", "student", "learned"}
    # The realistic rows are their models scored independently under the typical realism from the test seeds.
    for run, algo in (("real_s0", "dagger"), ("real_pure_s0", "ppo")):
        (row,) = [r for r in real if r.get("run") == run]
        folder = "students" if algo == "dagger" else "rl"
        (rec,) = evaluate(EvaluationConfig([ENV], [f"{algo}:{tmp / folder / run / 'best_model.zip'}"],
                                           sims=("kinematic",), suites=("test",), suite_size=3,
                                           seed=REALISTIC.test_seed, env_kwargs={"realism": "typical"}, out=None,
                                           progress=False))  # fmt: skip
        assert row["all"]["rms_position_error_m"]["median"] == pytest.approx(
            rec["statistics"]["rms_position_error_m"]["median"], rel=1e-4)  # fmt: skip
    # Each track's models in its own folder.
    assert sorted(p.name for p in (tmp / "models" / "leaderboard").glob("*.zip")) == [
        f"{ENV}_dagger_of_privileged-clik_horizon_1.zip"]  # fmt: skip
    assert sorted(p.name for p in (tmp / "models" / "leaderboard" / "realistic").glob("*.zip")) == [
        f"{ENV}_dagger_of_privileged-clik.zip", f"{ENV}_ppo_pure.zip"]  # fmt: skip
    assert (tmp / "out" / "realistic" / "kinematic" / ENV / "episodes.csv").is_file()
    # --replot draws both tracks' plots again from their files.
    written = replot(tmp / "out")
    assert {p.parent.parent.parent.parent.name for p in written} >= {"out", "realistic"}


def _bytes(entries: list[dict]) -> list[str]:
    return [json.dumps(e, sort_keys=True) for e in entries]


def test_adding_an_agent_kind_changes_no_other_entry(tracks, tmp_path):
    """A new kind scored into a copy of the board (test suite, then the near-singular one) and a submission entered:
    every other entry stays byte for byte, in its order, and so does every other shipped file."""
    from ur3_gym.training.students import ImitationSettings, train_imitation

    tmp, data = tracks
    out, models = tmp_path / "out", tmp_path / "models"
    shutil.copytree(tmp / "out", out)
    shutil.copytree(tmp / "models", models)
    paths = BoardPaths(out, models, out / "RESULTS.md")
    shipped = {p.name: p.read_bytes() for p in models.rglob("*.zip")}
    tiny = ImitationSettings(n_envs=4, rounds=1, steps_per_round=20, fit_steps=5, batch_size=32, validation_size=2,
                             command_history=1)  # fmt: skip
    train_imitation("dagger", ENV, tmp_path / "new" / "mpc_s0", expert="mpc", settings=tiny,
                    env_kwargs={"realism": "typical"})  # fmt: skip
    runs = finished_runs(tmp_path / "new")
    added = add_agents(runs, paths, progress=False)
    kind = "dagger of mpc, 1 commands"
    mine = [r for r in added["entries"] if r["agent"] == kind]
    others = [r for r in added["entries"] if r["agent"] != kind]
    # Every stored entry stays as it was, in its order; the new kind's entry joins its own table only.
    assert _bytes(others) == _bytes(data["entries"])
    (row,) = mine
    assert (row["track"], row["env_id"], row["sim"], row["kind"], row["suite"], row["source"]) == (
        "realistic", ENV, "kinematic", "student", "test", "run")  # fmt: skip
    table = [r for r in added["entries"] if (r["track"], r["env_id"], r["sim"]) == ("realistic", ENV, "kinematic")]
    assert table[-1] is row
    assert json.loads((out / "leaderboard.json").read_text())["entries"] == added["entries"]
    # Its statistics are those of an independent evaluation of its model under the table's protocol, with the
    # preview its teacher reads (the model asks for it).
    (rec,) = evaluate(EvaluationConfig([ENV], [f"dagger:{tmp_path / 'new' / 'mpc_s0' / 'best_model.zip'}"],
                                       sims=("kinematic",), suites=("test",), suite_size=3,
                                       seed=REALISTIC.test_seed, env_kwargs={"realism": "typical"}, out=None,
                                       progress=False))  # fmt: skip
    assert rec["env_kwargs"]["preview_steps"] == 10
    assert row["all"]["rms_position_error_m"]["median"] == pytest.approx(
        rec["statistics"]["rms_position_error_m"]["median"], rel=1e-4)  # fmt: skip
    assert row["wins"]["n"] == 3 and row["p50_step_time_s"] > 0
    # Its model is shipped as its own file, which its entry names (its spec too); every other file is untouched.
    after = {p.name: p.read_bytes() for p in models.rglob("*.zip")}
    assert set(after) - set(shipped) == {f"{ENV}_dagger_of_mpc_1_commands.zip"}
    assert all(after[name] == content for name, content in shipped.items())
    file = models / "leaderboard" / "realistic" / f"{ENV}_dagger_of_mpc_1_commands.zip"
    assert row["model"]["path"] == str(file) and row["spec"] == f"dagger:{file}"
    assert [r["run"] for r in added["runs"]] == [r["run"] for r in data["runs"]] + ["mpc_s0"]
    assert added["runs"][-1]["shipped"] and added["runs"][-1]["curve"] == "curves/realistic/mpc_s0.csv"
    # Its goal line compares it with its teacher, the realistic track's MPC row.
    (line,) = [g for g in student_goals(table, "realistic", ENV) if "a student of mpc" in g]
    teacher = next(r for r in table if r["policy"] == "mpc")
    ratio = row["all"]["rms_position_error_m"]["median"] / teacher["all"]["rms_position_error_m"]["median"]
    assert f"({ratio:.3g}x)" in line
    # Adding it again replaces its own entries, and leaves the rest.
    again = add_agents(runs, paths, progress=False)
    assert _bytes([r for r in again["entries"] if r["agent"] != kind]) == _bytes(data["entries"])
    assert len([r for r in again["entries"] if r["agent"] == kind]) == 1

    # A submission: its rows become entries of its name (nothing scored again), the rest byte for byte.
    before = again["entries"]
    submission = submit("clik-pinv:gain=10", "pinv-copy", tmp_path / "submissions" / "pinv-copy",
                        SubmissionScope(("realistic",), (ENV,), 3), progress=False)  # fmt: skip
    entered = add_submission(tmp_path / "submissions" / "pinv-copy" / "submission.json", paths)
    (sub,) = [e for e in entered["entries"] if e["source"] == "submission"]
    assert _bytes([e for e in entered["entries"] if e is not sub]) == _bytes(before)
    assert (sub["agent"], sub["kind"], sub["suite"]) == ("pinv-copy", "submitted", "test")
    assert {k: v for k, v in sub.items() if k in submission["rows"][0]} == submission["rows"][0]
    # It stands in its table, and its goal lines are computed with the rest.
    text = "\n".join(render(entered))
    assert "| pinv-copy | " in text and "goal (submission pinv-copy below every controller's median" in text
    with pytest.raises(ValueError, match="first 2 references"):  # another subset of references than its table's
        submit("clik-pinv:gain=10", "short", tmp_path / "submissions" / "short", SubmissionScope(("realistic",),
               (ENV,), 2), progress=False)  # fmt: skip
        add_submission(tmp_path / "submissions" / "short" / "submission.json", paths)

    # The near-singular suite: its tables scored, then the new kind added to them; the rest byte for byte.
    assert _main(["--near-singular", "--size", "2", "--sweep", str(tmp_path / "none")], out=out, models=models) == 0
    scored = json.loads((out / "leaderboard.json").read_text())
    near = suite_entries(scored, NEAR_SUITE)
    assert near and _bytes(suite_entries(scored)) == _bytes(entered["entries"])
    shipped = {p: p.read_bytes() for p in models.rglob("*.zip")}
    near_added = add_agents(runs, paths, suite=NEAR_SUITE, progress=False)
    new = [e for e in near_added["entries"] if (e["agent"], e["suite"]) == (kind, NEAR_SUITE)]
    assert len(new) == 1 and new[0]["all"]["n"] == 2
    # (--near-singular scored its shipped test-suite model there already: the add replaces that entry, its own key.)
    assert _bytes([e for e in near_added["entries"] if e not in new]) == _bytes(
        [e for e in scored["entries"] if entry_key(e) != entry_key(new[0])])  # fmt: skip
    near_file = models / "near_singular" / "realistic" / f"{ENV}_dagger_of_mpc_1_commands.zip"
    assert new[0]["model"]["path"] == str(near_file)
    after = {p: p.read_bytes() for p in models.rglob("*.zip")}
    assert set(after) - set(shipped) == {near_file} and all(after[p] == b for p, b in shipped.items())
    keys = [(*entry_key(e), e["kind"]) for e in near_added["entries"]]
    assert len(keys) == len(set(keys))  # one entry of a key and kind


def test_copy_goal_by_hand():

    def row(median, p50):
        stats = {"median": median, "median_ci": [median, median]}
        return {"policy": "x", "all": {"rms_position_error_m": stats}, "p50_step_time_s": p50}

    teacher = {**row(1e-4, 1e-3), "policy": "mpc"}
    assert ": met: " in copy_goal(row(1.29e-4, 1e-4), teacher)
    assert ": not met: " in copy_goal(row(1.31e-4, 1e-4), teacher)  # 1.31x its teacher's median
    assert ": not met: " in copy_goal(row(1.0e-4, 1.1e-4), teacher)  # 0.11x its step time
    assert ": not met: " in copy_goal(row(1.0e-4, None), teacher)  # no step time: not shown to be met


def test_hard_references_split_into_near_singular_and_infeasible(tracks):
    tmp, data = tracks
    with (tmp / "out" / "kinematic" / ENV / "episodes.csv").open() as f:
        eps = [r for r in csv.DictReader(f) if r["policy"] == "analytic-ik"]
    tags = reference_tags(eps)
    infeasible = [not t["feasible"] or t["max_speed_ratio"] > 1 for t in tags]
    near = [t["hard"] and not i for t, i in zip(tags, infeasible, strict=True)]
    for r in data["entries"]:
        # The two parts cover the hard subset exactly: an infeasible reference is a hard one.
        assert r["near_singular"]["n"] + r["infeasible"]["n"] == r["hard"]["n"]
        if r["track"] == "ideal" and r["policy"] == "analytic-ik":
            assert r["near_singular"]["n"] == sum(near) and r["infeasible"]["n"] == sum(infeasible)
    assert all(not i or t["hard"] for t, i in zip(tags, infeasible, strict=True))


def _track_row(policy, kind, median, ci=None, mean=None, success=1.0, **extra):
    entry = {"median": median, "median_ci": ci, "iqm": median, "iqm_ci": None, "mean": mean or median,
             "mean_ci": None}  # fmt: skip
    stats = {"n": 10, "rms_position_error_m": entry, "success_rate": {"value": success, "ci": None},
             "max_position_error_m": {"median": median, "median_ci": None, "worst": median}}  # fmt: skip
    return {"policy": policy, "kind": kind, "all": stats, "hard": stats, "near_singular": stats, "infeasible": stats,
            "mean_step_time_s": 1e-4, "track": "realistic", "sim": "kinematic", "env_id": ENV, "suite": "test",
            **extra}  # fmt: skip


def test_goals_by_hand():
    dls = "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05"
    classical = [_track_row(dls, "classical", 1e-3, [0.9e-3, 1.1e-3], mean=2e-3),
                 _track_row("analytic-ik", "classical", 2e-3, [1.8e-3, 2.2e-3])]  # fmt: skip
    agent = dict(validation_median_rms_position_error_m=1e-4, selected_at_timesteps=100)
    pure = _track_row("ppo pure, seed 0", "learned", 0.5e-3, [0.4e-3, 0.6e-3], agent="ppo pure", **agent)
    residual = _track_row("ppo residual, seed 1", "learned", 0.95e-3, [0.8e-3, 1.0e-3], mean=1.5e-3,
                          agent=f"ppo residual on {dls} x0.1", **agent)  # fmt: skip
    rows = [*classical, pure, residual]
    lines = precision_goals(rows, "realistic", ENV)
    assert ": met: ppo residual" in lines[0] and "1.5 mm against its base's 2 mm" in lines[0]
    assert lines[1].startswith("goal (best learned agent below") and ": met: ppo pure" in lines[1]
    # Intervals that touch are not apart: 0.95 mm < 1 mm in the medians, but 1.0 mm > 0.9 mm in the intervals.
    assert ": not met: " in beats_line("x", residual, classical) and "intervals overlap" in \
        beats_line("x", residual, classical)  # fmt: skip
    assert tasks_met(rows, precision_goals) == (1, 1)
    # Ideal track: the pure agent's median against 1 mm and its success against 80 % of the best controller's.
    ideal = [{**r, "track": "ideal"} for r in rows]
    ideal[2]["all"]["success_rate"] = {"value": 0.7, "ci": None}
    (line,) = [x for x in precision_goals(ideal, "ideal", ENV) if x.startswith("goal (best pure")]
    assert ": not met: " in line and "success 70% < 80% of 100%" in line
    # A residual chosen at step 0 misses its goal whatever its error.
    at_zero = {**residual, "selected_at_timesteps": 0}
    assert ": not met: " in precision_goals([*classical, at_zero], "realistic", ENV)[0]
    # Students: the DAgger goal (ideal) and the privileged teacher's (realistic).
    dagger = _track_row("dagger, seed 0", "student", 2e-4, algo="dagger", expert="privileged-clik", wall_time_s=60)
    (line,) = student_goals([*classical, {**dagger, "track": "ideal"}], "ideal", ENV)
    assert ": not met: " in line and "median 2 x the goal" in line
    (line,) = student_goals([*classical, {**dagger, "all": pure["all"]}], "realistic", ENV)
    assert ": met: " in line


def test_time_to_accuracy_reads_the_runs():
    runs = [{"env_id": "UR3LineTracking-v0", "run": f"r{i}", "wall_s_to_1mm": t, "variant": "precision",
             "validation_median_rms_position_error_m": 5e-4, "wall_time_s": 600} for i, t in enumerate((300, 90))]
    line = time_to_accuracy(runs)
    assert ": met: r1 (precision) in 1.5 min; 2 of 2 line runs" in line
    assert ": not met: no line run" in time_to_accuracy([{**r, "wall_s_to_1mm": None} for r in runs])


def test_the_near_singular_suite_scores_the_shipped_models_beside_the_controllers(tmp_path):
    stored = json.loads((ROOT / "baselines" / "results" / "leaderboard" / "leaderboard.json").read_text())
    runs = shipped_runs(stored, ROOT / "baselines" / "models", ["ideal"], ["UR3LineTracking-v0"])
    assert runs, "the ideal line's shipped models"
    gated = [r for r in near_singular_agents(stored, ROOT / "baselines" / "models")
             if r["track"] == "ideal" and r["env_id"] == "UR3LineTracking-v0" and ", gate " in r["kind"]]  # fmt: skip
    assert len(gated) == 1 and gated[0]["validation_suite"] == NEAR_SELECTION
    assert not any(", gate " in r["kind"] for r in runs)  # the near-singular suite's agents are not the test's
    runs += gated
    rows = score_near_singular(runs, tmp_path, size=2, progress=False)
    (row,) = [r for r in rows if r.get("validation_suite")]
    assert row["selected_at_timesteps"] == gated[0]["selected_at_timesteps"] and row["agent"] == gated[0]["kind"]
    assert {r["kind"] for r in rows} >= {"classical"} and len(rows) == len(IDEAL.classical) + len(runs)
    assert all(r["all"]["n"] == 2 and r["track"] == "ideal" and r["suite"] == NEAR_SUITE for r in rows)
    # The analytic IK follows a feasible path exactly on the ideal arm, singularity or not.
    ik = next(r for r in rows if r["spec"] == "analytic-ik")
    assert ik["all"]["rms_position_error_m"]["median"] < 1e-6 and ik["all"]["success_rate"]["value"] == 1.0
    (tmp_path / "leaderboard.json").write_text(json.dumps({"runs": [], "entries": rows}))
    paths = BoardPaths(tmp_path, tmp_path / "models", tmp_path / "RESULTS.md")
    render_all(paths)
    text = (tmp_path / "RESULTS.md").read_text()
    assert text.count(NEAR_BEGIN) == 1 and "UR3LineTracking-v0, ideal track (n = 2)" in text and "- Goal " in text
    assert text.count("- Residual goal (chosen after step 0 on near-singular-validation") == 1
    render_all(paths)  # rewrites its sections in place
    assert (tmp_path / "RESULTS.md").read_text() == text


def _near_row(policy, kind, success, mean, **extra):
    stats = {"n": 10, "rms_position_error_m": {"median": mean, "median_ci": None, "mean": mean, "mean_ci": None},
             "success_rate": {"value": success, "ci": None}}  # fmt: skip
    return {"policy": policy, "kind": kind, "all": stats, "suite": NEAR_SUITE, **extra}


def test_near_singular_goal_by_hand():
    controllers = [_near_row("a", "classical", 0.6, 2e-3), _near_row("b", "classical", 0.6, 1e-3)]
    assert near_singular_goal([*controllers, _near_row("x", "learned", 0.6, 0.9e-3)]).startswith("met")
    missed = near_singular_goal([*controllers, _near_row("x", "learned", 0.4, 0.5e-3)])
    assert missed.startswith("missed") and "best controller b success 60%" in missed and "0.5x" in missed
    # A submission counts as a learner; a pooled entry (no one model) does not.
    assert near_singular_goal([*controllers, _near_row("s", "submitted", 0.6, 0.9e-3)]).startswith("met: best "
                                                                                                    "learner s")
    assert near_singular_goal([*controllers, _near_row("p", "learned-pooled", 1.0, 1e-4)]) == "no learner scored"


def test_near_singular_residual_goal_by_hand():
    dls = "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05"
    kind = agent_kind({"algo": "ppo", "env_kwargs": {"sim": "kinematic"},
                          "residual": {"base": dls, "scale": 0.5, "gate": 0.1, "gate_floor": 0.0}})  # fmt: skip
    assert kind == f"ppo residual on {dls} x0.5, gate 0.1" and residual_base(kind) == dls
    assert short_kind(kind) == "ppo residual on clik-adaptive-dls x0.5, gate 0.1"
    base = _near_row(dls, "classical", 1.0, 2e-3, spec=dls)
    agent = _near_row("r", "learned", 1.0, 1.5e-3, agent=kind, validation_suite=NEAR_SELECTION,
                      selected_at_timesteps=200_000)  # fmt: skip
    (line,) = near_singular_residual_goal([base, agent])
    assert line.startswith("Residual goal") and " met: r, chosen at step 200000" in line and "(0.75x)" in line
    at_zero = {**agent, "selected_at_timesteps": 0}  # the untrained model: the base itself
    assert " missed: " in near_singular_residual_goal([base, at_zero])[0]
    worse = _near_row("r", "learned", 1.0, 2.5e-3, agent=kind, validation_suite=NEAR_SELECTION,
                      selected_at_timesteps=200_000)  # fmt: skip
    assert " missed: " in near_singular_residual_goal([base, worse])[0]
    assert near_singular_residual_goal([base]) == []  # no residual chosen on the near-singular suite
    chosen_on_validation = {k: v for k, v in agent.items() if k != "validation_suite"}
    assert near_singular_residual_goal([base, chosen_on_validation]) == []


def test_the_ceiling_rows_read_the_truth_and_sit_beside_each_realistic_table(tmp_path):
    rows = score_ceiling(tmp_path, size=1, progress=False)
    assert [r["env_id"] for r in rows] == list(ur3_gym.ENV_IDS)
    assert all(r["kind"] == "ceiling" and r["track"] == "realistic" and "reads the truth" in r["policy"] for r in rows)
    stored = json.loads((ROOT / "baselines" / "results" / "leaderboard" / "leaderboard.json").read_text())
    text = "\n".join(render({**stored, "ceiling": rows}))
    assert text.count(REALISTIC.ceiling_label) == len(ur3_gym.ENV_IDS)  # one table row a task, the realistic track's
    assert text.count("The privileged teacher (reading the truth, 2 steps ahead): median") == len(ur3_gym.ENV_IDS)
    line = ceiling_line([{"kind": "classical", "policy": "c", "all": {"rms_position_error_m": {"median": 4e-4}}},
                            {"kind": "student", "policy": "s", "all": {"rms_position_error_m": {"median": 2e-4}}}],
                           {"all": {"rms_position_error_m": {"median": 1e-4}}})  # fmt: skip
    assert line == ("The privileged teacher (reading the truth, 2 steps ahead): median 0.1 mm; best controller c "
                    "0.4 mm (4x); best learner s 0.2 mm (2x).")


# ------------------------------------------------------------------------------------------------ submissions

SUBMIT = ["--track", "ideal", "--env", ENV, "--size", "2"]  # one task, two test references: quick


def _submit(name, spec="clik-pinv:gain=10", *extra):
    """``leaderboard.py --submit`` from the current folder (its default ``submissions/NAME``)."""
    _main(["--submit", spec, "--name", name, *SUBMIT, *extra])


def _ranked(text: str, name: str) -> int:
    """How many table rows place the submission ``name`` (bold in its tables)."""
    return sum(1 for line in text.splitlines() if line.startswith("| ") and f"**{name}**" in line)


def test_a_second_submit_of_a_name_is_refused_and_overwrite_replaces_the_whole_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _submit("mine")
    folder = tmp_path / "submissions" / "mine"
    first = (folder / "submission.json").read_text()
    (folder / "stale.txt").write_text("left by an earlier run")
    capsys.readouterr()
    with pytest.raises(SystemExit) as err:
        _submit("mine", "clik-dls:gain=10,damping=0.05")
    assert err.value.code == 2
    message = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(message) == 1 and "mine" in message[0] and "--overwrite" in message[0]
    assert (folder / "submission.json").read_text() == first and (folder / "stale.txt").is_file()  # untouched

    _submit("mine", "clik-dls:gain=10,damping=0.05", "--overwrite")
    assert json.loads((folder / "submission.json").read_text())["spec"] == "clik-dls:gain=10,damping=0.05"
    assert not (folder / "stale.txt").exists()  # the whole folder was replaced, not only submission.json


def test_a_failed_rescore_with_overwrite_leaves_the_old_submission_whole(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _submit("mine")
    folder = tmp_path / "submissions" / "mine"
    before = {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    (tmp_path / "broken.py").write_text("def policy(env):\n    raise RuntimeError('broken on purpose')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(Exception, match="broken on purpose"):  # the policy's failure, named
        _submit("mine", "python:broken:policy", "--overwrite")
    after = {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    assert after == before  # every file of the old submission, byte for byte
    assert [p.name for p in (tmp_path / "submissions").iterdir()] == ["mine"]  # no scoring folder left behind


def test_overwrite_never_removes_a_folder_no_submission_wrote(tmp_path, capsys):
    folder = tmp_path / "notes"
    folder.mkdir()
    (folder / "mine.txt").write_text("keep me")
    with pytest.raises(SystemExit):
        _main(["--submit", "clik-pinv:gain=10", "--name", "x", *SUBMIT, "--out", str(folder), "--overwrite"])
    assert "no submission wrote" in capsys.readouterr().err
    assert (folder / "mine.txt").read_text() == "keep me" and not (folder / "submission.json").exists()


def test_check_rescores_outside_the_submission_and_the_report_ranks_it_once(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _submit("mine")
    folder = tmp_path / "submissions" / "mine"
    before = sorted(p.relative_to(folder) for p in folder.rglob("*"))
    capsys.readouterr()
    _main(["--check", "submissions/mine/submission.json"])
    assert "reproduces" in capsys.readouterr().out
    assert sorted(p.relative_to(folder) for p in folder.rglob("*")) == before  # nothing written inside it
    rescore = json.loads((tmp_path / "checks" / "mine" / "submission.json").read_text())
    assert rescore["name"] == "mine" and rescore["check_of"] == "submissions/mine/submission.json"
    _main(["--check", "submissions/mine/submission.json"])  # a second check replaces the first re-score
    assert "reproduces" in capsys.readouterr().out

    for where in ("submissions", "."):  # "." holds the re-score in checks/ too
        _main(["--submissions", where])
        assert _ranked(capsys.readouterr().out, "mine") == 1

    # The layout older versions wrote (the re-score in submissions/NAME/check/, unmarked) is still ranked once.
    (folder / "check").mkdir()
    (folder / "check" / "submission.json").write_text(json.dumps({k: v for k, v in rescore.items()
                                                                    if k != "check_of"}))  # fmt: skip
    _main(["--submissions", "submissions"])
    out = capsys.readouterr().out
    assert _ranked(out, "mine") == 1 and "left out 1" in out


def test_check_refuses_to_rescore_into_the_submission_folder(tmp_path, capsys):
    folder = tmp_path / "s"
    _main(["--submit", "clik-pinv:gain=10", "--name", "mine", *SUBMIT, "--out", str(folder)])
    first = (folder / "submission.json").read_text()
    for out in (folder, folder / "check"):
        with pytest.raises(SystemExit):
            _main(["--check", str(folder / "submission.json"), "--out", str(out)])
        assert "expected a folder outside" in capsys.readouterr().err
    assert (folder / "submission.json").read_text() == first and not (folder / "check").exists()


def test_retime_measures_every_rows_step_time_again_and_changes_nothing_else():
    stored = json.loads((ROOT / "baselines" / "results" / "leaderboard" / "leaderboard.json").read_text())
    group = [r for r in suite_entries(stored) if (r["env_id"], r["sim"], r["track"]) == (
        "UR3CircleTracking-v0", "kinematic", "ideal") and r["kind"] in ("classical", "learned", "learned-pooled")]
    orphan = {k: v for k, v in group[-1].items() if k != "model"} | {"agent": "ppo without a shipped model",
                                                                       "policy": "orphan"}  # fmt: skip
    data = {"entries": [dict(r) for r in group] + [orphan], "ceiling": []}
    for row in data["entries"]:
        row["mean_step_time_s"] = -1.0  # what retime must replace
    kept = retime(data, ROOT / "baselines" / "models", size=2)
    assert kept == ["orphan"] and data["entries"][-1]["mean_step_time_s"] == -1.0
    for before, after in zip(group, data["entries"], strict=False):
        assert after["mean_step_time_s"] > 0 and 0 < after["p50_step_time_s"] <= after["p99_step_time_s"]
        assert {k: v for k, v in after.items() if k not in STEP_KEYS} == {
            k: v for k, v in before.items() if k not in STEP_KEYS}  # fmt: skip
    # A pooled row is timed with its kind's shipped model: the chosen seed's row, the same measurement.
    (chosen,) = [r for r in data["entries"] if r["kind"] == "learned" and r["agent"] == "ppo pure"]
    (pooled,) = [r for r in data["entries"] if r["kind"] == "learned-pooled" and r["agent"] == "ppo pure"]
    assert all(pooled[k] == chosen[k] for k in STEP_KEYS)
    assert data["step_time"]["references"] == 2 and data["step_time"]["batch_size"] == 1
    assert data["step_time"]["torch_threads"] == data["step_time"]["versions"]["torch_threads"] >= 1
    assert "torch on 1 thread" in step_note({**data["step_time"], "torch_threads": 1})


# ------------------------------------------------------------------------------------ the MPC and the step times

BOARD = ROOT / "baselines" / "results" / "leaderboard"


def test_the_mpc_rows_are_scored_on_both_tracks_with_their_specs():
    """The ideal track's MPC told there is no delay or lag; the realistic track's with and without the filter."""
    assert IDEAL_MPC == "mpc:delay=0,lag=0" and IDEAL_MPC in IDEAL.classical
    assert DELAY_COMPENSATED_KALMAN == f"{DELAY_COMPENSATED},estimator=kalman"
    realistic = REALISTIC.classical
    assert {"mpc", "mpc:estimator=kalman", DELAY_COMPENSATED, DELAY_COMPENSATED_KALMAN} <= set(realistic)
    assert IDEAL_MPC not in realistic and not {"mpc", "mpc:estimator=kalman"} & set(IDEAL.classical)
    data = json.loads((BOARD / "leaderboard.json").read_text())
    for track, sims in (("ideal", ("kinematic", "pybullet", "mujoco")), ("realistic", ("kinematic",))):
        for env_id in ur3_gym.ENV_IDS:
            for sim in sims:
                rows = [r for r in suite_entries(data) if (r["track"], r["env_id"], r["sim"], r["kind"]) == (
                    track, env_id, sim, "classical")]  # fmt: skip
                assert [r["policy"] for r in rows] == list(TRACKS[track].classical), (track, env_id, sim)
                assert all(r["spec"] == r["policy"] == r["agent"] for r in rows)
    near = suite_entries(data, NEAR_SUITE)
    for track in TRACKS:
        for env_id in ur3_gym.ENV_IDS:
            specs = [r["spec"] for r in near if (r["track"], r["env_id"], r["kind"]) == (track, env_id, "classical")]
            assert specs == list(TRACKS[track].classical), (track, env_id)
    engines = json.loads((BOARD / "engines.json").read_text())
    assert all(IDEAL_MPC in [r["policy"] for r in task["rows"]] for task in engines["tasks"].values())


def test_every_stored_row_has_its_step_percentiles_and_the_tables_show_them():
    data = json.loads((BOARD / "leaderboard.json").read_text())
    for row in [*data["entries"], *data["ceiling"]]:
        assert 0 < row["p50_step_time_s"] <= row["p99_step_time_s"], row["policy"]
        assert row["mean_step_time_s"] > 0
    text = "\n".join(render(data))
    tables = {(r["track"], r["env_id"], r["sim"]) for r in suite_entries(data)}
    assert text.count("| step p50 / p99 [us] |") == len(tables)
    # One line a realistic table reads the MPC's p99 against the RTDE periods; the goals compare with the MPC too.
    assert text.count("- One MPC step for one env against a UR's RTDE control period (8 ms on CB3, 2 ms on "
                      "e-Series): `mpc` p99 ") == len(ur3_gym.ENV_IDS)  # fmt: skip
    mpc = next(r for r in suite_entries(data) if r["track"] == "realistic" and r["policy"] == "mpc")
    cell = f"{mpc['p50_step_time_s'] * 1e6:.0f} / {mpc['p99_step_time_s'] * 1e6:.0f} |"
    assert any(line.startswith("| mpc | ") and line.endswith(cell) for line in text.splitlines())


def test_rtde_line_by_hand():

    def row(policy, p99, kind="classical"):
        return {"policy": policy, "spec": policy, "kind": kind, "p99_step_time_s": p99}

    line = rtde_line([row("clik-pinv:gain=10", 1e-4), row("mpc", 1.2e-3), row("mpc:estimator=kalman", 3e-3),
                         row("mpc:horizon=40", 9e-3), row("ppo pure", 1e-2, "learned")])  # fmt: skip
    assert line.startswith("One MPC step for one env against a UR's RTDE control period (8 ms on CB3, 2 ms on "
                           "e-Series): ")  # fmt: skip
    assert "`mpc` p99 1.2 ms (within both: 15% of CB3's, 60% of e-Series')" in line
    assert "`mpc:estimator=kalman` p99 3 ms (within CB3's only: 38% of CB3's, 150% of e-Series')" in line
    assert "`mpc:horizon=40` p99 9 ms (over both" in line and "clik" not in line and "ppo" not in line
    assert rtde_line([row("clik-pinv:gain=10", 1e-4)]) is None


def test_step_percentiles_are_those_of_the_episodes_own_step_times():
    """An episode keeps its per-step times: its metrics' p50 and p99 are their percentiles, and a record's those of
    every step of its episodes."""
    import gymnasium as gym

    from ur3_gym import controllers
    from ur3_gym.policies.rollout import aggregate, episode_metrics, run_episode

    env = gym.make(ENV, sim="kinematic", duration=2.0)
    policy = controllers.make("clik-dls:gain=10,damping=0.05", env)
    eps = [run_episode(env, policy, seed) for seed in (0, 1)]
    metrics = [episode_metrics(ep, env) for ep in eps]
    for ep, m in zip(eps, metrics, strict=True):
        assert ep.step_time.shape == (m["steps"],)
        assert m["p50_step_time_s"] == np.percentile(ep.step_time, 50)
        assert m["p99_step_time_s"] == np.percentile(ep.step_time, 99)
        assert 0 < m["p50_step_time_s"] <= m["p95_step_time_s"] <= m["p99_step_time_s"] <= ep.step_time.max()
    record = aggregate(eps, metrics)
    every = np.concatenate([ep.step_time for ep in eps])
    assert record["p50_step_time_s"] == np.percentile(every, 50)
    assert record["p99_step_time_s"] == np.percentile(every, 99)
    assert record["mean_step_time_s"] == every.mean()


class _Sleeper:
    """A policy whose every ``predict`` sleeps 2 ms: its step times are known from below."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        import time

        time.sleep(0.002)
        return np.zeros((*np.shape(obs)[:-1], 6), dtype=np.float32), state


@pytest.mark.parametrize("batch", [True, False], ids=["batched", "per-episode"])
def test_a_policy_that_sleeps_2_ms_a_step_records_its_p50_and_p99(batch):
    """Both paths (the batch of a suite, timed on single observations, and episode by episode): p50 within
    [2 ms, 20 ms] (a sleep lasts at least its time; the upper bound leaves a loaded machine room), p50 <= p99."""
    from ur3_gym.evaluation.reports import step_cell

    (rec,) = evaluate(EvaluationConfig([ENV], [("sleeper", _Sleeper())], sims=("kinematic",), suites=("test",),
                                       suite_size=2, env_kwargs={"duration": 2.0}, out=None, progress=False,
                                       batch=batch))  # fmt: skip
    assert 2e-3 <= rec["p50_step_time_s"] <= 20e-3
    assert rec["p50_step_time_s"] <= rec["p99_step_time_s"] and rec["mean_step_time_s"] >= 2e-3
    step = step_times(rec)
    assert step == {k: rec[k] for k in ("mean_step_time_s", "p50_step_time_s", "p99_step_time_s")}
    assert step_cell(step) == f"{rec['p50_step_time_s'] * 1e6:.0f} / {rec['p99_step_time_s'] * 1e6:.0f}"


def test_check_leaves_another_submission_alone_and_names_a_file_that_is_none(tmp_path, capsys):
    mine, other = tmp_path / "a", tmp_path / "b"
    _main(["--submit", "clik-pinv:gain=10", "--name", "a", *SUBMIT, "--out", str(mine)])
    _main(["--submit", "clik-dls", "--name", "b", *SUBMIT, "--out", str(other)])
    (other / "NOTES.txt").write_text("mine")
    kept = (other / "submission.json").read_text()
    with pytest.raises(SystemExit):
        _main(["--check", str(mine / "submission.json"), "--out", str(other)])
    assert "holds another submission" in capsys.readouterr().err
    assert (other / "submission.json").read_text() == kept and (other / "NOTES.txt").read_text() == "mine"
    for text, words in (("{", "got no JSON"), ('{"name": "x"}', "got one without ['spec'")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        with pytest.raises(SystemExit):
            _main(["--check", str(bad)])
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err and err.count("\n") <= 2, err


# ------------------------------------------------------------------------------------------ the registry of tracks


def test_a_new_track_is_one_registration_and_its_tables_read_its_attributes(tmp_path):
    """A track registered from outside the package: its runs are found by their realism, its models have their
    folder, and its tables stand under its own heading with the goals it names, with no edit to the package."""
    from ur3_gym.leaderboard.tracks import Track, TrackGoals, get_track, register_track, track_of_realism

    noisy = Track(name="noisy", realism=({"preset": "typical", "action_delay": 0.0},), env_kwargs={}, test_seed=7,
                  classical=("clik-pinv:gain=10",), folder="noisy", intro="The arm with noise and no delay.",
                  goals=TrackGoals(below_controllers=True))  # fmt: skip
    assert register_track(noisy) is noisy
    try:
        with pytest.raises(ValueError, match="already registered"):
            register_track(noisy)
        assert get_track("noisy") is noisy and list(TRACKS)[-1] == "noisy"
        assert track_of_realism({"preset": "typical", "action_delay": 0.0}) == "noisy"
        assert track_of_realism("typical") == REALISTIC.name and track_of_realism(None) == IDEAL.name
        assert models_folder(tmp_path, "noisy") == tmp_path / "leaderboard" / "noisy"
        controller = _track_row("clik-pinv:gain=10", "classical", 1e-3, [0.9e-3, 1.1e-3], track="noisy")
        agent = _track_row("ppo pure, seed 0", "learned", 0.5e-3, [0.4e-3, 0.6e-3], track="noisy", agent="ppo pure",
                           validation_median_rms_position_error_m=1e-4, selected_at_timesteps=100)  # fmt: skip
        text = "\n".join(render({"entries": [controller, agent], "runs": []}))
        assert "### Noisy track\n\nThe arm with noise and no delay.\n" in text
        assert f"### {ENV}, noisy track, kinematic backend (n = 10 test references)" in text
        assert "- goal (best learned agent below every controller's median, 95 % intervals apart): met: " in text
        assert "goal 1 " not in text and "Noisy-track goal (the best learned agent" in text  # its goals only
    finally:
        TRACKS.pop("noisy")
    with pytest.raises(KeyError, match="no track 'noisy'; expected one of"):
        get_track("noisy")


def _compared_track_names(source: str, where: str) -> list[str]:
    """``where:line`` of every comparison of a registered track's name written as a literal in ``source``."""
    import ast

    found = []
    for node in ast.walk(ast.parse(source, where)):
        if isinstance(node, ast.Compare):
            parts = [node.left, *node.comparators]
            literals = [c.value for p in parts for c in ast.walk(p) if isinstance(c, ast.Constant)]
            if any(isinstance(v, str) and v in TRACKS for v in literals):
                found.append(f"{where}:{node.lineno}")
    return found


# Modules that compare one of these words for another meaning than a track.
OTHER_MEANINGS = {
    "ur3_gym/leaderboard/robustness.py": "its conditions are named by realism terms: 'ideal' is the arm without any",
}


def test_no_track_name_is_compared_outside_the_registry():
    files = [*sorted((ROOT / "ur3_gym" / "leaderboard").glob("*.py")), *sorted((ROOT / "baselines").glob("*.py"))]
    files = [f for f in files if f.name != "tracks.py" and f.relative_to(ROOT).as_posix() not in OTHER_MEANINGS]
    found = [where for f in files for where in _compared_track_names(f.read_text(), str(f.relative_to(ROOT)))]
    assert found == [], "a track's behaviour is an attribute of its Track (ur3_gym.leaderboard.tracks)"
    # The check sees a comparison of a track's name, in any of its forms.
    probe = 'ok = track == "ideal"\nok = r.get("track", "x") in ("realistic",)\nok = kind == "learned"\n'
    assert _compared_track_names(probe, "probe") == ["probe:1", "probe:2"]


def test_the_stored_renderings_are_the_stored_boards(tmp_path):
    """RESULTS.md's board sections and the README's headline table are ``--render``'s of the stored board."""
    for name in ("RESULTS.md", "README.md"):
        shutil.copy(ROOT / ("baselines" if name == "RESULTS.md" else "") / name, tmp_path / name)
    out = tmp_path / "board"
    out.mkdir()
    shutil.copy(BOARD / "leaderboard.json", out / "leaderboard.json")
    for sim in SIMS:  # the engines' comparison reads the evaluations' episodes
        if (BOARD / sim).is_dir():
            shutil.copytree(BOARD / sim, out / sim, ignore=shutil.ignore_patterns("plots", "steps"))
    render_all(BoardPaths(out, ROOT / "baselines" / "models", tmp_path / "RESULTS.md", tmp_path / "README.md"))
    assert (tmp_path / "RESULTS.md").read_text() == (ROOT / "baselines" / "RESULTS.md").read_text()
    assert (tmp_path / "README.md").read_text() == (ROOT / "README.md").read_text()
    assert (out / "engines.json").read_text() == (BOARD / "engines.json").read_text()
    assert not (BOARD / "near_singular.json").exists()  # the near-singular suite's results are the board's entries


def test_the_migration_turns_a_board_of_rows_into_entries_without_scoring(tracks, tmp_path):
    """A board of the layout before the entries (rows, near_singular.json's flat rows, the near-singular agents'
    index): the same statistics as entries, the near-singular ones rebuilt whole from their stored episodes."""
    from ur3_gym.leaderboard.migration import migrate

    tmp, _ = tracks
    out, models = tmp_path / "out", tmp_path / "models"
    shutil.copytree(tmp / "out", out)
    shutil.copytree(tmp / "models", models)
    assert _main(["--near-singular", "--size", "2", "--sweep", str(tmp_path / "none")], out=out, models=models) == 0
    new = json.loads((out / "leaderboard.json").read_text())
    entry_fields = ("agent", "suite", "source", "runs", "model", "versions")
    rows = [{k: v for k, v in e.items() if k not in entry_fields or (k == "agent" and e["source"] == "run")}
            for e in suite_entries(new)]  # fmt: skip
    flat = [{"track": e["track"], "env_id": e["env_id"], "policy": e["policy"],
             "kind": "classical" if e["kind"] == "classical" else e["agent"], "spec": e["spec"], "n": e["all"]["n"],
             **{k: e["all"]["rms_position_error_m"][k] for k in ("median", "median_ci", "mean", "mean_ci")},
             "success": e["all"]["success_rate"]} for e in suite_entries(new, NEAR_SUITE)]  # fmt: skip
    old = {k: v for k, v in new.items() if k != "entries"} | {"rows": rows}
    (out / "leaderboard.json").write_text(json.dumps(old))
    (out / "near_singular.json").write_text(json.dumps({"suite": NEAR_SUITE, "sim": "kinematic", "size": 2,
                                                         "rows": flat}))  # fmt: skip
    migrated = migrate(BoardPaths(out, models, out / "RESULTS.md"))
    assert not (out / "near_singular.json").exists()
    assert [entry_key(e) for e in migrated["entries"]] == [entry_key(e) for e in new["entries"]]
    for before, after in zip(new["entries"], migrated["entries"], strict=True):
        assert (after["source"], after["kind"], after["policy"]) == (before["source"], before["kind"], before["policy"])
        for part in ("all", "hard", "near_singular", "infeasible"):  # copied (test) or rebuilt alike (near-singular)
            assert after[part] == before[part], (after["policy"], part)
        assert (after.get("model") or {}).get("sha256") == (before.get("model") or {}).get("sha256")
        assert after["versions"]["ur3_gym"] == ur3_gym.__version__
    with pytest.raises(ValueError, match="entries already"):
        migrate(BoardPaths(out, models, out / "RESULTS.md"))
