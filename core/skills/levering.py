"""Levering a lid open (A.3 §III-A) with constraint-based UFIC.

    Levering (Sequence, memory) ─ Approach ─ Contact ─ Lever

Lever: x_d^t = [0, B sin(2πωt), 0, 0, 0] on the free axes, f_d = 12 N along EE z (eq. 25), with
S_t = 0.5, S_min = 1e-4, δ_c = 0.7 J (eq. 26). The tip pushes the lid's tail down in its slot
while sweeping along the hinge axis (EE y). Success: fixture_state["lid_angle"] > open_angle.
The skill aims at the nominal lid pose (models.fixtures.lever_pose without offset).
"""

from __future__ import annotations

import math

import py_trees
from py_trees.common import Status

from core.skills.constrained import ConstrainedSkill
from core.skills.levering_params import LeveringParams
from models.fixtures import lever_pose


class Lever(py_trees.behaviour.Behaviour):
    """Periodic sweep and constant push (eq. 25); SUCCESS when the lid is open."""

    def __init__(self, ctx, name: str = "Lever"):
        super().__init__(name)
        self.ctx = ctx

    def update(self) -> Status:
        c, p = self.ctx, self.ctx.params
        t = c.t - c.t_contact
        c.x_free[1] = p.B * math.sin(2 * math.pi * p.omega * t)  # eq. 25
        c.f_d = p.f_d
        return Status.SUCCESS if c.readout() > p.open_angle else Status.RUNNING


class LeveringSkill(ConstrainedSkill):
    readout_key = "lid_angle"
    d_unit = "rad"

    def __init__(self, params: LeveringParams, record: bool = False):
        p, R, _direction = lever_pose()  # nominal
        super().__init__(params, (p, R), Lever(self), "levering", record=record)

    def goal(self) -> float:
        return self.params.open_angle
