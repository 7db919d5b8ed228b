"""Whether the robot takes a pushed design or a whegs confirmation: schema validation, then the
installed whegs. Pure.

Refusals reuse ``shared.schema``'s problems verbatim (field, value, allowed range). A design whose
morphology differs from the installed whegs by more than the tolerance is refused unless forced:
its gait was optimised for other legs. The refusal is short and says what differs
(``front 58 -> 72 mm``); the laptop adds the one command that records new whegs once they are
fitted (a ``whegs`` request, ``accept_whegs``). A gait-only design is always checked against the
gait rules alone.
"""

from __future__ import annotations

from typing import Any

from shared.link import messages
from shared.link.messages import Refusal, problems_as_dicts
from shared.schema import MORPHOLOGY_PARAMETERS, Design, Morphology, check_design_dict, design_from_dict

#: How each wheg parameter is named in a one-line difference.
WHEG_LABELS = {"front_wheg_length_mm": "front", "back_wheg_length_mm": "back", "wheg_thickness_mm": "thickness"}


def morphology_differences(design: Morphology, installed: Morphology, tolerance_mm: float) -> list[dict[str, Any]]:
    """One problem per wheg parameter that differs from the installed value by more than the tolerance:
    ``field``, ``value`` (the design's), ``installed`` and a short ``message``."""
    out = []
    for p in MORPHOLOGY_PARAMETERS:
        want, have = getattr(design, p.name), getattr(installed, p.name)
        if abs(want - have) > tolerance_mm:
            out.append({"field": p.key, "value": want, "installed": have,
                        "message": f"installed {have:g} {p.unit}"})
    return out


def describe_differences(diffs: list[dict[str, Any]]) -> str:
    """``front 58 -> 72 mm, thickness 1.7 -> 2.1 mm``: installed -> design, per differing parameter."""
    parts = []
    for d in diffs:
        name = d["field"].split(".")[-1]
        unit = next((p.unit for p in MORPHOLOGY_PARAMETERS if p.name == name), "")
        parts.append(f"{WHEG_LABELS.get(name, name)} {d['installed']:g} -> {d['value']:g} {unit}".rstrip())
    return ", ".join(parts)


def _refuse_problems(obj: Any, require_morphology: bool) -> None:
    problems = check_design_dict(obj, require_morphology=require_morphology)
    if problems:
        reason = messages.INVALID_DESIGN
        if any(p.field == "schema" for p in problems):
            reason = messages.UNKNOWN_VERSION
        detail = "; ".join(str(p) for p in problems)
        raise Refusal(reason, detail, problems_as_dicts(problems))


def accept_design(obj: Any, installed: Morphology, tolerance_mm: float, force: bool) -> Design:
    """The ``Design`` to store and run, or ``Refusal`` (invalid_design, unknown_version, morphology_mismatch)."""
    _refuse_problems(obj, require_morphology=False)
    design = design_from_dict(obj)
    if design.morphology is not None and not force:
        diffs = morphology_differences(design.morphology, installed, tolerance_mm)
        if diffs:
            raise Refusal(messages.MORPHOLOGY_MISMATCH, f"other whegs are installed: {describe_differences(diffs)}",
                          [{k: d[k] for k in ("field", "value", "message")} for d in diffs],
                          body={"installed_whegs": installed.to_dict(),
                                "differences": [{k: d[k] for k in ("field", "value", "installed")} for d in diffs]})
    return design


def accept_whegs(obj: Any) -> Morphology:
    """The whegs a ``whegs`` request says are now fitted: a full design's morphology, or ``Refusal``."""
    _refuse_problems(obj, require_morphology=True)
    return design_from_dict(obj, require_morphology=True).require_morphology()
