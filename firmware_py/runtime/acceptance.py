"""Whether the robot takes a pushed design: schema validation, then the installed whegs. Pure.

Refusals reuse ``shared.schema``'s problems verbatim (field, value, allowed range). A design whose
morphology differs from the installed whegs by more than the tolerance is refused unless forced:
its gait was optimised for other legs. A gait-only design is always checked against the gait
rules alone.
"""

from __future__ import annotations

from typing import Any

from shared.link import messages
from shared.link.messages import Refusal, problems_as_dicts
from shared.schema import MORPHOLOGY_PARAMETERS, Design, Morphology, check_design_dict, design_from_dict


def morphology_differences(design: Morphology, installed: Morphology, tolerance_mm: float) -> list[dict[str, Any]]:
    """One problem per wheg parameter that differs from the installed value by more than the tolerance."""
    out = []
    for p in MORPHOLOGY_PARAMETERS:
        want, have = getattr(design, p.name), getattr(installed, p.name)
        if abs(want - have) > tolerance_mm:
            out.append({"field": p.key, "value": want,
                        "message": f"installed whegs have {have:g} {p.unit}; differs by more than {tolerance_mm:g} "
                                   f"{p.unit} (push with --force to run this gait on them anyway)"})
    return out


def accept_design(obj: Any, installed: Morphology, tolerance_mm: float, force: bool) -> Design:
    """The ``Design`` to store and run, or ``Refusal`` (invalid_design, unknown_version, morphology_mismatch)."""
    problems = check_design_dict(obj)
    if problems:
        reason = messages.INVALID_DESIGN
        if any(p.field == "schema" for p in problems):
            reason = messages.UNKNOWN_VERSION
        detail = "; ".join(str(p) for p in problems)
        raise Refusal(reason, detail, problems_as_dicts(problems))
    design = design_from_dict(obj)
    if design.morphology is not None and not force:
        diffs = morphology_differences(design.morphology, installed, tolerance_mm)
        if diffs:
            raise Refusal(messages.MORPHOLOGY_MISMATCH,
                          "the design is for other whegs than those installed: "
                          + "; ".join(f"{d['field']} {d['value']:g}" for d in diffs), diffs)
    return design
