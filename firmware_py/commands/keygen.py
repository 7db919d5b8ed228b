"""``rhex-robot keygen --out FILE``: the first step of pairing a laptop with this robot.

Writes a fresh random 32-byte link key as hex, readable by its owner only (mode 0600; the runtime
refuses a key file anyone else can read), and never over an existing file. Name it in the robot
config's ``[link] key_file``, copy the same file to the laptop (as private there) and pass it as
``--key FILE`` to the laptop's link commands (README: "Pairing a laptop").
"""

from __future__ import annotations

import argparse

from shared.cli import CliError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("keygen", help="write a new link key file (pairing: the robot's and the laptop's key)",
                       description="Write a random 32-byte link key as hex, mode 0600, never over an existing file. "
                                   "Name it in the config's [link] key_file and give the laptop a copy (--key FILE).")
    p.add_argument("--out", required=True, metavar="FILE", help="key file to create (e.g. /etc/rhex/link.key)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shared.link.auth import write_new_key

    try:
        write_new_key(args.out)
    except FileExistsError as exc:
        raise CliError(f"{args.out} exists; a key file is never overwritten") from exc
    except OSError as exc:
        raise CliError(f"cannot write {args.out}: {exc.strerror or exc}") from exc
    print(f"wrote a new link key to {args.out} (mode 0600): set [link] key_file to it, and copy it to the laptop "
          f"for --key")
    return 0
