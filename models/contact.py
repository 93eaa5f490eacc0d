"""Contact and material settings of the workcell, in one place (reasons in models/CONTACT.md)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ContactParams:
    solref: tuple[float, float]
    solimp: tuple[float, float, float, float, float]


#: Stiff contacts for tight fits (SPEC §6): ≈0.15 µm/N give instead of MuJoCo's default 50-64 µm/N.
TIGHT_FIT = ContactParams(solref=(0.002, 1.0), solimp=(0.99, 0.999, 0.0001, 0.5, 2.0))
#: Ordinary contacts (table, lid, surface): MuJoCo defaults with a slightly stiffer time constant.
DEFAULT = ContactParams(solref=(0.005, 1.0), solimp=(0.95, 0.99, 0.001, 0.5, 2.0))

TOOL_FRICTION = 0.5  # steel/aluminium on aluminium, dry
FIXTURE_FRICTION = 0.5
#: wiping pad on the glossy curved surface (A.2 §IV). At 0.5 the 15 N wipe stick-slips into the
#: force limit ~3 s into the 20 s policy (measured); a cloth pad on lacquer is ≈ 0.2.
WIPING_FRICTION = 0.2
TABLE_FRICTION = 0.8

TIMESTEP = 0.001  # s, the 1 kHz control period
NOSLIP_ITERATIONS = 10  # without it friction creep pushes wedged pegs through (SPEC §6)
