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
CLI_MODULES = {"ur3_gym.cliutil", "ur3_gym.evaluation.cli", "ur3_gym.policies.cli", "ur3_gym.training.cli"}
# Library modules that still import ur3_gym.cliutil, each for a reason that a later change removes; the test
# below fails when one of them stops, so that this set only shrinks. ur3_gym.evaluation re-exports its
# command line (main, build_parser) and parse_env_kwargs.
STILL_IMPORTING_CLIUTIL = {"ur3_gym.evaluation"}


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
    assert "ur3_gym.policies.algorithms" in _imports(PACKAGE / "evaluation" / "cli.py")
    assert len(LIBRARY_MODULES) > 30 and "ur3_gym.policies.residual" in LIBRARY_MODULES


def test_library_modules_do_not_import_the_command_line_helpers():
    importing = {name for name, path in LIBRARY_MODULES.items() if "ur3_gym.cliutil" in _imports(path)}
    assert importing - STILL_IMPORTING_CLIUTIL == set(), "library modules importing ur3_gym.cliutil"
    assert STILL_IMPORTING_CLIUTIL - importing == set(), "no longer imports cliutil: drop it from the set"


# The layers of the package, from the ground up: a unit (a subpackage, or a module at the root) imports units of
# lower layers only, and units of one layer do not import each other. The root package (``ur3_gym``, which
# registers the envs), ``names`` (checks of what a user names) and the command-line layer sit outside.
LAYERS = [
    {"ur3_gym.kinematics", "ur3_gym.threads"},  # threads: torch's thread count, no import of the package
    {"ur3_gym.robots"},
    {"ur3_gym.tasks", "ur3_gym.realism", "ur3_gym.sim"},
    {"ur3_gym.env"},
    {"ur3_gym.estimation"},  # the command pipeline's model and the Kalman filter: the MPC's and the controllers'
    {"ur3_gym.mpc"},  # the MPC's QP, which the controllers' MPC solves
    {"ur3_gym.controllers", "ur3_gym.suites", "ur3_gym.video"},
    {"ur3_gym.policies"},
    {"ur3_gym.imitation"},
    {"ur3_gym.evaluation", "ur3_gym.training"},  # both sit on the policies; neither imports the other
]
OUTSIDE_THE_LAYERS = {"ur3_gym", "ur3_gym.names", "ur3_gym.cliutil"}


def _unit(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2])


def _layer(unit: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if unit in layer)


def test_every_unit_of_the_package_has_a_layer():
    units = {_unit(m) for m in LIBRARY_MODULES} | {_unit(m) for m in CLI_MODULES}
    placed = set().union(*LAYERS) | OUTSIDE_THE_LAYERS
    assert units - placed == set(), "a new subpackage or root module: give it a layer in LAYERS"
    assert placed - units == set(), "LAYERS names a unit that is gone"


def _imported_units(path: pathlib.Path) -> set[str]:
    # "from ur3_gym import kinematics" names ur3_gym.kinematics; the bare package ur3_gym is outside the layers.
    return {_unit(m) for m in _imports(path) if m.startswith("ur3_gym.")} - OUTSIDE_THE_LAYERS


@pytest.mark.parametrize("module", sorted(m for m in LIBRARY_MODULES if _unit(m) not in OUTSIDE_THE_LAYERS))
def test_a_module_imports_only_lower_layers(module):
    unit = _unit(module)
    wrong = sorted(u for u in _imported_units(LIBRARY_MODULES[module]) - {unit} if _layer(u) >= _layer(unit))
    assert not wrong, f"{module} (layer {_layer(unit)}) imports {wrong}: the same layer or one above"


def test_the_layer_check_can_fail():
    # The check above reads real imports: evaluation's runner imports the policies (below it), and were the
    # policies to import the evaluation, the check would name it.
    assert "ur3_gym.policies" in _imported_units(PACKAGE / "evaluation" / "runner.py")
    assert _layer("ur3_gym.evaluation") > _layer("ur3_gym.policies")


def test_no_import_circle_between_units():
    graph = {}
    for module, path in LIBRARY_MODULES.items():
        graph.setdefault(_unit(module), set()).update(_imported_units(path) - {_unit(module)})
    seen, stack = set(), []

    def visit(unit):
        if unit in stack:
            raise AssertionError(f"import circle: {' -> '.join(stack[stack.index(unit):] + [unit])}")
        if unit in seen:
            return
        stack.append(unit)
        for other in sorted(graph.get(unit, ())):
            visit(other)
        stack.pop()
        seen.add(unit)

    for unit in sorted(graph):
        visit(unit)


def test_no_module_imports_another_modules_private_name():
    found = []
    for module, path in {**LIBRARY_MODULES, **{m: _path(m) for m in CLI_MODULES}}.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("ur3_gym"):
                found += [f"{module}: {node.module}.{a.name}" for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__")]  # fmt: skip
    assert found == [], "private names imported from another module (make them public where they are shared)"


def _path(module: str) -> pathlib.Path:
    path = PACKAGE.parent / (module.replace(".", "/") + ".py")
    return path if path.is_file() else path.with_suffix("") / "__init__.py"


# Modules outside the evaluation and training packages (whose __init__ import their command lines): importing
# and using each pulls in neither the command-line layer nor, for the residual agents, the evaluation.
_STANDALONE = sorted(m for m in LIBRARY_MODULES if not m.startswith(("ur3_gym.evaluation", "ur3_gym.training")))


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
