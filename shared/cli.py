"""The plumbing the three console scripts share: subcommand registry and error handling.

Each subcommand lives in a module with ``register(subparsers)``, which adds its parser and sets
``func`` (called with the parsed arguments, returning an exit status or None for 0). Modules are
imported when the parser is built, so they must import heavy libraries inside ``func`` only.

A user mistake (``CliError``, an invalid design, a file or port that cannot be opened) prints one
line ``PROG: error: ...`` on stderr and exits 2; anything else is a bug and prints a short message
(the traceback with ``RHEX_DEBUG=1``) and exits 1. Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
from collections.abc import Callable, Sequence

from shared.schema import DesignError


class CliError(Exception):
    """A mistake the user can fix; the message says what and how."""

    def __init__(self, message: str, exit_code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = exit_code


#: Exception types that mean "the user asked for something that cannot be done"; packages append.
USER_ERRORS: list[type[BaseException]] = [CliError, DesignError, FileNotFoundError, PermissionError,
                                          IsADirectoryError, NotADirectoryError]


def build_parser(prog: str, description: str, command_modules: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in command_modules:
        importlib.import_module(name).register(sub)
    return parser


def run(prog: str, description: str, command_modules: Sequence[str],
        argv: Sequence[str] | None = None) -> int:
    parser = build_parser(prog, description, command_modules)
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int | None] = args.func
    try:
        status = func(args)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (``| head``); not an error of ours.
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except tuple(USER_ERRORS) as exc:
        if os.environ.get("RHEX_DEBUG"):
            traceback.print_exc()
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", 2)
    except Exception as exc:  # noqa: BLE001 - last line of defence: no traceback for users
        if os.environ.get("RHEX_DEBUG"):
            traceback.print_exc()
        print(f"{prog}: internal error: {type(exc).__name__}: {exc} (set RHEX_DEBUG=1 for a traceback)",
              file=sys.stderr)
        return 1
    return int(status or 0)


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive finite number")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be positive")
    return value


def non_negative_int(text: str) -> int:
    """A whole number >= 0 (seeds: numpy's generators refuse negative ones)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def finite_float(text: str) -> float:
    """Any finite number (NaN and infinities refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"{text!r} must be finite")
    return value
