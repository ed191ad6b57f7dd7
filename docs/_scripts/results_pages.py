"""The results pages of the site: ``baselines/RESULTS.md`` cut into one page per view, fitted to the text column.

``docs/_scripts/gen_pages.py`` calls ``write_pages`` at every build. From the stored files, never from a run:

* ``results/<view>.md``, one page per entry of ``PAGES`` (each track, the near-singular suite, the engines, the
  robots, robustness and ablations, the submissions), made of the sections of RESULTS.md that ``PAGES`` names.
  Every section of RESULTS.md is on exactly one page: a section no page names stops the build (``ValueError``).
* Each table is shown as a reader needs it at 1400 px: the median and its 95 % interval in one cell (the interval
  in small type under it), the columns of detail (``DETAIL_COLUMNS``) and the columns equal on every row left out
  of the page (the latter said once under the table), and beside the page a CSV of the whole table, the intervals
  as columns of their own, linked under it.
* Each plot is a captioned figure at the column's width (at most its own), linked to the full image.
* A table's first cell that names an agent of the board links to its card (``write_pages``'s ``link``: the
  cards are ``agent_cards.py``'s, the interactive board ``board_pages.py``'s).
"""

from __future__ import annotations

import csv
import html
import io
import pathlib
import re
import struct
from dataclasses import dataclass, field

DOCS = pathlib.Path(__file__).resolve().parent.parent
ROOT = DOCS.parent
LEADERBOARD = ROOT / "baselines" / "results" / "leaderboard"


@dataclass(frozen=True)
class Part:
    """Sections of RESULTS.md that go on a page.

    Attributes:
        heading: The start of a level-2 heading of RESULTS.md.
        subsections: Which of its level-3 sections: a predicate on the heading's text that answers ``"section"``
            (keep it, with its heading), ``"body"`` (its text without its heading) or ``None`` (leave it out);
            ``None`` keeps them all.
        own_heading: Keep the level-2 heading (else its text opens the page and its subsections move up a level).
        intro: Keep the level-2 section's text before its first subsection.
    """

    heading: str
    subsections: object = None
    own_heading: bool = True
    intro: bool = True


@dataclass(frozen=True)
class Page:
    """One results page: its file name, title, first paragraph and parts."""

    name: str
    title: str
    lead: str
    parts: tuple[Part, ...] = field(default_factory=tuple)
    empty: str = ""  # the page's text where RESULTS.md has none of its parts


def _track(track: str):
    def pick(heading: str):
        if f", {track} track" in heading:
            return "section"
        if track == "realistic" and heading.startswith("Realistic track"):
            return "body"
        if track == "realistic" and heading.startswith("The runs"):
            return "section"
        return None

    return pick


PAGES: tuple[Page, ...] = (
    Page("ideal", "Ideal track",
         "The test-suite leaderboard on the ideal arm (the simulated arm is the controllers' model), on the "
         "kinematic, PyBullet and MuJoCo backends.",
         (Part("Test-suite leaderboard", _track("ideal"), own_heading=False),)),
    Page("realistic", "Realistic track",
         "The test-suite leaderboard under `realism=\"typical\"` (kinematic backend), and every training run of "
         "the leaderboard's agents.",
         (Part("Test-suite leaderboard", _track("realistic"), own_heading=False, intro=False),)),
    Page("near_singular", "Near-singular suite",
         "The references that pass within 3 deg of a singularity with a feasible exact path.",
         (Part("The near-singular test suite", own_heading=False),)),
    Page("engines", "Engines and classical controllers",
         "The same policies on the three backends, and the classical controllers on the fixed and on random "
         "references (what the numbers say about the course report's conclusions: "
         "[Controllers](../controllers.md)).",
         (Part("Across engines"), Part("Classical controllers (fixed references)"),
          Part("Classical controllers on random references"))),
    Page("robots", "Robots",
         "The classical controllers on every UR model, on the fixed references scaled to the robot.",
         (Part("Every UR model", own_heading=False),)),
    Page("ablations", "Robustness and ablations",
         "The classical controllers under each realism term, the break-even map of learner against controller, "
         "the training settings one at a time, memory, adaptation, and the first release's learned agents.",
         (Part("Robustness"), Part("Where learning pays"), Part("Ablation (random references)"),
          Part("Ablation (fixed references)"), Part("Memory"), Part("Adaptation"),
          Part("The precision and student goals"),
          Part("Large-batch PPO"), Part("Learned agents (best model of each seed"), Part("Learned agents"))),
    Page("submissions", "Submissions",
         "Agents scored by `python baselines/leaderboard.py --submit` "
         "([Your own agent](../guides/own_agent.md), \"Submitting to the leaderboard\").",
         (Part("Submission"),),
         empty="No submission is stored with the results yet."),
)
# RESULTS.md's sections that are on the results index page (docs/results.md), not on a view's page.
INDEX_SECTIONS = ("Setup",)
# Sections whose home is another page of the site, which includes them (``_generated/results/<name>.md``).
ELSEWHERE = {"What the numbers say about the report's conclusions": "conclusions"}

# Columns of detail that the page leaves to the table's CSV (exact header texts of RESULTS.md's tables).
DETAIL_COLUMNS = frozenset({
    "IQM RMS pos [mm]", "infeasible: median max pos [mm]", "final pos [mm]", "max ori [deg]", "step mean [us]",
    "return", "run", "timesteps (labels)", "RMS ori [deg] mean ± std", "max pos, best seed [mm]",
})
# Shorter headers, where the long one makes its column wider than its numbers.
SHORT_HEADERS = {
    "near-singular: n": "near-sing. n", "near-singular: success": "near-sing. success",
    "near-singular: mean RMS pos [mm]": "near-sing. mean RMS [mm]",
    "infeasible: n": "infeas. n", "infeasible: mean RMS pos [mm]": "infeas. mean RMS [mm]",
    "step p50 / p99 [us]": "step p50 / p99 [us]", "validation median RMS [mm]": "valid. median [mm]",
    "wall to 1 mm [min]": "to 1 mm [min]", "saturated steps": "satur. steps",
    "evaluations ended on a joint limit": "ended on a limit",
    "wall to validation median <= 1 mm [s]": "to 1 mm [s]", "wall to RMS <= 1 mm [s]": "to 1 mm [s]",
    "best validation median [mm]": "best valid. [mm]", "last validation median [mm]": "last valid. [mm]",
    "random refs: RMS pos [mm]": "random: RMS [mm]", "random refs: success": "random: success",
}
_NUMBER = r"[-+]?(?:\d[\d,]*\.?\d*(?:e[-+]?\d+)?%?|-)"
_INTERVAL = re.compile(rf"^(?P<value>{_NUMBER}) \[(?P<low>{_NUMBER}), (?P<high>{_NUMBER})\]$")
# RESULTS.md's relative links (re-rooted by ``relink``); a site-root path (``/results/agents/...``: an agent's
# card, which ``write_pages``'s ``link`` adds) is the site's own.
_LINK = re.compile(r"(!?)\[([^\]]*)\]\((?!https?:|#|/)([^)\s]+)\)")
_HEADING = re.compile(r"^(#+) (.*)$")
TASK_NAMES = {"UR3LineTracking-v0": "Line", "UR3CircleTracking-v0": "Circle",
              "UR3FigureEightTracking-v0": "Figure-eight"}
_BOARD_HEADING = re.compile(r"^(?P<env>UR3\w+-v\d+), (?P<track>ideal|realistic) track(?:, (?P<sim>\w+) backend)?")


# ------------------------------------------------------------------------------------------------ helpers


def slug(text: str) -> str:
    """A file and anchor name from a heading: lowercase letters, digits and hyphens."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower().replace("`", "")).strip("-")[:80] or "table"


def board_anchor(suite: str, track: str, sim: str, env_id: str) -> str:
    """The anchor of one (suite, track, backend, task)'s table on its results page."""
    return slug(f"board {suite} {track} {sim} {env_id}")


def png_width(path: pathlib.Path) -> int | None:
    """A PNG's width in pixels, from its header (no imaging library needed); None if it is not a PNG."""
    try:
        with path.open("rb") as file:
            head = file.read(24)
    except OSError:
        return None
    if head[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    return struct.unpack(">I", head[16:20])[0]


# Where a long token may break: after a comma, colon, equals sign, underscore or slash, and at a dot between
# letters (a module path); never inside a number or a word.
_BREAK = re.compile(r"(?<=[,:=_/])(?=[\w\"'(])|(?<=[A-Za-z_]\.)(?=[A-Za-z_])")
_LONG = 24  # a token longer than this gets its break points (identifiers up to this long stay whole)


def breakable(text: str, longest: int = _LONG) -> str:
    """A table cell's Markdown with break points (``<wbr>``) in its long plain tokens, so that it wraps there.

    Literals (```...```) are left to ``breakable_literal``, which ``docs/conf.py`` applies to every table's
    literals in the built site; links' targets and HTML tags are left as they are. Without break points the
    browser could only widen the table or break a word anywhere.
    """
    out = []
    for part in re.split(r"(`[^`]+`)", text):
        if part.startswith("`") and part.endswith("`") and len(part) > 2:
            out.append(part)
            continue
        for piece in re.split(r"(\]\([^)]*\)|<[^>]*>)", part):  # a link's target and HTML stay whole
            out.append(piece if piece.startswith(("](", "<")) else re.sub(
                rf"[^\s\[\]()]{{{longest + 1},}}", lambda m: _BREAK.sub("<wbr>", m.group(0)), piece))
    return "".join(out)


def breakable_literal(text: str, longest: int = _LONG) -> str | None:
    """An inline literal's text as HTML ``<code>`` with break points; None where no token is long."""
    if max((len(t) for t in text.split()), default=0) <= longest:
        return None
    pieces = [html.escape(piece, quote=False) for piece in _BREAK.split(text)]
    return '<code class="docutils literal notranslate">' + "<wbr>".join(pieces) + "</code>"


def split_cells(line: str) -> list[str]:
    """The cells of one Markdown table row."""
    return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]


def _plain(text: str) -> str:
    return text.replace("`", "").replace("**", "").replace("\\|", "|")


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


# ------------------------------------------------------------------------------------------------ sections


@dataclass
class Section:
    """A section of RESULTS.md: its heading's level and text, its own lines, its subsections."""

    level: int
    heading: str
    lines: list[str] = field(default_factory=list)
    children: list[Section] = field(default_factory=list)


def parse(markdown: str) -> list[Section]:
    """RESULTS.md's level-2 sections, each with its level-3 subsections (deeper headings stay in the text)."""
    tops: list[Section] = []
    current = None
    for line in markdown.splitlines():
        match = _HEADING.match(line)
        if match and len(match.group(1)) in (2, 3) and not line.startswith("####"):
            level = len(match.group(1))
            section = Section(level, match.group(2).strip())
            if level == 2:
                tops.append(section)
            elif tops:
                tops[-1].children.append(section)
            else:
                continue
            current = section
        elif current is not None and not line.startswith("<!-- "):
            current.lines.append(line)
    return tops


def home(heading: str) -> str | None:
    """The part heading (of ``PAGES``, ``INDEX_SECTIONS`` or ``ELSEWHERE``) that a level-2 heading belongs to.

    The longest that starts it: "Learned agents (best model of each seed, ...)" is not "Learned agents".
    """
    homes = [part.heading for page in PAGES for part in page.parts] + list(INDEX_SECTIONS) + list(ELSEWHERE)
    found = [h for h in homes if heading.startswith(h)]
    return max(found, key=len) if found else None


def select(sections: list[Section], page: Page) -> list[tuple[int, str | None, list[str]]]:
    """The blocks of one page: (heading level, heading or None, lines), from the sections its parts name."""
    out = []
    for part in page.parts:
        for top in (s for s in sections if home(s.heading) == part.heading):
            shift = 0 if part.own_heading else 1
            if part.own_heading:
                out.append((2, top.heading, top.lines if part.intro else []))
            elif part.intro:
                out.append((2, None, top.lines))
            for child in top.children:
                pick = part.subsections(child.heading) if part.subsections else "section"
                if pick == "section":
                    out.append((3 - shift, child.heading, child.lines))
                elif pick == "body":
                    out.append((3 - shift, None, child.lines))
    return out


def check_coverage(sections: list[Section]) -> None:
    """Every level-2 section of RESULTS.md is on one page (or the index): else a ValueError names it."""
    for top in sections:
        if home(top.heading) is None:
            raise ValueError(f"RESULTS.md's section {top.heading!r} is on no results page: add it to "
                             "docs/_scripts/results_pages.py's PAGES")


# ------------------------------------------------------------------------------------------------ fitting


@dataclass
class Fitted:
    """One table as the page shows it, with its CSV and the note of the columns equal on every row."""

    markdown: str
    csv: str
    note: str


def fit_table(lines: list[str], link=None) -> Fitted:
    """A RESULTS.md table fitted to the column (``DETAIL_COLUMNS``, constant columns, intervals) and its CSV.

    ``link(header, row)``, where given, is the target of a row's first cell (its agent's card) or None.
    """
    header = split_cells(lines[0])
    rows = [split_cells(line) for line in lines[2:]]
    rows = [row + [""] * (len(header) - len(row)) for row in rows]
    # The CSV: every column, an interval as value, low, high.
    intervals = [any(_INTERVAL.match(row[j]) for row in rows) for j in range(len(header))]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    csv_header = []
    for j, name in enumerate(header):
        csv_header += [_plain(name)] + ([f"{_plain(name)}: 95% low", f"{_plain(name)}: 95% high"]
                                        if intervals[j] else [])
    writer.writerow(csv_header)
    for row in rows:
        out = []
        for j, value in enumerate(row):
            match = _INTERVAL.match(value)
            if intervals[j]:
                out += [match.group("value"), match.group("low"), match.group("high")] if match else [_plain(value),
                                                                                                        "", ""]
            else:
                out.append(_plain(value))
        writer.writerow(out)
    # The page: which columns, then the cells.
    keep, constant = [], []
    for j, name in enumerate(header):
        values = {row[j] for row in rows}
        if j > 0 and name in DETAIL_COLUMNS:
            continue
        if j > 0 and len(rows) >= 3 and len(values) == 1:
            value = values.pop()
            if value not in ("-", ""):  # an empty column says nothing: it goes without a word
                constant.append(f"{name.rstrip(':')} = {value}" if name.endswith(" n") else f"{name}: {value}")
            continue
        keep.append(j)

    def show(value: str, name: str) -> str:
        # A number stays on one line (a browser would break 3.41e-05 at its hyphen); an env id in a task
        # column is its task's short name (the CSV keeps the id).
        match = _INTERVAL.match(value)
        if match:
            return (f'<span class="nowrap">{match.group("value")}</span> <span class="ci">[<span class="nowrap">'
                    f'{match.group("low")}</span>, <span class="nowrap">{match.group("high")}</span>]</span>')
        if re.fullmatch(_NUMBER, value) and "-" in value.lstrip("-"):
            return f'<span class="nowrap">{value}</span>'
        if name == "task" and value in TASK_NAMES:
            return TASK_NAMES[value]
        return breakable(_cell(value))

    text = ["| " + " | ".join(breakable(_cell(SHORT_HEADERS.get(header[j], header[j]))) for j in keep) + " |",
            "|" + "---|" * len(keep)]
    def first(row: list[str]) -> str:
        target = link(header, row) if link else None
        return f"[{show(row[0], header[0])}]({target})" if target else show(row[0], header[0])

    text += ["| " + " | ".join(first(row) if j == 0 else show(row[j], header[j]) for j in keep) + " |"
             for row in rows]
    note = ("Every row: " + "; ".join(constant) + ".") if constant else ""
    return Fitted("\n".join(text), buffer.getvalue(), note)


def relink(text: str, prefix: str) -> str:
    """RESULTS.md's relative links re-rooted at ``prefix`` (the path from the page to ``baselines/``)."""
    return _LINK.sub(lambda m: f"{m.group(1)}[{m.group(2)}]({prefix}{m.group(3)})", text)


def figure(target: str, caption: str, prefix: str) -> list[str]:
    """A captioned figure of a RESULTS.md plot; its width (at most the column's) makes Sphinx link the image."""
    width = png_width(ROOT / "baselines" / target)
    caption = caption.strip().rstrip(".")
    caption = caption[:1].upper() + caption[1:]
    # A width makes Sphinx's HTML link the image to its full-size file (html_scaled_image_link); custom.css caps it
    # at the column's width.
    return [f"```{{figure}} {prefix}{target}", f":alt: {caption}", f":width: {width}px" if width else ":width: 100%",
            ":class: results-plot", "", caption + ".", "```"]


def figures_of(paragraph: str, heading: str, prefix: str) -> list[str] | None:
    """A paragraph's plots as figures, and its text without them; None where it links no plot.

    "Per-episode errors: [a](x.png), [b](y.png)." becomes two figures captioned "Per-episode errors: a (heading)"
    and "... b (heading)"; a sentence that ends with an image keeps its text and is followed by the figure.
    """
    links = [m for m in _LINK.finditer(paragraph) if m.group(3).endswith(".png")]
    if not links:
        return None
    rest = _LINK.sub(lambda m: "" if m.group(3).endswith(".png") else m.group(0), paragraph)
    context = f": {heading}" if heading else ""
    out: list[str] = []
    if re.sub(r"[\s,.;:]", "", rest) and not all(m.group(1) == "" for m in links):
        out += [rest.strip(), ""]
    lead = "" if out else paragraph[:links[0].start()].strip().rstrip(":")
    for match in links:
        caption = f"{lead}, {match.group(2)}" if lead else match.group(2)
        out += figure(match.group(3), caption + context, prefix) + [""]
    return out


def fit_block(lines: list[str], heading: str, prefix: str, csv_dir: pathlib.Path, csv_link: str,
              files: dict[pathlib.Path, str], parent: str = "", link=None) -> list[str]:
    """One section's text, its tables fitted and its plots made figures.

    Each table's CSV goes into ``files``, named for ``parent`` (the level-2 heading above) and ``heading``;
    ``link`` goes to ``fit_table``.
    """
    out: list[str] = []
    paragraph: list[str] = []
    i, tables = 0, 0

    def flush():
        if paragraph:
            text = "\n".join(paragraph)
            made = figures_of(text, heading, prefix)
            out.extend(made if made is not None else [relink(text, prefix)])
            paragraph.clear()

    while i < len(lines):
        line = lines[i]
        if line.startswith("|") and i + 1 < len(lines) and re.match(r"^\|[-:| ]+\|$", lines[i + 1].strip()):
            flush()
            block = []
            while i < len(lines) and lines[i].startswith("|"):
                block.append(lines[i])
                i += 1
            tables += 1
            name = slug(f"{parent} {heading}" if parent else heading or "table") + (f"-{tables}" if tables > 1 else "")
            # Two sections of a page may share a heading (each task's under robustness and under an ablation).
            base, again = name, 1
            while csv_dir / f"{name}.csv" in files:
                again += 1
                name = f"{base}-{again}"
            fitted = fit_table(block, link)
            files[csv_dir / f"{name}.csv"] = fitted.csv
            out += [relink(fitted.markdown, prefix), ""]
            under = f"[The whole table (CSV)]({csv_link}{name}.csv)"
            out += [(fitted.note + " " if fitted.note else "") + under + ".", ""]
            continue
        if line.strip():
            paragraph.append(line)
        else:
            flush()
            out.append("")
        i += 1
    flush()
    return out


def board_label(heading: str, page: str) -> str | None:
    """The anchor that the interactive board's rows link to, for a leaderboard table's heading."""
    match = _BOARD_HEADING.match(heading)
    if not match or page not in ("ideal", "realistic", "near_singular"):
        return None
    suite = "near-singular-test" if page == "near_singular" else "test"
    return board_anchor(suite, match.group("track"), match.group("sim") or "kinematic", match.group("env"))


def render_page(page: Page, sections: list[Section], link=None) -> tuple[str, dict[pathlib.Path, str]]:
    """One results page's Markdown and its CSV files (paths relative to ``docs/results/``).

    ``link(page, parent, heading)``, where given, is a section's ``fit_table`` link (or None).
    """
    files: dict[pathlib.Path, str] = {}
    out = [f"# {page.title}", "", page.lead, "",
           "From `baselines/RESULTS.md` (the board's sections: `python baselines/leaderboard.py --render`, from its "
           "stored entries; the others: `python baselines/results.py`); every table's full statistics are in the "
           "CSV linked under it, and the [interactive leaderboard](leaderboard.md) filters and sorts every entry.", ""]
    blocks = select(sections, page)
    if not blocks:
        out += [page.empty, ""]
    parent = ""
    for level, heading, lines in blocks:
        if level == 2:
            parent = ""
        if heading:
            label = board_label(heading, page.name)
            if label:
                out += [f"({label})=", ""]
            out += [f"{'#' * level} {heading}", ""]
        above = parent if level > 2 else ""
        out += fit_block(lines, heading or page.title, "../../baselines/", pathlib.Path(page.name),
                         f"{page.name}/", files, above, link(page.name, above, heading or "") if link else None)
        if level == 2 and heading:
            parent = heading.split(":")[0]
    text = "\n".join(out)
    return re.sub(r"\n{3,}", "\n\n", text).rstrip() + "\n", files


def include_fragment(markdown: str, heading: str, name: str, level: int = 2) -> tuple[str, dict[pathlib.Path, str]]:
    """A section of RESULTS.md for a page at the site's root to include (``_generated/results/<name>.md``).

    The tables are fitted as on the results pages; their CSVs go beside the fragment.
    """
    sections = parse(markdown)
    top = next((s for s in sections if s.heading.startswith(heading)), None)
    if top is None:
        raise KeyError(f"RESULTS.md has no section {heading!r}")
    files: dict[pathlib.Path, str] = {}
    out = fit_block(top.lines, top.heading, "../baselines/", pathlib.Path(name), f"_generated/results/{name}/",
                    files)
    for child in top.children:
        out += ["", f"{'#' * (level + 1)} {child.heading}", ""]
        out += fit_block(child.lines, child.heading, "../baselines/", pathlib.Path(name),
                         f"_generated/results/{name}/", files)
    return re.sub(r"\n{3,}", "\n\n", "\n".join(out)).strip() + "\n", files


# ------------------------------------------------------------------------------------------------ all


def index_fragment(sections: list[Section]) -> str:
    """The results index's own sections of RESULTS.md (``INDEX_SECTIONS``), links re-rooted for ``docs/``."""
    out = []
    for top in sections:
        if top.heading in INDEX_SECTIONS:
            out += [f"## {top.heading}", "", relink("\n".join(top.lines).strip(), "../baselines/"), ""]
    return "\n".join(out)


def write_pages(results: pathlib.Path, docs: pathlib.Path, write, link=None) -> list[pathlib.Path]:
    """Write the results pages, their CSVs and the index's fragment; the pages.

    Args:
        results: ``baselines/RESULTS.md``.
        docs: The documentation's source folder.
        write: ``write(path, text)``, which writes only what changed.
        link: ``render_page``'s link of each section's tables to the agents' cards (None: no links).
    """
    text = results.read_text()
    sections = parse(text)
    check_coverage(sections)
    out_dir = docs / "results"
    pages = []
    for page in PAGES:
        markdown, files = render_page(page, sections, link)
        for path, content in files.items():
            write(out_dir / path, content)
        write(out_dir / f"{page.name}.md", markdown)
        pages.append(out_dir / f"{page.name}.md")
    write(docs / "_generated" / "results_index.md", index_fragment(sections))
    for heading, name in ELSEWHERE.items():
        fragment, files = include_fragment(text, heading, name)
        for path, content in files.items():
            write(docs / "_generated" / "results" / path, content)
        write(docs / "_generated" / "results" / f"{name}.md", fragment)
    return pages
