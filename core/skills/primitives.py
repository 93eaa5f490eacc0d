"""Motion primitives shared by the skills, as py_trees behaviours with one ``update`` each.

A primitive reads ``ctx.obs`` (the tick's Observation) and ``ctx.t`` (s since the skill
started) and writes ``ctx.cmd`` (a :class:`CartesianCommand`, base frame). The skill's
controller turns the command into torques after the tree tick.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import py_trees
from py_trees.common import Status


_ZERO6 = np.zeros(6)
_ZERO6.flags.writeable = False  # shared zero wrench/twist: nobody may write into it


def min_jerk(s: float) -> float:
    """Min-jerk time scaling, s ∈ [0, 1] → [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class Approach(py_trees.behaviour.Behaviour):
    """Move the TCP on a min-jerk path to ``ctx.approach_pose`` = (p m, R) with stiffness
    ``ctx.K_approach`` (6,), F_ff = 0 (A.1 §II-B). SUCCESS once the path is done and the TCP is
    within ``tol`` m of the goal and slower than 0.02 m/s."""

    def __init__(self, ctx, name: str = "Approach", tol: float = 1e-3):
        super().__init__(name)
        self.ctx = ctx
        self.tol = tol

    def initialise(self) -> None:
        c = self.ctx
        self.p0 = c.obs.dyn.p_tcp.copy()
        self.R0 = c.obs.dyn.R_tcp.copy()
        self.p1, self.R1 = c.approach_pose
        self.rot = pin.log3(self.R1 @ self.R0.T)
        dist = float(np.linalg.norm(self.p1 - self.p0))
        # mean speed v_approach; min-jerk peaks at 1.875× the mean
        self.T = max(dist / c.v_approach, float(np.linalg.norm(self.rot)) / 0.5, 0.3)
        self.t_begin = c.t

    def update(self) -> Status:
        c = self.ctx
        s = min_jerk((c.t - self.t_begin) / self.T)
        cmd = c.cmd
        cmd.p_d = self.p0 + s * (self.p1 - self.p0)
        cmd.R_d = pin.exp3(s * self.rot) @ self.R0
        cmd.K = c.K_approach
        cmd.F_ff = _ZERO6
        if c.t - self.t_begin < self.T:
            return Status.RUNNING
        d = c.obs.dyn
        if np.linalg.norm(d.p_tcp - self.p1) < self.tol and np.linalg.norm(d.v_tcp[:3]) < 0.02:
            return Status.SUCCESS
        return Status.RUNNING


class Contact(py_trees.behaviour.Behaviour):
    """Descend along ``ctx.axis_in`` (unit, base) from the approach pose at ``ctx.v_contact`` m/s
    until the axial contact force exceeds ``ctx.f_contact`` N or the TCP is already ``ctx.eps_in``
    m past the entry (it went straight in). F_ff = 0. FAILURE if the target passes
    ``ctx.contact_max_depth`` m without contact."""

    def __init__(self, ctx, name: str = "Contact"):
        super().__init__(name)
        self.ctx = ctx

    def initialise(self) -> None:
        self.t_begin = self.ctx.t
        self.p0 = self.ctx.approach_pose[0].copy()
        self.v_d = np.concatenate((self.ctx.v_contact * self.ctx.axis_in, np.zeros(3)))

    def update(self) -> Status:
        c = self.ctx
        travel = c.v_contact * (c.t - self.t_begin)
        c.cmd.p_d = self.p0 + travel * c.axis_in
        c.cmd.R_d = c.approach_pose[1]
        c.cmd.K = c.K_approach
        c.cmd.F_ff = _ZERO6
        c.cmd.v_d = self.v_d
        f_axial = -float(c.obs.wrench_ext[:3] @ c.axis_in)  # environment pushing back, N
        if f_axial > c.f_contact or c.depth() > c.eps_in:
            c.cmd.v_d = _ZERO6
            c.on_contact()
            return Status.SUCCESS
        if travel - c.h_above > c.contact_max_depth:
            c.tree_failure = "no_contact"
            return Status.FAILURE
        return Status.RUNNING
