"""Every float comparison of the tests holds on any CPU and library build: no tolerance below its floor.

A compiled kernel rounds by the CPU it runs on (onnxruntime, torch and numpy's BLAS pick their kernels by the
instructions the machine has; MuJoCo and PyBullet are built by other compilers on other platforms), so a value
that one machine computes to the last bit differs on the next in its last bits. The floors, for a comparison of
such a value with a stored one or with another runtime's:

* float32 inference (onnxruntime, torch, TorchScript, an SB3 or student model): relative 1e-4;
* float64 (numpy, the physics engines): relative 1e-12, as the stored v0 replays.

Bit-for-bit checks (``==``, ``assert_array_equal``) stay where the project promises them: the same seed twice on
one machine, in two processes. The scan reads every ``rel=`` / ``abs=`` / ``atol=`` / ``rtol=`` of the tests'
comparisons (``pytest.approx``, ``np.testing.assert_allclose``, ``np.allclose``, ``np.isclose``, ``math.isclose``;
a comparison with the library's default tolerance is not read) and the differences bounded by hand (``abs(a - b) <
1e-15``, held to the float64 floor):
a comparison in a test that touches a float32 runtime must allow at least 1e-4 (its largest tolerance), any other
at least 1e-12. A comparison that may be tighter (the same kernels on the same inputs in one process, or a value
the runtime only stores, never computes) says why in a comment that starts ``# tolerance:``, on the line above
the comparison or on its own lines.
"""

from __future__ import annotations

import ast
import pathlib
import re

TESTS = pathlib.Path(__file__).resolve().parent
FLOAT32_FLOOR = 1e-4
FLOAT64_FLOOR = 1e-12
TOLERANCE_KEYWORDS = ("rel", "abs", "atol", "rtol", "rel_tol", "abs_tol")
COMPARISONS = ("approx", "assert_allclose", "allclose", "isclose")
# What a test's source names when it computes with a float32 runtime: onnxruntime and ONNX files, torch and
# TorchScript, SB3's algorithms and the students (their networks are torch's).
FLOAT32_RUNTIME = re.compile(
    r"onnx|torchscript|torch\.|\.zip\b|\bPPO\b|\bSAC\b|\bTD3\b|\bBC\b|\bDAgger\b|load_network|\"(?:ppo|sac|td3|bc|dagger):"
    r"|f\"(?:ppo|sac|td3|bc|dagger):|make_student"
)
NOTE = "# tolerance:"


def _call_name(call: ast.Call) -> str:
    func = call.func
    return func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""


def _tolerances(call: ast.Call) -> list[float] | None:
    """The call's literal tolerances, or None where one is not a literal (a computed tolerance is not checked)."""
    values = []
    for keyword in call.keywords:
        if keyword.arg in TOLERANCE_KEYWORDS:
            try:
                values.append(float(ast.literal_eval(keyword.value)))
            except (ValueError, TypeError, SyntaxError):
                return None
    return values


def violations(source: str, name: str = "<test>") -> list[str]:
    """The comparisons of ``source`` (a test module) below their floor without a ``# tolerance:`` note."""
    lines = source.splitlines()
    found = []
    for fn in ast.walk(ast.parse(source)):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        floor = FLOAT32_FLOOR if FLOAT32_RUNTIME.search(ast.get_source_segment(source, fn) or "") else FLOAT64_FLOOR
        for call in ast.walk(fn):
            if not isinstance(call, ast.Call) or _call_name(call) not in COMPARISONS:
                continue
            tolerances = _tolerances(call)
            if not tolerances or max(tolerances) >= floor:
                continue
            span = lines[max(call.lineno - 2, 0) : call.end_lineno or call.lineno]  # the line above and the call's
            if any(NOTE in line for line in span):
                continue
            found.append(f"{name}:{call.lineno} {fn.name}: largest tolerance {max(tolerances):g} < {floor:g}: "
                         f"{lines[call.lineno - 1].strip()}")  # fmt: skip
        found += _bare_bounds(fn, lines, name)
    return found


def _bare_bounds(fn, lines: list[str], name: str) -> list[str]:
    """``abs(a - b) < 1e-15`` and its kin: a difference bounded by a literal below the float64 floor, unnoted.

    A bound of a difference is a tolerance written by hand; one below 1e-12 holds on one machine only (a single
    path and a vectorised one differ in the last bits on other instructions). Bounds of physical errors above the
    floor are the tests' own thresholds, not tolerances, and pass.
    """
    found = []
    for node in ast.walk(fn):
        if not (isinstance(node, ast.Compare) and len(node.ops) == 1 and isinstance(node.ops[0], (ast.Lt, ast.LtE))):
            continue
        try:
            bound = float(ast.literal_eval(node.comparators[0]))
        except (ValueError, TypeError, SyntaxError):
            continue
        left = ast.unparse(node.left)
        if "abs(" in left and "-" in left and 0 < bound < FLOAT64_FLOOR:
            span = lines[max(node.lineno - 2, 0) : node.end_lineno or node.lineno]
            if not any(NOTE in line for line in span):
                found.append(f"{name}:{node.lineno} {fn.name}: a difference bounded by {bound:g} < "
                             f"{FLOAT64_FLOOR:g}: {lines[node.lineno - 1].strip()}")  # fmt: skip
    return found


def test_no_test_compares_a_float_below_its_floor():
    found = []
    for path in sorted(TESTS.glob("test_*.py")):
        found += violations(path.read_text(), path.name)
    assert not found, "tolerances below their floor (raise them, or say why with '# tolerance:'):\n" + "\n".join(found)


def test_the_scan_catches_a_tight_float32_comparison_and_accepts_a_noted_one():
    tight = (
        "def test_x(onnx_file):\n"
        "    a = load_network(onnx_file, 'onnx').predict(obs)[0]\n"
        "    assert a == pytest.approx(b, rel=1e-5)\n"
    )
    assert len(violations(tight)) == 1
    assert not violations(tight.replace("rel=1e-5", "rel=1e-4"))
    assert not violations(tight.replace("rel=1e-5)", "rel=1e-5)  # tolerance: one session, the same kernels"))
    # Without a float32 runtime the float64 floor applies; rtol=0 beside a wide atol is not a violation.
    plain = ("def test_y():\n    np.testing.assert_allclose(a, b, rtol=1e-13)\n"
             "    np.testing.assert_allclose(a, b, rtol=0, atol=1e-3)\n")
    assert [v.split(" ")[0] for v in violations(plain)] == ["<test>:2"]
    # A hand-written bound of a difference below the float64 floor; a bound of an error above it is a threshold.
    bare = "def test_z():\n    assert abs(a - b) < 1e-15\n    assert np.abs(err).max() < 1e-15\n    assert x < 1e-3\n"
    assert [v.split(" ")[0] for v in violations(bare)] == ["<test>:2"]
