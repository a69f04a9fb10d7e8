"""planner/ is the pure numerical core: no web, api or I/O imports; roadheader_client (the client
distribution's package, client/) needs httpx and pydantic alone (docs/architecture.md)."""

from __future__ import annotations

import ast
import sys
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
    "roadheader_client",  # the wire models are pydantic's: the edge converts to and from them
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


CLIENT = PLANNER.parent / "client" / "roadheader_client"
CLIENT_MAY_IMPORT = {"httpx", "pydantic", "pydantic_core", "roadheader_client"}
"""What the client's package imports besides the standard library: its distribution requires
httpx and pydantic alone (pydantic_core is pydantic's own), not the planner or the service."""


@pytest.mark.parametrize(
    "path", sorted(CLIENT.rglob("*.py")), ids=lambda p: str(p.relative_to(CLIENT))
)
def test_client_module_needs_httpx_and_pydantic_alone(path: Path) -> None:
    stray = _imported_roots(path) - CLIENT_MAY_IMPORT - sys.stdlib_module_names
    assert not stray, f"roadheader_client/{path.relative_to(CLIENT)} imports {sorted(stray)}"


MAX_MODULE_LINES = 400
"""A module is read in one sitting: none in planner/, api/ or roadheader_client/ is longer
(docs/architecture.md)."""


@pytest.mark.parametrize("package", ["planner", "api", "client/roadheader_client"])
def test_no_module_is_over_400_lines(package: str) -> None:
    root = PLANNER.parent / package
    long = {
        str(p.relative_to(root.parent)): n
        for p in root.rglob("*.py")
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert long == {}
