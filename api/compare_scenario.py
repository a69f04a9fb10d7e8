"""Scenario files of ``roadheader compare``: a TOML base plan request and its variants, parsed and
validated into what ``POST /v1/plans/compare`` would be sent (docs/comparing-trajectories.md).

A bad file raises ``ScenarioError`` naming the line and column of a TOML syntax error, or the line
of the table (``[base]``, the variant's ``[[variants]]`` header) and the field path of a bad value.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from api.compare import ComparisonError, InvalidComparison, Variant, variants
from api.problems import field_errors
from api.schemas import CompareRequestModel, FieldErrorOut
from planner.model.errors import InvalidGeometry, InvalidParameter

SCENARIO_KEYS = ("title", "description", "seeds", "base", "variants")
"""Top-level keys a scenario file may have."""
MAX_SEEDS = 1000
"""Most closed-loop runs per variant a scenario (or ``--seeds``) may ask for."""


class ScenarioError(ComparisonError):
    """A scenario file that cannot be read or is not a valid comparison (the message says where)."""


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario file."""

    title: str
    description: str
    seeds: int | None
    """Default number of closed-loop runs per variant (``--seeds`` overrides it)."""
    body: CompareRequestModel
    """What ``POST /v1/plans/compare`` would be sent."""
    variants: tuple[Variant, ...]
    source: str
    """The file's name, for messages and the report."""
    text: str
    """The file's text, for the report."""


def _section_lines(text: str) -> tuple[int | None, list[int]]:
    """Line numbers (1-based) of the ``[base]`` table and of every ``[[variants]]`` header."""
    base: int | None = None
    headers: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        key = line.split("#", 1)[0].strip().replace(" ", "")
        if key == "[[variants]]":
            headers.append(number)
        elif key.startswith("[base") and base is None:
            base = number
    return base, headers


def _located(source: str, text: str, errors: Sequence[FieldErrorOut]) -> str:
    """``source:LINE: field: message`` per error (the line when the field's table is found)."""
    base_line, variant_lines = _section_lines(text)
    out = []
    for e in errors:
        parts = e.field.split(".")
        line: int | None = None
        if parts[0] == "base":
            line = base_line
        elif parts[0] == "variants" and len(parts) > 1 and parts[1].isdigit():
            i = int(parts[1])
            line = variant_lines[i] if i < len(variant_lines) else None
        where = f"{source}:{line}" if line is not None else source
        out.append(f"{where}: {e.field}: {e.message}")
    return "\n".join(out)


def parse_scenario(text: str, source: str = "scenario") -> Scenario:
    """Parse and validate a scenario file's text (TOML; see docs/comparing-trajectories.md).

    Raises ScenarioError naming the line and column of a TOML syntax error, or the line (of the
    variant's ``[[variants]]`` header) and the field path of an invalid value.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: TOML syntax error: {exc}") from exc
    unknown = sorted(set(data) - set(SCENARIO_KEYS))
    if unknown:
        raise ScenarioError(
            f"{source}: unknown top-level key(s) {', '.join(map(repr, unknown))}; "
            f"allowed: {', '.join(SCENARIO_KEYS)}"
        )
    title = data.get("title", Path(source).stem)
    description = data.get("description", "")
    seeds = data.get("seeds")
    if not isinstance(title, str) or not isinstance(description, str):
        raise ScenarioError(f"{source}: title and description must be strings")
    if seeds is not None and (
        isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_SEEDS
    ):
        raise ScenarioError(f"{source}: seeds: must be an integer in [1, {MAX_SEEDS}]")
    if "base" not in data:
        raise ScenarioError(f"{source}: base: missing (a [base] table: a POST /v1/plans body)")
    if not data.get("variants"):
        raise ScenarioError(f"{source}: variants: none (add at least one [[variants]] table)")
    try:
        body = CompareRequestModel.model_validate(
            {"base": data["base"], "variants": data["variants"]}
        )
        found = variants(body)
    except ValidationError as exc:
        errors = field_errors(exc.errors(), model=CompareRequestModel)  # with did-you-means
        raise ScenarioError(_located(source, text, errors)) from exc
    except InvalidComparison as exc:
        raise ScenarioError(_located(source, text, exc.errors)) from exc
    except (InvalidParameter, InvalidGeometry) as exc:  # the base's, already prefixed
        err = FieldErrorOut(field=exc.field, message=exc.message, type=type(exc).__name__)
        raise ScenarioError(_located(source, text, [err])) from exc
    return Scenario(title, description, seeds, body, tuple(found), source, text)


def load_scenario(path: str | Path) -> Scenario:
    """Read and parse a scenario file; ScenarioError when it cannot be read or is invalid."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"cannot read {p}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not UTF-8 text: {exc.reason}") from exc
    return parse_scenario(text, str(p))
