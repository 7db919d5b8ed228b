"""Servo ID lists as people type them: ``1-6``, ``1,3,5``, ``2-4,6``, ``all`` (0..252)."""

from __future__ import annotations

from firmware_py.xl320.protocol import MAX_ID


def parse_ids(text: str) -> tuple[int, ...]:
    """The IDs named by ``text``, in the order given, each once; ``ValueError`` says what is wrong."""
    text = text.strip()
    if text.lower() == "all":
        return tuple(range(0, MAX_ID + 1))
    if not text:
        raise ValueError("empty servo ID list")
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo_text, sep, hi_text = part.partition("-")
        try:
            lo = int(lo_text)
            hi = int(hi_text) if sep else lo
        except ValueError:
            raise ValueError(f"servo ID list {text!r}: {part!r} is not an ID or a range like 1-6") from None
        if not (0 <= lo <= MAX_ID and 0 <= hi <= MAX_ID):
            raise ValueError(f"servo ID list {text!r}: IDs run from 0 to {MAX_ID}")
        if hi < lo:
            raise ValueError(f"servo ID list {text!r}: range {part!r} runs backwards")
        for servo_id in range(lo, hi + 1):
            if servo_id not in out:
                out.append(servo_id)
    return tuple(out)
