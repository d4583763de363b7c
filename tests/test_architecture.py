"""Size limits of docs/architecture.md: no module over MAX_MODULE_LINES lines and no
function over MAX_FUNCTION_LINES lines (signature, docstring and body), outside the
compiled kernel (iacli/dynamics/kernel.py, whose numba functions are long by design).

ALLOWED lists today's offenders with their size today as a ceiling: a new offender, an
offender that grows, or an entry that is no longer needed fails the test, so the list can
only shrink (issue 16). The import layers are checked by ``lint-imports`` (pyproject.toml).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "iacli"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80
EXEMPT = {"iacli/dynamics/kernel.py"}   # the compiled kernel (numba), see the docstring

# Today's offenders -> their size today (lines). Remove an entry when its module or
# function is split; never raise a number. TODO(issue 16): split them.
ALLOWED: dict[str, int] = {
    # modules
    # grown by the momentum form (issue 11) in the session that added this test, raised
    # here explicitly rather than silently; split them next (TODO(issue 16)):
    "iacli/dynamics/exact.py": 984,          # being edited on main
    "iacli/logs/rosbag.py": 740,             # ROS 1 scan + rosbag2 + sqlite salvage
    "iacli/simulation.py": 1124,             # being edited on main; to simulation/
    # functions
    "iacli/calibration/membership.py::level2": 128,
    "iacli/cli/calibrate.py::calibrate": 105,   # option declarations are half of it
    "iacli/config/parse.py::parse_config": 93,           # velocity_error (issue 11)
    "iacli/detection/detector.py::Detector._prepare": 82,      # need_qdd (issue 11)
    "iacli/detection/momentum.py::MomentumEnvelope.push_rows": 104,   # issue 11
    "iacli/config_write.py::dump_config": 116,      # detection.form (issue 11)
    "iacli/detection/detector.py::Detector.run": 155,          # the momentum branch
    "iacli/dynamics/envelope.py::torque_envelope": 96,
    "iacli/dynamics/exact.py::exact_bounds": 91,
    "iacli/dynamics/exact.py::_interval_qdd": 116,
    "iacli/dynamics/ianea.py::ianea_bounds": 112,
    "iacli/simulation.py::simulate": 153,
    "iacli/simulation.py::_control_loop": 86,
    "iacli/simulation.py::_self_checks": 90,
}


def _functions(tree: ast.AST, prefix: str = "") -> list[tuple[str, int]]:
    """(qualified name, lines) of every function and method, nested ones included."""
    out: list[tuple[str, int]] = []
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            name = f"{prefix}{node.name}"
            if not isinstance(node, ast.ClassDef):
                assert node.end_lineno is not None
                out.append((name, node.end_lineno - node.lineno + 1))
            out += _functions(node, f"{name}.")
        else:
            out += _functions(node, prefix)
    return out


def measure(max_module: int = MAX_MODULE_LINES, max_function: int = MAX_FUNCTION_LINES
            ) -> dict[str, int]:
    """Everything over the limits: ``path`` or ``path::function`` -> lines."""
    over: dict[str, int] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel in EXEMPT:
            continue
        text = path.read_text(encoding="utf-8")
        n = len(text.splitlines())
        if n > max_module:
            over[rel] = n
        for name, lines in _functions(ast.parse(text)):
            if lines > max_function:
                over[f"{rel}::{name}"] = lines
    return over


def _problems(over: dict[str, int], allowed: dict[str, int]) -> list[str]:
    new = [f"{k}: {v} lines (new; split it)" for k, v in over.items() if k not in allowed]
    grown = [f"{k}: {v} lines > {allowed[k]} allowed (it grew; split it)"
             for k, v in over.items() if k in allowed and v > allowed[k]]
    stale = [f"{k}: no longer over the limit: remove it from ALLOWED"
             for k in allowed if k not in over]
    return new + grown + stale


def test_modules_and_functions_stay_small() -> None:
    problems = _problems(measure(), ALLOWED)
    assert not problems, "\n".join(problems)


def test_the_check_can_fail() -> None:
    """Lower limits flag more than the allow-list; a grown offender is flagged too."""
    assert _problems(measure(max_module=300, max_function=40), ALLOWED)
    over = measure()
    assert over, "the allow-list is empty: drop this test's second half"
    key = next(iter(over))
    assert _problems({**over, key: over[key] + 1}, ALLOWED)
    assert _problems(over, {k: v for k, v in ALLOWED.items() if k != key})
