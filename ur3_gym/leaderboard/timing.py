"""The step-time column: every entry's compute per control step, measured alike for every entry of the board.

``retime`` measures each stored test-suite entry's policy again alone (its controller, or its agent kind's shipped
model), one observation at a time in this process, on the first ``RETIME_SIZE`` test references of its table; new
entries (``adding.add_agents``) are measured the same way. A submission's entries keep the times its scoring
measured.
"""

from __future__ import annotations

import pathlib
import sys

from ur3_gym.evaluation import EvaluationConfig, evaluate, versions
from ur3_gym.leaderboard.entries import ENTRIES_KEY, TEST_SUITE
from ur3_gym.leaderboard.rows import step_times
from ur3_gym.leaderboard.shipping import model_name, models_folder
from ur3_gym.leaderboard.tracks import get_track, track_name
from ur3_gym.names import portable_path
from ur3_gym.threads import torch_threads

__all__ = ["RETIME_SIZE", "retime", "timed_spec"]

RETIME_SIZE = 10  # the test references a row's step time is measured on (the first K)


def timed_spec(row: dict, models: pathlib.Path) -> str | None:
    """The spec a row's step time is measured with: its controller, or its agent kind's shipped model (None: none).

    A pooled row is timed with its kind's shipped model, the chosen seed's: the seeds' networks are the same
    size, so their compute is the same. A submission's row has none: its times are its scoring's.
    """
    if row["kind"] in ("classical", "ceiling"):
        return row.get("spec", row["policy"])
    if row["kind"] == "submitted":
        return None
    file = models_folder(models, track_name(row)) / model_name(row["env_id"], row["agent"])
    if "model" in row:  # an entry names its file
        file = pathlib.Path(row["model"]["path"])
    return f"{row['algo']}:{portable_path(file)}" if file.is_file() else None


def retime(data: dict, models: pathlib.Path, size: int = RETIME_SIZE) -> list[str]:
    """Measure every stored test entry's step times again, in place; the rest stays. Returns the entries kept.

    Each policy of a (task, track, backend) is evaluated alone on the first ``size`` test references, the track's
    seeds and options, in this process (one observation at a time, torch on the threads of ``ur3_gym.threads``),
    so the column compares policies measured alike; a row gets the mean, p50 and p99 of its policy's steps
    (``rows.STEP_KEYS``). Alone, because a batch of several policies steps them in turn: another's compute between
    two of a policy's steps (the MPC's QPs) evicts its weights from the caches, which doubled a student's step
    beside the realistic table's 14 other policies. An entry whose model is not shipped (or a submission's) keeps
    its times and is named in the list returned; the near-singular suite's entries keep their evaluation's.

    Args:
        data: The board (its ``entries`` and ``ceiling``); gets ``step_time``, the record of how they were measured.
        models: The shipped models' folder.
        size: The test references a policy is timed on (the first K).
    """
    kept = []
    groups: dict[tuple[str, str, str], list[tuple[dict, str]]] = {}
    tests = [e for e in data.get(ENTRIES_KEY, []) if e.get("suite", TEST_SUITE) == TEST_SUITE]
    for row in [*tests, *data.get("ceiling", [])]:
        spec = timed_spec(row, models)
        if spec is None:
            kept.append(row["policy"])
            continue
        groups.setdefault((row["env_id"], track_name(row), row["sim"]), []).append((row, spec))
    for (env_id, track, sim), group in groups.items():
        specs = list(dict.fromkeys(spec for _, spec in group))
        print(f"step times: {env_id} ({track} track, {sim}), {len(specs)} policies", file=sys.stderr)
        the_track = get_track(track)
        times = {}
        for spec in specs:
            # The ceiling's teacher reads its own env's truth: it plays episode by episode (ceiling.score_ceiling).
            (record,) = evaluate(EvaluationConfig([env_id], [spec], sims=(sim,), suites=("test",), suite_size=size,
                                                  seed=the_track.test_seed, env_kwargs=dict(the_track.env_kwargs),
                                                  out=None, plots=False, progress=False,
                                                  batch=spec != the_track.ceiling, workers=1))  # fmt: skip
            times[spec] = step_times(record)
        for row, spec in group:
            row.update(times[spec])
    data["step_time"] = {"references": size, "batch_size": 1, "torch_threads": torch_threads(),
                         "versions": versions()}  # fmt: skip
    return kept
