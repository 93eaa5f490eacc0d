"""Levering a lid open (A.3 §III-A) with constraint-based UFIC.

    Levering (Sequence, memory) ─ Approach ─ Contact ─ Lever

Lever: x_d^t = [0, B sin(2πωt), 0, 0, 0] on the free axes, f_d = 12 N along EE z (eq. 25), with
S_t = 0.5, S_min = 1e-4, δ_c = 0.7 J (eq. 26). The tip pushes the lid's tail down in its slot
while sweeping along the hinge axis (EE y). The skill aims at the nominal lid pose
(models.fixtures.lever_pose without offset).

Success is judged on the tool's kinematics: the tip rides on the tail, so its descent d along
the tool axis since the first contact gives the lid's rotation through the part's nominal
geometry (its drawing: push point r = LEVER_ARM from the hinge less the blade's half thickness,
tail top h = TAIL_DROP below it): d(θ) = r tan θ + h (1/cos θ − 1), inverted by table. A lid placed off its nominal pose
changes r; the skill takes the longest r within ``lever_arm_tolerance``, i.e. the smallest angle
the descent can mean, so when it says open the lid is open for any placement within the
tolerance. Success when that sensed angle passes open_angle while the tip still pushes (F/T
along the tool axis above f_contact: it follows the tail, it has not slipped off it). The
result reports the sensed angle; the runner adds the true one.
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from core.skills.constrained import ConstrainedSkill
from core.skills.levering_params import LeveringParams
from core.skills.nodes import RUNNING, SUCCESS, Leaf
from models.fixtures import LEVER_ARM, LID_MAX_ANGLE, TAIL_DROP, lever_pose

#: the 3 mm blade rests on the tilted tail with its hinge-side edge: the push point's lever arm is
#: its half thickness shorter than the TCP's (the blade's drawing, models/tools.py)
_R_EDGE = LEVER_ARM - 0.0015  # m
_THETA = np.linspace(0.0, LID_MAX_ANGLE + 0.2, 400)  # rad, the table's angles


class Lever(Leaf):
    """Periodic sweep and constant push (eq. 25); SUCCESS when the lid is open."""

    def __init__(self, ctx, name: str = "Lever"):
        super().__init__(name)
        self.ctx = ctx

    def update(self) -> Status:
        c, p = self.ctx, self.ctx.params
        t = c.t - c.t_contact
        c.x_free[1] = p.B * math.sin(2 * math.pi * p.omega * t)  # eq. 25
        c.f_d = p.f_d
        following = c.f_meas > p.f_contact  # the tip still rides on the tail
        return SUCCESS if following and c.readout() > p.open_angle else RUNNING


class LeveringSkill(ConstrainedSkill):
    phase_words = ("approach", "contact", "levering")
    readout_key = "lid_angle"
    d_unit = "rad"

    def __init__(self, params: LeveringParams, record: bool = False):
        r = _R_EDGE + params.lever_arm_tolerance
        self._descent_table = r * np.tan(_THETA) + TAIL_DROP * (1.0 / np.cos(_THETA) - 1.0)
        p, R, _direction = lever_pose()  # nominal
        super().__init__(params, (p, R), Lever(self), "levering", record=record)

    def goal(self) -> float:
        return self.params.open_angle

    def readout(self) -> float:
        """Sensed lid angle, rad: from the tip's descent since first contact, with the longest lever
        arm the placement tolerance allows, i.e. the smallest angle that descent can mean (module doc)."""
        return float(np.interp(max(self.descent(), 0.0), self._descent_table, _THETA))
