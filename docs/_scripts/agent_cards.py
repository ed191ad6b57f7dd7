"""What the agent cards of the site are made from: the agents of the stored board, their runs, models and episodes.

A card is a page per agent of the interactive board (``card_pages.py`` writes them at every build); the board
(``board_pages.py``) and the results pages' tables (``results_pages.py``) link each row that names an agent to its
card. A learner's card (an RL or residual agent, an imitation student, an agent chosen near singularities: one per
track, task and agent kind, which is one shipped model) shows, each from where it is stored:

* its entries on the board with their 95 % intervals: ``leaderboard.json``'s ``entries`` of both suites;
* its runs (seeds, budget, wall time, validation score, the step chosen): ``leaderboard.json``'s ``runs``, those
  of the agents chosen on the near-singular validation suite included;
* the model file's size and sha256, computed here, and what the file records (seed, steps, residual base,
  memory): the zip's ``data``;
* its per-episode errors, drawn here (``card_plots``) from every stored ``episodes.csv`` that holds its model,
  and the plots of its first test episode (and of its seeds, for an agent added by ``--add``) stored beside them;
* the ``train.py`` command of its chosen run: its record's own where it keeps one (``recorded_command``), else
  made from the record, the model file and the run script that trained it (``RECIPES``: what the script passes
  that no stored record holds); and the command that scores it;
* its training curve where one is stored (``curve_file``), else the words "not stored".

A controller's card is short (its spec, its section of the controllers page, its rows); a submission's (an entry of
source ``submission``, entered with ``leaderboard.py --add-submission``) gives its ``--submit`` command.
"""

from __future__ import annotations

import csv
import hashlib
import json
import pathlib
import re
import shlex
import sys
import zipfile
from dataclasses import dataclass, field

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the sibling modules, however this one loads
import results_pages as rp  # noqa: E402

ROOT = rp.ROOT
LEADERBOARD = rp.LEADERBOARD
MODELS = ROOT / "baselines" / "models"
SUBMISSIONS = ROOT / "baselines" / "submissions"  # leaderboard.py --submit --out baselines/submissions/NAME
MAIN_SIM = "kinematic"  # the backend the agents train and are added on
BOARD_FILE = "leaderboard.json"
BOARD_SUITES = ("test", "near-singular-test")  # the suites of the board's entries, in the order the cards show them
SUITE_PAGES = {"test": {"ideal": "ideal", "realistic": "realistic"}, "near-singular-test": "near_singular"}
RL_ALGOS = ("ppo", "sac", "td3")
TRAIN = "train.py"  # the scripts the cards' commands run (tests/test_site.py checks their flags)
BOARD_SCRIPT = "baselines/leaderboard.py"
FOLDER = "agents"  # docs/results/agents/<slug>.md
ENTRIES = "entries"  # a task's folder of the agents added one at a time (baselines/leaderboard.py --add)


@dataclass(frozen=True)
class Recipe:
    """The run script that trains the runs of one name, and what it passes that no stored record holds.

    Attributes:
        pattern: The run's folder name (``re.fullmatch``).
        script: The run script.
        part: Its argument that trains these runs (``{track}``: the run's track).
        flags: ``train.py`` flags and values that the script gives and the run's record does not keep.
        env_kwargs: ``--env-kwargs`` entries likewise.
    """

    pattern: str
    script: str
    part: str
    flags: tuple[tuple[str, str], ...] = ()
    env_kwargs: tuple[str, ...] = ()


_PPO = "baselines/leaderboard_runs.sh"
_STUDENTS = "baselines/imitation_runs.sh"
_CONFIG = (("--config", "baselines/leaderboard.yaml"),)
_NEAR = ("reference_distribution=near-singular",)
# The students' rounds and gradient steps a round: train.py's default, and imitation_runs.sh's SHORT and BC_SHORT.
_DEFAULT = (("--rounds", "10"), ("--fit-steps", "8000"))
_SHORT = (("--rounds", "6"), ("--fit-steps", "4000"))
_BC_SHORT = (("--rounds", "3"), ("--fit-steps", "4000"))
RECIPES = (
    Recipe(r"ppo_.+_gated_residual_s\d+", _PPO, "near-singular", _CONFIG, _NEAR),
    Recipe(r"ppo_.+_(pure|residual)_s\d+", _PPO, "{track}", _CONFIG),
    Recipe(r"dagger_mpc_.+_realistic_s\d+", _STUDENTS, "realistic-dagger-mpc", _DEFAULT),
    Recipe(r"dagger_near_singular_.+_realistic_s\d+", _STUDENTS, "realistic-dagger-near-singular", _SHORT, _NEAR),
    Recipe(r"dagger_memory_long_.+_realistic_s\d+", _STUDENTS, "realistic-dagger-memory-long", _DEFAULT),
    Recipe(r"dagger_memory_.+_realistic_s\d+", _STUDENTS, "realistic-dagger-memory", _SHORT),
    Recipe(r"dagger_.+_ideal_s\d+", _STUDENTS, "ideal-dagger", _DEFAULT),
    Recipe(r"bc_.+_ideal_s\d+", _STUDENTS, "ideal-bc", _BC_SHORT),
    Recipe(r"dagger_.+_realistic_s\d+", _STUDENTS, "realistic-dagger", _SHORT),
    Recipe(r"bc_.+_realistic_s\d+", _STUDENTS, "realistic-bc", _BC_SHORT),
)


# ------------------------------------------------------------------------------------------------ the stored board


def stored_rows(board: pathlib.Path = LEADERBOARD) -> list[tuple[str, dict]]:
    """Every entry of the stored board (``leaderboard.json``'s ``entries``) as (suite, entry), in its order.

    The submissions are the board's entries of source ``submission`` (``leaderboard.py --add-submission``): a
    ``submission.json`` not entered is on no card.
    """
    main = board / BOARD_FILE
    entries = json.loads(main.read_text()).get("entries", []) if main.exists() else []
    return [(entry["suite"], entry) for entry in entries]


def short_kind(kind: str) -> str:
    """An agent kind without its base's arguments, as ``baselines/leaderboard.py`` names the model files."""
    if " on " not in kind:
        return kind
    head, base = kind.split(" on ", 1)
    spec, _, scale = base.partition(" ")
    return f"{head} on {spec.split(':')[0]} {scale}"


def shipped_file(models: pathlib.Path, track: str, env_id: str, kind: str) -> pathlib.Path:
    """Where ``baselines/leaderboard.py`` ships a (track, task, kind)'s model (``models_folder``, ``model_name``)."""
    folder = models / "leaderboard" / ("" if track == "ideal" else track)
    return folder / (re.sub(r"[^A-Za-z0-9._-]+", "_", f"{env_id}_{short_kind(kind)}") + ".zip")


def card_key(suite: str, row: dict) -> tuple:
    """Whose card a stored row is on: ("controller", spec), ("submission", name), ("learner", track, task, kind)."""
    if row.get("kind") == "classical":
        return ("controller", row.get("spec") or str(row["policy"]))
    if row.get("kind") == "submitted":
        return ("submission", str(row.get("agent") or row["policy"]))
    return ("learner", row["track"], row["env_id"], row.get("agent") or str(row["policy"]))


def card_slug(key: tuple) -> str:
    """The file name of a card (``results/agents/<slug>.md``): lowercase words and hyphens, whole."""
    if key[0] in ("controller", "submission"):
        text = f"{key[0]} {key[1]}"
    else:
        _, track, env_id, kind = key
        text = f"{track} {rp.TASK_NAMES.get(env_id, env_id)} {short_kind(kind)}"
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


@dataclass
class Card:
    """One agent's card: its key, its file name, its stored rows as (suite, row), its runs."""

    key: tuple
    slug: str
    rows: list[tuple[str, dict]] = field(default_factory=list)
    runs: list[dict] = field(default_factory=list)

    @property
    def title(self) -> str:
        """The page's title: the agent kind, its task and track; a controller's spec; a submission's name."""
        if self.key[0] == "controller":  # the arguments apart, so that the title wraps between them
            family, _, arguments = self.key[1].partition(":")
            return f"Controller {family}" + (f": {arguments.replace(',', ', ')}" if arguments else "")
        if self.key[0] == "submission":
            return f"Submission {self.key[1]}"
        _, track, env_id, kind = self.key
        return f"{short_kind(kind)}: {rp.TASK_NAMES.get(env_id, env_id)}, {track} track"

    def spec_path(self) -> pathlib.Path | None:
        """The model file of its rows' specs, where one of them is in the repository."""
        for _, row in self.rows:
            _, _, path = str(row.get("spec", "")).partition(":")
            if path and (ROOT / path).is_file():  # a model zip, an ONNX or TorchScript file
                return ROOT / path
        return None


@dataclass
class Board:
    """What the cards are made from: the cards, every stored episode, each table's best controller."""

    cards: dict[tuple, Card]
    episodes: dict[tuple, list[tuple[float, bool]]]
    best: dict[tuple, tuple[float, str]]
    board: pathlib.Path
    models: pathlib.Path
    submissions: pathlib.Path = SUBMISSIONS


def collect(board: pathlib.Path = LEADERBOARD, models: pathlib.Path = MODELS,
            submissions: pathlib.Path = SUBMISSIONS) -> Board:
    """The cards of every stored row (in the board's order) with their runs, and what their pages draw on."""
    cards: dict[tuple, Card] = {}
    best: dict[tuple, tuple[float, str]] = {}
    for suite, row in stored_rows(board):
        key = card_key(suite, row)
        cards.setdefault(key, Card(key, card_slug(key))).rows.append((suite, row))
        median = row_stats(suite, row).get("median")
        where = (suite, row["track"], row["sim"], row["env_id"])
        if row.get("kind") == "classical" and median is not None and median < best.get(where, (float("inf"),))[0]:
            best[where] = (median, str(row["policy"]))
    slugs = [card.slug for card in cards.values()]
    if len(set(slugs)) != len(slugs):
        raise ValueError(f"two agents' cards would share a file name: {sorted(s for s in slugs if slugs.count(s) > 1)}")
    main = board / BOARD_FILE
    runs = json.loads(main.read_text()).get("runs", []) if main.exists() else []
    for run in runs:
        card = cards.get(("learner", run["track"], run["env_id"], run["kind"]))
        if card is not None and all(r["run"] != run["run"] for r in card.runs):
            card.runs.append(run)
    return Board(cards, {**episodes_of(board), **episodes_of(submissions, submitted=True)}, best, board, models,
                 submissions)


def row_stats(suite: str, row: dict) -> dict:
    """An entry's statistics over all its references: median, mean (each with its interval), success, n.

    Every suite's entries hold them alike (``all``); ``suite`` is the entry's.
    """
    stats = row.get("all") or {}
    rms = stats.get("rms_position_error_m") or {}
    return {"median": rms.get("median"), "median_ci": rms.get("median_ci"), "mean": rms.get("mean"),
            "mean_ci": rms.get("mean_ci"), "success": stats.get("success_rate"), "n": stats.get("n")}


def episodes_of(board: pathlib.Path, submitted: bool = False) -> dict[tuple, list[tuple[float, bool]]]:
    """Every stored episode: (track, suite, backend, task, policy spec) -> [(RMS position error [m], hard)].

    ``board``: the board's folder, or (``submitted``) the submissions', whose evaluations are ``NAME/TRACK/TASK``.
    """
    out: dict[tuple, list[tuple[float, bool]]] = {}
    for path in sorted(board.rglob("episodes.csv")):
        parts = path.relative_to(board).parts
        if "ceiling" in parts or (submitted and len(parts) < 2):
            continue
        if submitted:
            track = parts[1]
        else:
            track = parts[1] if parts[0] == "near_singular" else ("realistic" if parts[0] == "realistic" else "ideal")
        with path.open() as file:
            for row in csv.DictReader(file):
                key = (track, row["suite"], row["sim"], row["env_id"], row["policy"])
                out.setdefault(key, []).append((float(row["rms_position_error_m"]), row.get("hard") == "True"))
    return out


# ------------------------------------------------------------------------------------------------ runs and models


def chosen_run(card: Card) -> dict | None:
    """The run whose model the card's agent is: its chosen row's run, the shipped one, else the lowest score."""
    named = {row.get("run") for _, row in card.rows if row.get("run")}
    for run in card.runs:
        if run["run"] in named:
            return run
    shipped = [run for run in card.runs if run.get("shipped")]
    if shipped:
        return shipped[0]
    return min(card.runs, key=selection_score) if card.runs else None


def selection_score(run: dict) -> float:
    """The score a kind's seeds are chosen on (its validation median, or mean), as ``baselines/leaderboard.py``'s."""
    return run.get("validation_score", run["validation_median_rms_position_error_m"])


def model_file(card: Card, run: dict | None, models: pathlib.Path) -> pathlib.Path | None:
    """The card's model file in the repository: the run's shipped copy, its rows' spec, or where it is shipped."""
    if run and run.get("model") and (ROOT / run["model"]).is_file():
        return ROOT / run["model"]
    found = card.spec_path()
    if found is None and card.key[0] == "learner":
        found = shipped_file(models, *card.key[1:])
    return found if found is not None and found.is_file() else None


def model_record(path: pathlib.Path) -> dict:
    """What a model zip records about itself (stable-baselines3's ``data``: seed, steps, the ur3_gym keys)."""
    try:
        data = json.loads(zipfile.ZipFile(path).read("data"))
    except (KeyError, ValueError, zipfile.BadZipFile):
        return {}
    keep = ("seed", "num_timesteps", "_total_timesteps")
    return {k: v for k, v in data.items() if k in keep or k.startswith("ur3_gym")}


def sha256(path: pathlib.Path) -> str:
    """The file's SHA-256, hex."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def recipe_of(run: dict) -> Recipe | None:
    """The run script entry that trains runs of this name (``RECIPES``), or None."""
    return next((r for r in RECIPES if re.fullmatch(r.pattern, run["run"])), None)


def curve_file(board: pathlib.Path, run: dict) -> pathlib.Path:
    """Where a run's validation curve is stored: its record's ``curve``, else ``curves/<track>/<run>.csv``.

    The file is the run's ``eval/curve.csv`` as ``train.py`` writes it, copied when its model was shipped
    (``ur3_gym.leaderboard.shipping.keep_run_files``); runs shipped before that have none.
    """
    return board / run["curve"] if run.get("curve") else board / "curves" / run["track"] / f"{run['run']}.csv"


def train_command(card: Card, run: dict, record: dict) -> list[str]:
    """The ``train.py`` command of ``run``: its record, its model file's ``record`` and its ``recipe_of``'s flags."""
    kind, recipe = card.key[3], recipe_of(run)
    trained = re.search(r"\((\w+)-trained\)$", kind)
    sim = record.get("ur3_gym_trained_on", {}).get("sim") or (trained.group(1) if trained else MAIN_SIM)
    words = ["python", TRAIN, "--algo", run["algo"], "--env", run["env_id"], "--sim", sim]
    rl = run["algo"] in RL_ALGOS
    # Model selection on the validation suite, which the board's runs all have, is train.py's with random references.
    kwargs = (["randomize=true"] if rl else []) + (["realism=typical"] if run["track"] == "realistic" else [])
    kwargs += list(recipe.env_kwargs if recipe else ())
    if kwargs:
        words += ["--env-kwargs", *kwargs]
    flags = list(recipe.flags if recipe else ())
    if rl:
        flags += [("--variant", run["variant"])] if run.get("variant") else []
        residual = record.get("ur3_gym_residual")
        if residual:
            flags += [("--residual", residual["base"])]
            flags += [("--residual-scale", f"{residual['scale']:g}")] if residual.get("scale") != 0.1 else []
        flags += [("--timesteps", str(record.get("_total_timesteps") or run["timesteps"]))]
    else:
        imitation = record.get("ur3_gym_imitation", {})
        flags += [("--expert", run["expert"])] if run.get("expert") else []
        flags += [("--frame-stack", str(imitation["frame_stack"]))] if imitation.get("frame_stack", 1) > 1 else []
        flags += ([("--command-history", str(imitation["command_history"]))]
                  if imitation.get("command_history") else [])
        suite = run.get("validation_suite", "validation")
        flags += [("--validation-suite", suite)] if suite != "validation" else []
    for flag, value in flags + [("--seed", str(run["seed"])), ("--out", f"runs/{run['run']}")]:
        words += [flag, value]
    return words


def recorded_command(run: dict) -> list[str] | None:
    """The run's own ``train.py`` command where its record keeps one (``command``: its ``command.txt``), or None.

    Kept since the runs' shipping keeps it (``ur3_gym.leaderboard.shipping.keep_run_files``); the interpreter's
    path becomes ``python``.
    """
    words = shlex.split(run["command"]) if isinstance(run.get("command"), str) else list(run.get("command") or [])
    if not words:
        return None
    return ["python", *words[1:]] if words[0].endswith(("python", "python3")) or "/python" in words[0] else words


def script_command(run: dict) -> str | None:
    """The run script's command that trains every seed of the run's kind (and its neighbours), or None."""
    recipe = recipe_of(run)
    return f"bash {recipe.script} {recipe.part.format(track=run['track'])}" if recipe else None


def shell(words: list[str], width: int = 100) -> str:
    """A command as shell lines of at most about ``width`` characters, broken before a flag and continued."""
    units: list[list[str]] = []  # the command, then each flag with its values
    for word in map(shlex.quote, words):
        if word.startswith("--") or not units:
            units.append([word])
        else:
            units[-1].append(word)
    lines, line = [], ""
    for unit in (" ".join(u) for u in units):
        if line and len(line) + 1 + len(unit) > width - 2:
            lines.append(line + " \\")
            line = "  " + unit
        else:
            line = f"{line} {unit}" if line else unit
    return "\n".join(lines + [line])
