"""The power monitor's transport: a bus of 16-bit registers behind one abstract class.

``WordBus`` does the shared work (argument checks, one transaction at a time, error mapping) and
calls two small hooks a backend implements. Backends, chosen by ``open_word_bus``:

- ``SmbusWordBus``: a Linux ``/dev/i2c-N`` adapter through smbus2 (imported only when asked for).
- ``UnixSocketWordBus``: the simulated chips of ``rhex-hil power``, over the frames of ``wire.py``.

Values are register values, MSB first as the chips send them; only this module knows that an
SMBus word read delivers the first byte on the wire as the low byte.
"""

from __future__ import annotations

import errno
import socket
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

from firmware_py.power import wire
from firmware_py.power.errors import I2cError, I2cNackError, I2cTimeoutError, PowerSensorError, WireFormatError

DEFAULT_TIMEOUT_S = 1.0


class WordBus(ABC):
    """Read and write 16-bit registers of devices at 7-bit addresses; thread safe."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._lock = threading.Lock()
        self._closed = False

    def read_word(self, address: int, register: int) -> int:
        self._check(address, register)
        with self._lock:
            self._check_open()
            value = self._read_word(address, register)
        if not 0 <= value <= 0xFFFF:
            raise I2cError(f"{self.name}: read of 0x{address:02X} register 0x{register:02X} gave {value!r}")
        return value

    def write_word(self, address: int, register: int, value: int) -> None:
        self._check(address, register)
        if not (isinstance(value, int) and 0 <= value <= 0xFFFF):
            raise ValueError(f"a register value is 0..0xFFFF, not {value!r}")
        with self._lock:
            self._check_open()
            self._write_word(address, register, value)

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> WordBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check(self, address: int, register: int) -> None:
        if not (isinstance(address, int) and 0x03 <= address <= 0x77):
            raise ValueError(f"an I2C address is 0x03..0x77, not {address!r}")
        if not (isinstance(register, int) and 0 <= register <= 0xFF):
            raise ValueError(f"a register pointer is 0..0xFF, not {register!r}")

    def _check_open(self) -> None:
        if self._closed:
            raise I2cError(f"{self.name} is closed")

    @abstractmethod
    def _read_word(self, address: int, register: int) -> int: ...

    @abstractmethod
    def _write_word(self, address: int, register: int, value: int) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...


def swap_bytes(word: int) -> int:
    return ((word & 0xFF) << 8) | (word >> 8)


class SmbusWordBus(WordBus):
    """A Linux I2C adapter (``/dev/i2c-N``) through smbus2.

    ``smbus_factory(path)`` must return an object shaped like ``smbus2.SMBus``; tests pass a fake.
    """

    def __init__(self, path: str, smbus_factory: Callable[[str], Any] | None = None) -> None:
        super().__init__(path)
        if smbus_factory is None:
            try:
                import smbus2
            except ImportError as exc:
                raise PowerSensorError("a real I2C bus needs smbus2: pip install 'rhex-codesign[robot]'") from exc
            smbus_factory = smbus2.SMBus
        try:
            self._bus = smbus_factory(path)
        except OSError as exc:
            raise I2cError(f"cannot open I2C bus {path}: {exc.strerror or exc} "
                           "(is I2C enabled and do you have access to it?)") from exc

    def _read_word(self, address: int, register: int) -> int:
        try:
            raw = self._bus.read_word_data(address, register)
        except OSError as exc:
            raise self._error("read", address, register, exc) from exc
        # SMBus puts the first byte received in the low byte; the INA chips send the MSB first.
        return swap_bytes(raw)

    def _write_word(self, address: int, register: int, value: int) -> None:
        try:
            self._bus.write_word_data(address, register, swap_bytes(value))
        except OSError as exc:
            raise self._error("write", address, register, exc) from exc

    def _close(self) -> None:
        self._bus.close()

    def _error(self, what: str, address: int, register: int, exc: OSError) -> I2cError:
        where = f"{self.name}: {what} of 0x{address:02X} register 0x{register:02X}"
        if exc.errno in (errno.EREMOTEIO, errno.ENXIO, errno.EIO):
            return I2cNackError(f"{where}: no acknowledge (is the chip connected at that address?)")
        if exc.errno == errno.ETIMEDOUT:
            return I2cTimeoutError(f"{where} timed out")
        return I2cError(f"{where} failed: {exc.strerror or exc}")


class UnixSocketWordBus(WordBus):
    """The simulated chips served by ``rhex-hil power --socket PATH`` (see ``wire.py``).

    After a timeout or a garbled reply the connection is dropped and made again on the next call,
    so a late reply can never be taken for the answer to a later request.
    """

    def __init__(self, path: str, timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        super().__init__(f"unix:{path}")
        self.path = path
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None
        self._connect()

    def _connect(self) -> socket.socket:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(self.timeout_s)
        try:
            sock.connect(self.path)
        except OSError as exc:
            sock.close()
            raise I2cError(f"no simulated I2C bus at {self.path}: {exc.strerror or exc} "
                           f"(start one with: rhex-hil power --socket {self.path})") from exc
        self._sock = sock
        return sock

    def _drop(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _recv_exactly(self, sock: socket.socket, n: int) -> bytes:
        data = bytearray()
        while len(data) < n:
            chunk = sock.recv(n - len(data))
            if not chunk:
                raise I2cError(f"the simulated I2C bus at {self.path} closed the connection")
            data += chunk
        return bytes(data)

    def _transact(self, frame: bytes, address: int, register: int) -> wire.Reply:
        sock = self._sock or self._connect()
        try:
            sock.sendall(frame)
            length = self._recv_exactly(sock, 1)[0]
            reply = wire.decode_reply(self._recv_exactly(sock, length))
        except TimeoutError as exc:
            self._drop()
            raise I2cTimeoutError(f"{self.name}: no reply from 0x{address:02X} register 0x{register:02X} "
                                  f"within {self.timeout_s:g} s") from exc
        except WireFormatError as exc:
            self._drop()
            raise I2cError(f"{self.name}: garbled reply: {exc}") from exc
        except I2cError:
            self._drop()
            raise
        except OSError as exc:
            self._drop()
            raise I2cError(f"{self.name}: {exc.strerror or exc}") from exc
        if reply.status == wire.STATUS_NACK:
            raise I2cNackError(f"{self.name}: 0x{address:02X} register 0x{register:02X}: {reply.message}")
        if reply.status != wire.STATUS_OK:
            raise I2cError(f"{self.name} refused the request: {reply.message}")
        return reply

    def _read_word(self, address: int, register: int) -> int:
        reply = self._transact(wire.encode_read(address, register), address, register)
        if reply.value is None:
            self._drop()
            raise I2cError(f"{self.name}: a read of 0x{address:02X} register 0x{register:02X} came back empty")
        return reply.value

    def _write_word(self, address: int, register: int, value: int) -> None:
        self._transact(wire.encode_write(address, register, value), address, register)

    def _close(self) -> None:
        self._drop()


def open_word_bus(transport: str, target: str, timeout_s: float = DEFAULT_TIMEOUT_S) -> WordBus:
    """The bus for a parsed spec: ``("unix", PATH)`` or ``("i2c", "/dev/i2c-N")``."""
    if transport == "unix":
        return UnixSocketWordBus(target, timeout_s)
    if transport == "i2c":
        return SmbusWordBus(target)
    raise PowerSensorError(f"unknown I2C transport {transport!r} (known: i2c, unix)")
