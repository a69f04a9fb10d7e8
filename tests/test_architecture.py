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
    "dask",  # a sweep's cluster is the edge's (api.sweeps); planner.sim.sweeps is the seam
    "distributed",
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


@pytest.mark.parametrize(
    "path", sorted(PLANNER.rglob("*.py")), ids=lambda p: str(p.relative_to(PLANNER))
)
def test_planner_module_is_pure(path: Path) -> None:
    assert not (_imported_roots(path) & FORBIDDEN)


def test_planner_does_no_file_io() -> None:
    for path in PLANNER.rglob("*.py"):
        text = path.read_text()
        assert "open(" not in text.replace("# open(", ""), path.name


ROLES = ("model", "planning", "estimation", "control", "sim")
ALLOWED = {
    "model": set(),
    "planning": {"model"},
    "estimation": {"model"},
    "control": {"model", "planning", "estimation"},
    "sim": {"model", "planning", "estimation", "control"},
}
"""Which roles each role may import: dependencies point one way, towards the model
(planner/__init__.py)."""


def _planner_roles(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    used: set[str] = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "planner" and len(parts) > 1 and parts[1] in ROLES:
                used.add(parts[1])
    return used


def test_every_planner_module_lives_in_a_role_package() -> None:
    loose = [p.name for p in PLANNER.glob("*.py") if p.name != "__init__.py"]
    assert loose == []
    assert {p.name for p in PLANNER.iterdir() if (p / "__init__.py").exists()} == set(ROLES)


@pytest.mark.parametrize("role", ROLES)
def test_roles_import_only_towards_the_model(role: str) -> None:
    for path in (PLANNER / role).rglob("*.py"):
        stray = _planner_roles(path) - ALLOWED[role] - {role}
        assert not stray, f"planner/{role}/{path.name} imports {sorted(stray)}"


MAX_MODULE_LINES = 400
"""A module is read in one sitting: none in planner/ or api/ is longer (docs/architecture.md)."""


@pytest.mark.parametrize("package", ["planner", "api"])
def test_no_module_is_over_400_lines(package: str) -> None:
    root = PLANNER.parent / package
    long = {
        str(p.relative_to(root.parent)): n
        for p in root.rglob("*.py")
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert long == {}
