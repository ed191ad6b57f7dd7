"""The built documentation site, as a reader's browser shows it (headless Chromium, 1400 px wide).

* Every page of ``docs/_build/html``: no table wider than its room or squeezed until its words break, no image
  that does not load, no script error, no formula MathJax cannot typeset (``docs/_scripts/check_pages.py``).
* The interactive leaderboard filters and sorts: a filter leaves only its rows, a sort orders them.
* The check itself fails on a page with each of those faults.

The site is built by ``python -m sphinx -W -b html docs docs/_build/html``; ``.ci/run`` builds it after the test
suite, then runs this module again. Without a build, or without Chromium or the ``websockets`` package (the
``docs`` extra), the tests skip, except that under CI (``CI`` set) a missing Chromium or websockets fails.
"""

from __future__ import annotations

import importlib.util
import json
import os
import pathlib
import shutil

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
    # Each agent links to its table: the anchor is on the page it names.
    href = browser.evaluate("document.querySelector('#ur3-board tbody a').getAttribute('href')")
    target, anchor = href.split("#")
    assert f'id="{anchor}"' in (page.parent / target).read_text(), href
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
    for page in pages:
        body = page.read_text()
        for table in re.findall(r"(?:^\|.*\|\n)+", body, flags=re.M):
            after = body[body.index(table) + len(table):].lstrip("\n").split("\n", 1)[0]
            assert "(CSV)" in after, f"{page.name}: a table without its CSV link"
