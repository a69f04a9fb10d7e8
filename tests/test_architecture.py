"""planner/ is the pure numerical core: no web, api or I/O imports (docs/architecture.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PLANNER = Path(__file__).resolve().parents[1] / "planner"
FORBIDDEN = {
    "fastapi",
    "starlette",
    "pydantic",
    "pydantic_settings",
    "httpx",
    "uvicorn",
    "api",
    "sqlite3",
    "requests",
    "socket",
    "tqdm",
    "matplotlib",
}


def _imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


@pytest.mark.parametrize("path", sorted(PLANNER.glob("*.py")), ids=lambda p: p.name)
def test_planner_module_is_pure(path: Path) -> None:
    assert not (_imported_roots(path) & FORBIDDEN)


def test_planner_does_no_file_io() -> None:
    for path in PLANNER.glob("*.py"):
        text = path.read_text()
        assert "open(" not in text.replace("# open(", ""), path.name
