"""The compliant C-shaped wheg: the paper's beam model and its rigid-link chain.

A wheg is a semicircular PLA arc from the hip axis to the tip, of hip-to-tip length L (radius
R = L / 2), width w and radial thickness t. The co-design paper's appendix (Castigliano) gives its
tip stiffness along the hip-tip chord

    K = 2 E I / (pi R^3),   I = w t^3 / 12.

In MuJoCo the arc is ``n`` straight links (capsules on the chords between ``n + 1`` vertices on
the arc) joined by spring hinges about the leg's axis: one at the root (the clamped end, at the
hip) and one at each interior vertex. The hinge stiffnesses follow a uniform beam
(``k_j = c / w_j``, trapezoid weights ``w_0 = 1/2`` at the root, 1 inside) and ``c`` comes from
the chain's Jacobian: with ``J2`` the tip's displacement along the chord per joint angle, the
energy of a tip deflection ``1/2 K (J2 dtheta)^2`` must equal the joints' ``1/2 dtheta^T K_T
dtheta``, i.e. ``J2 K_T^-1 J2^T = 1/K``, so ``c = K sum_j w_j J2_j^2``. For vertices on the arc
this is exactly ``E I / ds`` (ds = pi R / n, the beam's own discretisation), for every n >= 2;
a test checks both, and a static simulation checks the deflection.

Leg frame: x forward, z up, hip at the origin, leg angle 0 = the chord pointing straight down,
the arc bulging forward (the side that rolls on the ground as the leg turns forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.sim import materials


@dataclass(frozen=True)
class WhegBeam:
    """One wheg as a curved beam (SI units)."""

    length_m: float
    thickness_m: float
    width_m: float = materials.WHEG_WIDTH_M
    youngs_modulus_pa: float = materials.PLA_YOUNGS_MODULUS_PA
    density_kg_m3: float = materials.PLA_DENSITY_KG_M3

    def __post_init__(self) -> None:
        for name in ("length_m", "thickness_m", "width_m", "youngs_modulus_pa", "density_kg_m3"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ValueError(f"wheg {name} must be a positive finite number, got {value!r}")

    @property
    def radius_m(self) -> float:
        return 0.5 * self.length_m

    @property
    def arc_length_m(self) -> float:
        return math.pi * self.radius_m

    @property
    def second_moment_m4(self) -> float:
        return self.width_m * self.thickness_m ** 3 / 12.0

    @property
    def bending_stiffness_n_m2(self) -> float:
        return self.youngs_modulus_pa * self.second_moment_m4

    @property
    def tip_stiffness_n_per_m(self) -> float:
        """K = 2 E I / (pi R^3): force along the hip-tip chord per metre of tip deflection."""
        return 2.0 * self.bending_stiffness_n_m2 / (math.pi * self.radius_m ** 3)

    @property
    def volume_m3(self) -> float:
        return self.width_m * self.thickness_m * self.arc_length_m

    @property
    def mass_kg(self) -> float:
        return self.density_kg_m3 * self.volume_m3


def beam_for(length_mm: float, thickness_mm: float,
             youngs_modulus_pa: float = materials.PLA_YOUNGS_MODULUS_PA) -> WhegBeam:
    return WhegBeam(length_mm * 1e-3, thickness_mm * 1e-3, youngs_modulus_pa=youngs_modulus_pa)


def vertices(radius_m: float, n_links: int) -> list[tuple[float, float]]:
    """The chain's n + 1 vertices (x, z) on the arc, hip first, tip last (leg frame, angle 0)."""
    if n_links < 2:
        raise ValueError(f"a wheg needs at least 2 links, got {n_links}")
    out = []
    for j in range(n_links + 1):
        alpha = math.pi * j / n_links
        out.append((radius_m * math.sin(alpha), -radius_m * (1.0 - math.cos(alpha))))
    return out


def joint_vertices(n_links: int) -> range:
    """Indices of the vertices carrying a spring hinge: the root and every interior vertex."""
    return range(n_links)


def trapezoid_weights(n_links: int) -> list[float]:
    return [0.5 if j == 0 else 1.0 for j in joint_vertices(n_links)]


def tip_jacobian(points: list[tuple[float, float]], direction: tuple[float, float]) -> list[float]:
    """Tip displacement along ``direction`` (unit, x-z) per radian of each hinge (about +y).

    A rotation d about +y of the hinge at p moves the tip by d * (dz, -dx), (dx, dz) = tip - p.
    """
    tx, tz = points[-1]
    ux, uz = direction
    return [(tz - pz) * ux - (tx - px) * uz for px, pz in (points[j] for j in joint_vertices(len(points) - 1))]


def chord_direction(points: list[tuple[float, float]]) -> tuple[float, float]:
    """Unit vector from the tip toward the hip: the direction of the load that presses the tip in."""
    (hx, hz), (tx, tz) = points[0], points[-1]
    norm = math.hypot(hx - tx, hz - tz)
    return ((hx - tx) / norm, (hz - tz) / norm)


def joint_stiffnesses(beam: WhegBeam, n_links: int) -> list[float]:
    """Hinge stiffnesses (N m/rad), root first, so that the chain's chord stiffness is K."""
    points = vertices(beam.radius_m, n_links)
    j2 = tip_jacobian(points, chord_direction(points))
    weights = trapezoid_weights(n_links)
    c = beam.tip_stiffness_n_per_m * sum(w * j * j for w, j in zip(weights, j2))
    return [c / w for w in weights]


def chain_compliance(points: list[tuple[float, float]], stiffnesses: list[float],
                     direction: tuple[float, float]) -> float:
    """Linear tip compliance (m/N) of the hinge chain for a tip force along ``direction``."""
    jac = tip_jacobian(points, direction)
    return sum(j * j / k for j, k in zip(jac, stiffnesses))


def castigliano_compliance(beam: WhegBeam, direction: str) -> float:
    """The continuous beam's tip compliance (m/N): ``"chord"`` (= 1/K) or ``"perpendicular"``.

    Perpendicular (in-plane, across the chord): the moment at arc angle a is F R (1 + cos a), so
    delta = F R^3 / (E I) * integral_0^pi (1 + cos a)^2 da = 3 pi F R^3 / (2 E I).
    """
    r3_ei = beam.radius_m ** 3 / beam.bending_stiffness_n_m2
    if direction == "chord":
        return math.pi / 2.0 * r3_ei
    if direction == "perpendicular":
        return 1.5 * math.pi * r3_ei
    raise ValueError(f"unknown load direction {direction!r}: use 'chord' or 'perpendicular'")


def damping_coefficients(stiffnesses: list[float], time_constant_s: float = materials.WHEG_DAMPING_TIME_S
                         ) -> list[float]:
    """Stiffness-proportional damping (N m s/rad): tau * k per hinge."""
    return [time_constant_s * k for k in stiffnesses]


def armatures(stiffnesses: list[float], timestep_s: float = materials.TIMESTEP_S,
              mode_step_product: float = materials.WHEG_MODE_STEP_PRODUCT) -> list[float]:
    """Hinge armature (kg m^2) that caps each hinge's mode at ``mode_step_product / timestep_s``."""
    scale = (timestep_s / mode_step_product) ** 2
    return [k * scale for k in stiffnesses]
