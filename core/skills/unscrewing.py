"""Unscrewing with a push-to-start screwdriver (A.3 §III-B) and constraint-based UFIC.

    Unscrewing (Sequence, memory) ─ Approach ─ Contact ─ Unscrew

Unscrew: x_d^t = 0 on the free axes (hold the bit on the screw axis), f_d = 20 N along EE z
(eq. 27), S_t = 3.5, S_min = 1e-4, δ_c = 1.8 J (eq. 28). The driver turns while the bit pushes
with more than its trigger force (models.fixtures: 10 N); the screw rises and pushes the tool
back. Success: fixture_state["screw_rise"] ≥ rise_goal. Aims at the nominal screw pose.
"""

from __future__ import annotations

import py_trees
from py_trees.common import Status

from core.skills.constrained import ConstrainedSkill
from core.skills.unscrewing_params import UnscrewingParams
from models.fixtures import screw_pose


class Unscrew(py_trees.behaviour.Behaviour):
    """Hold the axis and push (eq. 27); SUCCESS when the screw is out."""

    def __init__(self, ctx, name: str = "Unscrew"):
        super().__init__(name)
        self.ctx = ctx

    def update(self) -> Status:
        c = self.ctx
        c.x_free[:] = 0.0  # eq. 27
        c.f_d = c.params.f_d
        return Status.SUCCESS if c.readout() >= c.params.rise_goal else Status.RUNNING


class UnscrewingSkill(ConstrainedSkill):
    readout_key = "screw_rise"

    def __init__(self, params: UnscrewingParams, record: bool = False):
        super().__init__(params, screw_pose(), Unscrew(self), "unscrewing", record=record)

    def goal(self) -> float:
        return self.params.rise_goal
