"""``rhex-hil suite``: run the hardware-in-the-loop tests, against the simulated bus or a real robot.

Every argument the command does not know itself goes to pytest as typed
(``rhex-hil suite -k walking -x``); a ``--`` before them is accepted and dropped.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from shared.cli import CliError

SUITE_DIR = Path(__file__).resolve().parent.parent / "suite"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("suite", help="run the hardware-in-the-loop test suite (other options go to pytest)",
                       allow_abbrev=False,
                       description="Run the HIL suite with pytest. Without --bus it starts the simulated "
                                   "hardware itself; with --bus it drives the real robot on that port. Any other "
                                   "argument goes to pytest as typed, e.g. rhex-hil suite -k walking -x.")
    p.add_argument("--bus", default=None, help="serial port of a real robot's servo bus (e.g. /dev/rhex-servo-bus)")
    p.set_defaults(func=run, pytest_args=[], pass_unknown_to="pytest_args")


def run(args: argparse.Namespace) -> int:
    try:
        import pytest
    except ImportError as exc:
        raise CliError("the HIL suite needs pytest: pip install 'rhex-codesign[dev]'") from exc
    if args.bus:
        os.environ["RHEX_HIL_BUS"] = args.bus
    extra = [a for a in args.pytest_args if a != "--"]
    return int(pytest.main([str(SUITE_DIR), *extra]))
