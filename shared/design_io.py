"""Reading a design named on a command line: a path, or ``-`` for standard input."""

from __future__ import annotations

import sys

from shared.schema import MAX_DESIGN_FILE_BYTES, Design, load_design, parse_design_json


def read_design_arg(name: str, require_morphology: bool = False) -> Design:
    if name == "-":
        # One byte past the limit is enough for the check to refuse an endless stream.
        data = sys.stdin.buffer.read(MAX_DESIGN_FILE_BYTES + 1)
        return parse_design_json(data, require_morphology=require_morphology, source="<stdin>")
    return load_design(name, require_morphology=require_morphology)
