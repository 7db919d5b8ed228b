"""Whether the other end of a link port is a robot link at all, judged from the bytes it sends. Pure.

A laptop pointed at the wrong port (the servo bus pty, a GPS, a link at another baud rate) gets
bytes back that never form a link frame. ``PeerCheck`` watches what arrives until the first valid
frame: Dynamixel Protocol 2.0 status packets (``FF FF FD 00``) mean a servo bus; a run of bytes
without a frame means something else, or another baud rate. The client then stops at once and says
so in one line, instead of sending again and reading for seconds a stream that belongs to another
program (on a shared pty, each byte the laptop reads is one that program never gets).
"""

from __future__ import annotations

from shared.link.errors import LinkError

#: The header of every Dynamixel Protocol 2.0 packet (``FF FF FD`` then the reserved 00).
DYNAMIXEL_HEADER = b"\xff\xff\xfd\x00"
#: Bytes in finished frames none of which decoded, after which the other end is taken for something
#: else (a robot's reply decodes whole: noise on a radio link damages a frame or two, not hundreds
#: of bytes of them).
MAX_STRAY_BYTES = 256
#: At the end of a request's wait with no frame at all, this many bytes of anything are enough.
MIN_STRAY_BYTES_AT_TIMEOUT = 64
#: Stray bytes kept for the header search (bounded: the peer may stream without end).
_KEEP = 64


class NotALinkError(LinkError):
    """The other end of the port sends bytes that are not the robot's link frames."""


class PeerCheck:
    """Feed it every chunk read with the number of valid frames decoded from it (``feed``);
    ``verdict`` is None while the peer may be a robot link, else a sentence saying what it looks like."""

    def __init__(self) -> None:
        self.frames_ok = 0
        self.stray_bytes = 0      # bytes of finished frames (up to a delimiter) that did not decode
        self.unfinished = 0       # bytes since the last delimiter
        self._tail = b""
        self._dynamixel = False

    def feed(self, data: bytes, frames: int = 0) -> None:
        if frames:
            self.frames_ok += frames
        if self.frames_ok or not data:
            return
        window = self._tail + data
        if DYNAMIXEL_HEADER in window:
            self._dynamixel = True
        self._tail = window[-_KEEP:]
        last_zero = data.rfind(0)
        if last_zero < 0:
            self.unfinished += len(data)
        else:
            self.stray_bytes += self.unfinished + last_zero + 1
            self.unfinished = len(data) - last_zero - 1

    def verdict(self, waited_out: bool = False) -> str | None:
        """What the peer looks like; ``waited_out``: a request's whole wait passed without an answer."""
        if self.frames_ok:
            return None
        if self._dynamixel:
            return "it answers with Dynamixel Protocol 2.0 packets: that is a servo bus, not the robot's link"
        received = self.stray_bytes + self.unfinished
        if self.stray_bytes > MAX_STRAY_BYTES or (waited_out and received >= MIN_STRAY_BYTES_AT_TIMEOUT):
            return (f"it sent {received} bytes and not one link frame (another device, or a baud rate other than "
                    "the robot link's)")
        return None
