"""The agent cards' pages: ``results/agents/<slug>.md`` per agent, ``results/agents.md`` their index.

``docs/_scripts/gen_pages.py`` calls ``write_cards`` at every build, from what ``agent_cards.collect`` reads; the
results pages link their tables' agents to the cards through ``table_link``, the interactive board through
``card_href``. A card's sections: what it is (spec, budget, wall time, seeds, the checkpoint chosen and why, the
model file and its sha256), its scores on the board, its runs, its training curve, its per-episode errors, the
commands that train and score it, and what of it is not stored.
"""

from __future__ import annotations

import csv
import pathlib
import re
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the sibling modules, however this one loads
import agent_cards as ac  # noqa: E402
import card_plots  # noqa: E402
import results_pages as rp  # noqa: E402

SIMS = ("kinematic", "pybullet", "mujoco")
BASELINES = "../../../baselines/"  # from docs/results/agents/ to the repository's baselines/
WRAP = 86  # a command's lines: what a code block of the column shows at 1400 px
# A card is in no table of contents (the sidebar would list every agent): the index and the board link to it.
ORPHAN = ["---", "orphan: true", "---", ""]
TRACKS = {"ideal": "ideal track (the simulated arm is the controllers' model)",
          "realistic": 'realistic track (`realism="typical"`: calibration error, delay, lag, noise)'}


# ------------------------------------------------------------------------------------------------ cells


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e3:.3g}"


def _interval(value: float | None, ci, show=_mm) -> str:
    """A value with its 95 % interval in small type under it, as the results pages' cells."""
    if value is None:
        return "-"
    cell = f'<span class="nowrap">{show(value)}</span>'
    if ci and ci[0] is not None:
        cell += (f' <span class="ci">[<span class="nowrap">{show(ci[0])}</span>, <span class="nowrap">'
                 f"{show(ci[1])}</span>]</span>")
    return cell


def _percent(value: float) -> str:
    return f"{value:.0%}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    cells = [[rp.breakable(str(c).replace("|", "\\|")) for c in row] for row in [header, *rows]]
    return (["| " + " | ".join(cells[0]) + " |", "|" + "---|" * len(header)]
            + ["| " + " | ".join(row) + " |" for row in cells[1:]] + [""])


def _code(text: str) -> str:
    return f"`{text}`"


def _sorted_rows(card: ac.Card) -> list[tuple[str, dict]]:
    """Its rows: the test suite first, the ideal track, by task and backend, a chosen row before its pooled one."""
    tasks = list(rp.TASK_NAMES)

    def order(item):
        suite, row = item
        sim = SIMS.index(row["sim"]) if row["sim"] in SIMS else len(SIMS)
        task = tasks.index(row["env_id"]) if row["env_id"] in tasks else len(tasks)
        return (suite != "test", row["track"] != "ideal", task, sim, "pooled" in str(row.get("kind", "")))
    return sorted(card.rows, key=order)


def _table_ref(suite: str, row: dict, text: str) -> str:
    """A reference to the row's table on its results page (the label ``render_page`` puts over it)."""
    anchor = rp.board_anchor(suite, row["track"], row["sim"], row["env_id"])
    return "{ref}`" + text.replace("<", "(").replace(">", ")").replace("`", "") + f" <{anchor}>`"


def scores(card: ac.Card, with_task: bool = False) -> list[str]:
    """The card's rows on the board: median, mean, success with their intervals, the step time.

    ``with_task`` (a controller's or a submission's card, whose rows are one spec's on every task and track): a
    row is named by its task and table, not by its label (the spec).
    """
    header = (["Task", "Suite, backend, track (its table)"] if with_task else ["Suite, backend", "Row (its table)"])
    header += ["Median RMS [mm]", "Mean RMS [mm]", "Success", "Step p50 [us]"]
    rows, wins = [], []
    for suite, row in _sorted_rows(card):
        stats = ac.row_stats(suite, row)
        success = stats.get("success") or {}
        step = row.get("p50_step_time_s")
        where = f"{suite}, {row['sim']}"
        named = ([rp.TASK_NAMES.get(row["env_id"], row["env_id"]), _table_ref(suite, row, f"{where}, {row['track']}")]
                 if with_task else [where, _table_ref(suite, row, str(row["policy"]))])
        rows.append(named + [
            _interval(stats.get("median"), stats.get("median_ci")), _interval(stats.get("mean"), stats.get("mean_ci")),
            _interval(success.get("value"), success.get("ci"), _percent) if success else "-",
            "-" if step is None else f"{step * 1e6:.0f}"])
        won = row.get("wins")
        if won:
            wins.append(f"on the {suite} suite, {row['sim']} backend: {won['all']} of {won['n']} references "
                        f"({won['hard']} of the {won['n_hard']} hard ones)")
    out = _table(header, rows)
    if wins:
        out += ["Reference by reference, a lower RMS position error than every controller of its table: "
                + "; ".join(wins) + ".", ""]
    return out


# ------------------------------------------------------------------------------------------------ a learner's card


def describe(card: ac.Card, record: dict) -> str:
    """What the agent is, in a sentence, from its kind and its model file."""
    _, track, env_id, kind = card.key
    algo = kind.split(" ", 1)[0]
    residual = record.get("ur3_gym_residual")
    if " residual on " in kind:
        base = residual["base"] if residual else kind.split(" on ", 1)[1].split(" ")[0]
        scale = f"{residual['scale']:g}" if residual else kind.rsplit(" x", 1)[-1].split(",")[0]
        text = (f"A residual RL agent ({algo.upper()}) on the controller `{base}`: the env receives the base's "
                f"command plus {scale} x the agent's action")
        if residual and residual.get("gate") is not None:
            text += (f", the correction gated to act only where the Jacobian's smallest singular value is under "
                     f"{residual['gate']:g}")
    elif " pure" in kind:
        text = f"An RL agent ({algo.upper()}) whose action is the joint speed command itself"
    else:
        imitation = record.get("ur3_gym_imitation", {})
        expert = kind.split(" of ", 1)[1].split(", ")[0] if " of " in kind else "its expert"
        text = f"An imitation student ({'DAgger' if algo == 'dagger' else algo.upper()}) of the expert `{expert}`"
        if imitation.get("frame_stack", 1) > 1 or imitation.get("command_history"):
            text += (f", reading its last {imitation.get('frame_stack', 1)} observations and "
                     f"{imitation.get('command_history', 0)} executed commands")
    return text + f", on `{env_id}`."


def _why(run: dict, runs: list[dict], residual: bool) -> str:
    selection = run.get("selection", "median")
    suite = run.get("validation_suite") or "validation"
    scores = {ac.selection_score(r) for r in runs}
    seeds = (f"its {len(runs)} seeds tie: the first" if len(runs) > 1 and len(scores) == 1 else
             f"the lowest of its {len(runs)} seeds" if len(runs) > 1 else "the board stores this seed's run only")
    last = " (the last evaluation)" if run["selected_at_timesteps"] == run["timesteps"] else ""
    text = (f"seed {run['seed']}, by its validation {selection} on the `{suite}` suite, "
            f"{ac.selection_score(run) * 1e3:.3g} mm ({seeds}), at step {run['selected_at_timesteps']:,} of "
            f"{run['timesteps']:,}{last}")
    if selection != "median":
        text += f"; its validation median there: {run['validation_median_rms_position_error_m'] * 1e3:.3g} mm"
    if run["selected_at_timesteps"] == 0:
        text += (": the untrained model, " + ("which is its base controller alone: " if residual else "")
                 + "learning never beat it on validation")
    return text


def _budget(run: dict, record: dict, recipe: ac.Recipe | None) -> str:
    if run["algo"] in ac.RL_ALGOS:
        asked = record.get("_total_timesteps")
        text = f"{run['timesteps']:,} steps"
        if asked and asked != run["timesteps"]:
            text += f" ({asked:,} asked with `--timesteps`, the model file's record; whole rollouts run past it)"
        return text
    flags = dict(recipe.flags) if recipe else {}
    text = f"{run['timesteps']:,} expert labels"
    if "--rounds" in flags:
        rounds = int(flags["--rounds"])
        text += (f": {rounds} rounds of {run['timesteps'] // rounds:,}, {int(flags['--fit-steps']):,} gradient steps "
                 f"a round (the run script's, `{ac.script_command(run)}`: not stored with the run)")
    return text


def _recorded(record: dict) -> str:
    parts = []
    if "seed" in record:
        parts.append(f"seed {record['seed']}")
    if "num_timesteps" in record:
        parts.append(f"{record['num_timesteps']:,} steps")
    residual = record.get("ur3_gym_residual")
    if residual:
        parts.append(f"residual on `{residual['base']}` x{residual['scale']:g}"
                     + (f", gate {residual['gate']:g}" if residual.get("gate") is not None else ""))
    imitation = record.get("ur3_gym_imitation")
    if imitation:
        parts.append(f"{imitation.get('algo')} of `{imitation.get('expert')}`, {imitation.get('frame_stack', 1)} "
                     f"frame(s), {imitation.get('command_history', 0)} command(s)")
    trained = record.get("ur3_gym_trained_on")
    if trained:
        parts.append("trained on " + ", ".join(f"{k} {v}" for k, v in trained.items()))
    return "; ".join(parts) or "-"


def facts(card: ac.Card, run: dict | None, model: pathlib.Path | None, record: dict) -> list[str]:
    """The card's first table: kind, task, track, spec, seeds, budget, wall time, the choice, the model file."""
    _, track, env_id, kind = card.key
    rows = [["Agent kind", _code(kind)],
            ["Task", f"[{env_id}](../../environments/{env_id}.md)"], ["Track", TRACKS.get(track, track)]]
    if model is not None:
        algo = run["algo"] if run else kind.split(" ", 1)[0]
        spec = f"{algo}:{model.relative_to(ac.ROOT).as_posix()}"
        scored = sorted({str(row["spec"]) for _, row in card.rows if row.get("spec") and row["spec"] != spec})
        rows.append(["Policy spec", _code(spec) + ("".join(
            f"; the board scored it as {_code(other)}, its run's best model, of which this file is the copy"
            for other in scored))])
    if card.runs:
        seeds = sorted(r["seed"] for r in card.runs)
        walls = sorted(r["wall_time_s"] / 60 for r in card.runs)
        rows.append(["Seeds", ", ".join(map(str, seeds)) + f" ({len(seeds)} run{'s' if len(seeds) > 1 else ''})"])
    if run:
        rows.append(["Budget", _budget(run, record, ac.recipe_of(run))])
        wall = f"{run['wall_time_s'] / 60:.1f} min (chosen seed)"
        if len(card.runs) > 1:
            wall += f"; {walls[0]:.1f} to {walls[-1]:.1f} min a seed, {sum(walls):.1f} min in all"
        rows.append(["Wall time", wall])
        rows.append(["Chosen checkpoint", _why(run, card.runs, " residual on " in kind)])
    if model is not None:
        rows.append(["Model file", f"{_code(model.relative_to(ac.ROOT).as_posix())} ({model.stat().st_size:,} bytes)"])
        rows.append(["Model file's sha256", _code(ac.sha256(model))])
        check = ""
        if run and record.get("seed") == run["seed"] and record.get("num_timesteps") == run["selected_at_timesteps"]:
            check = ": the chosen checkpoint"
        rows.append(["The model file records", _recorded(record) + check])
    else:
        rows.append(["Model file", "not stored in the repository"])
    return _table(["", ""], rows)


def runs_table(card: ac.Card, run: dict | None) -> list[str]:
    """Every stored run of the card's kind: seed, steps, wall time, validation score, the step chosen."""
    rows = []
    for r in sorted(card.runs, key=lambda r: r["seed"]):
        mark = "**" if run is not None and r["run"] == run["run"] else ""
        selection = r.get("selection", "median")
        score = f"{ac.selection_score(r) * 1e3:.3g}" + ("" if selection == "median" else f" ({selection})")
        to_1mm = r.get("wall_s_to_1mm")
        rows.append([f"{mark}{r['run']}{mark}", str(r["seed"]), f"{r['timesteps']:,}", f"{r['wall_time_s'] / 60:.1f}",
                     score, f"{r['selected_at_timesteps']:,}", "-" if to_1mm is None else f"{to_1mm / 60:.1f}"])
    if not rows:
        return ["No run of this agent is stored with the board.", ""]
    return _table(["Run (bold: chosen)", "Seed", "Steps (labels)", "Wall [min]", "Validation score [mm]",
                   "Chosen at step", "To 1 mm [min]"], rows)


def curve(card: ac.Card, board: ac.Board, run: dict | None, files: dict) -> list[str]:
    """The runs' validation curves where stored (a figure), else what is missing."""
    curves, chosen = {}, {}
    for r in sorted(card.runs, key=lambda r: r["seed"]):
        path = ac.curve_file(board.board, r)
        if path.is_file():
            with path.open() as file:
                points = [(int(float(p["timesteps"])), float(p["rms_position_error_m"])) for p in csv.DictReader(file)]
            curves[f"seed {r['seed']}"] = points
            if run is not None and r["run"] == run["run"]:
                chosen[f"seed {r['seed']}"] = r["selected_at_timesteps"]
    if not curves:
        names = ", ".join(f"`runs/.../{r['run']}/eval/curve.csv`" for r in card.runs[:1])
        return ["Not stored: each run's validation curve (" + (names or "`eval/curve.csv`") + " and its seeds') is "
                "in its run folder, which the repository does not hold; the board keeps each run's chosen point "
                "(the table above).", ""]
    files[f"{card.slug}-curve.svg"] = card_plots.curve_svg(curves, chosen, f"{card.title}: validation curve")
    return _figure(f"{card.slug}-curve.svg", "Validation median RMS position error against training steps, a line "
                   "per seed; ringed: the chosen checkpoint")


def _figure(target: str, caption: str, width: int = card_plots.WIDTH) -> list[str]:
    """A figure of a file beside the card (its SVGs), at most the column's width, linked to the full image."""
    return ["```{figure} " + target, f":alt: {caption}", f":width: {width}px", ":class: results-plot", "",
            caption + ".", "```", ""]


# ------------------------------------------------------------------------------------------------ episodes


def _spec_slugs(spec: str) -> list[str]:
    """The file-name labels that the evaluation gives a spec's plots (``ur3_gym.evaluation.reports.unique_slugs``).

    A model's is ``ALGO_STEM``, or ``ALGO_FOLDER_STEM`` where two specs of one evaluation share a stem; a
    controller's its spec, made safe.
    """
    algo, _, path = spec.partition(":")
    if not path.endswith(".zip"):
        return [re.sub(r"[^A-Za-z0-9._-]+", "_", spec)]
    model = pathlib.PurePosixPath(path)
    return [re.sub(r"[^A-Za-z0-9._-]+", "_", f"{algo}_{model.stem}"),
            re.sub(r"[^A-Za-z0-9._-]+", "_", f"{algo}_{model.parent.name}_{model.stem}")]


def stored_plots(board: ac.Board, track: str, suite: str, sim: str, env_id: str, spec: str) -> list[pathlib.Path]:
    """The plots of the spec's first episode that its evaluation stored (the task's folder or an entry's)."""
    if suite != "test":
        return []
    folder = board.board / ("" if track == "ideal" else track) / sim / env_id
    names = [f"{env_id}_{sim}_{suite}_{slug}.png" for slug in _spec_slugs(spec)]
    return [p for where in [folder / "plots", *sorted(folder.glob(f"{ac.ENTRIES}/*/plots"))]
            for p in (where / name for name in names) if p.is_file()][:1]


def episodes(card: ac.Card, board: ac.Board, run: dict | None, files: dict) -> list[str]:
    """Its per-episode errors: a figure drawn from the stored episodes, and the evaluation's own plots.

    A learner's are on its track and task; a submission's on every track and task it was scored on.
    """
    places = list(dict.fromkeys((row["track"], row["env_id"]) for _, row in _sorted_rows(card)))
    seeds = {r["run"]: r["seed"] for r in card.runs}
    specs = {str(row.get("spec")) for _, row in card.rows if row.get("spec")}
    chosen_seed = run["seed"] if run else None
    bands, plots, best = [], [], []
    for (track, env_id), suite, sim in ((p, u, b) for p in places for u in ac.BOARD_SUITES for b in SIMS):
        for (t, s, b, e, policy), values in sorted(board.episodes.items()):
            folder = pathlib.PurePosixPath(policy.partition(":")[2]).parent.name
            if (t, s, b, e) != (track, suite, sim, env_id) or not (policy in specs or folder in seeds):
                continue
            seed = seeds.get(folder, chosen_seed)
            median = card_plots.quantile([v for v, _ in values], 0.5)
            reference = board.best.get((suite, track, sim, env_id))
            if len(places) > 1:  # a submission's: its track and task name the band, the suite and backend if not main
                where = f"{track}, {rp.TASK_NAMES.get(env_id, env_id)}"
                label = where + ("" if (suite, sim) == ("test", ac.MAIN_SIM) else f", {suite}, {sim}")
                where += ", "
            else:
                where = ""
                label = f"{suite.removesuffix('-test')}, {sim}" + ("" if seed is None else f", seed {seed}")
            chosen = " (chosen)" if seed is not None and seed == chosen_seed and len(card.runs) > 1 else ""
            bands.append(card_plots.Band(label + chosen, values, reference[0] if reference else None,
                                         f"n = {len(values)}, median {_mm(median)} mm"))
            if reference and (track, env_id, suite, sim) not in {w for w, _ in best}:
                best.append(((track, env_id, suite, sim), f"{where}{suite}, {sim}: `{reference[1]}` "
                             f"({_mm(reference[0])} mm)"))
            # The chosen model's plot first: the figure, the other seeds' the links after it.
            plots += [(seed != chosen_seed, label, p) for p in stored_plots(board, track, suite, sim, env_id,
                                                                            policy)]
    if not bands:
        return ["Not stored: no stored evaluation holds this agent's episodes.", ""]
    files[f"{card.slug}-episodes.svg"] = card_plots.episodes_svg(bands, f"{card.title}: per-episode errors")
    out = _figure(f"{card.slug}-episodes.svg", "Per-episode RMS position error of every stored evaluation of this "
                  "agent (from its episodes.csv): a dot an episode (red: a hard reference), the quartiles' box and the "
                  "median's tick; dashed: the best controller's median on the same table (" +
                  "; ".join(text for _, text in best) + ")")
    plots = [(label, p) for _, label, p in sorted(plots, key=lambda item: item[0])]
    if plots:
        label, first = plots[0]
        out += rp.figure(first.relative_to(ac.ROOT / "baselines").as_posix(),
                         f"Its first test reference's episode ({label}), as the evaluation plotted it", BASELINES)
        out += [""]
        if len(plots) > 1:
            out += ["The same for " + ", ".join(f"[{label}]({BASELINES}{p.relative_to(ac.ROOT / 'baselines')})"
                                              for label, p in plots[1:]) + ".", ""]
    if card.key[0] != "learner":
        return out
    # An agent added with --add was evaluated alone, all its seeds: its entry's folder holds their distribution.
    _, track, env_id, _ = card.key
    entry = (board.board / ("" if track == "ideal" else track) / ac.MAIN_SIM / env_id / ac.ENTRIES
             / ac.shipped_file(board.models, *card.key[1:]).stem)
    picture = entry / "plots" / f"{env_id}_{ac.MAIN_SIM}_test_distribution.png"
    if picture.is_file():
        out += rp.figure(picture.relative_to(ac.ROOT / "baselines").as_posix(),
                         "Its seeds' per-episode errors on the test suite, as the evaluation plotted them", BASELINES)
        out += [""]
    return out


# ------------------------------------------------------------------------------------------------ commands


def _bash(command: str) -> list[str]:
    # custom.css wraps a card's commands inside the column (a model's path is longer than the column is wide).
    return ["```{code-block} bash", ":class: card-command", "", command, "```", ""]


def _score_command(spec: str, name: str, tracks: list[str], env_ids: list[str]) -> str:
    words = ["python", ac.BOARD_SCRIPT, "--submit", spec, "--name", name, "--track", *tracks]
    return ac.shell(words + (["--env", *env_ids] if env_ids else []), WRAP)


def reproduce(card: ac.Card, run: dict | None, model: pathlib.Path | None, record: dict) -> list[str]:
    """The commands that train the chosen run again and score its model with the board's protocol."""
    _, track, env_id, kind = card.key
    out = []
    if run:
        out += [f"Its chosen run, `{run['run']}` (another seed: its `--seed`)"
                + (", as its record keeps it:" if run.get("command") else ":"), ""]
        out += _bash(ac.shell(ac.recorded_command(run) or ac.train_command(card, run, record), WRAP))
        script = ac.script_command(run)
        if script:
            out += [f"Every seed of the kind as the board's runs were trained (the run script, which skips a finished "
                    f"run): `{script}`.", ""]
    if model is not None:
        spec = f"{run['algo'] if run else kind.split(' ', 1)[0]}:{model.relative_to(ac.ROOT).as_posix()}"
        if any(suite == "test" for suite, _ in card.rows):
            out += [f"Its test-suite row scored again from the shipped model, with the board's protocol ({track} "
                    f"track, {ac.MAIN_SIM} backend; into `submissions/`, the stored board untouched):", ""]
            out += _bash(_score_command(spec, card.slug, [track], [env_id]))
        if any(suite == "near-singular-test" for suite, _ in card.rows):
            out += [f"Its near-singular row: `python {ac.BOARD_SCRIPT} --near-singular` scores every controller and "
                    "shipped model on that suite again (into the stored board's entries).", ""]
    return out


def not_stored(card: ac.Card, board: ac.Board, run: dict | None) -> list[str]:
    """What a reader would want of the card that no stored file holds."""
    out = []
    if not any(ac.curve_file(board.board, r).is_file() for r in card.runs):
        out.append("the runs' validation curves (each run folder's `eval/curve.csv`);")
    recipe = ac.recipe_of(run) if run and not run.get("command") else None
    if recipe:
        given = [f"`{flag} {value}`" for flag, value in recipe.flags] + [f"`{kw}`" for kw in recipe.env_kwargs]
        out.append(f"the settings {', '.join(given)} of the command above: the run's `config.yaml` is not kept, so "
                   f"they are the run script's (`{ac.script_command(run)}`);")
    if len(card.runs) == 1:
        out.append("the other seeds' runs: the board keeps the chosen seed's record only;")
    pooled = any("pooled" in str(row.get("kind", "")) for _, row in card.rows)
    seeds_stored = any(pathlib.PurePosixPath(policy.partition(":")[2]).parent.name in {r["run"] for r in card.runs}
                       for (_, _, _, _, policy) in board.episodes)
    if pooled and not seeds_stored:
        out.append("the other seeds' test episodes (the pooled rows' per-seed errors): only the chosen model's are "
                   "in `episodes.csv`;")
    if not out:
        return []
    out[-1] = out[-1].rstrip(";") + "."
    return ["## Not stored", "", "Not in the repository, so not on this card:", "", *(f"* {line}" for line in out), ""]


# ------------------------------------------------------------------------------------------------ the pages


def learner_page(card: ac.Card, board: ac.Board, files: dict) -> str:
    """A learner's card: what it is, its scores, runs, curve, episodes, commands and what is not stored."""
    run = ac.chosen_run(card)
    model = ac.model_file(card, run, board.models)
    record = ac.model_record(model) if model is not None else {}
    # Zero-width spaces after the spec's commas and colons: the title wraps there, not inside a word.
    out = [*ORPHAN, "# " + re.sub(r"([,:])(?=\S)", "\\1\u200b", card.title), "", describe(card, record) + " From "
           "`baselines/results/leaderboard/leaderboard.json`, the stored evaluations and the model file, read "
           "at the site's build.", ""]
    out += facts(card, run, model, record)
    out += ["## Scores", "", "Its rows on the board (95 % bootstrap intervals in small type); each links to its "
            "table.", ""] + scores(card)
    out += ["## Runs", ""] + runs_table(card, run)
    out += ["## Training curve", ""] + curve(card, board, run, files)
    out += ["## Per-episode errors", ""] + episodes(card, board, run, files)
    out += ["## Reproduce", ""] + reproduce(card, run, model, record)
    out += not_stored(card, board, run)
    return "\n".join(out).rstrip() + "\n"


def controller_page(card: ac.Card) -> str:
    """A controller's short card: its spec, its section of the controllers page, its rows on the board."""
    spec = card.key[1]
    family = spec.split(":", 1)[0]
    tracks = sorted({row["track"] for _, row in card.rows})
    out = [*ORPHAN, f"# {card.title}", "", f"`{spec}`: a built-in controller, the same spec on every task and track. "
           f"Its law, its arguments and its compute per step: [Controllers](../../controllers.md#{family}).", "",
           "## Scores", "", "Its rows on the board (95 % bootstrap intervals in small type); each links to its table.",
           ""] + scores(card, with_task=True)
    out += ["## Reproduce", "", "Its test-suite rows scored again with the board's protocol (kinematic backend):", ""]
    out += _bash(_score_command(spec, card.slug, tracks, []))
    return "\n".join(out).rstrip() + "\n"


def submission_page(card: ac.Card, board: ac.Board, files: dict) -> str:
    """A submission's card: its spec and file's sha256, its rows, its per-episode errors, its commands."""
    spec = str(next((row.get("spec") for _, row in card.rows if row.get("spec")), ""))
    tracks = [t for t in ("ideal", "realistic") if any(row["track"] == t for _, row in card.rows)]
    # Its folder, from its entry's submission.json (leaderboard.py --add-submission).
    folder = next((pathlib.PurePosixPath(row["submission"]).parent for _, row in card.rows
                   if row.get("submission")), None)  # fmt: skip
    model = card.spec_path()
    out = [*ORPHAN, f"# {card.title}", "", f"`{spec}`, scored by `python {ac.BOARD_SCRIPT} --submit` with the "
           "board's protocol ([Your own agent](../../guides/own_agent.md), \"Submitting to the leaderboard\")"
           + (f"; stored in `{folder}/`." if folder else "."), ""]
    if model is not None:
        out += _table(["", ""], [["Policy spec", _code(spec)],
                                 ["File", f"{_code(model.relative_to(ac.ROOT).as_posix())} "
                                          f"({model.stat().st_size:,} bytes)"],
                                 ["File's sha256", _code(ac.sha256(model))]])
    out += ["## Scores", "", "Its rows, each against the table of its track, task and backend (95 % bootstrap "
            "intervals in small type).", ""] + scores(card, with_task=True)
    out += ["## Per-episode errors", ""] + episodes(card, board, None, files)
    words = ["python", ac.BOARD_SCRIPT, "--submit", spec, "--name", card.key[1], "--track", *tracks]
    if folder:
        words += ["--out", str(folder)]
    out += ["## Reproduce", "", "Scored with:", ""] + _bash(ac.shell(words, WRAP))
    if folder:
        out += ["Whether its stored rows reproduce (re-scored into `checks/`, the stored submission untouched):", ""]
        out += _bash(ac.shell(["python", ac.BOARD_SCRIPT, "--check", f"{folder}/submission.json"], WRAP))
    return "\n".join(out).rstrip() + "\n"


def index_page(cards: list[ac.Card]) -> str:
    """``results/agents.md``: every card, the learners with their chosen seed and test median."""
    out = ["# Agent cards", "", "A page per agent of the [interactive leaderboard](leaderboard.md): its spec or run, "
           "budget, wall time, seeds, the checkpoint chosen and why, its scores, per-episode errors, the commands "
           "that reproduce it and its model file's sha256, each read from the stored files at the site's build. "
           "The board's rows and the results pages' tables link to them.", ""]
    tasks = list(rp.TASK_NAMES)
    learners = sorted((c for c in cards if c.key[0] == "learner"), key=lambda c: (
        c.key[1] != "ideal", tasks.index(c.key[2]) if c.key[2] in tasks else len(tasks)))  # stable: board order
    rows = []
    for card in learners:
        run = ac.chosen_run(card)
        medians = []
        for suite in ac.BOARD_SUITES:  # its chosen model's row on each suite's kinematic table
            row = next((r for s, r in _sorted_rows(card) if s == suite and r["sim"] == ac.MAIN_SIM
                        and "pooled" not in str(r.get("kind", ""))), None)
            medians.append(_mm(ac.row_stats(suite, row).get("median")) if row else "-")
        rows.append([f"[{card.title}]({ac.FOLDER}/{card.slug}.md)", str(len(card.runs)),
                     f"seed {run['seed']}" if run else "-", *medians])
    if rows:
        out += ["## Learners", "", "Each (track, task, agent kind): one shipped model, the seed chosen on validation. "
                "Medians: RMS position error over the suite's references, kinematic backend.", ""]
        out += _table(["Agent", "Runs stored", "Chosen", "Test median [mm]", "Near-singular median [mm]"], rows)
    controllers = [f"[{c.key[1]}]({ac.FOLDER}/{c.slug}.md)" for c in cards if c.key[0] == "controller"]
    if controllers:
        out += ["## Controllers", "", ", ".join(controllers) + ".", ""]
    submissions = [f"[{c.key[1]}]({ac.FOLDER}/{c.slug}.md)" for c in cards if c.key[0] == "submission"]
    out += ["## Submissions", "", (", ".join(submissions) + ".") if submissions else
            "No submission is on the stored board yet.", ""]
    return "\n".join(out)


# ------------------------------------------------------------------------------------------------ links


def card_href(suite: str, row: dict) -> str:
    """A stored row's card, relative to ``results/`` (the board's page)."""
    return f"{ac.FOLDER}/{ac.card_slug(ac.card_key(suite, row))}.html"


def table_link(stored: ac.Board):
    """``render_page``'s link: for a section of the board's tables, the card of each row that names an agent.

    The labels are the stored rows' (``policy``) by task and track; "The runs" table's first cell is a run's name,
    whose task and track are its own columns.
    """
    labels: dict[tuple, dict[str, str]] = {}
    for card in stored.cards.values():
        for _, row in card.rows:
            labels.setdefault((row["env_id"], row["track"]), {})[str(row["policy"])] = f"{ac.FOLDER}/{card.slug}.html"
    runs: dict[tuple, str] = {}
    for card in stored.cards.values():
        for run in card.runs:
            runs[(run["env_id"], run["track"], run["run"])] = f"{ac.FOLDER}/{card.slug}.html"

    def link(page: str, parent: str, heading: str):
        if heading.startswith("The runs"):
            def run_link(header, row):
                at = {name: i for i, name in enumerate(header)}
                if not {"task", "track"} <= set(at):
                    return None
                return _md(runs.get((row[at["task"]], row[at["track"]], row[0])))
            return run_link
        env = re.search(r"UR3\w+-v\d+", heading) or re.search(r"UR3\w+-v\d+", parent)
        if env is None or page not in ("ideal", "realistic", "near_singular", "engines") or (
                page == "engines" and not parent.startswith("Across engines")):
            return None
        track = "realistic" if "realistic track" in heading or page == "realistic" else "ideal"
        known = labels.get((env.group(0), track), {})
        return lambda header, row: _md(known.get(row[0].replace("`", "")))

    return link


def _md(href: str | None) -> str | None:
    """A card's address as a results page's link target: its source from the site's root (Sphinx checks it exists)."""
    return None if href is None else "/results/" + href.removesuffix(".html") + ".md"


def write_cards(docs: pathlib.Path, write, stored: ac.Board | None = None) -> list[pathlib.Path]:
    """Write every card, its figures and the index under ``docs/results/``; the pages. Stale cards are removed.

    Args:
        docs: The documentation's source folder.
        write: ``write(path, text)``, which writes only what changed.
        stored: What the cards are made from (default ``agent_cards.collect()``: the project's board and models).
    """
    stored = stored or ac.collect()
    folder = docs / "results" / ac.FOLDER
    written: dict[pathlib.Path, str] = {}
    for card in stored.cards.values():
        files: dict[str, str] = {}
        if card.key[0] == "learner":
            text = learner_page(card, stored, files)
        elif card.key[0] == "controller":
            text = controller_page(card)
        else:
            text = submission_page(card, stored, files)
        written[folder / f"{card.slug}.md"] = text
        written.update({folder / name: content for name, content in files.items()})
    written[docs / "results" / f"{ac.FOLDER}.md"] = index_page(list(stored.cards.values()))
    for path, text in written.items():
        write(path, text)
    # A card of an agent no longer on the board would stay a page of the site, linked from nowhere.
    for stale in folder.glob("*") if folder.is_dir() else []:
        if stale not in written:
            stale.unlink()
    return [p for p in written if p.suffix == ".md"]
