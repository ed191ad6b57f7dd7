"""The robustness study (baselines/robustness.py) on a tiny suite: its numbers, files and table."""

import json
import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "baselines"))
import robustness  # noqa: E402

ID = "UR3CircleTracking-v0"


@pytest.fixture(scope="module")
def study():
    todo = [("ideal", 0.0, "ideal"), ("action_delay", 2.0, robustness.scaled("action_delay", 2.0)),
            ("typical", 1.0, "typical")]
    specs = ["analytic-ik", "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05", robustness.CONTROLLERS[-1]]
    return robustness.run([ID], 4, todo, specs)


def test_scaled_terms_are_multiples_of_the_typical_values():
    assert robustness.scaled("action_delay", 2.0) == {"action_delay": 2 * robustness.TYPICAL.action_delay}
    assert robustness.scaled("dh_error_std", 0.5)["dh_error_std"] == tuple(
        0.5 * v for v in robustness.TYPICAL.dh_error_std
    )
    names = [c[0] for c in robustness.conditions()]
    assert names.count("ideal") == 1 and names.count("typical") == 1
    assert len(names) == 2 + len(robustness.TERMS) * 3


def test_study_numbers(study):
    rows = {(r["term"], r["controller"].partition(":")[0]): r for r in study["envs"][ID]}
    ideal_ik = rows[("ideal", "analytic-ik")]
    assert ideal_ik["median_rms_mm"] < 1e-3  # the exact model: the analytic IK is exact
    for r in study["envs"][ID]:
        assert r["median_rms_mm"] == pytest.approx(float(np.median(r["rms_mm"])))
        lo, hi = r["median_rms_ci_mm"]
        assert lo <= r["median_rms_mm"] <= hi
    # A delay of two typical delays hurts the plain CLIK; its Smith predictor takes most of it back.
    plain = rows[("action_delay", "clik-adaptive-dls")]["median_rms_mm"]
    assert plain > rows[("ideal", "clik-adaptive-dls")]["median_rms_mm"]
    assert rows[("action_delay", "clik-delay-compensated")]["median_rms_mm"] < plain
    # The calibration error of the typical preset costs the analytic IK millimetres.
    assert rows[("typical", "analytic-ik")]["median_rms_mm"] > 0.3


def test_study_files_and_table(study, tmp_path):
    robustness.write_csv(study, tmp_path / "r.csv")
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert len(lines) == 1 + len(study["envs"][ID])
    paths = robustness.plot(study, tmp_path)
    assert paths and all(p.stat().st_size > 10_000 for p in paths)
    text = "\n".join(robustness.render(json.loads(json.dumps(study))))
    assert "whole `typical` preset" in text and "analytic IK" in text
