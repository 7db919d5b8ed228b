"""Reading a design named on a command line: a path, or ``-`` for standard input."""

from __future__ import annotations

import sys

from shared.schema import Design, load_design, parse_design_json


def read_design_arg(name: str, require_morphology: bool = False) -> Design:
    if name == "-":
        return parse_design_json(sys.stdin.buffer.read(), require_morphology=require_morphology, source="<stdin>")
    return load_design(name, require_morphology=require_morphology)
