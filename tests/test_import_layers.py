"""Import layers: library modules never import the command-line helpers, and residual agents not the evaluation.

``ur3_gym.cliutil`` is the command-line layer (argument parsing, one-line errors, exit statuses); the checks that
library code shares live in ``ur3_gym.names`` and ``ur3_gym.quiet``. ``ur3_gym.residual`` builds its base from the
controllers' registry, so that the evaluation (which scores residual agents) and the residual agents do not import
each other.
"""

import ast
import pathlib
import subprocess
import sys

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parent.parent / "ur3_gym"
# The command-line layer: these may import ur3_gym.cliutil.
CLI_MODULES = {"ur3_gym.cliutil", "ur3_gym.evaluation.cli", "ur3_gym.training.cli"}
# Library modules that still import ur3_gym.cliutil, each for a reason that a later change removes; the test
# below fails when one of them stops, so that this set only shrinks. ur3_gym.evaluation re-exports its
# command line (main, build_parser) and parse_env_kwargs; runner imports check_env_id & co. from cliutil
# (ur3_gym.names has them: a one-line change).
STILL_IMPORTING_CLIUTIL = {"ur3_gym.evaluation", "ur3_gym.evaluation.runner"}


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: pathlib.Path) -> set[str]:
    """Every module an ``import`` anywhere in the file (functions included) names, relative ones resolved.

    ``from ur3_gym import cliutil`` counts as ``ur3_gym.cliutil`` (and ``ur3_gym``).
    """
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


LIBRARY_MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py")) if _module_name(p) not in CLI_MODULES}


def test_the_import_parser_sees_every_form():
    # The parser itself, on the CLI modules whose imports are known, so that the test below cannot pass blind.
    assert "ur3_gym.cliutil" in _imports(PACKAGE / "evaluation" / "cli.py")
    assert "ur3_gym.evaluation.policies" in _imports(PACKAGE / "evaluation" / "cli.py")
    assert len(LIBRARY_MODULES) > 30 and "ur3_gym.residual" in LIBRARY_MODULES


def test_library_modules_do_not_import_the_command_line_helpers():
    importing = {name for name, path in LIBRARY_MODULES.items() if "ur3_gym.cliutil" in _imports(path)}
    assert importing - STILL_IMPORTING_CLIUTIL == set(), "library modules importing ur3_gym.cliutil"
    assert STILL_IMPORTING_CLIUTIL - importing == set(), "no longer imports cliutil: drop it from the set"


def test_residual_does_not_import_the_evaluation():
    imported = _imports(PACKAGE / "residual.py")
    assert not {m for m in imported if m == "ur3_gym.evaluation" or m.startswith("ur3_gym.evaluation.")}


# Modules outside the evaluation and training packages (whose __init__ import their command lines): importing
# and using each pulls in neither the command-line layer nor, for the residual agents, the evaluation.
_STANDALONE = sorted(m for m in LIBRARY_MODULES if not m.startswith(("ur3_gym.evaluation", "ur3_gym.training")))


@pytest.mark.parametrize("module", _STANDALONE)
def test_importing_a_library_module_loads_no_command_line_helper(module):
    # The residual spec and base are built too: the import circle went through function-level imports there.
    use = (
        "from ur3_gym.residual import ResidualSpec, make_base; "
        "make_base(ResidualSpec('clik-dls:gain=10', 0.1), 'ur3', 0.04); "
        if module == "ur3_gym.residual"
        else ""
    )
    code = (
        f"import sys, importlib; importlib.import_module({module!r}); {use}"
        "print(sorted(m for m in sys.modules if m == 'ur3_gym.cliutil' or m.startswith('ur3_gym.evaluation')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", f"{module} loads {out.stdout.strip()}"
