"""baselines/imitation.py on real (tiny) student runs: both tracks, seeds chosen and pooled, goals, RESULTS section."""

import importlib.util
import json
import pathlib
import sys

import pytest

from ur3_gym.evaluation import evaluate
from ur3_gym.training.imitation import ImitationSettings, train_imitation

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = "UR3CircleTracking-v0"
TINY = ImitationSettings(n_envs=8, rounds=2, fit_steps=20, batch_size=64, validation_size=4)


def _module():
    sys.path.insert(0, str(ROOT / "baselines"))
    spec = importlib.util.spec_from_file_location("imitation_board", ROOT / "baselines" / "imitation.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("students")
    runs = tmp / "runs"
    for seed in (0, 1):
        train_imitation("dagger", ENV, runs / f"dagger_s{seed}", expert="privileged-clik:horizon=1", seed=seed,
                        settings=TINY)  # fmt: skip
    train_imitation("dagger", ENV, runs / "real_s0", expert="privileged-clik", seed=0, settings=TINY,
                    env_kwargs={"realism": "typical"})  # fmt: skip
    notes = tmp / "notes.md"
    notes.write_text("First note.\n\nSecond note.\n")
    mod = _module()
    mod.main(["--runs", str(runs), "--size", "3", "--notes", str(notes), "--machine", "test box"], out=tmp / "out",
             models=tmp / "models")  # fmt: skip
    return mod, tmp, json.loads((tmp / "out" / "imitation.json").read_text())


def test_rows_of_both_tracks_with_the_chosen_and_pooled_seeds(board):
    mod, tmp, data = board
    rows = data["rows"]
    ideal = [r for r in rows if r["track"] == "ideal"]
    real = [r for r in rows if r["track"] == "realistic"]
    assert [r["policy"] for r in ideal if r["kind"] == "classical"] == list(mod.CLASSICAL["ideal"])
    assert [r["policy"] for r in real if r["kind"] == "classical"] == list(mod.CLASSICAL["realistic"])
    assert real[0]["test_seed"] == mod.TEST_SEED and ideal[0]["test_seed"] == 0
    (chosen,) = [r for r in ideal if r["kind"] == "student"]
    (pooled,) = [r for r in ideal if r["kind"] == "student-pooled"]
    assert pooled["seeds"] == [0, 1] and chosen["agent"] == "DAgger of privileged-clik:horizon=1"
    runs = {r["run"]: r for r in data["runs"]}
    best = min((runs["dagger_s0"], runs["dagger_s1"]), key=lambda r: r["validation_median_rms_position_error_m"])
    assert chosen["seeds"] == [best["seed"]] and chosen["wall_time_s"] == best["wall_time_s"] > 0
    # The realistic row is its model scored independently under the typical realism from the test seeds.
    (student,) = [r for r in real if r["kind"] == "student"]
    (rec,) = evaluate([ENV], [f"dagger:{tmp / 'runs' / 'real_s0' / 'best_model.zip'}"], sims=("kinematic",),
                      suites=("test",), suite_size=3, seed=mod.TEST_SEED, env_kwargs={"realism": "typical"},
                      out=None, progress=False)  # fmt: skip
    assert student["all"]["rms_position_error_m"]["median"] == pytest.approx(
        rec["statistics"]["rms_position_error_m"]["median"], rel=1e-12)
    assert sorted(p.name for p in (tmp / "models" / "imitation").glob("*.zip")) == [
        "ideal_UR3CircleTracking-v0_DAgger_of_privileged-clik_horizon_1.zip",
        "realistic_UR3CircleTracking-v0_DAgger_of_privileged-clik.zip",
    ]


def test_goals_and_the_rendered_section(board):
    mod, _, data = board
    ideal = [r for r in data["rows"] if r["track"] == "ideal"]
    lines = mod.goals(ideal, "ideal", ENV)
    assert len(lines) == 1 and lines[0].startswith("goal (DAgger median RMS <= 0.1 mm")
    # A tiny run tracks far worse than 0.1 mm: the line says so and by how much.
    assert ": not met: " in lines[0] and "x the goal" in lines[0]
    real = [r for r in data["rows"] if r["track"] == "realistic"]
    (line,) = mod.goals(real, "realistic", ENV)
    assert "privileged teacher" in line and "best controller's" in line
    # Met when the student's interval lies below every controller's: the rule, on a copy of the rows.
    best = min((r for r in real if r["kind"] == "classical"), key=mod._median)
    faked = [dict(r) for r in real]
    for r in faked:
        if r["kind"] == "student":
            low = 0.5 * min(mod._ci(c)[0] for c in real if c["kind"] == "classical")
            r["all"] = {**r["all"], "rms_position_error_m": {**r["all"]["rms_position_error_m"], "median": low * 0.9,
                                                              "median_ci": [low * 0.8, low]}}  # fmt: skip
    line = mod.goals(faked, "realistic", ENV)[0]
    assert ": met: " in line and best["policy"] in line
    text = "\n".join(mod.render(data))
    assert "## Imitation" in text and f"### {ENV}, ideal track" in text and f"### {ENV}, realistic track" in text
    assert "Machine: test box." in text and "Second note." in text and "met on 0 of 1 tasks" in text
