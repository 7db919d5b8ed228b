"""Can a design be built? Each wheg's swept disc against its neighbours' shafts and the body.

A wheg turns a full circle about its hip, so it sweeps a disc of radius L + t/2 (hip-to-tip length
plus half the arc's thickness: the tip's outer skin) in its own plane band, the 11 mm of its
width. Any part of the robot whose extent across the body (y) overlaps that band must stay outside
the disc by ``clearance_mm`` in the side view (x, z). On the MiniRHex (``MINIRHEX``, the
assumptions in ``docs/simulation.md``) that part is the middle leg's shaft: the middle legs sit
14.5 mm further out than the front and back ones, so their shafts cross the front and back whegs'
bands at x = 0, 65 mm from those hips. The body box and the front and back shafts are checked the
same way (no wheg band reaches them on the MiniRHex); the front and back whegs share a band but
belong to the same tripod and turn in phase, so their discs may overlap (the simulator's
self-collision catches any contact between them).

All lengths in mm. Pure Python (the robot imports ``shared``); the optimiser's search space and
``rhex-codesign validate`` call the same ``check``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from shared.schema import Problem

POSITIONS = ("front", "middle", "back")


@dataclass(frozen=True)
class RobotGeometry:
    """Where the MiniRHex's parts are (mm, body frame: x forward, y left, z up, hips at z = 0)."""

    #: Hip axes along the body (reference: hips at x = +65, 0, -65 mm).
    hip_x_mm: Mapping[str, float] = field(default_factory=lambda: {"front": 65.0, "middle": 0.0, "back": -65.0})
    #: Wheg mid-planes: just outside the body's side (half the 11 mm width plus 2 mm); the middle
    #: legs 14.5 mm further out (reference), so that they pass the front and back whegs.
    wheg_plane_y_mm: Mapping[str, float] = field(default_factory=lambda: {"front": 57.5, "middle": 72.0,
                                                                          "back": 57.5})
    wheg_width_mm: float = 11.0
    #: The body box (186 x 100 mm footprint; 40 mm tall, an assumption), hips at mid-height.
    body_length_mm: float = 186.0
    body_width_mm: float = 100.0
    body_height_mm: float = 40.0
    #: Radius of each leg's shaft (the printed shaft on the XL-320 horn), from the body's side to
    #: its wheg. Not published: 5 mm is the largest with which the robot as built (58 mm whegs,
    #: 1.7 mm thick) clears the middle shafts by ``clearance_mm``.
    shaft_radius_mm: float = 5.0
    #: How far the leg's screw heads stand proud of the wheg's outer face (M3 socket heads).
    fastener_height_mm: float = 3.0
    #: Gap kept between a sweeping wheg and any part: print tolerance and the rubber dip on the tips.
    clearance_mm: float = 1.0

    def band(self, position: str) -> tuple[float, float]:
        """The wheg's plane band across the body (y range, mm)."""
        y = self.wheg_plane_y_mm[position]
        return y - 0.5 * self.wheg_width_mm, y + 0.5 * self.wheg_width_mm

    def parts(self) -> list[Part]:
        """The parts a wheg can meet: each leg's shaft (with its fasteners) and the body."""
        out = [Part("body", "box", 0.0, 0.0, 0.5 * self.body_width_mm,
                    (0.5 * self.body_length_mm, 0.5 * self.body_height_mm))]
        for p in POSITIONS:
            inner, outer = self.band(p)
            out.append(Part(f"{p} shaft", "shaft", self.hip_x_mm[p], 0.5 * self.body_width_mm, inner,
                            (self.shaft_radius_mm,), p))
            out.append(Part(f"{p} fasteners", "shaft", self.hip_x_mm[p], outer, outer + self.fastener_height_mm,
                            (self.shaft_radius_mm,), p))
        return out


@dataclass(frozen=True)
class Part:
    """A part in the side view: a ``shaft`` (circle of radius ``size[0]`` at (x, 0)) or a ``box``
    (half extents ``size`` in x and z, centred at (x, 0)), spanning ``y_from..y_to`` across the body."""

    name: str
    shape: str
    x_mm: float
    y_from_mm: float
    y_to_mm: float
    size: tuple[float, ...]
    owner: str | None = None


MINIRHEX = RobotGeometry()


@dataclass(frozen=True)
class Interference:
    """A wheg whose swept disc comes closer to a part than the clearance (``gap_mm`` < clearance)."""

    wheg: str
    part: str
    gap_mm: float
    clearance_mm: float

    @property
    def message(self) -> str:
        what = "sweep through" if self.gap_mm < 0 else "pass within"
        return (f"cannot be built: the {self.wheg} whegs {what} the {self.part} as they turn (gap "
                f"{self.gap_mm:.2f} mm, {self.clearance_mm:g} mm needed)")

    @property
    def field(self) -> str:
        # The middle whegs have no length of their own (the mean of front and back).
        return "morphology" if self.wheg == "middle" else f"morphology.{self.wheg}_wheg_length_mm"

    def __str__(self) -> str:
        return f"{self.field}: {self.message}"


def sweep_radius_mm(length_mm: float, thickness_mm: float) -> float:
    """Radius of the disc a wheg sweeps about its hip: hip-to-tip length plus half the thickness."""
    return length_mm + 0.5 * thickness_mm


def _distance_to_part(hip_x: float, part: Part) -> float:
    """Side-view distance from a hip axis (x, 0) to the part's outline (0 if inside it)."""
    if part.shape == "shaft":
        return abs(part.x_mm - hip_x) - part.size[0]
    half_x, _ = part.size  # the hip axes sit at the box's mid-height: only x separates them
    return max(0.0, abs(hip_x - part.x_mm) - half_x)


def _overlaps(band: tuple[float, float], part: Part) -> bool:
    return part.y_from_mm < band[1] and band[0] < part.y_to_mm


def reach_limits_mm(position: str, geometry: RobotGeometry = MINIRHEX) -> list[tuple[str, float]]:
    """(part, the largest sweep radius that keeps the clearance) for every part in the wheg's band."""
    band = geometry.band(position)
    hip_x = geometry.hip_x_mm[position]
    return [(part.name, _distance_to_part(hip_x, part) - geometry.clearance_mm)
            for part in geometry.parts() if part.owner != position and _overlaps(band, part)]


def max_wheg_length_mm(position: str, thickness_mm: float, geometry: RobotGeometry = MINIRHEX) -> float:
    """The longest wheg at ``position`` (mm, hip to tip) of this thickness that is buildable
    (``math.inf`` when no part is in its band)."""
    limits = [limit for _, limit in reach_limits_mm(position, geometry)]
    return min(limits) - 0.5 * thickness_mm if limits else math.inf


def check(front_wheg_length_mm: float, back_wheg_length_mm: float, wheg_thickness_mm: float,
          geometry: RobotGeometry = MINIRHEX) -> list[Interference]:
    """Every interference of a morphology (empty: buildable). The middle whegs take the mean of
    the front and back lengths, as in ``shared.schema``."""
    lengths = {"front": front_wheg_length_mm, "back": back_wheg_length_mm,
               "middle": 0.5 * (front_wheg_length_mm + back_wheg_length_mm)}
    found = []
    for position in POSITIONS:
        reach = sweep_radius_mm(lengths[position], wheg_thickness_mm)
        for part, limit in reach_limits_mm(position, geometry):
            gap = limit + geometry.clearance_mm - reach
            if gap < geometry.clearance_mm:
                found.append(Interference(position, part, gap, geometry.clearance_mm))
    return found


def check_morphology(morphology, geometry: RobotGeometry = MINIRHEX) -> list[Interference]:
    """``check`` for a ``shared.schema.Morphology``."""
    return check(morphology.front_wheg_length_mm, morphology.back_wheg_length_mm, morphology.wheg_thickness_mm,
                 geometry)


def problems(morphology, geometry: RobotGeometry = MINIRHEX) -> list[Problem]:
    """The interferences of a ``Morphology`` as design-file problems (field, value, message)."""
    lengths = {"front": morphology.front_wheg_length_mm, "back": morphology.back_wheg_length_mm}
    return [Problem(i.field, lengths.get(i.wheg), i.message) for i in check_morphology(morphology, geometry)]


def is_buildable(front_wheg_length_mm: float, back_wheg_length_mm: float, wheg_thickness_mm: float,
                 geometry: RobotGeometry = MINIRHEX) -> bool:
    return not check(front_wheg_length_mm, back_wheg_length_mm, wheg_thickness_mm, geometry)
