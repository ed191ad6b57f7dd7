"""The built documentation site, as a reader's browser shows it (headless Chromium, 1400 px wide).

* Every page of ``docs/_build/html``, the agents' cards among them: no table wider than its room or squeezed until
  its words break, no image that does not load, no script error, no formula MathJax cannot typeset
  (``docs/_scripts/check_pages.py``).
* The interactive leaderboard filters and sorts: a filter leaves only its rows, a sort orders them; a row's agent
  opens its card, which names it.
* The check itself fails on a page with each of those faults.
* Without a browser: every row of the board has its card, each learner's card the sha256 of its model file and a
  ``train.py`` command that train.py's parser takes; a stored curve and a submission get their card's parts; the
  site links to its repository and writes no DOI as plain text.

The site is built by ``python -m sphinx -W -b html docs docs/_build/html``; ``.ci/run`` builds it after the test
suite, then runs this module again. Without a build, or without Chromium or the ``websockets`` package (the
``docs`` extra), the tests skip, except that under CI (``CI`` set) a missing Chromium or websockets fails.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import pathlib
import re
import shutil
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
BUILD = ROOT / "docs" / "_build" / "html"
CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def _check_pages():
    spec = importlib.util.spec_from_file_location("ur3_gym_docs_check_pages",
                                                  ROOT / "docs" / "_scripts" / "check_pages.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


check_pages = _check_pages()


def _missing() -> str | None:
    """Why the browser cannot run here, or None."""
    if importlib.util.find_spec("websockets") is None:
        return "the websockets package is not installed (pip install -e \".[docs]\")"
    if check_pages.find_chromium() is None:
        return "no Chromium on the PATH (apt-get install chromium; .ci/run installs it)"
    return None


@pytest.fixture(scope="module")
def browser():
    reason = _missing()
    if reason:
        if CI:
            pytest.fail(f"CI is set and {reason}")
        pytest.skip(reason)
    with check_pages.Browser() as chromium:
        yield chromium


@pytest.fixture(scope="module")
def built():
    if not (BUILD / "index.html").exists():
        pytest.skip("the site is not built: python -m sphinx -W -b html docs docs/_build/html")
    return BUILD


def test_every_page_fits_loads_its_images_and_runs_its_scripts(built, browser):
    reports = {page.relative_to(built).as_posix(): check_pages.measure(browser, page)
               for page in check_pages.pages(built)}
    assert len(reports) > 20, f"only {len(reports)} pages in {built}"
    cards = {f"results/{row['card']}" for row in _board_data(built)["rows"]}
    assert cards and cards <= set(reports), f"cards not checked: {sorted(cards - set(reports))[:5]}"
    failed = [f"{name}: {text}" for name, report in reports.items() for text in check_pages.problems(report, name)]
    assert not failed, check_pages.summary(reports) + "\n" + "\n".join(failed)


def _rows(browser) -> list[dict]:
    """The interactive table's rows as shown: one dict of column label -> cell text each."""
    return browser.evaluate("""(() => {
        const labels = [...document.querySelectorAll('#ur3-board thead th')].map(th => th.textContent.trim()
            .replace(/ [\\u25B2\\u25BC]$/, ''));
        return [...document.querySelectorAll('#ur3-board tbody tr')].map(tr => Object.fromEntries(
            [...tr.children].map((td, i) => [labels[i], td.firstChild ? td.firstChild.textContent : ''])));
    })()""")


def _value(text: str) -> float:
    return float("inf") if text in ("-", "") else float(text.rstrip("%"))


def test_the_interactive_leaderboard_filters_and_sorts(built, browser):
    page = built / "results" / "leaderboard.html"
    assert page.exists(), "no results/leaderboard.html in the build"
    browser.open(page.as_uri())
    data = browser.evaluate("window.UR3_BOARD")
    assert data and data["rows"], "the board's data did not load"
    assert len(_rows(browser)) == len(data["rows"])
    # A filter: only the realistic track's rows, all of them.
    browser.evaluate("""(() => { const s = document.querySelector('#ur3-board select[name=track]');
        s.value = 'realistic'; s.dispatchEvent(new Event('change')); })()""")
    rows = _rows(browser)
    assert rows and all(row["Track"] == "realistic" for row in rows)
    assert len(rows) == sum(row["track"] == "realistic" for row in data["rows"])
    # A sort: by the step time, then by the median (an error sorts ascending on its first select, a second
    # select reverses it); the rows without a value last either way.
    for key, descending in (("step_us", False), ("median", False), ("median", True)):
        label = next(c["label"] for c in data["columns"] if c["key"] == key)
        browser.evaluate("[...document.querySelectorAll('#ur3-board button.board-sort')]"
                         f".find(b => b.textContent === {json.dumps(label)}).click()")
        values = [_value(row[label]) for row in _rows(browser)]
        known = [v for v in values if v != float("inf")]
        assert known and known == sorted(known, reverse=descending) and values[:len(known)] == known, (key, values)
        order = "descending" if descending else "ascending"
        assert browser.evaluate(f"document.querySelector('#ur3-board th[aria-sort={order}]').textContent") == label
    # Each agent's "table" links to its table: the anchor is on the page it names.
    href = browser.evaluate("document.querySelector('#ur3-board tbody a.board-table-link').getAttribute('href')")
    target, anchor = href.split("#")
    assert f'id="{anchor}"' in (page.parent / target).read_text(), href
    assert not browser.errors()


def _board_data(built: pathlib.Path) -> dict:
    text = (built / "_static" / "board-data.js").read_text()
    return json.loads(text[text.index("{"):text.rindex("}") + 1])


def test_a_board_row_opens_the_card_of_its_agent(built, browser):
    browser.open((built / "results" / "leaderboard.html").as_uri())
    # A learner of the realistic track (the filter, then the first row), clicked as a reader clicks it.
    browser.evaluate("""(() => { const s = document.querySelector('#ur3-board select[name=track]');
        s.value = 'realistic'; s.dispatchEvent(new Event('change')); })()""")
    agent = browser.evaluate("""(() => { const a = [...document.querySelectorAll('#ur3-board a.board-card')]
        .find(a => !a.parentElement.querySelector('.kind').textContent.startsWith('classical'));
        a.dataset.picked = '1'; return a.textContent; })()""")
    browser.events.clear()
    browser.evaluate("document.querySelector('#ur3-board a[data-picked]').click()")
    browser.wait_for("Page.loadEventFired")
    where = browser.evaluate("location.pathname")
    assert "/results/agents/" in where, where
    title = browser.evaluate("document.querySelector('h1').textContent")
    text = browser.evaluate("document.querySelector('article').textContent")
    kind = agent.split(", seed")[0].split(", 3 seeds")[0]
    assert kind.split(" ")[0] in title and agent in text, (agent, title)
    assert "sha256" in text and "train.py" in text
    assert not browser.errors()


def test_the_check_finds_a_wide_table_a_missing_image_and_a_script_error(browser, tmp_path):
    page = tmp_path / "bad.html"
    cells = "".join(f"<td>{'x' * 30}{i}</td>" for i in range(12))
    page.write_text("<html><body><article role='main' style='width: 600px'>"
                    f"<table class='docutils' style='display: block; overflow-x: auto'><tr>{cells}</tr></table>"
                    "<img src='missing.png'><script>undefinedFunction();</script></article></body></html>")
    report = check_pages.measure(browser, page)
    found = check_pages.problems(report, page.name)
    assert any("wider than its room" in text for text in found), found
    assert any("image did not load" in text for text in found), found
    assert any("script error" in text and "undefinedFunction" in text for text in found), found


def test_chromium_is_found_the_way_ci_installs_it():
    # .ci/run installs Debian's package, whose executable is `chromium`.
    assert "chromium" in check_pages.CHROMIUM_NAMES
    if CI:
        assert shutil.which("chromium") or os.environ.get("CHROMIUM"), "CI is set and chromium is not installed"


def _gen_pages():
    spec = importlib.util.spec_from_file_location("ur3_gym_docs_gen_pages", ROOT / "docs" / "_scripts" / "gen_pages.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_results_pages_hold_every_table_as_a_csv_and_every_plot_as_a_figure(tmp_path):
    """No browser: the results pages that gen_pages writes from RESULTS.md, checked as text."""
    import csv
    import re

    results = ROOT / "baselines" / "RESULTS.md"
    _gen_pages().results_pages(results, tmp_path)
    pages = sorted((tmp_path / "results").glob("*.md"))
    assert {p.stem for p in pages} >= {"ideal", "realistic", "near_singular", "engines", "robots", "ablations",
                                       "submissions", "leaderboard"}
    text = results.read_text()
    n_tables = len(re.findall(r"^\|[-| ]+\|$", text, flags=re.M))
    csvs = sorted((tmp_path / "results").rglob("*.csv"))
    assert len(csvs) == n_tables, f"{len(csvs)} CSV files for the {n_tables} tables of RESULTS.md"
    for path in csvs:
        rows = list(csv.reader(path.open()))
        assert len(rows) >= 2 and all(len(row) == len(rows[0]) for row in rows), path.name
    plots = set(re.findall(r"\]\((results/[^)]+\.png)\)", text))
    written = "\n".join(p.read_text() for p in pages)
    for plot in plots:
        assert f"```{{figure}} ../../baselines/{plot}" in written, f"{plot} is no figure"
    # No image left inline in a sentence, no "Per-episode errors: , ." remains.
    assert "![" not in written and not re.search(r"^[,.;]\s*$", written, flags=re.M)
    for page in (p for p in pages if p.stem != "agents"):  # the cards' index holds no table of RESULTS.md
        body = page.read_text()
        for table in re.findall(r"(?:^\|.*\|\n)+", body, flags=re.M):
            after = body[body.index(table) + len(table):].lstrip("\n").split("\n", 1)[0]
            assert "(CSV)" in after, f"{page.name}: a table without its CSV link"


# ------------------------------------------------------------------------------------------ the cards, as text


def _script(name: str):
    sys.path.insert(0, str(ROOT / "docs" / "_scripts"))
    return importlib.import_module(name)


@pytest.fixture(scope="module")
def cards():
    return _script("card_pages"), _script("agent_cards").collect()


def test_every_board_row_has_its_card_and_each_learner_the_sha256_of_its_model(cards, tmp_path):
    import hashlib

    card_pages, stored = cards
    written = card_pages.write_cards(tmp_path, _write, stored)
    rows = _script("board_pages").board_rows()
    assert rows and all((tmp_path / "results" / row["card"]).with_suffix(".md") in written for row in rows)
    learners = [c for c in stored.cards.values() if c.key[0] == "learner"]
    assert len(learners) >= 30, len(learners)
    for card in learners:
        run = _script("agent_cards").chosen_run(card)
        model = _script("agent_cards").model_file(card, run, stored.models)
        assert run is not None and model is not None, card.slug
        page = (tmp_path / "results" / "agents" / f"{card.slug}.md").read_text()
        assert hashlib.sha256(model.read_bytes()).hexdigest() in page, card.slug
        # What no stored file holds is said; a run shipped with its command and curve lacks nothing of it.
        assert f"seed {run['seed']}" in page and ("Not stored" in page or run.get("curve")), card.slug
    assert all(row["agent"] in (tmp_path / "results" / row["card"]).with_suffix(".md").read_text()
               for row in rows), "a card does not name its row's agent"


def _write(path: pathlib.Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_the_cards_train_commands_are_train_pys_and_their_run_scripts_give_the_flags(cards):
    import shlex

    import yaml

    from ur3_gym.training.cli import build_parser, check_flags
    from ur3_gym.training.students import ImitationSettings

    ac = _script("agent_cards")
    _, stored = cards
    parser = build_parser()
    variants = yaml.safe_load((ROOT / "baselines" / "leaderboard.yaml").read_text())["default"]["ppo"]["variants"]
    for card in (c for c in stored.cards.values() if c.key[0] == "learner"):
        run = ac.chosen_run(card)
        record = ac.model_record(ac.model_file(card, run, stored.models))
        words = shlex.split(ac.shell(ac.train_command(card, run, record)).replace("\\\n", " "))
        assert words[:2] == ["python", ac.TRAIN] and (ROOT / ac.TRAIN).is_file()
        args = parser.parse_args(words[2:])
        given = {a.dest for a in parser._actions if a.option_strings and set(a.option_strings) & set(words)}
        check_flags(args.algo, given, parser)  # a flag of another algorithm family is refused
        assert (args.env, args.seed, args.algo) == (run["env_id"], run["seed"], run["algo"]), card.slug
        assert args.variant is None or args.variant in variants, args.variant
        assert ac.recipe_of(run) is not None, f"no run script trains {run['run']}: add it to RECIPES"
    defaults = ImitationSettings()
    for recipe in ac.RECIPES:
        script = (ROOT / recipe.script).read_text()
        part = re.escape(recipe.part)  # a case label of the script's parts, or the test of one
        assert recipe.part == "{track}" or re.search(rf"(^\s*|\|){part}(\)|\|)|== {part} \]\]", script, flags=re.M), (
            f"{recipe.script} has no part {recipe.part}")
        for flag, value in recipe.flags:
            default = {"--rounds": defaults.rounds, "--fit-steps": defaults.fit_steps}.get(flag)
            assert f"{flag} {value}" in script or str(default) == value, (recipe.pattern, flag, value)
        assert all(kw in script for kw in recipe.env_kwargs), recipe.pattern
    # The board's script takes the flags the cards' commands give (its parser: ur3_gym.leaderboard.cli's).
    board = _script_parser(ROOT / ac.BOARD_SCRIPT)._option_string_actions
    assert all(flag in board for flag in ("--submit", "--name", "--track", "--env", "--near-singular"))


def _script_parser(path: pathlib.Path):
    """The ``build_parser()`` of a script of the repository, loaded from its file."""
    spec = importlib.util.spec_from_file_location(f"ur3_gym_site_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.build_parser()


def test_a_stored_curve_and_a_submission_get_their_cards_parts(tmp_path):
    """A board of one agent with a stored validation curve and command, and a submission: what today's lacks."""
    ac, card_pages = _script("agent_cards"), _script("card_pages")
    board, models = tmp_path / "board", tmp_path / "models"
    stats = {"n": 2, "rms_position_error_m": {"median": 1e-3, "median_ci": [5e-4, 2e-3], "mean": 1e-3,
                                              "mean_ci": [5e-4, 2e-3]}, "success_rate": {"value": 0.5, "ci": [0, 1]}}
    row = {"env_id": "UR3LineTracking-v0", "sim": "kinematic", "track": "ideal", "suite": "test", "all": stats}
    run = {"run": "dagger_UR3LineTracking-v0_ideal_s0", "env_id": "UR3LineTracking-v0", "algo": "dagger",
           "kind": "dagger of clik-dls", "student": True, "track": "ideal", "seed": 0, "expert": "clik-dls",
           "variant": None, "timesteps": 1000, "wall_time_s": 60.0, "validation_median_rms_position_error_m": 1e-3,
           "validation_score": 1e-3, "selection": "median", "selected_at_timesteps": 1000, "wall_s_to_1mm": None,
           "command": "/venv/bin/python train.py --algo dagger --env UR3LineTracking-v0 --expert clik-dls --seed 0"}
    board.mkdir()
    (board / "leaderboard.json").write_text(json.dumps({"runs": [run], "entries": [
        {**row, "source": "run", "policy": "dagger of clik-dls, seed 0 (chosen on validation)", "kind": "student",
         "agent": "dagger of clik-dls", "run": run["run"], "spec": "dagger:nowhere.zip"},
        {**row, "source": "submission", "agent": "my-agent", "policy": "my-agent", "kind": "submitted",
         "spec": "onnx:policies/my.onnx", "submission": "baselines/submissions/my-agent/submission.json"}]}))
    (board / "curves" / "ideal").mkdir(parents=True)
    (board / "curves" / "ideal" / f"{run['run']}.csv").write_text(
        "timesteps,rms_position_error_m,wall_s\n500,0.01,1\n1000,0.001,2\n")
    card_pages.write_cards(tmp_path / "docs", _write, ac.collect(board, models, tmp_path / "no-submissions"))
    folder = tmp_path / "docs" / "results" / "agents"
    student = (folder / "ideal-line-dagger-of-clik-dls.md").read_text()
    assert "ideal-line-dagger-of-clik-dls-curve.svg" in student and "validation curves" not in student
    svg = (folder / "ideal-line-dagger-of-clik-dls-curve.svg").read_text()
    assert svg.startswith("<svg") and "polyline" in svg and "seed 0 (chosen)" in svg
    assert "Model file | not stored in the repository" in student
    assert "python train.py --algo dagger --env UR3LineTracking-v0 --expert clik-dls --seed 0" in student
    assert "the run's `config.yaml` is not kept" not in student  # its record's command holds its settings
    submission = re.sub(r"\s*\\\n\s*", " ", (folder / "submission-my-agent.md").read_text())  # one line
    assert "--submit onnx:policies/my.onnx --name my-agent --track ideal" in submission
    assert "--check baselines/submissions/my-agent/submission.json" in submission  # its folder, from its entry
    assert "[my-agent](agents/submission-my-agent.md)" in (tmp_path / "docs" / "results" / "agents.md").read_text()


def test_the_site_links_to_its_repository_and_writes_no_doi_as_plain_text(built):
    import html.parser

    tomllib = pytest.importorskip("tomllib")  # Python 3.11 on, as the site's build
    urls = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["urls"]
    assert {"Repository", "Documentation", "Issues"} <= set(urls)
    assert f'href="{urls["Repository"]}"' in (built / "index.html").read_text(), "no repository link in the footer"

    class Text(html.parser.HTMLParser):
        def __init__(self):
            super().__init__()
            self.links, self.plain = 0, []

        def handle_starttag(self, tag, attrs):
            self.links += tag == "a"

        def handle_endtag(self, tag):
            self.links -= tag == "a" and self.links > 0

        def handle_data(self, data):
            if not self.links:
                self.plain += re.findall(r"\b10\.\d{4,9}/[^\s<>\"]+", data)

    found = {}
    for page in check_pages.pages(built):
        parser = Text()
        parser.feed(page.read_text())
        if parser.plain:
            found[page.relative_to(built).as_posix()] = parser.plain
    assert not found, f"DOIs that are no link: {found}"
