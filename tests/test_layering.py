"""The layering of DESIGN.md: each package imports only the packages below it, nothing upwards.

    bench/ -> reports/ -> store/ -> metrics/, geometry/
    bench/ -> methods/ -> metrics/, geometry/;  bench/ -> store/;  metrics/ -> geometry/
"""
import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ALLOWED = {
    "geometry": {"geometry"},
    "metrics": {"metrics", "geometry"},
    "store": {"store", "metrics", "geometry"},
    "methods": {"methods", "metrics", "geometry"},
    "reports": {"reports", "store", "metrics", "geometry"},
    "bench": {"bench", "reports", "store", "methods", "metrics", "geometry"},
}


def _imported_packages(path: Path) -> set[str]:
    """The top-level packages of ours that a file imports (at top level or inside functions)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found & set(ALLOWED)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_a_package_imports_only_the_packages_below_it(package):
    wrong = {str(f.relative_to(REPO)): sorted(_imported_packages(f) - ALLOWED[package])
             for f in sorted((REPO / package).rglob("*.py"))}
    assert {f: w for f, w in wrong.items() if w} == {}


MAX_FUNCTION_LINES = 80  # a function longer than a screen does more than one thing (issue 30)


def test_no_function_of_ours_is_longer_than_a_screen():
    long = []
    for package in ALLOWED:
        for path in sorted((REPO / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_FUNCTION_LINES:
                        long.append(f"{path.relative_to(REPO)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, long
