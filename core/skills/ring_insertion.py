"""Ring insertion (A.4 §3.3): the copper sliding ring into its pallet, on the skills' impedance law.

Tree (a memory Sequence, ticked every 1 ms): Approach ─ Contact ─ Seat. Approach and Contact are
the shared primitives (core/skills/primitives.py: a min-jerk path to ``h_above`` over the target,
then a descent at ``v_contact`` until ``f_contact`` N or the entry is passed); Seat pushes along
the insertion axis with the insertion stiffness (A.1 Table I's K_xyz, K_r) and a constant a_z: the
target's depth descends at ``v_push``, at most ``e_push_max`` below the TCP, so the push builds
up to a_z + K_xyz·e_push_max wherever the ring is stopped. No wiggle: the lugs are compliant (they
bend, models/tools.py ``ring_builder``), and a wiggle rocks a ring resting on a lug hole's edge
into the hole at small offsets, which the real task's rigid fixture would not allow.

Success is sensed by depth **and** F/T together: the TCP (the ring base's bottom centre) within
``seat_tol`` of the seat's depth **and** the axial contact force (the wrist F/T along the
insertion axis) above ``f_seat`` N, both for ``t_seat`` s: the base sits on the seat's floor.
Both lugs are then in their holes: a lug that misses its hole lands on the pallet top when the
base is 2 mm into its seat (models/parts.py ``RING.ear_below``: the lug tips are 2 mm above the
base's bottom) and holds the base ≥ 3 mm short of the seat's floor (measured 2.4–2.7 mm deep with
one lug bent outward by 0.12–0.3 rad), so depth alone would already say it; the force says the
depth is not a transient of the push. A lug bent by 0.08 rad still goes in (its hinge gives). Failure: the A.4
§3.2 stop — the filtered axial push above ``f_search_stop`` (10 N) while not seated
(``search_force_limit``), the contact force limit, or the timeout.

Task frame: the skill's target ``p_seat`` (the pallet's seat entry, models.fixtures.ring_seat_pose,
plus the target error ``target_dx``, ``target_dy``: the fault of A.4 §3.3, which the skill takes
for the seat — it does not know better); depth = (p_tcp − p_seat)·axis_in, m.
"""

from __future__ import annotations

import numpy as np
import py_trees
from py_trees.common import Status

from core.control.integral import PoseIntegral, PoseIntegralParams
from core.estimation.filters import BlackmanFilter
from core.observation import Observation
from core.skills.nodes import RUNNING, SUCCESS, Leaf
from core.skills.primitives import Approach, Contact, skill_impedance
from core.skills.program import SkillProgram
from core.skills.ring_insertion_params import RingInsertionParams
from models.fixtures import ring_seat_pose
from models.parts import RING


class Seat(Leaf):
    """Push the ring into its seat; SUCCESS once seated (depth and force, module docstring)."""

    def __init__(self, ctx, name: str = "Seat"):
        super().__init__(name)
        self.ctx = ctx

    def update(self) -> Status:
        c = self.ctx
        c.seat_command()
        return SUCCESS if c.seated() else RUNNING


class RingInsertionSkill(SkillProgram):
    name = "ring_insertion"
    phase_words = ("approach", "contact", "seating")
    trace_columns = ("t", "depth", "F_r", "F_axial", "fx", "fy", "fz", "mx", "my", "mz")

    def __init__(self, params: RingInsertionParams, record: bool = False):
        self.params = p = params
        p_seat, R = ring_seat_pose()
        self.p_seat_true = p_seat.copy()
        self.p_hole = p_seat + np.array([p.target_dx, p.target_dy, 0.0])  # the skill's target (task frame)
        self.axis_in = R[:, 2].copy()
        self.depth_goal = RING.seat_depth
        self.p_goal = self.p_hole + self.depth_goal * self.axis_in
        self.h_above = p.h_above
        self.approach_pose = (self.p_hole - self.h_above * self.axis_in, R)
        self.K_approach = np.array([p.K_approach] * 3 + [p.K_r_approach] * 3)
        self.K_insert = np.array([p.K_xyz] * 3 + [p.K_r] * 3)
        self.v_approach, self.v_contact, self.f_contact = p.v_approach, p.v_contact, p.f_contact
        self.eps_in = 1e-3
        # Contact fails only when the target passes well below the seat's floor without a touch
        self.contact_max_depth = RING.seat_depth + 0.004
        self.impedance = skill_impedance(self.K_approach)
        self.p_d, self.R_d, self.twist_d = self.approach_pose[0].copy(), R.copy(), None
        self.F_ff_ee: list[float] | None = None
        self.integral = PoseIntegral(PoseIntegralParams(ki_trans=p.i_rate_approach * p.K_approach,
                                                        ki_rot=p.i_rate_approach * p.K_r_approach))
        self.t_contact: float | None = None
        self.depth_d = 0.0
        self.tree_failure: str | None = None
        self._depth = self._f_axial = 0.0
        self._push_filter = BlackmanFilter(50)
        self._push_f = 0.0
        self._seated_since: float | None = None
        root = py_trees.composites.Sequence("RingInsertion", memory=True,
                                            children=[Approach(self), Contact(self), Seat(self)])
        super().__init__(root, p.t_max, p.force_limit, record=record)

    # ---- signals ------------------------------------------------------------------------------
    def depth(self) -> float:
        return self._depth

    def seated(self) -> bool:
        p = self.params
        ok = self._depth >= self.depth_goal - p.seat_tol and self._f_axial >= p.f_seat
        if not ok:
            self._seated_since = None
            return False
        if self._seated_since is None:
            self._seated_since = self.t
        return self.t - self._seated_since >= p.t_seat

    def on_contact(self) -> None:
        self.impedance.set_stiffness(self.K_insert)
        self.integral.reset()
        self.t_contact = self.t
        self.depth_d = self.depth()
        self.F_ff_ee = [0.0, 0.0, self.params.a_z, 0.0, 0.0, 0.0]

    def seat_command(self) -> None:
        p = self.params
        self.depth_d = min(self.depth_d + p.v_push * 1e-3, self._depth + p.e_push_max)
        self.p_d = self.p_hole + self.depth_d * self.axis_in
        self.R_d = self.approach_pose[1]
        self.twist_d = None

    # ---- SkillProgram hooks -------------------------------------------------------------------
    def before_tree(self, obs: Observation) -> None:
        ax, ay, az = self.axis_in.tolist()
        r = (obs.dyn.p_tcp - self.p_hole).tolist()
        self._depth = r[0] * ax + r[1] * ay + r[2] * az
        fx, fy, fz = obs.wrench_ext.tolist()[:3]
        self._f_axial = -(fx * ax + fy * ay + fz * az)
        wx, wy, wz = self.impedance.wrench.tolist()[:3]
        self._push_f = self._push_filter.update(wx * ax + wy * ay + wz * az)

    def guard(self, obs: Observation) -> str | None:
        if self.t_contact is not None and self._depth < self.depth_goal - self.params.seat_tol and \
                self._push_f > self.params.f_search_stop:
            return "search_force_limit"
        return None

    def control(self, obs: Observation) -> np.ndarray:
        if self._status != "running":
            self.F_ff_ee = self.twist_d = None
            if self.t_exe == self.t:
                self.p_d, self.R_d = obs.dyn.p_tcp.copy(), obs.dyn.R_tcp.copy()
        elif self.t_contact is None and self.params.i_rate_approach > 0.0 and self._integrating():
            F_I = self.integral.update(self.impedance.error_ee, 1e-3)
            return self.impedance.torque(obs, self.p_d, self.R_d, self.twist_d, wrench_ff_ee=F_I)
        return self.impedance.torque(obs, self.p_d, self.R_d, self.twist_d, wrench_ff_ee=self.F_ff_ee)

    def _integrating(self) -> bool:
        approach, contact = self.root.children[0], self.root.children[1]
        if contact.status == RUNNING:
            return True
        return approach.status == RUNNING and self.t - approach.t_begin >= approach.T

    def goal_position(self) -> np.ndarray:
        return self.p_goal

    def distance_to_goal(self, obs: Observation) -> float:
        return float(np.linalg.norm(obs.dyn.p_tcp - self.p_goal))

    def live(self) -> dict[str, float | str]:
        return {"depth": self._depth, "f_axial": self._f_axial}

    def trace_row(self, obs: Observation) -> tuple[float, ...]:
        return (obs.t, self._depth, self._push_f, self._f_axial, *obs.wrench_ext)

    def result(self) -> dict:
        r = super().result()
        r.update(depth=self._depth, depth_goal=self.depth_goal, f_axial=self._f_axial, t_contact=self.t_contact,
                 target_dx=self.params.target_dx, target_dy=self.params.target_dy)
        return r

