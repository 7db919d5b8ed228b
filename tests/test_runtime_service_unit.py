"""The shipped systemd unit: well formed, and its command line is one ``rhex-robot run`` accepts."""

from __future__ import annotations

import configparser
import shlex
from pathlib import Path

from firmware_py.cli import COMMANDS
from shared.cli import build_parser

UNIT = Path("examples/rhex-robot.service")


def _unit():
    parser = configparser.ConfigParser(strict=False, interpolation=None)
    parser.optionxform = str
    parser.read_string(UNIT.read_text())
    return parser


def test_unit_runs_the_runtime_with_arguments_it_accepts():
    unit = _unit()
    argv = shlex.split(unit["Service"]["ExecStart"])
    assert argv[0].endswith("/rhex-robot") and argv[1] == "run"
    args = build_parser("rhex-robot", "", COMMANDS).parse_args(argv[1:])
    assert args.bus == "/dev/rhex-servo-bus" and args.power.startswith("ina226:")
    assert args.config == "/etc/rhex/robot.toml"


def test_unit_stops_with_sigterm_keeps_state_and_restarts_on_failure():
    service = _unit()["Service"]
    assert service["KillSignal"] == "SIGTERM"
    assert service["StateDirectory"] == "rhex-robot"
    assert service["Restart"] == "on-failure"
    assert _unit()["Install"]["WantedBy"] == "multi-user.target"


def test_state_directory_from_systemd_is_the_default(monkeypatch, tmp_path):
    from firmware_py.commands.run import default_state_dir

    monkeypatch.setenv("STATE_DIRECTORY", str(tmp_path / "rhex-robot"))
    assert default_state_dir() == tmp_path / "rhex-robot"


def test_unit_stops_the_legs_after_the_runtime_exits_for_any_reason():
    service = _unit()["Service"]
    run = shlex.split(service["ExecStart"])
    post = shlex.split(service["ExecStopPost"])
    assert post[0] == run[0] and post[1] == "safe-stop"
    args = build_parser("rhex-robot", "", COMMANDS).parse_args(post[1:])
    run_args = build_parser("rhex-robot", "", COMMANDS).parse_args(run[1:])
    assert (args.bus, args.config) == (run_args.bus, run_args.config)
