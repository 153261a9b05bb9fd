"""controller/ is pure numerics: it imports nothing that does I/O, reads clocks or draws
random numbers, and nothing else of the project."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "controller"
ALLOWED = {
    "__future__",
    "math",
    "typing",
    "dataclasses",
    "enum",
    "collections",
    "numpy",
    "controller",
}


@pytest.mark.parametrize("path", sorted(PACKAGE.glob("*.py")), ids=lambda p: p.name)
def test_controller_imports_only_numerics(path: Path) -> None:
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""]
        else:
            continue
        for name in names:
            assert name.split(".")[0] in ALLOWED, f"{path.name} imports {name}"
        if isinstance(node, ast.ImportFrom) and node.module == "numpy":
            assert all(alias.name != "random" for alias in node.names)
    assert "np.random" not in path.read_text()
