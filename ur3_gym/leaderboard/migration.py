"""The one-time conversion of a board of rows (and ``near_singular.json``) into a board of entries.

Before the entries, ``leaderboard.json`` kept the test suite's ``rows``, the near-singular suite's results were
flat rows of their own file (``near_singular.json``: median, mean, success) and the near-singular agents' runs an
index beside their models (``models/near_singular/agents.json``). ``migrate`` converts such a board without
scoring anything: the test suite's statistics are copied; the near-singular entries' full statistics are built
from the episodes their evaluations stored (``near_singular/<track>/<task>/episodes.csv``), with the builder of
every entry (``rows.table_row``), so that their median, mean and success are the stored ones; each entry gets its
source, its runs, its model file (with its sha256) and the versions its evaluation recorded. The two side files are
removed; the run records gain what the agents' cards need where their folders are at hand
(``shipping.keep_run_files``). Run once: ``python -c "from ur3_gym.leaderboard.migration import migrate; ..."``.
"""

from __future__ import annotations

import json
import pathlib

from ur3_gym.leaderboard.board import NEAR_FOLDER, BoardPaths, table_folder, write_board
from ur3_gym.leaderboard.entries import ENTRIES_KEY, NEAR_SUITE, TEST_SUITE, make_entry, model_info
from ur3_gym.leaderboard.rows import read_episodes, reference_metrics, reference_tags, step_times, table_row, wins
from ur3_gym.leaderboard.shipping import keep_run_files, model_name, models_folder
from ur3_gym.leaderboard.tracks import MAIN_SIM, track_name
from ur3_gym.names import portable_path
from ur3_gym.records import RunFolder

__all__ = ["NEAR_FILE", "NEAR_INDEX", "migrate"]

NEAR_FILE = "near_singular.json"  # the near-singular suite's results before the entries
NEAR_INDEX = "agents.json"  # the near-singular agents' runs before the entries (models/near_singular/)


def _summary(folder: pathlib.Path) -> dict:
    path = folder / "summary.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _versions(folder: pathlib.Path) -> dict | None:
    """The library versions an evaluation recorded (its ``summary.json``), or None."""
    return _summary(folder).get("suite", {}).get("versions")


def _source(row: dict) -> tuple[str, str]:
    """A stored row's source and agent: a controller's spec, a submission's name, a learner's kind."""
    if row["kind"] in ("classical", "ceiling"):
        return "controller", row.get("spec", row["policy"])
    if row["kind"] == "submitted":
        return "submission", str(row["policy"])
    return "run", row["agent"]


def _test_entry(row: dict, runs: list[dict], paths: BoardPaths) -> dict:
    """A stored test-suite row as an entry: its statistics as stored, its runs, model and versions added."""
    source, agent = _source(row)
    track = track_name(row)
    row = {**row, "track": track}
    folder = table_folder(paths.out, track, row["sim"], row["env_id"])
    extra: dict = {}
    if source == "run":
        mine = sorted((r for r in runs if (track_name(r), r["env_id"], r["kind"]) == (track, row["env_id"], agent)
                       and r["seed"] in row["seeds"]), key=lambda r: r["seed"])  # fmt: skip
        extra["runs"] = [row["run"]] if "run" in row else [r["run"] for r in mine]
        shipped = models_folder(paths.models, track) / model_name(row["env_id"], agent)
        if shipped.is_file():
            extra["model"] = model_info(shipped)
            if "spec" in row:  # the spec names the shipped file (an agent added from its run folder named the run's)
                row["spec"] = f"{row['algo']}:{extra['model']['path']}"
        added = folder / "entries" / model_name(row["env_id"], agent).removesuffix(".zip")
        folder = added if (added / "summary.json").is_file() else folder
    return make_entry(row, TEST_SUITE, source, agent, **extra, versions=_versions(folder))


def _near_entries(flat: dict, tests: list[dict], near_runs: list[dict], paths: BoardPaths) -> list[dict]:
    """The flat near-singular rows as entries: full statistics from their stored episodes, their labels kept."""
    entries = []
    cache: dict[pathlib.Path, tuple[dict, dict]] = {}
    for old in flat["rows"]:
        track, env_id, spec = old["track"], old["env_id"], old["spec"]
        folder = table_folder(paths.out, track, MAIN_SIM, env_id, NEAR_SUITE)
        if folder not in cache:
            records = {r["policy"]: r for r in _summary(folder).get("records", [])}
            cache[folder] = (read_episodes(folder), records)
        episodes, records = cache[folder]
        eps = episodes[(env_id, MAIN_SIM, spec)]
        step = step_times(records[spec]) if spec in records else None
        base = {"track": track, "env_id": env_id, "sim": MAIN_SIM}
        versions = _versions(folder)
        if old["kind"] == "classical":
            row = table_row(old["policy"], "classical", reference_metrics(eps), reference_tags(eps), step,
                            suite_size=flat.get("size"), spec=spec)  # fmt: skip
            entries.append(make_entry({**base, **row}, NEAR_SUITE, "controller", spec, versions=versions))
            continue
        run = next((r for r in near_runs if (r["track"], r["env_id"], r["kind"]) == (track, env_id, old["kind"])),
                   None)  # fmt: skip
        if run is None:  # a test-suite agent's shipped model: the run of its chosen entry
            chosen = next(e for e in tests if (e["track"], e["env_id"], e["sim"], e["agent"]) == (
                track, env_id, MAIN_SIM, old["kind"]) and "run" in e)  # fmt: skip
            run = {"run": chosen["run"], "seed": chosen["seeds"][0], "algo": chosen["algo"],
                   "expert": chosen.get("expert"), "student": chosen["kind"] == "student",
                   **{k: chosen[k] for k in ("selected_at_timesteps", "validation_median_rms_position_error_m",
                                             "wall_time_s")}}  # fmt: skip
        controllers = [episodes[(env_id, MAIN_SIM, e["spec"])] for e in entries
                       if (e["track"], e["env_id"], e["kind"]) == (track, env_id, "classical")]  # fmt: skip
        info = {"agent": old["kind"], "algo": run["algo"], "expert": run.get("expert"), "suite_size": flat.get("size")}
        if "validation_suite" in old:
            info["validation_suite"] = old["validation_suite"]
        row = table_row(old["policy"], "student" if run.get("student") else "learned", reference_metrics(eps),
                        reference_tags(eps), step, **info, seeds=[run["seed"]], run=run["run"], spec=spec,
                        selected_at_timesteps=run["selected_at_timesteps"],
                        validation_median_rms_position_error_m=run["validation_median_rms_position_error_m"],
                        wall_time_s=run["wall_time_s"], wins=wins(eps, controllers))  # fmt: skip
        file = pathlib.Path(spec.partition(":")[2])
        model = {"model": model_info(file)} if file.is_file() else {}
        entries.append(make_entry({**base, **row}, NEAR_SUITE, "run", old["kind"], runs=[run["run"]], **model,
                                  versions=versions))  # fmt: skip
    return entries


def _enrich(runs: list[dict], sweeps) -> None:
    """The run records whose folders are in ``sweeps`` get their commands and curves (``keep_run_files``)."""
    for run in runs:
        for sweep in sweeps:
            folder = RunFolder(pathlib.Path(sweep) / run["run"])
            if folder.is_run():
                run["path"] = portable_path(folder.path)
                break


def migrate(paths: BoardPaths, sweeps=()) -> dict:
    """Convert the board of ``paths`` to entries in place (``leaderboard.json``), nothing scored; the new board.

    The test suite's rows become its entries (their statistics copied), ``near_singular.json``'s rows the
    near-singular suite's (built from their episodes), ``models/near_singular/agents.json``'s records runs of
    the board marked ``shipped``; both files are removed. The run records whose folders lie in ``sweeps`` get
    their commands and curves (the curves copied under the board's folder). Every other key stays.

    Args:
        paths: The board's folder and its shipped models' folder.
        sweeps: Folders of run folders to read the runs' commands and curves from.

    Raises:
        ValueError: The board holds entries already.
    """
    data = json.loads(paths.board_file.read_text())
    if ENTRIES_KEY in data:
        raise ValueError(f"{paths.board_file} holds entries already: nothing to migrate")
    runs = data.get("runs", [])
    index = paths.models / NEAR_FOLDER / NEAR_INDEX
    near_runs = json.loads(index.read_text()) if index.is_file() else []
    for run in near_runs:  # the shipped seed's record (its "model" the file, as shipping.ship_runs names it)
        run["shipped"] = True
    tests = [_test_entry(row, runs, paths) for row in data["rows"]]
    near_file = paths.out / NEAR_FILE
    near = _near_entries(json.loads(near_file.read_text()), tests, near_runs, paths) if near_file.is_file() else []
    runs = runs + near_runs
    _enrich(runs, sweeps)
    keep_run_files(runs, paths.out)
    for run in runs:
        run.pop("path", None)
    out = {}
    for key, value in data.items():  # the entries where the rows were
        if key == "rows":
            out[ENTRIES_KEY] = tests + near
        else:
            out[key] = runs if key == "runs" else value
    for stale in (near_file, index):
        if stale.is_file():
            stale.unlink()
    write_board(paths.out, out)
    return out
