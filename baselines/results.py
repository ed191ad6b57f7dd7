"""Regenerate the tables and figures of baselines/RESULTS.md.

Usage: ``python baselines/results.py [--runs runs]``

1. Evaluates every built-in controller on both tasks and both backends (fixed references) into
   ``baselines/results/classical/``.
2. Evaluates analytic IK, CLIK pinv, DLS and transpose (K = 10) and the MPC (the ideal track's, without a delay or
   lag to model) on every UR model, every task and every backend (fixed references, scaled to each robot) into
   ``baselines/results/models/<robot>/``: a table per model. The evaluation builds each env with the preview the
   MPC declares (``controllers.required_env_options``).
3. Scores the learned agents trained into ``RUNS`` by ``train.py`` or ``baselines/sweep.py`` (every
   ``RUNS/*/best_model.zip``) on the same fixed references into ``baselines/results/learned/``, aggregates
   them over seeds (mean and standard deviation) and draws their learning curves (``eval/curve.csv``) into
   ``baselines/results/learning_curves_*.png``. The best model of each (algorithm, task, backend) is copied to
   ``baselines/models/`` so that the learned rows can be re-scored without retraining.
   Without a ``RUNS`` folder the learned table is rebuilt from the stored ``baselines/results/learned_summary.json``.
4. Rewrites the part of ``baselines/RESULTS.md`` between the GENERATED markers; the prose around it stays: the
   robustness study of ``baselines/robustness.py`` (from ``baselines/results/robustness/robustness.json``) and
   the training-settings ablation of ``baselines/ablation.py`` (from
   ``baselines/results/ablation/ablation_{random,fixed}.json``), then the tables above. The test-suite
   leaderboard above them is ``python baselines/leaderboard.py --render``'s, from the stored board.

The tables are ``ur3_gym.leaderboard.results``'; this script gives them this repository's folders.
"""

import argparse
import json
import pathlib
import sys

from ur3_gym.leaderboard import ablation, robustness
from ur3_gym.leaderboard.results import (
    batch_learning_sections,
    classical_sections,
    learned_sections,
    model_sections,
    write_results,
)

HERE = pathlib.Path(__file__).resolve().parent


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="runs", help="folder of train.py run folders (default runs)")
    args = parser.parse_args()
    results = HERE / "results"
    classical = classical_sections(results)
    sections = []  # the leaderboard's sections: python baselines/leaderboard.py --render
    study = results / "robustness" / "robustness.json"
    if study.is_file():
        sections += robustness.render(json.loads(study.read_text()))
    else:
        print(f"no {study}: the robustness study is left out (python baselines/robustness.py)", file=sys.stderr)
    for reference in ("random", "fixed"):
        study = results / "ablation" / f"ablation_{reference}.json"
        if study.is_file():
            sections += ablation.render(json.loads(study.read_text()))
        else:
            print(f"no {study}: left out (python baselines/ablation.py --reference {reference})", file=sys.stderr)
    sections += classical
    sections += model_sections(results / "models")
    sections += learned_sections(pathlib.Path(args.runs), results, HERE / "models")
    sections += batch_learning_sections(results)
    path = HERE / "RESULTS.md"
    write_results(path, sections)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
