"""Motion primitives shared by the skills, as py_trees behaviours with one ``update`` each.

A primitive reads ``ctx.obs`` (the tick's Observation) and ``ctx.t`` (s since the skill
started) and writes the reference of the skill's Cartesian impedance (A.1 eq. 2, base frame):
``ctx.p_d`` (3,) m, ``ctx.R_d`` (3, 3), ``ctx.twist_d`` (6,) m/s, rad/s or None (at rest); on
entry it sets the stiffness on ``ctx.impedance`` (made by :func:`skill_impedance`). The skill
runs the law after the tree tick (``impedance.torque(obs, ctx.p_d, ctx.R_d, ctx.twist_d)``).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from py_trees.common import Status

from core.control.impedance import CartesianImpedance, CartesianImpedanceParams
from core.control.pose import pose_along
from core.control.task_space import NullSpaceParams
from core.skills.nodes import FAILURE, RUNNING, SUCCESS, Leaf

#: The posture spring every skill's impedance uses in the null space (Nm/rad, Nms/rad). The static
#: projector: with the dynamically consistent one the posture spring leaves the peg 0.2 mm off the
#: hole axis when it touches the board after the approach (0.07 mm with this one; object A's
#: clearance is 0.1 mm), and the insertion of A stops searching at 10 N (measured).
SKILL_NULL_SPACE = NullSpaceParams(stiffness=10.0, damping=3.0, projector="static")


def skill_impedance(stiffness: np.ndarray) -> CartesianImpedance:
    """The skills' Cartesian impedance (core.control's A.1 eq. 2) with the initial ``stiffness``
    (6,) [N/m ×3, Nm/rad ×3]. The skills' stiffnesses are isotropic per block, so EE and base
    axes are the same for them."""
    return CartesianImpedance(CartesianImpedanceParams(stiffness=tuple(stiffness.tolist()),
                                                       null_space=SKILL_NULL_SPACE))


def min_jerk(s: float) -> float:
    """Min-jerk time scaling, s ∈ [0, 1] → [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class Approach(Leaf):
    """Move the TCP on a min-jerk path to ``ctx.approach_pose`` = (p m, R) with stiffness
    ``ctx.K_approach`` (6,), no F_ff (A.1 §II-B). SUCCESS once the path is done and the TCP is
    within ``tol`` m of the goal and slower than 0.02 m/s."""

    def __init__(self, ctx, name: str = "Approach", tol: float = 1e-3):
        super().__init__(name)
        self.ctx = ctx
        self.tol = tol

    def initialise(self) -> None:
        c = self.ctx
        c.impedance.set_stiffness(c.K_approach)
        self.p0 = c.obs.dyn.p_tcp.copy()
        self.R0 = c.obs.dyn.R_tcp.copy()
        self.p1, self.R1 = c.approach_pose
        self.dp = self.p1 - self.p0
        self.rot = pin.log3(self.R1 @ self.R0.T)
        dist = float(np.linalg.norm(self.p1 - self.p0))
        # mean speed v_approach; min-jerk peaks at 1.875× the mean
        self.T = max(dist / c.v_approach, float(np.linalg.norm(self.rot)) / 0.5, 0.3)
        self.t_begin = c.t

    def update(self) -> Status:
        c = self.ctx
        c.p_d, c.R_d = np.empty(3), np.empty((3, 3))  # fresh each tick: a reader may keep the last
        pose_along(self.p0, self.dp, self.R0, self.rot, min_jerk((c.t - self.t_begin) / self.T), c.p_d, c.R_d)
        c.twist_d = None
        if c.t - self.t_begin < self.T:
            return RUNNING
        d = c.obs.dyn
        e, v = d.p_tcp - self.p1, d.v_tcp[:3]
        if e.dot(e) < self.tol * self.tol and v.dot(v) < 0.02 * 0.02:  # np.linalg.norm: 2 µs each
            return SUCCESS
        return RUNNING


class Contact(Leaf):
    """Descend along ``ctx.axis_in`` (unit, base) from the approach pose at ``ctx.v_contact`` m/s
    until the axial contact force exceeds ``ctx.f_contact`` N or the TCP is already ``ctx.eps_in``
    m past the entry (it went straight in); stiffness ``ctx.K_approach``, no F_ff. FAILURE if the
    target passes ``ctx.contact_max_depth`` m without contact."""

    def __init__(self, ctx, name: str = "Contact"):
        super().__init__(name)
        self.ctx = ctx

    def initialise(self) -> None:
        self.ctx.impedance.set_stiffness(self.ctx.K_approach)
        self.t_begin = self.ctx.t
        self.p0 = self.ctx.approach_pose[0].copy()
        self.v_d = np.concatenate((self.ctx.v_contact * self.ctx.axis_in, np.zeros(3)))

    def update(self) -> Status:
        c = self.ctx
        travel = c.v_contact * (c.t - self.t_begin)
        c.p_d = self.p0 + travel * c.axis_in
        c.R_d = c.approach_pose[1]
        c.twist_d = self.v_d
        f_axial = -float(c.obs.wrench_ext[:3].dot(c.axis_in))  # environment pushing back, N
        if f_axial > c.f_contact or c.depth() > c.eps_in:
            c.twist_d = None
            c.on_contact()
            return SUCCESS
        if travel - c.h_above > c.contact_max_depth:
            c.tree_failure = "no_contact"
            return FAILURE
        return RUNNING
