"""``rhex-robot scan --bus URL``: find the servos on a bus, one JSON line each."""

from __future__ import annotations

import argparse
import json
import logging

from shared.cli import CliError

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scan", help="list the XL-320 servos on a bus, one JSON line each",
                       description="Ping every ID in --ids and print one JSON line per servo that answers: "
                                   '{"id", "model", "model_name", "firmware", "mode", "voltage_v"}. '
                                   "Exit 1 when none answers.")
    p.add_argument("--bus", required=True,
                   help="serial device, pty path or pyserial URL (/dev/ttyUSB0, socket://host:port, "
                        "rhexsim://?ids=1-6 for an in-process simulated bus)")
    p.add_argument("--ids", default="all", help="IDs to try: 'all' (0-252, default), '1-6', '1,3,5'")
    p.add_argument("--baud", type=int, default=1_000_000, help="bus baud rate (default 1000000)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from firmware_py.xl320.driver import ServoBus
    from firmware_py.xl320.errors import CorruptReplyError, ServoStatusError, ServoTimeoutError
    from firmware_py.xl320.ids import parse_ids
    from shared.xl320_units import raw_to_volts

    try:
        ids = parse_ids(args.ids)
    except ValueError as exc:
        raise CliError(f"--ids: {exc}") from None
    found = 0
    log.debug("pinging %d ID(s) on %s at %d baud", len(ids), args.bus, args.baud)
    with ServoBus.open(args.bus, args.baud) as bus:
        for info in bus.scan(ids):
            found += 1
            line = {"id": info.servo_id, "model": info.model_number, "model_name": info.model_name,
                    "firmware": info.firmware_version, "mode": None, "voltage_v": None}
            try:
                line["mode"] = bus.read_mode(info.servo_id).name.lower()
                line["voltage_v"] = round(raw_to_volts(bus.read_register(info.servo_id, "present_voltage")), 1)
            except (ServoTimeoutError, CorruptReplyError, ServoStatusError) as exc:
                line["error"] = str(exc)
            print(json.dumps(line), flush=True)
    if not found:
        log.error("no servo answered on %s (IDs %s, %d baud)", args.bus, args.ids, args.baud)
        return 1
    return 0
