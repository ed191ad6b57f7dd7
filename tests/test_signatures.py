"""No function of ``ur3_gym`` takes more than 8 parameters: a longer list is a settings object waiting to be named.

The package's source is walked with ``ast``: every ``def`` counts its parameters (positional, keyword-only,
``*args`` and ``**kwargs``; a method's ``self`` or ``cls`` aside). A dataclass's ``__init__`` is generated, not
written, so its fields never count. The functions that still take more are listed below with the reason; the
list only shrinks: an entry whose function now takes 8 or fewer (or is gone) fails the test until it is removed.

The same holds for modules: none is longer than 600 lines, past which a module holds more than one concept (a
longer one becomes a package, or gives a concept a module beside it).
"""

import ast
import pathlib

import ur3_gym

MAX_PARAMETERS = 8
MAX_MODULE_LINES = 600
PACKAGE = pathlib.Path(ur3_gym.__file__).parent

# "path/in/package.py:Qualified.name" -> why it still takes more than MAX_PARAMETERS.
ALLOWED: dict[str, str] = {}


def _parameters(node: ast.FunctionDef | ast.AsyncFunctionDef, in_class: bool) -> list[str]:
    args = node.args
    names = [a.arg for a in (*args.posonlyargs, *args.args, *args.kwonlyargs)]
    names += [a.arg for a in (args.vararg, args.kwarg) if a is not None]
    static = any(isinstance(d, ast.Name) and d.id == "staticmethod" for d in node.decorator_list)
    if in_class and not static and names and names[0] in ("self", "cls"):
        names = names[1:]
    return names


def _functions(tree: ast.AST, prefix: str = "", in_class: bool = False):
    """(qualified name, parameter names) of every ``def`` under ``tree``, nested ones included."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.ClassDef):
            yield from _functions(node, f"{prefix}{node.name}.", in_class=True)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield f"{prefix}{node.name}", _parameters(node, in_class)
            yield from _functions(node, f"{prefix}{node.name}.<locals>.", in_class=False)
        else:
            yield from _functions(node, prefix, in_class)


def _long_signatures() -> dict[str, int]:
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        where = path.relative_to(PACKAGE).as_posix()
        for name, params in _functions(ast.parse(path.read_text(), filename=str(path))):
            if len(params) > MAX_PARAMETERS:
                found[f"{where}:{name}"] = len(params)
    return found


def test_no_function_takes_more_than_eight_parameters():
    long = _long_signatures()
    new = {name: n for name, n in long.items() if name not in ALLOWED}
    assert not new, f"more than {MAX_PARAMETERS} parameters (group them in a settings object): {new}"


def test_the_allowed_list_only_shrinks():
    long = _long_signatures()
    fixed = sorted(name for name in ALLOWED if name not in long)
    assert not fixed, f"now at most {MAX_PARAMETERS} parameters or gone: remove them from ALLOWED: {fixed}"


def test_the_walk_counts_what_a_call_can_pass():
    source = '''
def nine(a, b, c, d, e, f, g, h, i): ...
def starred(a, *args, b, **kwargs): ...
class K:
    def method(self, a, b, c, d, e, f, g, h): ...
    @staticmethod
    def static(self, a, b, c, d, e, f, g, h): ...
    def outer(self):
        def inner(a, b, c, d, e, f, g, h, i): ...
'''
    counted = {name: len(params) for name, params in _functions(ast.parse(source))}
    assert counted == {"nine": 9, "starred": 4, "K.method": 8, "K.static": 9, "K.outer": 0,
                       "K.outer.<locals>.inner": 9}  # fmt: skip
    # The configs are dataclasses: their fields are no function's parameters.
    assert "training/plan.py:TrainConfig.__init__" not in _long_signatures()
    assert "evaluation/runner.py:evaluate" not in _long_signatures()


def _long_modules(package: pathlib.Path = PACKAGE) -> dict[str, int]:
    found = {}
    for path in sorted(package.rglob("*.py")):
        lines = len(path.read_text().splitlines())
        if lines > MAX_MODULE_LINES:
            found[path.relative_to(package).as_posix()] = lines
    return found


def test_no_module_is_longer_than_600_lines():
    long = _long_modules()
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them along their concepts): {long}"


def test_the_module_length_check_can_fail(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "short.py").write_text("x = 1\n" * MAX_MODULE_LINES)
    (tmp_path / "sub" / "long.py").write_text("x = 1\n" * (MAX_MODULE_LINES + 1))
    assert _long_modules(tmp_path) == {"sub/long.py": MAX_MODULE_LINES + 1}
