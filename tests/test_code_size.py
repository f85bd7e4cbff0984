"""Rooms a newcomer can hold in the head: no module of smatui over 600 lines, no function over 80.

A longer function is split into named steps, a longer module into modules with one job each
(docs/architecture.md says where things go).
"""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "smatui"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _modules():
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def test_the_package_has_modules_to_check():
    assert len(_modules()) > 50


def test_no_module_is_over_600_lines():
    long = [
        f"{p.relative_to(PACKAGE.parent)}: {n}"
        for p in _modules()
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    ]
    assert not long, "split these modules by concern:\n" + "\n".join(long)


def test_no_function_is_over_80_lines():
    long = []
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno} {node.name}: {n} lines")
    assert not long, "split these functions into named steps:\n" + "\n".join(long)
