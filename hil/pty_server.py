"""Serve a ``SimulatedBus`` on a pseudo-terminal, so any program (the ROBOTIS SDK included) can open it.

``PtyBusServer(bus)`` opens a pty pair, puts the slave in raw mode and keeps it open (so a client
closing and reopening the path does not hang the line), and runs one loop, in the caller's thread
(``serve_forever``) or in a background thread (``start``/``stop``): read what the host wrote, hand
it to the bus, write each reply when its ``Transmission.at_s`` comes, and advance the physics at
least every 10 ms. The host's baud rate is read from the pty's termios settings (what pyserial set);
unknown rates count as matching (``ignore_baud`` always does). A packet whose bytes stop for over
``BYTE_GAP_S`` while the line is quiet is dropped, as a servo does.

Telemetry (``telemetry=`` a text file): one JSON object per line, flushed, at ``telemetry_rate_hz``
(default 100) and once more when the server stops::

    {"t_s": 1.23,            # seconds since the bus started
     "mono_s": 81234.5,      # time.monotonic() of this process: CLOCK_MONOTONIC, comparable across processes
     "supply_v": 7.4, "supply_current_a": 0.31, "supply_energy_j": 2.1,
     "servos": {"1": {"id": 1,              # key: start-up ID (the leg); "id": the ID it answers to now
                      "angle_rad": 2.61,    # true servo-frame angle in [0, 2 pi); 0 = raw 0, + = raw increasing
                      "unwrapped_rad": 2.61, "speed_rad_s": 0.0,
                      "goal_speed_raw": 0,  # moving speed register (32) as written, 0..2047
                      "torque_enable": 0, "control_mode": 1, "hardware_error_status": 0,
                      "current_a": 0.01, "load_ratio": 0.0, "voltage_v": 7.4, "temperature_c": 25.0},
                "2": {...}}}
"""

from __future__ import annotations

import heapq
import json
import os
import select
import termios
import threading
import tty
from typing import TextIO

from hil.bus_sim import BYTE_GAP_S, SimulatedBus, Transmission

PHYSICS_PERIOD_S = 0.01
#: Replies due within this much of each other go out in one write (less wake-up jitter).
COALESCE_S = 0.0001

_BAUD_CONSTANTS = {getattr(termios, name): int(name[1:]) for name in dir(termios)
                   if name.startswith("B") and name[1:].isdigit()}


class PtyBusServer:
    def __init__(self, bus: SimulatedBus, *, telemetry: TextIO | None = None, telemetry_rate_hz: float = 100.0,
                 ignore_baud: bool = False) -> None:
        self.bus = bus
        self.telemetry = telemetry
        self.telemetry_period_s = 1.0 / telemetry_rate_hz
        self.ignore_baud = ignore_baud
        self.master_fd, self.slave_fd = os.openpty()
        tty.setraw(self.slave_fd)
        os.set_blocking(self.master_fd, False)
        self.path = os.ttyname(self.slave_fd)
        self._wake_r, self._wake_w = os.pipe()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._queue: list[tuple[float, int, Transmission]] = []
        self._seq = 0
        self.bytes_in = 0
        self.bytes_out = 0
        self.overflowed_bytes = 0

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self) -> PtyBusServer:
        self._thread = threading.Thread(target=self.serve_forever, name="pty-bus", daemon=True)
        self._thread.start()
        return self

    def request_stop(self) -> None:
        """Ask the loop to end (safe from a signal handler)."""
        self._stop.set()
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass

    def stop(self) -> None:
        self.request_stop()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._thread = None

    def close(self) -> None:
        self.stop()
        for fd in (self.master_fd, self.slave_fd, self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> PtyBusServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- the loop ----------------------------------------------------------------------------
    def line_baud(self) -> int | None:
        if self.ignore_baud:
            return None
        try:
            speed = termios.tcgetattr(self.slave_fd)[5]
        except termios.error:
            return None
        return _BAUD_CONSTANTS.get(speed)

    def _push(self, transmissions: list[Transmission]) -> None:
        for tx in transmissions:
            self._seq += 1
            heapq.heappush(self._queue, (tx.at_s, self._seq, tx))

    def _flush_due(self, now: float) -> None:
        out = bytearray()
        while self._queue and self._queue[0][0] <= now + COALESCE_S:
            out += heapq.heappop(self._queue)[2].data
        if out:
            try:
                written = os.write(self.master_fd, out)
            except BlockingIOError:
                written = 0  # nobody reads the port: the bytes fall off the end of the line
            self.bytes_out += written
            self.overflowed_bytes += len(out) - written

    def _write_telemetry(self) -> None:
        if self.telemetry is None:
            return
        try:
            self.telemetry.write(json.dumps(self.bus.snapshot(), separators=(",", ":")) + "\n")
            self.telemetry.flush()
        except (OSError, ValueError):
            self.telemetry = None  # the file went away; keep serving the bus

    def serve_forever(self) -> None:
        bus = self.bus
        clock = bus.clock
        next_physics = clock()
        next_telemetry = next_physics
        last_rx = -1.0
        while not self._stop.is_set():
            now = clock()
            wake = min(next_physics, next_telemetry if self.telemetry else next_physics)
            if self._queue:
                wake = min(wake, self._queue[0][0])
            if bus.parser.pending and last_rx >= 0:
                wake = min(wake, last_rx + BYTE_GAP_S)
            timeout = max(0.0, wake - now)
            try:
                readable, _, _ = select.select([self.master_fd, self._wake_r], [], [], timeout)
            except InterruptedError:
                continue
            now = clock()
            if self.master_fd in readable:
                try:
                    data = os.read(self.master_fd, 4096)
                except (BlockingIOError, InterruptedError):
                    data = b""
                except OSError:
                    data = b""  # EIO: no client holds the slave; ours keeps it alive, so transient
                if data:
                    self.bytes_in += len(data)
                    last_rx = now
                    self._push(bus.receive(data, now, self.line_baud()))
            elif bus.parser.pending and last_rx >= 0 and now - last_rx > BYTE_GAP_S:
                self._push(bus.line_idle(now, self.line_baud()))
            if self._wake_r in readable:
                try:
                    os.read(self._wake_r, 64)
                except OSError:
                    pass
            self._flush_due(clock())
            now = clock()
            if now >= next_physics:
                bus.advance_to(now)
                next_physics = now + PHYSICS_PERIOD_S
            if self.telemetry is not None and now >= next_telemetry:
                self._write_telemetry()
                next_telemetry += self.telemetry_period_s
                if next_telemetry < now:
                    next_telemetry = now + self.telemetry_period_s
        bus.advance_to(clock())
        self._write_telemetry()

