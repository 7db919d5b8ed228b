"""USB-serial adapters of a servo bus: which chip a port is, its stable name, and the FTDI latency timer.

An FTDI chip holds received bytes until 62 have arrived or its *latency timer* runs out, 16 ms by
default. A six-servo sync read answers in well under a millisecond at 1 Mbps, and the driver waits
about 11 ms for it (``firmware_py.xl320.port.ReplyTiming``): with the default timer every reply
arrives too late and the runtime latches a bus fault on its first ticks. ROBOTIS advise 1 ms. The
Linux ``ftdi_sio`` driver exposes the timer as ``/sys/bus/usb-serial/devices/ttyUSBn/latency_timer``
(milliseconds, writable by root; it resets when the adapter is plugged in again, hence the udev
rule ``examples/99-rhex-servo-bus.rules``). CH340 and CP210x chips have no such timer.

Reads only (sysfs and ``/dev/serial/by-id``); every root is a parameter (None: the real one), so
tests use a fake tree.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

SYSFS_USB_SERIAL = Path("/sys/bus/usb-serial/devices")
BY_ID_DIR = Path("/dev/serial/by-id")
#: What ROBOTIS advise, and the most this runtime's reply timeouts allow.
MAX_LATENCY_MS = 1
#: The stable name the shipped udev rule gives the servo bus adapter.
STABLE_BUS_PATH = "/dev/rhex-servo-bus"
UDEV_RULE = "examples/99-rhex-servo-bus.rules"

#: USB vendor:product IDs of common USB-serial adapter chips.
ADAPTERS: dict[tuple[int, int], str] = {
    (0x0403, 0x6001): "FTDI FT232R",
    (0x0403, 0x6010): "FTDI FT2232",
    (0x0403, 0x6011): "FTDI FT4232",
    (0x0403, 0x6014): "FTDI FT232H (ROBOTIS U2D2)",
    (0x0403, 0x6015): "FTDI FT-X",
    (0x1A86, 0x7523): "CH340",
    (0x1A86, 0x5523): "CH341",
    (0x1A86, 0x55D4): "CH9102",
    (0x10C4, 0xEA60): "CP210x (CP2102/CP2104)",
    (0x10C4, 0xEA70): "CP2105",
    (0x10C4, 0xEA71): "CP2108",
    (0x16D0, 0x06A7): "USB2AX (CDC ACM)",
}
FTDI_VID = 0x0403


def adapter_name(vid: int | None, pid: int | None) -> str | None:
    """The chip behind a USB vendor/product ID, or None when unknown (or not USB)."""
    if vid is None or pid is None:
        return None
    name = ADAPTERS.get((vid, pid))
    if name is None and vid == FTDI_VID:
        name = f"FTDI (product 0x{pid:04x})"
    return name


def is_ftdi(vid: int | None) -> bool:
    return vid == FTDI_VID


def kernel_name(path: str | os.PathLike[str]) -> str:
    """``ttyUSB0`` for ``/dev/ttyUSB0`` or any symlink to it (by-id, ``/dev/rhex-servo-bus``)."""
    return os.path.basename(os.path.realpath(path))


def latency_timer_ms(path: str | os.PathLike[str], sysfs: Path | None = None) -> int | None:
    """The FTDI latency timer of the port at ``path`` in milliseconds; None when it has none or it
    cannot be read (not an FTDI port, not Linux, a pty)."""
    try:
        text = ((sysfs or SYSFS_USB_SERIAL) / kernel_name(path) / "latency_timer").read_text().strip()
    except OSError:
        return None
    try:
        return int(text)
    except ValueError:
        return None


def by_id_paths(device: str | os.PathLike[str], by_id: Path | None = None) -> list[str]:
    """The ``/dev/serial/by-id`` names of ``device`` (stable across reboots and USB re-enumeration)."""
    target = os.path.realpath(device)
    try:
        entries = sorted((by_id or BY_ID_DIR).iterdir())
    except OSError:
        return []
    return [str(e) for e in entries if os.path.realpath(e) == target]


def latency_fix(path: str | os.PathLike[str], sysfs: Path | None = None) -> str:
    """The commands that set the timer to 1 ms: now, and for good."""
    node = (sysfs or SYSFS_USB_SERIAL) / kernel_name(path) / "latency_timer"
    return (f"echo {MAX_LATENCY_MS} | sudo tee {node} (until it is unplugged), and for good: "
            f"sudo install -m 644 {UDEV_RULE} /etc/udev/rules.d/ && sudo udevadm control --reload && "
            "sudo udevadm trigger")


@dataclass(frozen=True)
class LatencyCheck:
    """The latency timer of a bus port and whether it is too high (None: the port has no timer)."""

    path: str
    latency_ms: int | None

    @property
    def too_high(self) -> bool:
        return self.latency_ms is not None and self.latency_ms > MAX_LATENCY_MS


def check_bus_port(path: str, sysfs: Path | None = None) -> LatencyCheck:
    """The latency timer of the servo bus at ``path`` (a URL such as ``rhexsim://`` has none)."""
    if "://" in path:
        return LatencyCheck(path, None)
    return LatencyCheck(path, latency_timer_ms(path, sysfs))


def latency_warning(path: str, sysfs: Path | None = None) -> str | None:
    """A warning with the fix when the bus adapter's latency timer is above 1 ms, else None."""
    check = check_bus_port(path, sysfs)
    if not check.too_high:
        return None
    return (f"servo bus {path}: the USB adapter's latency timer is {check.latency_ms} ms; replies will miss the "
            f"~11 ms reply timeout and the legs will stop with a bus fault (ROBOTIS advise {MAX_LATENCY_MS} ms). "
            f"Fix: {latency_fix(path, sysfs)}")
