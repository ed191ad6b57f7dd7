"""The robustness study (ur3_gym.leaderboard.robustness) on a tiny suite: its numbers, files and table."""

import json

import numpy as np
import pytest

from ur3_gym.leaderboard import robustness

ID = "UR3CircleTracking-v0"


DELAY_COMPENSATED = next(s for s in robustness.CONTROLLERS if s.startswith("clik-delay-compensated"))
TODO = [("ideal", 0.0, "ideal"), ("action_delay", 2.0, robustness.scaled("action_delay", 2.0)),
        ("typical", 1.0, "typical")]  # fmt: skip


@pytest.fixture(scope="module")
def study():
    # The MPC among the CLIKs: it refuses an env without its preview, so the run builds it one.
    specs = ["analytic-ik", "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05", DELAY_COMPENSATED, "mpc"]
    return robustness.run([ID], 4, TODO, specs)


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
    # The MPC models the typical delay and lag and previews the reference: below the plain CLIK under the preset.
    assert rows[("typical", "mpc")]["median_rms_mm"] < rows[("typical", "clik-adaptive-dls")]["median_rms_mm"]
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


def test_the_study_holds_the_mpc_with_and_without_its_filter():
    assert {"mpc", "mpc:estimator=kalman"} <= set(robustness.CONTROLLERS)
    assert robustness.label("mpc") == "MPC" and robustness.label("mpc:estimator=kalman") == "MPC + Kalman"
    assert robustness.label("mpc:horizon=5") == "MPC" and robustness.label(DELAY_COMPENSATED) == "delay-comp. CLIK"
    assert len({robustness.label(s) for s in robustness.CONTROLLERS}) == len(robustness.CONTROLLERS)


def test_each_controller_gets_the_env_options_it_declares():
    groups = robustness._option_groups(robustness.CONTROLLERS)
    by_options = {json.dumps(options, sort_keys=True): members for options, members in groups}
    assert by_options["{}"] == [s for s in robustness.CONTROLLERS if not s.startswith("mpc")]
    assert by_options['{"preview_steps": 10}'] == ["mpc", "mpc:estimator=kalman"]  # the preview of its horizon
    assert robustness._option_groups(["mpc:horizon=4"]) == [({"preview_steps": 4}, ["mpc:horizon=4"])]


def test_added_controllers_merge_into_the_stored_study(study):
    stored = {**study, "controllers": study["controllers"][:2],
              "envs": {ID: [r for r in study["envs"][ID] if r["controller"] in study["controllers"][:2]]}}
    added = robustness.run([ID], 4, TODO, ["mpc", DELAY_COMPENSATED])
    merged = robustness.merge(stored, added)
    assert merged["controllers"] == study["controllers"]  # the study's order, whatever the order added
    assert [(r["term"], r["controller"]) for r in merged["envs"][ID]] == [
        (r["term"], r["controller"]) for r in study["envs"][ID]
    ]
    for r, s in zip(merged["envs"][ID], study["envs"][ID], strict=True):
        assert r["rms_mm"] == pytest.approx(s["rms_mm"], abs=1e-9)  # the same seeds: the same episodes
    again = robustness.merge(merged, added)  # a controller added twice is replaced, not repeated
    assert len(again["envs"][ID]) == len(merged["envs"][ID])
    with pytest.raises(ValueError, match="size"):
        robustness.merge(stored, {**added, "size": 5})
    other = "UR3LineTracking-v0"  # a task the run left out keeps its rows, and its cells stay empty
    partial = robustness.merge({**stored, "envs": {**stored["envs"], other: stored["envs"][ID]}}, added)
    assert partial["envs"][other] == stored["envs"][ID] and partial["envs"][ID] == merged["envs"][ID]
    assert f"### {other}" in "\n".join(robustness.render(partial))


def test_the_section_is_rewritten_in_place(study, tmp_path):
    path = tmp_path / "RESULTS.md"
    old = robustness.render({**study, "size": 3})
    path.write_text("\n".join(["# Results", "<!-- BEGIN -->", "## Before", "kept", *old, "## After", "kept too",
                               "<!-- END -->", ""]))  # fmt: skip
    robustness.write_section(path, robustness.render(study))
    text = path.read_text()
    assert text.count("## Robustness") == 1 and "(4 references a task)" in text and "(3 references" not in text
    assert text.index("## Before") < text.index("## Robustness") < text.index("## After") < text.index("<!-- END")
    assert "\n\n## After\n" in text  # the blank line before the next section stays
    assert "| condition | analytic IK | adaptive DLS | delay-comp. CLIK | MPC |" in text
    assert "kept\n" in text and "kept too\n" in text
    robustness.write_section(tmp_path / "new.md", robustness.render(study))  # no section yet: it is added
    assert (tmp_path / "new.md").read_text().count("## Robustness") == 1


def _script():
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parent.parent / "baselines" / "robustness.py"
    spec = importlib.util.spec_from_file_location("robustness_cli", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_command_line_draws_a_stored_study_again(study, tmp_path, capsys):
    cli = _script()
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--replot", "--out", str(tmp_path)])
    assert exit_info.value.code == 2 and "no " in capsys.readouterr().err  # no robustness.json yet
    with pytest.raises(SystemExit):
        cli.main(["--replot", "--add", "mpc", "--out", str(tmp_path)])
    assert "choose one" in capsys.readouterr().err
    (tmp_path / "robustness.json").write_text(json.dumps(study))
    assert cli.main(["--replot", "--out", str(tmp_path)]) == 0
    assert (tmp_path / f"robustness_{ID}.png").is_file() and (tmp_path / "robustness.csv").is_file()
    assert "## Robustness" in (tmp_path / "RESULTS.md").read_text()  # not the repository's: the folder's
