"""List the functions over 60 lines and the modules over 500 lines (CONTRIBUTING's limits).

    python scripts/check_limits.py [PATH ...]     # default: workbench/ benchmarks/ scripts/ examples/

A function's length runs from its ``def`` (decorators excluded) to its last line, docstring
included; a module's is its number of lines. Prints one offender per line, longest first, and
exits 1 if there is any.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

MAX_FUNCTION_LINES = 60
MAX_MODULE_LINES = 500


def offenders(paths: list[Path]) -> list[tuple[int, str]]:
    """``(lines, "path:line name")`` of every function and module over its limit under ``paths``."""
    found = []
    for path in sorted(p for root in paths for p in ([root] if root.is_file() else root.rglob("*.py"))):
        text = path.read_text(encoding="utf-8")
        n_lines = len(text.splitlines())
        if n_lines > MAX_MODULE_LINES:
            found.append((n_lines, f"{path}: module, {n_lines} lines (limit {MAX_MODULE_LINES})"))
        for node in ast.walk(ast.parse(text, filename=str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    found.append((length, f"{path}:{node.lineno} {node.name}, {length} lines "
                                          f"(limit {MAX_FUNCTION_LINES})"))
    return sorted(found, key=lambda item: -item[0])


def main(argv: list[str]) -> int:
    root = Path(__file__).resolve().parents[1]
    paths = [Path(a) for a in argv] or [root / p for p in ("workbench", "benchmarks", "scripts", "examples")]
    found = offenders(paths)
    for _, line in found:
        print(line)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
