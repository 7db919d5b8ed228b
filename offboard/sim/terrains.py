"""The four terrains, read from the data files in ``terrains/`` and turned into MJCF.

Each ``terrains/NAME.json`` holds one terrain's parameters (``kind`` says how to build it):
``plane`` (flat), ``heightfield`` (rough, random bumps drawn from the trial's seed), ``stairs``
(boxes) and ``ramp`` (an inclined plane). Every terrain geom has contact ``priority`` 1, so its own
friction is the contact's, whatever the whegs' (MuJoCo would otherwise take the larger of the two,
and a slippery ramp under rubber tips would not be slippery).

A terrain also gives the frame the robot starts in (``surface_origin``, ``surface_rotation``: the
home pose is that frame lifted by the standing height) and the ``up`` direction tilt is measured
from. Only ``rough`` depends on the seed; the others are the same for every seed.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from offboard.sim import materials
from offboard.sim.names import TERRAINS

TERRAIN_DIR = Path(__file__).with_name("terrains")
KINDS = ("plane", "heightfield", "stairs", "ramp")
HFIELD_NAME = "terrain_hfield"


class TerrainError(ValueError):
    """An unknown terrain name, or a terrain data file that is missing or malformed."""


@dataclass(frozen=True)
class TerrainSpec:
    """One terrain's data file, decoded."""

    name: str
    kind: str
    friction: float
    description: str
    params: dict[str, Any] = field(default_factory=dict)

    def number(self, key: str) -> float:
        try:
            value = self.params[key]
        except KeyError:
            raise TerrainError(f"terrain {self.name!r}: data file lacks {key!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise TerrainError(f"terrain {self.name!r}: {key!r} must be a finite number, got {value!r}")
        return float(value)

    def pair(self, key: str) -> tuple[float, float]:
        value = self.params.get(key)
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise TerrainError(f"terrain {self.name!r}: {key!r} must be a pair of numbers, got {value!r}")
        lo, hi = float(value[0]), float(value[1])
        if not lo < hi:
            raise TerrainError(f"terrain {self.name!r}: {key!r} must be increasing, got {value!r}")
        return lo, hi


def load_terrain(name: str) -> TerrainSpec:
    """The terrain called ``name`` (one of ``TERRAINS``); raises ``TerrainError`` otherwise."""
    if name not in TERRAINS:
        raise TerrainError(f"unknown terrain {name!r}: choose one of {', '.join(TERRAINS)}")
    path = TERRAIN_DIR / f"{name}.json"
    try:
        raw = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise TerrainError(f"terrain data file {path} cannot be read: {exc}") from exc
    return terrain_from_dict(raw, source=str(path))


def resolve(terrain: str | TerrainSpec) -> TerrainSpec:
    """A terrain name's data file, or a ``TerrainSpec`` as given (calibration studies pass their own)."""
    return terrain if isinstance(terrain, TerrainSpec) else load_terrain(terrain)


def terrain_from_dict(raw: Any, source: str = "terrain") -> TerrainSpec:
    if not isinstance(raw, dict):
        raise TerrainError(f"{source}: a terrain must be a JSON object")
    kind = raw.get("kind")
    if kind not in KINDS:
        raise TerrainError(f"{source}: kind must be one of {', '.join(KINDS)}, got {kind!r}")
    friction = raw.get("friction")
    if isinstance(friction, bool) or not isinstance(friction, (int, float)) or not 0.0 < friction < 10.0:
        raise TerrainError(f"{source}: friction must be a number in (0, 10), got {friction!r}")
    params = {k: v for k, v in raw.items() if k not in ("name", "kind", "friction", "description")}
    return TerrainSpec(str(raw.get("name", source)), kind, float(friction), str(raw.get("description", "")), params)


@dataclass
class TerrainScene:
    """A terrain ready to go into a scene: MJCF fragments, heightfield data and the start frame."""

    spec: TerrainSpec
    asset_xml: str
    worldbody_xml: str
    surface_origin: tuple[float, float, float]
    surface_rotation: np.ndarray  # 3 x 3, world from surface frame
    up: tuple[float, float, float]
    #: Heightfield elevations normalised to [0, 1], row 0 at -y, column 0 at -x (MuJoCo's layout).
    hfield: np.ndarray | None = None
    hfield_nrow: int = 0
    hfield_ncol: int = 0


def _fmt(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _friction(spec: TerrainSpec) -> str:
    # The contact parameters ride along with the friction on every terrain geom (priority 1 makes
    # the terrain's own values the contact's).
    return (f'{_fmt(spec.friction, 0.005, 0.0001)}" solref="{_fmt(*materials.CONTACT_SOLREF)}"'
            f' solimp="{_fmt(*materials.CONTACT_SOLIMP)}')


def build_terrain(spec: TerrainSpec, seed: int = 0, hfield_source: str = "runtime") -> TerrainScene:
    """MJCF for ``spec``. ``hfield_source``: ``runtime`` (the caller fills ``hfield_data`` after
    compiling), ``inline`` (elevations in the XML) or ``file:NAME`` (a binary file to write beside)."""
    builder = {"plane": _flat, "heightfield": _rough, "stairs": _stairs, "ramp": _ramp}[spec.kind]
    return builder(spec, seed, hfield_source)


_GROUND_ASSETS = """
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
      markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
    <material name="terrain" rgba="0.45 0.42 0.38 1"/>
    <material name="ramp" rgba="0.55 0.65 0.75 1"/>"""


def _flat(spec: TerrainSpec, seed: int, hfield_source: str) -> TerrainScene:
    body = (f'    <geom name="floor" type="plane" size="0 0 0.05" material="groundplane" priority="1"'
            f' friction="{_friction(spec)}" contype="0" conaffinity="1"/>\n')
    return TerrainScene(spec, _GROUND_ASSETS, body, (0.0, 0.0, 0.0), np.eye(3), (0.0, 0.0, 1.0))


def heightfield_heights(spec: TerrainSpec, seed: int) -> tuple[np.ndarray, float, float, float, float]:
    """(heights m, nrow x ncol, row 0 at -y), x0, x1, half width y, cell: the rough terrain's grid."""
    x0, x1 = spec.pair("x_range_m")
    half_y = spec.number("y_half_width_m")
    cell = spec.number("cell_m")
    max_h = spec.number("max_bump_height_m")
    min_frac = spec.number("min_bump_height_fraction")
    r_lo, r_hi = spec.pair("bump_radius_range_m")
    density = spec.number("bumps_per_m2")
    flat_until = spec.number("flat_start_until_x_m")
    blend = spec.number("blend_length_m")
    if not (cell > 0 and max_h > 0 and half_y > 0 and density >= 0 and blend > 0 and 0 <= min_frac <= 1):
        raise TerrainError(f"terrain {spec.name!r}: heightfield parameters out of range")
    ncol = int(round((x1 - x0) / cell)) + 1
    nrow = int(round(2 * half_y / cell)) + 1
    xs = np.linspace(x0, x1, ncol)
    ys = np.linspace(-half_y, half_y, nrow)
    rng = np.random.default_rng(seed)
    n_bumps = int(round(density * (x1 - x0) * 2 * half_y))
    cx = rng.uniform(x0, x1, n_bumps)
    cy = rng.uniform(-half_y, half_y, n_bumps)
    radius = rng.uniform(r_lo, r_hi, n_bumps)
    height = max_h * rng.uniform(min_frac, 1.0, n_bumps)
    heights = np.zeros((nrow, ncol))
    for bx, by, br, bh in zip(cx, cy, radius, height):
        # Each bump touches only the cells within its radius: add it on that window.
        c0, c1 = np.searchsorted(xs, [bx - br, bx + br])
        r0, r1 = np.searchsorted(ys, [by - br, by + br])
        if c0 >= c1 or r0 >= r1:
            continue
        dx = xs[c0:c1][None, :] - bx
        dy = ys[r0:r1][:, None] - by
        d = np.sqrt(dx * dx + dy * dy) / br
        heights[r0:r1, c0:c1] += np.where(d < 1.0, 0.5 * bh * (1.0 + np.cos(np.pi * np.minimum(d, 1.0))), 0.0)
    np.minimum(heights, max_h, out=heights)
    # Level under the start pose, blended in so there is no step at the edge.
    u = np.clip((xs - flat_until) / blend, 0.0, 1.0)
    heights *= (u * u * (3.0 - 2.0 * u))[None, :]
    return heights, x0, x1, half_y, cell


def _rough(spec: TerrainSpec, seed: int, hfield_source: str) -> TerrainScene:
    heights, x0, x1, half_y, _ = heightfield_heights(spec, seed)
    nrow, ncol = heights.shape
    top = float(heights.max()) or 1e-6
    normalised = heights / top
    base = 0.01  # depth of the heightfield's solid base below z = 0
    size = _fmt(0.5 * (x1 - x0), half_y, top, base)
    if hfield_source == "runtime":
        source = f'nrow="{nrow}" ncol="{ncol}"'
    elif hfield_source == "inline":
        # The elevation attribute lists rows image-style, the +y row first.
        values = " ".join(f"{v:.5g}" for v in normalised[::-1].ravel())
        source = f'nrow="{nrow}" ncol="{ncol}" elevation="{values}"'
    elif hfield_source.startswith("file:"):
        source = f'file="{hfield_source[5:]}"'
    else:
        raise ValueError(f"unknown heightfield source {hfield_source!r}")
    asset = _GROUND_ASSETS + f'\n    <hfield name="{HFIELD_NAME}" {source} size="{size}"/>'
    centre = 0.5 * (x0 + x1)
    body = (f'    <geom name="floor" type="plane" size="0 0 0.05" pos="0 0 {-base:.6g}" material="groundplane"'
            f' priority="1" friction="{_friction(spec)}" contype="0" conaffinity="1"/>\n'
            f'    <geom name="rough" type="hfield" hfield="{HFIELD_NAME}" pos="{_fmt(centre, 0, 0)}"'
            f' material="terrain" priority="1" friction="{_friction(spec)}" contype="0" conaffinity="1"/>\n')
    return TerrainScene(spec, asset, body, (0.0, 0.0, 0.0), np.eye(3), (0.0, 0.0, 1.0),
                        normalised, nrow, ncol)


def _stairs(spec: TerrainSpec, seed: int, hfield_source: str) -> TerrainScene:
    steps = int(spec.number("steps"))
    rise = spec.number("rise_m")
    run = spec.number("run_m")
    edge = spec.number("landing_edge_x_m")
    back = spec.number("landing_back_x_m")
    half_w = spec.number("half_width_m")
    if not (steps >= 1 and rise > 0 and run > 0 and back < edge and half_w > 0):
        raise TerrainError(f"terrain {spec.name!r}: stairs parameters out of range")
    top = steps * rise
    fr = _friction(spec)
    lines = [f'    <geom name="floor" type="plane" size="0 0 0.05" material="groundplane" priority="1"'
             f' friction="{fr}" contype="0" conaffinity="1"/>']
    # Each tread is a box from the floor up to its own height; the last drop lands on the floor.
    treads = [(back, edge, top)] + [(edge + (k - 1) * run, edge + k * run, top - k * rise) for k in range(1, steps)]
    for k, (xa, xb, h) in enumerate(treads):
        name = "landing" if k == 0 else f"step_{k}"
        lines.append(f'    <geom name="{name}" type="box" size="{_fmt(0.5 * (xb - xa), half_w, 0.5 * h)}"'
                     f' pos="{_fmt(0.5 * (xa + xb), 0, 0.5 * h)}" material="terrain" priority="1"'
                     f' friction="{fr}" contype="0" conaffinity="1"/>')
    return TerrainScene(spec, _GROUND_ASSETS, "\n".join(lines) + "\n", (0.0, 0.0, top), np.eye(3), (0.0, 0.0, 1.0))


def _ramp(spec: TerrainSpec, seed: int, hfield_source: str) -> TerrainScene:
    slope = spec.number("slope_deg")
    if not 0.0 <= slope < 45.0:
        raise TerrainError(f"terrain {spec.name!r}: slope_deg must be in [0, 45), got {slope}")
    a = math.radians(slope)
    # Rotating by -slope about y tilts +x uphill: x -> (cos a, 0, sin a), normal -> (-sin a, 0, cos a).
    rotation = np.array([[math.cos(a), 0.0, -math.sin(a)],
                         [0.0, 1.0, 0.0],
                         [math.sin(a), 0.0, math.cos(a)]])
    quat = _fmt(math.cos(-a / 2), 0.0, math.sin(-a / 2), 0.0)
    body = (f'    <geom name="ramp" type="plane" size="0 0 0.05" quat="{quat}" material="ramp" priority="1"'
            f' friction="{_friction(spec)}" contype="0" conaffinity="1"/>\n')
    up = (-math.sin(a), 0.0, math.cos(a))
    return TerrainScene(spec, _GROUND_ASSETS, body, (0.0, 0.0, 0.0), rotation, up)
