"""The break-even map's grid, its contenders and its verdicts (ur3_gym.leaderboard.breakeven)."""

import pathlib

import pytest

from ur3_gym.leaderboard import breakeven as be
from ur3_gym.leaderboard import read_board
from ur3_gym.realism import PRESETS, resolve_realism

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_the_grid_moves_one_term_of_the_typical_preset_at_a_time():
    points = be.conditions()
    assert len(points) == 2 * (5 + 4)
    typical = PRESETS["typical"]
    for p in points:
        realism = resolve_realism(p["realism"])
        expected = typical.replace(
            dh_error_std=tuple(p["value"] * s for s in typical.dh_error_std) if p["axis"] == "calibration"
            else typical.dh_error_std,
            action_delay=p["value"] if p["axis"] == "latency" else typical.action_delay,
            pose_sensor_noise=typical.pose_sensor_noise if p["sensor"] == "pose sensor" else None,
        )  # fmt: skip
        assert realism == expected, p
    latencies = sorted(p["value"] for p in points if p["axis"] == "latency" and p["sensor"] == "pose sensor")
    assert latencies == [0.0, 0.008, 0.016, 0.035]  # 35 ms: servoj's measured lag on a UR10e and a CB3 UR5


def test_the_delay_compensated_controller_is_told_each_points_mean_latency():
    spec = "clik-delay-compensated:gain=10,damping=0.05,eps=0.05,delay=0.012"
    assert be.controller_spec(spec, {"action_delay": 0.035}) == spec.replace("delay=0.012", "delay=0.039")
    assert be.controller_spec(spec, {}) == spec  # the preset's 8 ms + half its 8 ms jitter
    assert be.controller_spec("clik-pinv:gain=10", {"action_delay": 0.035}) == "clik-pinv:gain=10"


@pytest.mark.parametrize("spec, told", [
    ("mpc", "mpc:delay=0.039"),
    ("mpc:estimator=kalman", "mpc:estimator=kalman,delay=0.039"),
    ("mpc:delay=0.012,lag=0.05", "mpc:delay=0.039,lag=0.05"),
    ("mpc:horizon=12,delay=0", "mpc:horizon=12,delay=0.039"),
])  # fmt: skip
def test_the_mpc_is_told_each_points_mean_latency_and_keeps_its_other_arguments(spec, told):
    from ur3_gym import controllers

    assert be.controller_spec(spec, {"action_delay": 0.035}) == told
    args = controllers.parse_controller_spec(told).args
    assert args["delay"] == pytest.approx(0.039)
    assert args["lag"] == controllers.parse_controller_spec(spec).args["lag"]  # no point moves the speed loop
    assert be.controller_spec("mpc", {"action_delay": 0.0}) == "mpc:delay=0.004"  # the jitter's half stays


def test_a_point_scores_the_mpc_in_an_env_with_its_preview():
    point = next(p for p in be.conditions() if p["axis"] == "latency" and p["value"] == 0.035)
    # A plain CLIK stands in for the learner: what matters is that each policy gets its own env options.
    entry = be.score_point("UR3LineTracking-v0", "mpc:estimator=kalman", "clik-pinv:gain=10", point, size=2)
    assert entry["controller"]["spec"] == "mpc:estimator=kalman,delay=0.039"
    assert entry["controller"]["preview_steps"] == 10  # the MPC's horizon, which it refuses to run without
    assert entry["learner"]["spec"] == "clik-pinv:gain=10" and entry["learner"]["preview_steps"] == 0
    assert {k: entry[k] for k in ("axis", "value", "sensor")} == {k: point[k] for k in ("axis", "value", "sensor")}
    for who in ("controller", "learner"):
        lo, hi = entry[who]["median_ci"]
        assert 0 < lo <= entry[who]["median"] <= hi < 0.01  # metres: a working controller on two references


def test_the_section_says_when_the_map_ran_on_fewer_references():
    entry = {"median": 1e-3, "median_ci": [9e-4, 1.1e-3], "success": 1.0}
    point = {"axis": "latency", "value": 0.008, "sensor": "pose sensor", "controller": entry, "learner": entry}
    task = {"controller": "mpc", "learner": "a learner", "points": [point]}
    assert "--size 40" in "\n".join(be.render({"size": 40, "tasks": {"UR3LineTracking-v0": task}}))
    assert "--size" not in "\n".join(be.render({"size": None, "tasks": {"UR3LineTracking-v0": task}}))


def test_the_contenders_are_the_best_controller_and_a_trained_learner():
    stored = read_board(ROOT / "baselines" / "results" / "leaderboard")
    for env_id in ("UR3LineTracking-v0", "UR3FigureEightTracking-v0"):
        controller, learner = be.contenders(stored, env_id, ROOT / "baselines" / "models")
        rows = [r for r in stored["entries"] if r["env_id"] == env_id and r["track"] == "realistic"
                and r["suite"] == "test" and r["sim"] == "kinematic" and r["kind"] == "classical"]  # fmt: skip
        best = min(r["all"]["rms_position_error_m"]["median"] for r in rows)
        assert controller["all"]["rms_position_error_m"]["median"] == best
        assert learner["selected_at_timesteps"] != 0  # never an untrained model (a residual at step 0 is its base)
        assert (ROOT / learner["spec"].split(":", 1)[1]).is_file()


@pytest.mark.parametrize("c, lrn, expected", [
    ((1.0, 0.9, 1.1), (0.5, 0.4, 0.6), "learner"),
    ((0.5, 0.4, 0.6), (1.0, 0.9, 1.1), "controller"),
    ((1.0, 0.8, 1.2), (0.9, 0.7, 1.1), "tie"),
])  # fmt: skip
def test_a_verdict_needs_the_intervals_apart(c, lrn, expected):
    entry = lambda m, lo, hi: {"median": m, "median_ci": [lo, hi], "success": 1.0}  # noqa: E731
    assert be.verdict({"controller": entry(*c), "learner": entry(*lrn)}) == expected
