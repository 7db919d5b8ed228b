"""``rhex-hil bus --pty``: serve simulated XL-320s on a pseudo-terminal until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import math
import signal
import sys

from shared.cli import CliError, positive_float

FAULT_HELP = """\
fault SPEC, repeatable: KIND[@IDS][=VALUE][+AFTER_S]
  drop[@IDS][=P]     lose each reply with probability P (default 1)
  corrupt[@IDS][=P]  flip a bit in each reply with probability P (default 1)
  silent[@IDS]       the servo hears and answers nothing (it keeps its last command)
  stuck[@IDS]        the output shaft is jammed (stall current, overload after ~1 s)
  lowvolt[@IDS]=V    supply of V volts (without @IDS: the whole bus)
IDS: 'all' (default) or e.g. 3 or 1,4-6 (start-up IDs). +AFTER_S: start that many seconds
after the bus starts. Examples: drop@3=0.2  silent@2+5  lowvolt=6.2  stuck@1,4"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bus", help="serve simulated XL-320 servos on a pseudo-terminal",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Create a pseudo-terminal, print 'BUS <path>' (flushed) as the first line, and "
                                   "answer Protocol 2.0 on it as the servos would, until SIGINT or SIGTERM.",
                       epilog=FAULT_HELP + "\n\nTelemetry: see the docstring of hil/pty_server.py (JSON lines, "
                                           "t_s, mono_s, per servo angle_rad, speed_rad_s, goal_speed_raw, "
                                           "torque_enable, hardware_error_status, current_a ...).")
    p.add_argument("--pty", action="store_true", help="serve on a new pseudo-terminal (the transport)")
    p.add_argument("--ids", default="1-6", help="servo IDs on the bus (default 1-6)")
    p.add_argument("--realtime", action="store_true",
                   help="release replies only after the packets' wire time at the servos' baud rate plus their "
                        "return delay")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC", help="inject a fault (see below)")
    p.add_argument("--seed", type=int, default=0, help="seed for random faults and --initial-deg random")
    p.add_argument("--supply-v", type=positive_float, default=7.4, help="supply voltage (default 7.4 V, 2S LiPo)")
    p.add_argument("--return-delay-us", type=int, default=None,
                   help="initial return delay of every servo in microseconds (0..508, even; default: factory 500)")
    p.add_argument("--wheel", action="store_true", help="start the servos in wheel mode (factory: joint mode)")
    p.add_argument("--initial-deg", default="150",
                   help="start-up servo angle in degrees, for all servos, or 'random' (default 150: legs down)")
    p.add_argument("--load-inertia", type=float, default=0.0, metavar="KG_M2",
                   help="extra inertia on each output shaft (default 0)")
    p.add_argument("--load-friction", type=float, default=0.0, metavar="N_M",
                   help="extra Coulomb friction on each output shaft (default 0)")
    p.add_argument("--telemetry", default=None, metavar="PATH",
                   help="write each servo's state as JSON lines to PATH ('-' for standard error)")
    p.add_argument("--telemetry-rate", type=positive_float, default=100.0, metavar="HZ",
                   help="telemetry lines per second (default 100)")
    p.add_argument("--ignore-baud", action="store_true",
                   help="answer whatever baud rate the client set on the pty")
    p.set_defaults(func=run)


def build_bus(args: argparse.Namespace):
    """The ``SimulatedBus`` the options describe; ``CliError`` for a bad option."""
    import random

    from firmware_py.xl320.ids import parse_ids
    from hil.bus_faults import FaultSpecError, parse_fault
    from hil.bus_sim import SimulatedBus, default_world
    from hil.servo_physics import LoadModel

    try:
        ids = parse_ids(args.ids)
    except ValueError as exc:
        raise CliError(f"--ids: {exc}") from None
    try:
        faults = [parse_fault(spec) for spec in args.fault]
    except FaultSpecError as exc:
        raise CliError(f"--fault: {exc}") from None
    rng = random.Random(args.seed)
    if args.initial_deg == "random":
        angles = {i: rng.uniform(0.0, 2 * math.pi) for i in ids}
    else:
        try:
            angle = math.radians(float(args.initial_deg))
        except ValueError:
            raise CliError(f"--initial-deg: {args.initial_deg!r} is not a number of degrees or 'random'") from None
        if not math.isfinite(angle):
            raise CliError("--initial-deg must be finite")
        angles = {i: angle for i in ids}
    if args.load_inertia < 0 or args.load_friction < 0 or not math.isfinite(args.load_inertia + args.load_friction):
        raise CliError("--load-inertia and --load-friction must be finite and not negative")
    eeprom = {}
    if args.return_delay_us is not None:
        if not 0 <= args.return_delay_us <= 508:
            raise CliError("--return-delay-us must be in 0..508")
        eeprom["return_delay_time"] = args.return_delay_us // 2
    if args.wheel:
        eeprom["control_mode"] = 1
    world = default_world(ids, initial_angles_rad=angles, supply_v=args.supply_v,
                          load=LoadModel(inertia_kg_m2=args.load_inertia, coulomb_nm=args.load_friction))
    return SimulatedBus(ids, world=world, realtime=args.realtime, faults=faults, seed=args.seed,
                        supply_v=args.supply_v, eeprom=eeprom)


def run(args: argparse.Namespace) -> int:
    from hil.pty_server import PtyBusServer

    if not args.pty:
        raise CliError("choose a transport: --pty (the only one so far)")
    bus = build_bus(args)
    telemetry = None
    if args.telemetry == "-":
        telemetry = sys.stderr
    elif args.telemetry:
        try:
            telemetry = open(args.telemetry, "w", encoding="utf-8")  # noqa: SIM115 - closed below
        except OSError as exc:
            raise CliError(f"--telemetry: cannot write {args.telemetry!r}: {exc.strerror}") from None
    server = PtyBusServer(bus, telemetry=telemetry, telemetry_rate_hz=args.telemetry_rate,
                          ignore_baud=args.ignore_baud)

    def stop(signum, frame) -> None:
        server.request_stop()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(f"BUS {server.path}", flush=True)
    try:
        server.serve_forever()
    finally:
        server.close()
        if telemetry is not None and telemetry is not sys.stderr:
            telemetry.close()
    return 0
