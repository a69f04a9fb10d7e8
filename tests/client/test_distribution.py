"""The client's distribution (``client/pyproject.toml``) is small: its wheel holds the
``roadheader_client`` package alone and requires httpx and pydantic alone; the service's
distribution (``pyproject.toml``) ships the same package besides ``planner`` and ``api``.

The wheels are built offline from copies of the sources (``pip wheel --no-deps
--no-build-isolation``: the test environment's setuptools, nothing downloaded, no build files
left in the checkout)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
import zipfile
from email.parser import Parser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "client" / "roadheader_client"
PIP_WHEEL = (sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q")


def _wheel(source: Path, out: Path) -> zipfile.ZipFile:
    """The wheel of the project at ``source``, built into ``out``."""
    subprocess.run(
        [*PIP_WHEEL, str(source), "-w", str(out)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    (wheel,) = out.glob("*.whl")
    return zipfile.ZipFile(wheel)


def _metadata(wheel: zipfile.ZipFile) -> dict[str, list[str]]:
    (name,) = [n for n in wheel.namelist() if n.endswith(".dist-info/METADATA")]
    message = Parser().parsestr(wheel.read(name).decode())
    return {key: message.get_all(key, []) for key in ("Name", "Version", "Requires-Dist")}


def _requirement_name(requirement: str) -> str:
    """``httpx>=0.27`` -> ``httpx`` (the name before any version, extra or marker)."""
    for i, c in enumerate(requirement):
        if not (c.isalnum() or c in "-_."):
            return requirement[:i].lower()
    return requirement.lower()


def _sources(root: Path) -> set[str]:
    return {str(p.relative_to(root.parent)) for p in root.rglob("*.py")}


@pytest.fixture(scope="module")
def client_wheel(tmp_path_factory: pytest.TempPathFactory) -> zipfile.ZipFile:
    copy = tmp_path_factory.mktemp("client-src") / "client"
    shutil.copytree(ROOT / "client", copy, ignore=shutil.ignore_patterns("__pycache__", "build"))
    return _wheel(copy, tmp_path_factory.mktemp("client-wheel"))


def test_the_client_wheel_requires_httpx_and_pydantic_alone(client_wheel: zipfile.ZipFile) -> None:
    meta = _metadata(client_wheel)
    assert meta["Name"] == ["roadheader-client"]
    assert {_requirement_name(r) for r in meta["Requires-Dist"]} == {"httpx", "pydantic"}
    service = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["Version"] == [service["version"]]  # the client of this version of the service


def test_the_client_wheel_holds_the_client_package_alone(client_wheel: zipfile.ZipFile) -> None:
    names = client_wheel.namelist()
    packaged = {n for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert {n.split("/")[0] for n in packaged} == {"roadheader_client"}
    assert {n for n in packaged if n.endswith(".py")} == _sources(PACKAGE)  # every module
    assert "roadheader_client/py.typed" in packaged  # type checkers read its annotations


def test_the_service_wheel_ships_the_client_package_too(tmp_path: Path) -> None:
    copy = tmp_path / "src"
    # what the image copies (docker/Dockerfile): the client's package, not its distribution's files
    keep = ("planner", "api", "client/roadheader_client", "pyproject.toml", "README.md")
    skip = shutil.ignore_patterns("__pycache__", "build", "*.egg-info")
    for name in keep:
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, copy / name, ignore=skip)
        else:
            shutil.copy2(source, copy / name)
    wheel = _wheel(copy, tmp_path / "wheel")
    names = set(wheel.namelist())
    assert _sources(PACKAGE) <= names
    assert "roadheader_client/py.typed" in names
    assert {"planner/__init__.py", "api/__init__.py", "api/client.py"} <= names
    assert not any(n.startswith("client/") for n in names)  # the package, not the folder
    assert _metadata(wheel)["Name"] == ["roadheader-planner"]
