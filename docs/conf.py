"""Sphinx configuration of the ur3_gym documentation site (furo, MyST Markdown, autodoc with napoleon).

Build: ``python -m sphinx -W -b html docs docs/_build/html``. The pages of the registries (one per env id, the
robots, the controllers, the realism terms) and the results pages are written into ``docs/_generated/`` by
``docs/_scripts/gen_pages.py`` before the build reads its sources.
"""

from __future__ import annotations

import os
import pathlib
import re
import sys

DOCS = pathlib.Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS / "_scripts"))
os.environ.setdefault("UR3_GYM_TORCH_THREADS", "1")

import gen_pages  # noqa: E402

import ur3_gym  # noqa: E402

gen_pages.generate(DOCS)

project = "ur3_gym"
author = "The ur3_gym authors"
copyright = "the ur3_gym authors, MIT licence"  # noqa: A001 (Sphinx's name)
release = ur3_gym.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    # MathJax 3 from the package (copied into _static/mathjax/), not from a CDN: the equations render offline too.
    "sphinx-mathjax-offline",
    "sphinx.ext.viewcode",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "_scripts", "_generated", "Thumbs.db", ".DS_Store"]

# MyST: $...$ and $$...$$ maths (MathJax), amsmath environments, definition lists, anchors of the headings.
myst_enable_extensions = ["dollarmath", "amsmath", "deflist", "colon_fence", "attrs_inline"]
myst_heading_anchors = 3
myst_dmath_double_inline = True

# autodoc and napoleon: Google-style docstrings; members in source order; attributes as fields of the class
# (a dataclass's documented attributes would otherwise be described twice).
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_mock_imports: list[str] = []
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True
napoleon_use_rtype = False

html_theme = "furo"
html_title = f"ur3_gym {release}"
# _generated/static: the interactive leaderboard's data (board-data.js), written by gen_pages.py at each build.
html_static_path = ["_static", "_generated/static"]
html_css_files = ["custom.css"]


def _repository() -> str:
    """The repository's address: pyproject.toml's ``project.urls`` (Repository, Source or Homepage), else ""."""
    import tomllib

    urls = tomllib.loads((ROOT / "pyproject.toml").read_text()).get("project", {}).get("urls", {})
    return next((urls[k] for k in ("Repository", "Source", "Source Code", "Homepage") if urls.get(k)), "")


REPOSITORY = _repository()
html_theme_options = {
    "navigation_with_keys": True,
}
if REPOSITORY:
    # furo's "edit this page" and footer icon; without an address the site links nowhere outside itself.
    html_theme_options.update({
        "source_repository": REPOSITORY.rstrip("/") + "/",
        "source_branch": "main",
        "source_directory": "docs/",
        "footer_icons": [{"name": "Repository", "url": REPOSITORY, "html": "Source code", "class": ""}],
    })
html_show_sourcelink = False
# The folders of the pages that gen_pages.py writes at each build (git ignores them): their source is no file of the
# repository, so they get no "view" or "edit this page" link (_no_source_links), which would lead nowhere.
GENERATED_PAGES = ("environments/", "api/", "results/")


# The docstrings write absolute values and norms as |x| (plain text), which reStructuredText would read as
# substitution references; they are escaped outside inline literals. Lines that open with "|" (tables) are left.
_BARS = re.compile(r"(?<![\\\w])\|([^|`\n]+?)\|(?!\w)")
_LITERAL = re.compile(r"(``.*?``)")


def _escape_bars(app, what, name, obj, options, lines):
    for i, line in enumerate(lines):
        if "|" not in line or line.lstrip().startswith("|"):
            continue
        parts = _LITERAL.split(line)
        lines[i] = "".join(part if part.startswith("``") else _BARS.sub(r"\\|\1\\|", part) for part in parts)


# A default that is a robot's spec or DH table shows as its name (UR3_SPEC, kinematics.UR3), not as its repr: a
# RobotSpec's repr is 1,500 characters. (autodoc_preserve_defaults would do it, but it cannot read the signatures
# that the env classes build from their options table.)
_NAMED = re.compile(r"\b(RobotSpec|DHTable)\(")


def _name_defaults(app, what, name, obj, options, signature, return_annotation):
    if not signature or "(" not in signature[1:]:
        return None
    out, i = [], 0
    for match in _NAMED.finditer(signature):
        if match.start() < i:
            continue
        depth, j = 0, match.end() - 1
        while j < len(signature):
            depth += {"(": 1, ")": -1}.get(signature[j], 0)
            if depth == 0:
                break
            j += 1
        body = signature[match.start():j + 1]
        model = re.search(r"name='([^']*)'", body)
        if not model:
            continue
        key = model.group(1).upper().replace(" ", "")
        label = f"{key}_SPEC" if match.group(1) == "RobotSpec" and key == "UR3" else (
            f"ROBOTS['{key.lower()}']" if match.group(1) == "RobotSpec" else f"kinematics.{key}")
        out += [signature[i:match.start()], label]
        i = j + 1
    if not out:
        return None
    return "".join(out) + signature[i:], return_annotation


def _breakable_literals(app, doctree, docname):
    """A table's long inline literal gets break points (``<wbr>``), so that its cell wraps it there.

    Sphinx writes a literal's words as unbreakable spans: a cell holding ``ur3_gym.env.sb3_vec_env.make_sb3_vec_env``
    would widen its table past the text column. The break points are ``results_pages.breakable_literal``'s.
    """
    from docutils import nodes

    if app.builder.format != "html":
        return
    breakable = gen_pages._results_module().breakable_literal
    for literal in list(doctree.findall(nodes.literal)):
        if not any(isinstance(parent, nodes.entry) for parent in _ancestors(literal)):
            continue
        html = breakable(literal.astext())
        if html:
            literal.replace_self(nodes.raw("", html, format="html"))


def _ancestors(node):
    while node.parent is not None:
        node = node.parent
        yield node


def _no_source_links(app, pagename, templatename, context, doctree):
    """A generated page has no source file in the repository: furo's view and edit buttons are left out."""
    if pagename.startswith(GENERATED_PAGES):
        context["page_source_suffix"] = ""  # furo's (sphinx-basic-ng's) buttons need it


def setup(app):
    """Sphinx hooks: the docstring filter, the signatures' named defaults, the tables' long literals, the links."""
    app.connect("autodoc-process-docstring", _escape_bars)
    app.connect("autodoc-process-signature", _name_defaults)
    app.connect("doctree-resolved", _breakable_literals)
    app.connect("html-page-context", _no_source_links)
