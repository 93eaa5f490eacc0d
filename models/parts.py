"""Dimensions of the insertion objects (A.1 Fig. 1), shared by the tools and the peg board.

All lengths in metres. ``clearance`` is the gap per side between object and hole as the
paper gives it; ``sim_clearance`` is what the simulation uses (see models/CONTACT.md):
C's 0.025 mm is below what 1 ms contacts resolve, so it is scaled ×2 (SPEC §6; measured in
reports/clearance-c.md: at 1 ms the peg overlaps the board by 54 % of the 0.025 mm gap, 32 % of
the 0.05 mm one). Every number that depends on C's clearance must quote ``sim_clearance``; so do the insertion skill's
per-object defaults (core/skills/insertion_params.py: ``TILT_SCALE`` = sim_clearance / A's, and
the 20 mm ``H_ABOVE`` of the 0.05 mm objects B and C).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

ObjectName = Literal["A", "B", "C", "D"]


@dataclass(frozen=True)
class InsertionObject:
    name: str
    shape: Literal["box", "cylinder", "key"]
    #: box: (x, y) side lengths; cylinder: (diameter, diameter); key: (blade width, thickness)
    section: tuple[float, float]
    length: float
    clearance: float
    sim_clearance: float
    #: Stop force along z for this object, N (SPEC §6: wall forces differ per object).
    force_limit: float


OBJECTS: dict[str, InsertionObject] = {
    "A": InsertionObject("A", "box", (0.035, 0.025), 0.060, 1.0e-4, 1.0e-4, 40.0),
    "B": InsertionObject("B", "cylinder", (0.040, 0.040), 0.050, 5.0e-5, 5.0e-5, 60.0),
    "C": InsertionObject("C", "cylinder", (0.030, 0.030), 0.050, 2.5e-5, 5.0e-5, 60.0),
    "D": InsertionObject("D", "key", (0.008, 0.0025), 0.037, 1.0e-4, 1.0e-4, 40.0),
}


# ---------------------------------------------------------------------------------------------
# the copper sliding ring of a car starter (A.4 §3.3, Fig. 5): a ring base with two wings and two
# lugs (ears), inserted into a metal pallet (a multiple peg-in-hole: the base into its round seat,
# both lugs into their holes). The paper gives no dimensions; these are of a small starter's
# slip ring, chosen so that a 1 mm target error already fails (clearances 0.3 mm per side).


@dataclass(frozen=True)
class RingPart:
    """Dimensions, m. Part frame = tool frame: z down into the work, origin at the flange. The
    ring base is a cylinder (its bore is hidden under the gripper and plays no part in the fit);
    the wings are flat tabs at the base's top along ±y; each ear is a radial arm at the base's
    top along ±x ending in a lug that hangs down beside the base, its tip ``−ear_below`` above the
    base's bottom: the "upper part lugs" of A.4 §3.3 — the base enters its seat first, the lugs
    their holes 2 mm later."""

    base_radius: float = 0.014
    base_height: float = 0.008
    wing_length: float = 0.010  # radially beyond the base
    wing_width: float = 0.008
    wing_thickness: float = 0.0012
    ear_radius: float = 0.022  # lug's inner face from the axis
    ear_thickness: float = 0.0025  # lug, radial
    ear_width: float = 0.005  # lug, tangential
    ear_below: float = -0.002  # lug tip below the base's bottom (< 0: above it: "upper part lugs", A.4 §3.3)
    arm_thickness: float = 0.0015  # the arm from the base to the lug, at the base's top
    #: clearance per side of the base in its seat and of a lug in its hole
    clearance: float = 3.0e-4
    seat_depth: float = 0.006  # the base's seat below the pallet top
    #: the lug's stiffness against bending about its tangential axis at the arm, N·m/rad (a
    #: 0.8 mm copper strip 5 mm wide, 14 mm long: E I / L = 117 GPa · 2.1e-13 m⁴ / 14 mm ≈ 1.8)
    ear_stiffness: float = 1.8
    mass: float = 0.012  # kg, the copper ring (ρ 8.9 g/cm³)
    #: stop force along z (the contact limit of the insertion), N
    force_limit: float = 40.0


RING = RingPart()
