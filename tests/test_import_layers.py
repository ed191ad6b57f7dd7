"""Import layers: the package's units stand in layers, with no circle, and no library module imports the CLI.

``ur3_gym.cliutil`` is the command-line layer (argument parsing, one-line errors, exit statuses); the checks that
library code shares live in ``ur3_gym.names`` and ``ur3_gym.sim.quiet``. ``ur3_gym.policies.residual`` builds its
base from the controllers' registry, so that the evaluation (which scores residual agents) and the residual agents
do not import each other.
"""

import ast
import pathlib
import subprocess
import sys

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parent.parent / "ur3_gym"
# The command-line layer: these may import ur3_gym.cliutil.
CLI_MODULES = {"ur3_gym.cliutil", "ur3_gym.evaluation.cli", "ur3_gym.leaderboard.cli", "ur3_gym.policies.cli",
               "ur3_gym.training.cli"}
# Library modules that still import ur3_gym.cliutil, each for a reason that a later change removes; the test
# below fails when one of them stops, so that this set only shrinks. ur3_gym.evaluation re-exports its
# command line (main, build_parser) and parse_env_kwargs.
STILL_IMPORTING_CLIUTIL = {"ur3_gym.evaluation"}


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _path(module: str) -> pathlib.Path:
    path = PACKAGE.parent / (module.replace(".", "/") + ".py")
    return path if path.is_file() else path.with_suffix("") / "__init__.py"


def _imports(path: pathlib.Path, source: str | None = None) -> set[str]:
    """Every module an ``import`` anywhere in the file (functions included) names, relative ones resolved.

    A name of the package is the module it imports: ``from ur3_gym import cliutil`` is ``ur3_gym.cliutil``,
    ``from ur3_gym import ENV_IDS`` the root ``ur3_gym`` and ``from ur3_gym.policies.specs import make_policy``
    ``ur3_gym.policies.specs``; a package a module is in is not counted (Python runs it first, whoever imports).
    Other names stay as written. ``source`` stands for the file's text (the checks' own tests).
    """
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text() if source is None else source, str(path))):
        if isinstance(node, ast.Import):
            found.update(_package_module(alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.update(_package_module(f"{base}.{alias.name}") for alias in node.names)
    return found


def _package_module(name: str) -> str:
    """The module of the package that ``name`` (a module, or a name in one) is, or ``name`` outside the package."""
    if name.split(".")[0] != PACKAGE.name:
        return name
    module = name
    while module and not _path(module).is_file():
        module = module.rpartition(".")[0]
    return module or name


LIBRARY_MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py")) if _module_name(p) not in CLI_MODULES}


def test_the_import_parser_sees_every_form():
    # The parser itself, on the CLI modules whose imports are known, so that the test below cannot pass blind.
    assert "ur3_gym.cliutil" in _imports(PACKAGE / "evaluation" / "cli.py")
    assert "ur3_gym.policies.algorithms" in _imports(PACKAGE / "evaluation" / "cli.py")
    assert len(LIBRARY_MODULES) > 30 and "ur3_gym.policies.residual" in LIBRARY_MODULES


def test_library_modules_do_not_import_the_command_line_helpers():
    importing = {name for name, path in LIBRARY_MODULES.items() if "ur3_gym.cliutil" in _imports(path)}
    assert importing - STILL_IMPORTING_CLIUTIL == set(), "library modules importing ur3_gym.cliutil"
    assert STILL_IMPORTING_CLIUTIL - importing == set(), "no longer imports cliutil: drop it from the set"


# The layers of the package, from the ground up: a unit (a subpackage, or a module at the root) imports units of
# lower layers only, and units of one layer do not import each other. Every unit has its layer, the root package
# and the command-line helpers included.
LAYERS = [
    # errors: the failures the command lines report; threads: torch's thread count; records: the evaluation's
    # records and the run folder, which every layer above reads or writes; none imports the package
    {"ur3_gym.errors", "ur3_gym.kinematics", "ur3_gym.records", "ur3_gym.threads"},
    {"ur3_gym.robots"},
    {"ur3_gym.tasks", "ur3_gym.sim"},
    # The root registers the tasks' envs. Every module runs it first, so it imports nothing above them at import
    # time; what it exports from above (evaluate_policy) is imported on first read (ROOT_LAZY_EXPORTS).
    {"ur3_gym"},
    {"ur3_gym.names"},  # checks of what a user names: env ids (the root's), kwargs, backends, close matches
    {"ur3_gym.realism"},
    {"ur3_gym.cliutil"},  # the command lines' helpers; no library module imports it (the test above)
    {"ur3_gym.env"},
    {"ur3_gym.estimation"},  # the command pipeline's model and the Kalman filter: the MPC's and the controllers'
    {"ur3_gym.mpc"},  # the MPC's QP, which the controllers' MPC solves
    {"ur3_gym.controllers", "ur3_gym.suites", "ur3_gym.video"},
    {"ur3_gym.policies"},
    {"ur3_gym.imitation"},
    {"ur3_gym.evaluation", "ur3_gym.training"},  # both sit on the policies; neither imports the other
    {"ur3_gym.leaderboard"},  # the leaderboard and its studies score with the evaluation and train with the training
]
ALL_MODULES = {**LIBRARY_MODULES, **{m: _path(m) for m in CLI_MODULES}}


def _unit(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2])


def _layer(unit: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if unit in layer)


def test_every_unit_of_the_package_has_a_layer():
    units = {_unit(m) for m in ALL_MODULES}
    placed = set().union(*LAYERS)
    assert units - placed == set(), "a new subpackage or root module: give it a layer in LAYERS"
    assert placed - units == set(), "LAYERS names a unit that is gone"


def _imported_units(path: pathlib.Path, source: str | None = None) -> set[str]:
    return {_unit(m) for m in _imports(path, source) if m.split(".")[0] == PACKAGE.name}


def _above(module: str, source: str | None = None) -> list[str]:
    """The units that ``module`` imports on its own layer or above it (none, where the layers hold)."""
    unit = _unit(module)
    return sorted(u for u in _imported_units(_path(module), source) - {unit} if _layer(u) >= _layer(unit))


@pytest.mark.parametrize("module", sorted(ALL_MODULES))
def test_a_module_imports_only_lower_layers(module):
    wrong = _above(module)
    assert not wrong, f"{module} (layer {_layer(_unit(module))}) imports {wrong}: the same layer or one above"


def test_the_layer_check_can_fail():
    # The check above reads real imports: evaluation's runner imports the policies (below it), and were the
    # policies to import the evaluation, the check would name it.
    assert "ur3_gym.policies" in _imported_units(PACKAGE / "evaluation" / "runner.py")
    assert _layer("ur3_gym.evaluation") > _layer("ur3_gym.policies")
    # A function's import counts as one at the top: the root's evaluate_policy that imported the evaluation in
    # its body, and the command lines' helpers that imported the policies' PolicyFailure, are arrows up.
    in_a_function = "def evaluate_policy(policy):\n    from ur3_gym.evaluation import evaluate\n"
    assert _above("ur3_gym", in_a_function) == ["ur3_gym.evaluation"]
    assert _above("ur3_gym.cliutil", "from ur3_gym.policies.user import PolicyFailure\n") == ["ur3_gym.policies"]
    assert _above("ur3_gym.names", "from ur3_gym import ENV_IDS, kinematics\n") == []  # the root is below names


# What the root exports from the layers above it: name -> the module that defines it (the root's _LAZY_EXPORTS).
ROOT_LAZY_EXPORTS = {"evaluate_policy": "ur3_gym.evaluation.quick"}


def test_the_roots_exports_from_above_are_imported_on_first_read():
    import importlib

    import ur3_gym

    assert ur3_gym._LAZY_EXPORTS == ROOT_LAZY_EXPORTS
    for name, module in ROOT_LAZY_EXPORTS.items():
        assert _layer(_unit(module)) > _layer("ur3_gym"), f"{module} is below the root: import {name} at the top"
        assert getattr(ur3_gym, name) is getattr(importlib.import_module(module), name)
        assert name in ur3_gym.__all__ and name in dir(ur3_gym)
    with pytest.raises(AttributeError, match="has no attribute 'evaluate_polic'"):
        ur3_gym.evaluate_polic  # noqa: B018
    code = ("import sys, ur3_gym; from ur3_gym import *; "
            f"print(sorted(m for m in sys.modules if m in {sorted(set(ROOT_LAZY_EXPORTS.values()))!r}))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    # "from ur3_gym import *" reads every name of __all__, the lazy ones included: only then are they imported.
    assert out.stdout.strip() == str(sorted(set(ROOT_LAZY_EXPORTS.values())))
    code = "import sys, ur3_gym; print(sorted(m for m in sys.modules if m.startswith('ur3_gym.evaluation')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", "import ur3_gym loads the evaluation"


def _circle(graph: dict[str, set[str]]) -> list[str] | None:
    """An import circle of ``graph`` (node -> the nodes it imports) as ``[a, b, ..., a]``, or None."""
    seen, stack = set(), []

    def visit(node):
        if node in stack:
            return [*stack[stack.index(node) :], node]
        if node in seen:
            return None
        stack.append(node)
        for other in sorted(graph.get(node, ())):
            found = visit(other)
            if found:
                return found
        stack.pop()
        seen.add(node)
        return None

    return next(filter(None, (visit(node) for node in sorted(graph))), None)


def test_the_circle_check_can_fail():
    assert _circle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert _circle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None
    # The circle the policies had: the algorithm table imported the students' module for their classes, which
    # imports the table's activations.
    source = "def algorithm_class(name):\n    from ur3_gym.policies import students\n"
    graph = _module_graph("ur3_gym.policies")
    graph["ur3_gym.policies.algorithms"] = {m for m in _imports(_path("ur3_gym.policies.algorithms"), source)
                                            if m in graph}  # fmt: skip
    assert _circle(graph) == ["ur3_gym.policies.algorithms", "ur3_gym.policies.students", "ur3_gym.policies.algorithms"]


def test_no_import_circle_between_units():
    graph = {}
    for module, path in ALL_MODULES.items():
        graph.setdefault(_unit(module), set()).update(_imported_units(path) - {_unit(module)})
    circle = _circle(graph)
    assert circle is None, f"import circle: {' -> '.join(circle)}"


def _module_graph(unit: str) -> dict[str, set[str]]:
    """The modules of ``unit`` and, for each, the ones of ``unit`` it imports (anywhere in it)."""
    modules = {m: path for m, path in ALL_MODULES.items() if _unit(m) == unit}
    return {m: {other for other in _imports(path) if other in modules and other != m} for m, path in modules.items()}


PACKAGES = sorted(u for u in set().union(*LAYERS) if (PACKAGE.parent / u.replace(".", "/")).is_dir())


@pytest.mark.parametrize("unit", PACKAGES)
def test_no_import_circle_inside_a_package(unit):
    circle = _circle(_module_graph(unit))
    assert circle is None, f"import circle: {' -> '.join(circle)}"


def test_no_module_imports_another_modules_private_name():
    found = []
    for module, path in ALL_MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("ur3_gym"):
                found += [f"{module}: {node.module}.{a.name}" for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__")]  # fmt: skip
    assert found == [], "private names imported from another module (make them public where they are shared)"


# Modules outside the evaluation and training packages (whose __init__ import their command lines) and the
# leaderboard above them: importing and using each pulls in neither the command-line layer nor, for the residual
# agents, the evaluation.
_STANDALONE = sorted(m for m in LIBRARY_MODULES
                     if not m.startswith(("ur3_gym.evaluation", "ur3_gym.training", "ur3_gym.leaderboard")))


@pytest.mark.parametrize("module", _STANDALONE)
def test_importing_a_library_module_loads_no_command_line_helper(module):
    # The residual spec and base are built too: the import circle went through function-level imports there.
    use = (
        "from ur3_gym.policies.residual import ResidualSpec, make_base; "
        "make_base(ResidualSpec('clik-dls:gain=10', 0.1), 'ur3', 0.04); "
        if module == "ur3_gym.policies.residual"
        else ""
    )
    code = (
        f"import sys, importlib; importlib.import_module({module!r}); {use}"
        "print(sorted(m for m in sys.modules if m == 'ur3_gym.cliutil' or m.startswith('ur3_gym.evaluation')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", f"{module} loads {out.stdout.strip()}"
