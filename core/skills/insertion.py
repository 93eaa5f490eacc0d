"""Peg-in-hole insertion (A.1 §II-B, Fig. 2) for objects A–D, as a behavior tree or the FSM baseline.

BT (Fig. 2 lower), depth 5, ticked every 1 ms:

    Insertion (Sequence, memory) ─ Approach ─ Contact ─ Repeat ─ Loop (Sequence, reactive)
                                                                  ├ Fallback (reactive) ─ Aligned? ─ Wiggle
                                                                  └ Push

FSM baseline (Fig. 2 upper, [8]): Approach → Contact → Wiggle until inserted (a fixed sequence; the
contact state estimator still runs, for the plots, but decides nothing).

Task frame: the hole entry ``p_hole`` (centre of the hole on the board top, base frame) with the
insertion axis ``axis_in`` (unit, base, pointing into the hole); depth = (p_tcp − p_hole)·axis_in,
m. The skill aims at the *nominal* hole pose (models.fixtures.hole_pose without offset): it does
not know about injected fixture offsets.
"""

from __future__ import annotations

import math

import numpy as np
import py_trees
from py_trees.common import Status

from core.control.integral import PoseIntegral, PoseIntegralParams
from core.estimation.contact_state import ALIGNED, SEARCHING, ContactState, ContactStateEstimator
from core.estimation.filters import BlackmanFilter
from core.observation import Observation
from core.skills.insertion_params import DEPTH_GOAL, H_ABOVE, TILT_SCALE, InsertionParams
from core.skills.nodes import FAILURE, RUNNING, SUCCESS, Leaf, Repeat
from core.skills.primitives import Approach, Contact, skill_impedance
from core.skills.program import SkillProgram
from core.skills.spiral_search import SpiralSearch, SpiralSearchParams
from models.fixtures import hole_pose
from models.parts import OBJECTS


def wiggle_wrench_ee(p: InsertionParams, t: float) -> list[float]:
    """F_ff in the EE frame at time t s (A.1 eq. 3): [N, N, N, Nm, Nm, Nm]; z is the constant a_z.
    A list: the impedance law reads it as floats, so an array would cost two numpy calls a tick."""
    s = math.sin  # scalars: math is ~10x cheaper than numpy per call
    tp = 2 * math.pi * t
    return [p.a_x * s(tp * p.f_x + p.phi_x), p.a_y * s(tp * p.f_y + p.phi_y), p.a_z,
            p.a_rx * s(tp * p.f_rx + p.phi_rx), p.a_ry * s(tp * p.f_ry + p.phi_ry),
            p.a_rz * s(tp * p.f_rz + p.phi_rz)]


class Aligned(Leaf):
    """Condition: the contact state estimator says Aligned."""

    def __init__(self, ctx, name: str = "Aligned?"):
        super().__init__(name)
        self.ctx = ctx

    def update(self) -> Status:
        return SUCCESS if self.ctx.estimator.state == ALIGNED else FAILURE


class Wiggle(Leaf):
    """Lissajous feed-forward wrench (eq. 3) on the insertion impedance; SUCCESS once inserted."""

    def __init__(self, ctx, name: str = "Wiggle"):
        super().__init__(name)
        self.ctx = ctx

    def update(self) -> Status:
        c = self.ctx
        c.F_ff_ee = wiggle_wrench_ee(c.wiggle_params, c.t - c.t_contact)
        c.insertion_command()
        return SUCCESS if c.inserted() else RUNNING


class Push(Leaf):
    """Keep the last feed-forward wrench (A.1 §II-B) and push on; SUCCESS once inserted."""

    def __init__(self, ctx, name: str = "Push"):
        super().__init__(name)
        self.ctx = ctx

    def update(self) -> Status:
        self.ctx.insertion_command()
        return SUCCESS if self.ctx.inserted() else RUNNING


def _pre_insertion(ctx) -> list[py_trees.behaviour.Behaviour]:
    """Approach, Contact and, for a resumed attempt (``search_radius`` > 0), the spiral search."""
    return [Approach(ctx), Contact(ctx)] + ([SpiralSearch(ctx)] if ctx.spiral is not None else [])


def insertion_tree(pre: list[py_trees.behaviour.Behaviour], aligned: py_trees.behaviour.Behaviour,
                   wiggle: py_trees.behaviour.Behaviour, push: py_trees.behaviour.Behaviour,
                   repeat: type = Repeat) -> py_trees.behaviour.Behaviour:
    """A.1 Fig. 2 lower from its leaves: Insertion ─ *pre, Repeat ─ Loop ─ Fallback[aligned,
    wiggle], push (``repeat``: the decorator's class; bench/bench_tree.py times py_trees' own)."""
    fallback = py_trees.composites.Selector("Fallback", memory=False, children=[aligned, wiggle])
    loop = py_trees.composites.Sequence("Loop", memory=False, children=[fallback, push])
    return py_trees.composites.Sequence("Insertion", memory=True,
                                        children=[*pre, repeat("Repeat", child=loop, num_success=1)])


def build_bt(ctx) -> py_trees.behaviour.Behaviour:
    return insertion_tree(_pre_insertion(ctx), Aligned(ctx), Wiggle(ctx), Push(ctx))


def build_fsm(ctx) -> py_trees.behaviour.Behaviour:
    return py_trees.composites.Sequence("InsertionFSM", memory=True, children=[*_pre_insertion(ctx), Wiggle(ctx)])


class InsertionSkill(SkillProgram):
    """The insertion program; also the context its behaviours read and write."""

    name = "insertion"
    # A.1 §II-B: approach above the hole, move into contact, then wiggle and push until inserted
    phase_words = ("approach", "contact", "inserting")
    trace_columns = ("t", "depth", "speed", "F_r", "F_ext", "F_res", "depth_f", "speed_f", "F_res_f",
                     "state", "fx", "fy", "fz", "mx", "my", "mz", "Frx", "Fry", "Frz")

    def __init__(self, params: InsertionParams, record: bool = False):
        self.params = p = params
        obj = OBJECTS[p.object]
        self.p_hole, R_hole = hole_pose(p.object)  # nominal: the skill does not know faults
        # a resumed run aims where a correction found the hole (target_dx/dy, base axes, m); it
        # goes through Approach and Contact again, as pushing straight down does not enter the hole
        self.p_hole = self.p_hole + np.array([p.target_dx, p.target_dy, 0.0])
        self.axis_in = R_hole[:, 2].copy()  # tool z points down the hole
        self._axis_l, self._p_hole_l = self.axis_in.tolist(), self.p_hole.tolist()
        self.depth_goal = p.depth_goal if p.depth_goal is not None else DEPTH_GOAL[p.object]
        self.p_goal = self.p_hole + self.depth_goal * self.axis_in
        self.h_above = p.h_above if p.h_above is not None else H_ABOVE[p.object]
        self.tilt_scale = p.tilt_scale if p.tilt_scale is not None else TILT_SCALE[p.object]
        # eq. 3 with the object's tilt torques (insertion_params: TILT_SCALE), scaled once here
        self.wiggle_params = p.model_copy(update={"a_rx": self.tilt_scale * p.a_rx,
                                                  "a_ry": self.tilt_scale * p.a_ry})
        self.approach_pose = (self.p_hole - self.h_above * self.axis_in, R_hole)
        self.K_approach = np.array([p.K_approach] * 3 + [p.K_r_approach] * 3)
        self.K_insert = np.array([p.K_xyz] * 3 + [p.K_r] * 3)
        self.v_approach, self.v_contact, self.f_contact = p.v_approach, p.v_contact, p.f_contact
        self.eps_in = 1e-3  # m past the entry that counts as contact already made
        self.contact_max_depth = 0.01  # m below the entry without any contact: the hole is not there
        self.impedance = skill_impedance(self.K_approach)  # A.1 eq. 2, core.control's law
        self.p_d, self.R_d, self.twist_d = self.approach_pose[0].copy(), R_hole.copy(), None  # its reference
        self.F_ff_ee: list[float] | None = None  # its feed-forward wrench, EE axes (the wiggle, eq. 3)
        self.estimator = ContactStateEstimator()
        # integral action on the lateral and rotational pose error once the approach path is done
        # and during Contact's descent: the impedance alone stops short of x_d by the unmodelled
        # joint friction over K (core/control/integral.py; models/CONTACT.md §8)
        self.integral = PoseIntegral(PoseIntegralParams(ki_trans=p.i_rate_approach * p.K_approach,
                                                        ki_rot=p.i_rate_approach * p.K_r_approach))
        self.t_contact: float | None = None
        self.depth_d = 0.0  # target depth while inserting, m
        self.tree_failure: str | None = None
        self._f_axial = 0.0
        self._depth = self._speed = self._rel2 = 0.0
        self._push_filter = BlackmanFilter(50)
        self._push_f = 0.0  # the robot's axial push F_r, eq. 6-filtered, N
        # a resumed attempt's spiral search around its target (core/skills/spiral_search.py); the
        # pitch 1.5× the clearance: the peg drops where it passes within the clearance of the hole
        self.spiral = SpiralSearchParams(radius=p.search_radius, pitch=1.5 * obj.sim_clearance) \
            if p.search_radius > 0 else None
        root = build_fsm(self) if p.method == "fsm" else build_bt(self)
        super().__init__(root, p.t_max, p.force_limit if p.force_limit is not None else obj.force_limit,
                         record=record)
        self.name = "insertion_fsm" if p.method == "fsm" else "insertion"
        # the FSM's third state is Wiggle (Fig. 2 upper); the BT's is its insertion loop
        last = "wiggle" if p.method == "fsm" else "inserting"
        search = ("spiral search",) if self.spiral is not None else ()  # before the insertion's
        self.phase_words = ("approach", "contact", *search, last)

    # ---- signals in the task frame ------------------------------------------------------------
    def depth(self) -> float:
        """TCP depth past the hole entry, m (computed once per tick in ``before_tree``)."""
        return self._depth

    def inserted(self) -> bool:
        return self._depth >= self.depth_goal

    def on_contact(self) -> None:
        self.impedance.set_stiffness(self.K_insert)  # K_xyz, K_r (Table I) from here on
        self.integral.reset()  # the wiggle's search takes over; the integral was for the approach
        self.t_contact = self.t
        self.depth_d = self.depth()
        self.estimator = ContactStateEstimator()  # x_z0 recorded at the first update

    def on_hole_found(self) -> None:
        """The spiral search's peg dropped into the hole: the insertion goes on from here, its hole
        target re-centred across on where the peg went in (the spiral's centre was an estimate)."""
        p = self.obs.dyn.p_tcp
        lateral = (p - self.p_hole) - float((p - self.p_hole) @ self.axis_in) * self.axis_in
        self.p_hole = self.p_hole + lateral
        self._p_hole_l = self.p_hole.tolist()
        self.p_goal = self.p_hole + self.depth_goal * self.axis_in
        self.F_ff_ee = None
        self.on_contact()

    def insertion_command(self) -> None:
        """x_d on the hole axis; its depth descends at v_push (v_search while the peg still rests on
        the board), at most e_push_max ahead of the TCP; at rest. Not capped at the goal: a cap
        there (it was goal + 2 mm) let the spring part K_xyz·(cap − depth) fade to ≈ 1.4 N at 39.3 mm,
        and object B, jammed there, crept on at ≈ 6.5 N axial (measured: 38.6 → 39.6 mm in 3 s)
        into its timeout; the lead alone bounds the push
        to a_z + K_xyz·e_push_max, also when a peg bottoms out at the hole floor. Stiffness
        K_xyz, K_r (Table I, set in on_contact); F_ff = ``F_ff_ee`` (EE axes, the last wiggle)."""
        p = self.params
        d = self.depth()
        searching = self.estimator.state == SEARCHING and d < self.eps_in  # on the board
        rate = p.v_search if searching else p.v_push
        self.depth_d = min(self.depth_d + rate * 1e-3, d + p.e_push_max)
        self.p_d = self.p_hole + self.depth_d * self.axis_in
        self.R_d = self.approach_pose[1]
        self.twist_d = None

    # ---- SkillProgram hooks -------------------------------------------------------------------
    def before_tree(self, obs: Observation) -> None:
        # on Python floats: six numpy calls on 3-vectors cost ≈ 1 µs more, at 1 kHz
        ax, ay, az = self._axis_l
        hx, hy, hz = self._p_hole_l
        px, py, pz = obs.dyn.p_tcp.tolist()
        rx, ry, rz = px - hx, py - hy, pz - hz
        self._depth = rx * ax + ry * ay + rz * az
        self._rel2 = rx * rx + ry * ry + rz * rz
        vx, vy, vz = obs.dyn.v_tcp.tolist()[:3]
        self._speed = vx * ax + vy * ay + vz * az
        fx, fy, fz = obs.wrench_ext.tolist()[:3]
        self._f_axial = -(fx * ax + fy * ay + fz * az)  # F_ext against insertion, N
        fx, fy, fz = self.impedance.wrench.tolist()[:3]
        F_r = fx * ax + fy * ay + fz * az  # eq. 8: the robot's force on the object, N
        if self.estimator.state == SEARCHING:  # only the search stop reads it
            self._push_f = self._push_filter.update(F_r)  # eq. 6
        if self.t_contact is not None:
            self.estimator.update(self.t, self._depth, self._speed, F_r - self._f_axial)  # eq. 9

    def guard(self, obs: Observation) -> str | None:
        # A.4 §3.2: the peg sits on the board instead of in the hole (still searching, not past the
        # entry): stop at 10 N in z. Checked on the robot's axial push F_r, which a resting peg
        # balances on average: the measured axial force swings by tens of N while the wiggle
        # torques rock the peg on the rim (object C: ±60 N raw, > 10 N even filtered).
        if (self.t_contact is not None or self.root.children[1].status == RUNNING) and \
                self.estimator.state == SEARCHING and self._depth < self.eps_in and \
                self._push_f > self.params.f_search_stop:
            return "search_force_limit"
        return None

    def control(self, obs: Observation) -> np.ndarray:
        if self._status != "running":  # hold where it ended, no push
            self.F_ff_ee = self.twist_d = None
            if self.t_exe == self.t:
                self.p_d, self.R_d = obs.dyn.p_tcp.copy(), obs.dyn.R_tcp.copy()
        elif self.t_contact is None and self.params.i_rate_approach > 0.0 and self._integrating():
            F_I = self.integral.update(self.impedance.error_ee, 1e-3)  # last tick's error, 1 ms
            return self.impedance.torque(obs, self.p_d, self.R_d, self.twist_d, wrench_ff_ee=F_I)
        return self.impedance.torque(obs, self.p_d, self.R_d, self.twist_d, wrench_ff_ee=self.F_ff_ee)

    def _integrating(self) -> bool:
        """The approach's path is done (it settles) or Contact descends: the reference is at rest or
        slow (v_contact), so the integral sees the friction's offset, not a tracking lag."""
        approach, contact = self.root.children[0], self.root.children[1]
        if contact.status == RUNNING:
            return True
        return approach.status == RUNNING and self.t - approach.t_begin >= approach.T

    def goal_position(self) -> np.ndarray:
        return self.p_goal  # the TCP fully inserted

    def distance_to_goal(self, obs: Observation) -> float:
        # |p − p_goal|² with p_goal = p_hole + depth_goal·axis_in, from this tick's (p − p_hole)
        g = self.depth_goal
        return math.sqrt(max(self._rel2 - 2.0 * g * self._depth + g * g, 0.0))

    def live(self) -> dict[str, float | str]:
        e = self.estimator
        return {"contact_state": e.state.value, "zscore": e.zscore, "depth": self.depth(),
                "f_axial": self._f_axial}

    def trace_row(self, obs: Observation) -> tuple[float, ...]:
        e = self.estimator
        F_r = float(self.impedance.wrench[:3] @ self.axis_in)
        state = list(ContactState).index(e.state) if self.t_contact is not None else -1
        return (obs.t, self._depth, self._speed, F_r, self._f_axial,
                F_r - self._f_axial, *e.filtered, state, *obs.wrench_ext, *self.impedance.wrench[:3])

    def contact_state_reached(self) -> str | None:
        """The furthest of A.1 Alg. 1's contact states (Searching → Stuck → Unstuck → Aligned)
        the estimator entered; None before contact."""
        if self.t_contact is None:
            return None
        order = list(ContactState)
        return max((s for _, s in self.estimator.events), key=order.index,
                   default=self.estimator.state).value

    def result(self) -> dict:
        r = super().result()
        r.update(object=self.params.object, method=self.params.method, depth=self.depth(),
                 depth_goal=self.depth_goal, h_above=self.h_above, tilt_scale=self.tilt_scale,
                 events=[(t + 0.0, s.value) for t, s in self.estimator.events],
                 t_contact=self.t_contact, contact_state_reached=self.contact_state_reached())
        return r
