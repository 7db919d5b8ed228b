"""systemd's notify protocol, from the standard library: READY=1 once the loop ticks, WATCHDOG=1 while it does.

Under ``Type=notify`` systemd waits for ``READY=1`` on the datagram socket named by
``$NOTIFY_SOCKET`` (a path, or ``@name`` in the abstract namespace) before it counts the service
as started; with ``WatchdogSec=`` it sets ``$WATCHDOG_USEC`` and restarts the service when no
``WATCHDOG=1`` arrives for that long (sd_notify(3), sd_watchdog_enabled(3)). ``LoopSupervisor``
sends ``READY=1`` at the control loop's first tick and then ``WATCHDOG=1`` every half watchdog
interval, but only if the loop's tick counter has moved since the last ping: a loop that hangs
(a deadlock, a stuck driver call) stops the pings and systemd restarts the runtime. Outside
systemd (no ``$NOTIFY_SOCKET``) nothing is sent and nothing runs.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from collections.abc import Callable, Mapping

log = logging.getLogger(__name__)


class Notifier:
    """Datagrams to ``$NOTIFY_SOCKET``; every method is a no-op (returning False) without one."""

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        self.address = env.get("NOTIFY_SOCKET") or None
        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        self.watchdog_s: float | None = None
        try:
            if usec and (not pid or int(pid) == os.getpid()) and int(usec) > 0:
                self.watchdog_s = int(usec) / 1e6
        except ValueError:
            log.warning("ignoring a malformed WATCHDOG_USEC=%r / WATCHDOG_PID=%r", usec, pid)
        self._sock: socket.socket | None = None

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def notify(self, *fields: str) -> bool:
        """Send ``fields`` (``READY=1`` ...) in one datagram; False if there is no socket or it failed."""
        if self.address is None:
            return False
        address = "\0" + self.address[1:] if self.address.startswith("@") else self.address
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto("\n".join(fields).encode("utf-8"), address)
        except OSError as exc:
            log.warning("sd_notify to %s failed: %s", self.address, exc)
            return False
        return True

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class LoopSupervisor:
    """READY=1 at the first tick, WATCHDOG=1 while ``ticks()`` keeps rising (see the module docstring)."""

    def __init__(self, notifier: Notifier, ticks: Callable[[], int], *, status: str = "control loop running",
                 poll_s: float = 0.05) -> None:
        self.notifier = notifier
        self.ticks = ticks
        self.status = status
        self.poll_s = poll_s
        self.interval_s = notifier.watchdog_s / 2 if notifier.watchdog_s else None
        self.ready_sent = False
        self.pings = 0
        self.missed = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> LoopSupervisor:
        if self.notifier.enabled:
            self._thread = threading.Thread(target=self._run, name="sd-notify", daemon=True)
            self._thread.start()
        return self

    def stop(self, stopping: bool = True) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            if stopping:
                self.notifier.notify("STOPPING=1")
        self.notifier.close()

    def _run(self) -> None:
        while not self._stop.wait(self.poll_s):
            if self.ticks() > 0:
                break
        else:
            return
        self.ready_sent = self.notifier.notify("READY=1", f"STATUS={self.status}")
        if self.interval_s is None:
            return
        last = self.ticks()
        while not self._stop.wait(self.interval_s):
            now = self.ticks()
            if now != last:
                self.notifier.notify("WATCHDOG=1")
                self.pings += 1
            else:
                self.missed += 1
                log.error("control loop has not ticked for %.2f s: no watchdog ping (systemd restarts the runtime "
                          "after WatchdogSec)", self.interval_s)
            last = now
