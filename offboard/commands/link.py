"""``rhex-codesign push | status | trial | mode | keygen``: talk to the robot over the link.

Exit status: 0 once the robot acknowledged; 3 when it refused (its reason is printed); 4 when it
did not answer in time; 2 for a mistake on this side (a bad design file, a missing key file, a
port that cannot be opened).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from shared.cli import CliError, positive_float

EXIT_REFUSED = 3
EXIT_TIMEOUT = 4


def _link_args(p: argparse.ArgumentParser, timeout_s: float = 2.0) -> None:
    p.add_argument("--link", required=True, metavar="URL",
                   help="the robot's link: a serial port (/dev/ttyUSB0), the pty path 'rhex-robot run --link pty' "
                        "printed, socket://HOST:PORT, or can://INTERFACE/CHANNEL")
    p.add_argument("--key", default=None, metavar="FILE", help="pre-shared key file, if the robot requires one")
    p.add_argument("--baud", type=int, default=115200, help="serial baud rate (default 115200)")
    p.add_argument("--timeout", type=positive_float, default=timeout_s,
                   help=f"seconds to wait for each reply (default {timeout_s:g})")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("push", help="send a design's gait to the robot",
                       description="Send a design (or gait-only design) to the robot. It is checked there, stored "
                                   "and takes effect at the next gait cycle boundary. A design whose whegs differ "
                                   "from those the robot has installed is refused unless --force.")
    p.add_argument("design", help="design JSON file ('-' reads standard input)")
    _link_args(p)
    p.add_argument("--force", action="store_true", help="accept a design whose whegs differ from the installed ones")
    p.set_defaults(func=run_push)

    p = sub.add_parser("status", help="print the robot's state as JSON",
                       description="Print the robot's state as JSON: mode, gait, loop rate reached, overruns, "
                                   "faults, battery, energy counter.")
    _link_args(p)
    p.set_defaults(func=run_status)

    p = sub.add_parser("trial", help="run a power trial on the robot",
                       description="Walk for SECONDS while the robot integrates its electrical energy, then print "
                                   "energy (J), duration (s), mean power (W) and, with --distance-m, the "
                                   "efficiency (m/J).")
    _link_args(p)
    p.add_argument("--seconds", type=positive_float, required=True, help="trial length in seconds")
    p.add_argument("--distance-m", type=positive_float, default=None, help="distance covered, measured by you")
    p.add_argument("--no-walk", action="store_true", help="measure in the robot's current mode instead of walking")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run_trial)

    p = sub.add_parser("mode", help="make the robot walk, stand or stop",
                       description="Set the robot's mode. walk: the gait; stand: hold the stand pose; stop: zero "
                                   "speeds, torque off. walk or stand after a safety stop clears it if its cause "
                                   "has gone.")
    p.add_argument("mode", choices=("walk", "stand", "stop"))
    # Clearing a servo fault reboots servos on the robot: up to about a second each.
    _link_args(p, timeout_s=12.0)
    p.set_defaults(func=run_mode)

    p = sub.add_parser("keygen", help="write a new pre-shared link key file",
                       description="Write a random 32-byte key as hex, readable by you only. Copy it to the robot "
                                   "and name it in the robot config's [link] key_file.")
    p.add_argument("file", help="key file to create (never overwritten)")
    p.set_defaults(func=run_keygen)


def _client(args: argparse.Namespace) -> Any:
    from shared.link.client import LinkClient
    from shared.link.errors import KeyFileError, TransportError

    try:
        return LinkClient.open(args.link, key_file=args.key, baud=args.baud, timeout_s=args.timeout)
    except (KeyFileError, TransportError) as exc:
        raise CliError(str(exc)) from exc


def _call(args: argparse.Namespace, fn: Any) -> Any:
    """Run ``fn(client)``, turning refusals and timeouts into one line and their exit status."""
    from shared.link.errors import LinkTimeoutError, RefusedError, TransportError

    client = _client(args)
    try:
        return fn(client)
    except RefusedError as exc:
        raise CliError(str(exc), EXIT_REFUSED) from exc
    except LinkTimeoutError as exc:
        raise CliError(str(exc), EXIT_TIMEOUT) from exc
    except TransportError as exc:
        raise CliError(str(exc)) from exc
    finally:
        client.close()


def _print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2) + "\n")
    sys.stdout.flush()


def run_push(args: argparse.Namespace) -> int:
    from shared.design_io import read_design_arg

    design = read_design_arg(args.design)
    _print_json(_call(args, lambda c: c.push(design, force=args.force)))
    return 0


def run_status(args: argparse.Namespace) -> int:
    _print_json(_call(args, lambda c: c.status()))
    return 0


def run_mode(args: argparse.Namespace) -> int:
    _print_json(_call(args, lambda c: c.set_mode(args.mode)))
    return 0


def run_trial(args: argparse.Namespace) -> int:
    def trial(client: Any) -> dict[str, Any]:
        client.trial_start(walk=not args.no_walk)
        try:
            time.sleep(args.seconds)
        finally:
            # Stop even on Ctrl-C, so the robot does not walk on with a trial open.
            result = client.trial_stop()
        return result

    result = _call(args, trial)
    if args.distance_m is not None:
        energy = result.get("energy_j")
        result["distance_m"] = args.distance_m
        if isinstance(energy, (int, float)) and energy > 0:
            result["efficiency_m_per_j"] = args.distance_m / energy
        else:
            result["efficiency_m_per_j"] = None
    if args.json:
        _print_json(result)
        return 0
    for key in ("energy_j", "duration_s", "mean_power_w", "distance_m", "efficiency_m_per_j", "samples",
                "missed_samples", "lost_s"):
        if key in result:
            value = result[key]
            print(f"{key}: {value:.6g}" if isinstance(value, float) else f"{key}: {value}")
    return 0


def run_keygen(args: argparse.Namespace) -> int:
    from shared.link.auth import write_new_key

    try:
        write_new_key(args.file)
    except FileExistsError as exc:
        raise CliError(f"{args.file} exists; a key file is never overwritten") from exc
    except OSError as exc:
        raise CliError(f"cannot write {args.file}: {exc.strerror or exc}") from exc
    print(f"wrote a new link key to {args.file}")
    return 0
