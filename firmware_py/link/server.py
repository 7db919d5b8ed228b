"""The robot's end of the link: frames in, requests checked and dispatched, an answer for every one.

``LinkServer.handle_bytes`` is the whole protocol without I/O (bytes in, encoded reply frames out),
so it is tested directly; ``start`` runs it on a transport in a thread. Nothing a sender does can
raise out of it: a damaged frame gets a ``bad_frame`` refusal (rate-limited, since line noise can
make many), a bad key or replay a ``bad_key``/``replay`` refusal, an invalid message its reason, and
a handler bug an ``internal`` refusal. The handler only ever sees requests that passed all checks.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from shared.link import messages
from shared.link.auth import RobotAuth
from shared.link.errors import AuthError, FrameError, LinkError, MessageError
from shared.link.framing import DELIMITER, FrameDecoder, encode_frame
from shared.link.messages import Refusal, Request
from shared.link.transport import Transport

BAD_FRAME_REPLY_INTERVAL_S = 0.2


class RequestHandler(Protocol):
    def handle(self, request: Request) -> dict[str, Any]:
        """The ack body for a valid request; raise ``messages.Refusal`` to refuse."""


@dataclass
class LinkStats:
    frames: int = 0
    bad_frames: int = 0
    acks: int = 0
    refusals: int = 0
    last_refusal: str = ""
    #: Monotonic time of the last request that passed framing, authentication and parsing.
    last_valid_request_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"frames": self.frames, "bad_frames": self.bad_frames, "acks": self.acks,
                "refusals": self.refusals, "last_refusal": self.last_refusal}


class LinkServer:
    def __init__(self, handler: RequestHandler, auth: RobotAuth, transport: Transport | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 log: Callable[[str], None] | None = None) -> None:
        self.handler = handler
        self.auth = auth
        self.transport = transport
        self.clock = clock
        self.log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.stats = LinkStats()
        self._decoder = FrameDecoder()
        self._last_bad_reply_s = -1e9
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # The protocol, without I/O.

    def handle_bytes(self, data: bytes) -> list[bytes]:
        """Encoded reply frames (each with a leading delimiter) for the bytes received."""
        out = []
        for item in self._decoder.feed(data):
            reply = self._bad_frame(item) if isinstance(item, FrameError) else self.handle_payload(item)
            if reply is not None:
                out.append(DELIMITER + encode_frame(reply))
        return out

    def _bad_frame(self, error: FrameError) -> bytes | None:
        self.stats.frames += 1
        self.stats.bad_frames += 1
        self.stats.last_refusal = f"{messages.BAD_FRAME}: {error}"
        now = self.clock()
        if now - self._last_bad_reply_s < BAD_FRAME_REPLY_INTERVAL_S:
            return None
        self._last_bad_reply_s = now
        self.stats.refusals += 1
        return self.auth.seal_reply(None, messages.encode_refusal(
            None, messages.BAD_FRAME, f"frame dropped: {error}"))

    def handle_payload(self, payload: bytes) -> bytes:
        """The reply envelope for one frame's payload."""
        self.stats.frames += 1
        try:
            counter, message = self.auth.open_request(payload)
        except AuthError as exc:
            body = {"highest_counter": self.auth.highest} if exc.reason == messages.REPLAY else None
            return self._refuse(exc.verified_counter, None, exc.reason, exc.detail, body=body)
        except MessageError as exc:
            return self._refuse(None, None, exc.reason, exc.detail)
        rid = messages.request_id_of(message)
        try:
            request = messages.decode_request(message)
        except MessageError as exc:
            return self._refuse(counter, rid, exc.reason, exc.detail, exc.problems)
        self.stats.last_valid_request_s = self.clock()
        try:
            body = self.handler.handle(request)
        except Refusal as exc:
            return self._refuse(counter, rid, exc.reason, exc.detail, exc.problems, exc.body)
        except Exception as exc:  # noqa: BLE001 - a handler bug must not take the link down
            self.log(f"link: handler failed on {request.type}: {type(exc).__name__}: {exc}")
            return self._refuse(counter, rid, messages.INTERNAL, f"{type(exc).__name__}: {exc}")
        try:
            reply = messages.encode_ack(rid, body)
        except (TypeError, ValueError) as exc:
            return self._refuse(counter, rid, messages.INTERNAL, f"reply not encodable: {exc}")
        self.stats.acks += 1
        return self.auth.seal_reply(counter, reply)

    def _refuse(self, counter: int | None, rid: int | None, reason: str, detail: str,
                problems: list[dict[str, Any]] | None = None, body: dict[str, Any] | None = None) -> bytes:
        self.stats.refusals += 1
        self.stats.last_refusal = f"{reason}: {detail}"
        return self.auth.seal_reply(counter, messages.encode_refusal(rid, reason, detail, problems, body))

    # Serving a transport.

    def start(self) -> None:
        if self.transport is None:
            raise LinkError("the link server has no transport to serve")
        self._thread = threading.Thread(target=self._serve, name="link-server", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 1.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def _serve(self) -> None:
        assert self.transport is not None
        while not self._stop.is_set():
            try:
                data = self.transport.read(0.1)
                if not data:
                    continue
                for frame in self.handle_bytes(data):
                    self.transport.write(frame)
            except LinkError as exc:
                self.log(f"link: {exc}")
                self._stop.wait(0.5)
            except Exception as exc:  # noqa: BLE001 - the runtime stays up whatever the link does
                self.log(f"link: unexpected {type(exc).__name__}: {exc}")
                self._stop.wait(0.5)
