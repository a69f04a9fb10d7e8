"""The CLI explains itself: every option's help gives its unit and default, every command's
epilog its exit codes, ``--version`` the package's version, a value that starts with '-' gets a
hint, ``serve`` ends a start it cannot make with one line and exit code 2, and ``tune`` prints its
gains as the wire takes them."""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import httpx
import pytest

from api.cli import build_parser, main
from api.cli.common import EXIT_MEANINGS
from api.cli.simulate import _WIRE_GAINS, format_trials
from api.schemas import ControllerModel, SessionCreateModel, session_to_planner
from planner.control.law import ControllerGains
from planner.sim import tuning
from planner.sim.tuning import Trial

ROOT = Path(__file__).resolve().parents[2]
SAYS_DEFAULT = re.compile(r"\(default\b|default:")
UNIT = re.compile(r"\[[^\]]+\]")  # [m], [s], [count], [m,m,deg], ...
UNIT_IN_NAME = re.compile(r"-(s|m|deg|rpm|bytes)$")  # --time-budget-s: the house's unit suffixes

EXPECTED_EXIT_CODES = {
    # plan and the closed loops: invalid input, infeasible, solver or filter failure, out of time
    "plan": {0, 2, 3, 4, 5},
    "simulate": {0, 2, 3, 4, 5},
    "tune": {0, 2, 3, 4, 5},
    # a variant that cannot be planned is a row of the table, not an exit code
    "compare": {0, 2, 5},
    # 1: the service failed after its start began (a worker that does not start)
    "serve": {0, 1, 2},
}


def _commands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {"roadheader": parser, **sub.choices}


COMMANDS = _commands()


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The options a user sets (not --help/--version, not the sub-command)."""
    return [
        a
        for a in parser._actions
        if a.option_strings and not isinstance(a, argparse._HelpAction | argparse._VersionAction)
    ]


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The option's help as --help prints it, on one line."""
    return " ".join(parser._get_formatter()._expand_help(action).split())


def test_the_commands_are_the_documented_ones() -> None:
    assert set(EXPECTED_EXIT_CODES) <= set(COMMANDS)


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_option_gives_its_default_and_every_number_its_unit(name: str) -> None:
    parser = COMMANDS[name]
    for action in _options(parser):
        text = _help(parser, action)
        option = action.option_strings[-1]
        if not action.required:
            assert SAYS_DEFAULT.search(text), f"{name} {option}: no default in {text!r}"
            assert "default: None" not in text, f"{name} {option}: say what None means"
        if action.type in (int, float) or "_M" in str(action.metavar):
            assert UNIT.search(text) or UNIT_IN_NAME.search(option), (
                f"{name} {option}: a number needs its unit in its name or as [unit] in {text!r}"
            )


def test_defaults_are_the_values_the_parser_uses() -> None:
    parser = COMMANDS["tune"]
    seeds = next(a for a in parser._actions if "--seeds" in a.option_strings)
    assert "(default: 20)" in _help(parser, seeds)
    assert build_parser().parse_args(["tune"]).seeds == 20
    flag = next(a for a in COMMANDS["plan"]._actions if "--json" in a.option_strings)
    assert _help(COMMANDS["plan"], flag).endswith("(default: off)")


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_epilog_lists_the_commands_exit_codes(name: str) -> None:
    epilog = " ".join((COMMANDS[name].epilog or "").split())
    assert epilog.startswith("exit codes: 0 success"), epilog
    codes = {int(c) for c in re.findall(r"(?:^exit codes: |, )(\d) ", epilog)}
    for code in codes:
        assert f"{code} {EXIT_MEANINGS[code]}" in epilog
    if name in EXPECTED_EXIT_CODES:
        assert codes == EXPECTED_EXIT_CODES[name]
    assert {0, 2} <= codes  # argparse itself exits 2 on a bad option


def test_version_is_the_installed_distributions(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out == f"roadheader {metadata.version('roadheader-planner')}\n"


@pytest.mark.parametrize("given", ["--start", "--sta"])  # argparse takes an abbreviation too
def test_a_negative_start_without_equals_gets_the_fix(
    given: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main(["plan", given, "-1.0,0,90", "--json"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "write --start=-1.0,0,90" in err
    # and the fix parses to that value
    assert build_parser().parse_args(["plan", "--start=-1.0,0,90"]).start == "-1.0,0,90"


def test_a_missing_value_gets_no_misleading_hint(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["plan", "--start", "--json"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --start: expected one argument" in err and "write" not in err


# --- serve: what stops the start is one line and exit 2 ----------------------------------------


def _serve(tmp_path: Path, port: int, **settings: str) -> subprocess.Popen[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROADHEADER_")}
    env.update(
        ROADHEADER_DATABASE_PATH=str(tmp_path / "roadheader.sqlite3"),
        ROADHEADER_SOLVER_WORKERS="1",
        ROADHEADER_WARM_STEPS="[]",  # no solver to build: the start is what is tested
    )
    env.update({f"ROADHEADER_{k.upper()}": v for k, v in settings.items()})
    command = [sys.executable, "-m", "api.cli", "serve", "--port", str(port)]
    return subprocess.Popen(
        command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def _one_line_and_exit_2(proc: subprocess.Popen[str]) -> str:
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("roadheader: "), err
    return lines[0]


def _serve_in_process(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], port: int, **settings: str
) -> str:
    """``roadheader serve`` in this process (what stops it stops it before the service starts)."""
    for name, value in settings.items():
        monkeypatch.setenv(f"ROADHEADER_{name.upper()}", value)
    assert main(["serve", "--port", str(port)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and err.startswith("roadheader: "), err
    return err


def test_serve_with_an_invalid_setting_names_it(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    line = _serve_in_process(monkeypatch, capsys, _free_port(), queue_limit="lots")
    assert "ROADHEADER_QUEUE_LIMIT" in line


def test_serve_with_a_database_that_cannot_be_opened_names_the_setting(tmp_path: Path) -> None:
    (tmp_path / "a-file").write_text("not a directory")
    database = tmp_path / "a-file" / "roadheader.sqlite3"  # even root cannot create it
    line = _one_line_and_exit_2(_serve(tmp_path, _free_port(), database_path=str(database)))
    assert "ROADHEADER_DATABASE_PATH" in line and str(database) in line


def test_serve_with_a_postgresql_that_does_not_answer_names_the_setting_not_the_password(
    tmp_path: Path,
) -> None:
    closed = _free_port()  # nothing listens there once the probe socket is closed
    url = f"postgresql://planner:s3cret-pw@127.0.0.1:{closed}/roadheader?connect_timeout=5"
    line = _one_line_and_exit_2(_serve(tmp_path, _free_port(), database_url=url))
    assert "ROADHEADER_DATABASE_URL" in line and "s3cret-pw" not in line


def test_serve_on_a_port_in_use_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    database = tmp_path / "roadheader.sqlite3"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        line = _serve_in_process(monkeypatch, capsys, port, database_path=str(database))
    assert f"127.0.0.1:{port}" in line and "in use" in line and "--port" in line
    assert not database.exists()  # it stopped before the store was opened


def test_serve_serves_on_its_port_and_ctrl_c_ends_it_with_0(tmp_path: Path) -> None:
    port = _free_port()
    proc = _serve(tmp_path, port)
    try:
        deadline = time.monotonic() + 60
        while True:
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            try:
                if httpx.get(f"http://127.0.0.1:{port}/livez", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "roadheader serve did not answer /livez"
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err[-2000:]
    assert "Traceback" not in err
    assert f"listening on http://127.0.0.1:{port}" in err


# --- tune: the gains as the wire takes them ----------------------------------------------------


def _printed_controller(text: str) -> dict[str, float]:
    line = next(x for x in text.splitlines() if x.startswith("best gains"))
    controller: dict[str, float] = json.loads(line.removeprefix("best gains"))
    return controller


def _through_the_api(controller: dict[str, float]) -> ControllerGains:
    """The gains a session gets from a POST /v1/sessions body with this controller."""
    body = {"plan_request": {"start": {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}}}
    model = SessionCreateModel.model_validate({**body, "controller": controller})
    return session_to_planner(model).gains


def _assert_same_gains(got: ControllerGains, want: ControllerGains) -> None:
    for field in ("k1", "k2", "eps1", "eps2", "delta1", "delta2", "k_lateral"):
        assert math.isclose(getattr(got, field), getattr(want, field), rel_tol=1e-12), field


def test_tune_prints_gains_that_paste_into_the_api_unchanged() -> None:
    gains = ControllerGains(k1=0.4, k2=0.5, eps1=0.02, eps2=0.004, delta2=0.012, k_lateral=2.0)
    trials = [
        Trial(0, ControllerGains(), 0.2, 0.05, 1.0, 0.25),
        Trial(1, gains, 0.1, 0.04, 1.0, 0.14),
    ]
    text = format_trials("traj1-clean", [0], trials, seed=0)
    controller = _printed_controller(text)
    # the wire's units: 0.004 rad/step is 0.2292 deg/step, 0.012 rad is 0.6875 deg
    assert math.isclose(controller["eps2_deg_per_step"], 0.004 * 180 / math.pi, rel_tol=1e-12)
    assert math.isclose(controller["delta2_deg"], 0.012 * 180 / math.pi, rel_tol=1e-12)
    assert set(controller) == set(ControllerModel.model_fields)
    _assert_same_gains(_through_the_api(controller), gains)
    # the table is in the same units
    best_row = next(x for x in text.splitlines() if x.split()[:2] == ["1", "1"])
    assert "0.2292" in best_row.split()


def test_the_search_box_in_tunes_help_names_wire_fields() -> None:
    assert set(_WIRE_GAINS) == set(tuning.GAIN_BOUNDS)
    assert {wire for wire, _ in _WIRE_GAINS.values()} <= set(ControllerModel.model_fields)
    text = " ".join((COMMANDS["tune"].description or "").split())
    assert "eps2_deg_per_step in [0, 0.573]" in text  # 0.01 rad


def test_a_real_tune_run_prints_its_best_candidate_in_wire_units(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["tune", "--scenario", "traj1-clean", "--trials", "2", "--seeds", "1"]) == 0
    out = capsys.readouterr().out
    best = int(re.search(r"best score .* \(trial (\d+)\)", out)[1])  # type: ignore[index]
    _assert_same_gains(
        _through_the_api(_printed_controller(out)), tuning.gain_candidates(2, 0)[best]
    )
