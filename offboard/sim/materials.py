"""Every physical constant of the simulated MiniRHex, in one place (SI units).

Sources: ``shared/reference/minirhex.md`` (the robot, the XL-320 datasheet) unless a line says the
value is our assumption. The motor's own constants live in ``shared.xl320_motor`` (shared with the
simulated servo bus), and are only re-exported here.
"""

from __future__ import annotations

from shared.xl320_motor import XL320, MotorSpec

# PLA, printed at 100 % infill. Printed parts sit at the low end of the 2.5-3.5 GPa range; 2.5 GPa
# with the Castigliano formula reproduces the published 0.3 N/mm of the 1.7 mm leg.
PLA_YOUNGS_MODULUS_PA = 2.5e9
PLA_DENSITY_KG_M3 = 1240.0

# The wheg: a semicircular arc of the design's hip-to-tip length; its width is fixed by the hub.
WHEG_WIDTH_M = 0.011
# Rubber-coated tips grip; terrains carry contact priority, so their own friction decides.
WHEG_FRICTION = 1.0
# Hub and servo horn that turn with each leg (assumption: a few grams of PLA and plastic).
HUB_MASS_KG = 0.002
HUB_RADIUS_M = 0.010

# The body: everything that does not turn (plate, six servos, battery, electronics).
ROBOT_MASS_KG = 0.425              # all in, nominal legs (the robot as built)
BODY_LENGTH_M = 0.186
BODY_WIDTH_M = 0.100
# Not published: the servo stack plus battery is about 40 mm tall; the hip axes sit at mid-height.
BODY_HEIGHT_M = 0.040
BODY_FRICTION = 0.5                # acrylic plate
HIP_X_M = {"front": 0.065, "middle": 0.0, "back": -0.065}
# Wheg mid-planes: just outside the body's side (half the 11 mm width plus 2 mm clearance);
# the middle legs sit 14.5 mm further out so that they pass the front and back whegs.
HIP_Y_M = {"front": 0.0575, "middle": 0.0720, "back": 0.0575}

# Motor and battery.
MOTOR: MotorSpec = XL320
SUPPLY_VOLTAGE_V = 7.4             # 2S LiPo, nominal; the datasheet values are given at 7.4 V

# Numerics (see docs/simulation.md: the convergence study and the timestep).
TIMESTEP_S = 0.001
LINKS_PER_WHEG = 6
# The wheg's hinges carry, besides the beam's stiffness k, an armature a = k (dt / c)^2 and a
# damping tau * k. Printed links weigh a fraction of a gram, and a stiff spring on such a link
# would need a timestep of tens of microseconds; the armature caps every bending mode at
# c / dt = 500 rad/s (80 Hz: the nominal PLA wheg's own first mode is about 85 Hz, stiffer whegs
# are slowed to it), which is still fast against a stance of hundreds of milliseconds, so the leg
# stays quasi-static. It also gives MuJoCo's contact model a sensible effective mass at the
# links: its soft contacts scale with the inverse mass of the body touched, and a bare 0.3 g link
# pressed by a third of the robot's weight sinks millimetres into the floor (docs/simulation.md).
WHEG_MODE_STEP_PRODUCT = 0.5       # c: highest bending mode omega times the timestep
WHEG_DAMPING_TIME_S = 0.001        # tau: damping ratio about 0.25 at the capped mode
# Terrain contacts (every terrain geom carries these and contact priority): a 5 ms time constant
# (5 timesteps, MuJoCo's stable range starts at 2) and impedance up to 0.99, so that a wheg link
# loaded by a third of the robot's weight penetrates about a tenth of a millimetre.
CONTACT_SOLREF = (0.005, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
GRAVITY_M_S2 = 9.81


def body_mass_kg(nominal_wheg_mass_kg: float) -> float:
    """Mass of the body so that the nominal robot weighs ``ROBOT_MASS_KG`` all in."""
    return ROBOT_MASS_KG - 6.0 * (HUB_MASS_KG + nominal_wheg_mass_kg)
