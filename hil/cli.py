"""``rhex-hil``: simulated MiniRHex hardware and the hardware-in-the-loop suite."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from shared import cli

COMMANDS = (
    "hil.commands.suite",
    "hil.commands.bus",
    "hil.commands.power",
    "hil.commands.twin_check",
    "hil.commands.twin_distance",
)


def main(argv: Sequence[str] | None = None) -> int:
    return cli.run("rhex-hil", "Simulated MiniRHex hardware and the hardware-in-the-loop suite.", COMMANDS, argv)


if __name__ == "__main__":
    sys.exit(main())
