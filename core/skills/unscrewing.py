"""Unscrewing with a push-to-start screwdriver (A.3 §III-B) and constraint-based UFIC.

    Unscrewing (Sequence, memory)
    ├─ Approach
    ├─ Contact
    └─ Re-engage (Retry, max_reengagements + 1 attempts)
       └─ Attempt (Sequence, memory)
          ├─ Seated (Selector, memory)
          │  ├─ Bit on head?
          │  └─ Re-seat (Sequence, memory) ─ Lift ─ Re-approach ─ Re-contact
          └─ Unscrew

Unscrew: x_d^t = 0 on the free axes (hold the bit on the screw axis), f_d = 20 N along EE z
(eq. 27), S_t = 3.5, S_min = 1e-4, δ_c = 1.8 J (eq. 28). The driver turns while the bit pushes
with more than its trigger force (models.fixtures: 10 N); the screw rises and pushes the tool
back. Aims at the nominal screw pose.

Success is judged on what the robot senses: the screw's rise is how far the head has pushed the
TCP back along the screw axis while the bit held it (the F/T reads the push), measured from the
deepest point the head held the bit at (so the thread's give under the push is not counted as
rise): rise = s_deepest − s_head, with s the TCP along the tool axis. Done when that reaches
rise_goal with the push held.

Bit engagement (not in A.3, which shows one undisturbed run). A side push can knock the bit off
the head; the force controller then pushes into nothing, or on the block beside the head, and
the driver never turns again. The skill watches for that with what the robot senses, never the
fixture's state (:meth:`UnscrewingSkill.bit_lost`):

- plunge: the TCP advanced along the tool axis more than ``plunge_max`` past where the head last
  held it. The head can only recede (the screw rises) and the thread gives 50 µm at 20 N, so
  advancing means nothing is under the bit (it slipped off, or now pushes on the block);
- lost push off the axis: the measured push along EE z fell below ``force_lost_ratio`` of the
  commanded ρ_frc·f_d (eq. 22–23) while the TCP is more than ``lateral_max`` off the screw axis
  (the line along the tool axis through the first contact point, where the bit did engage).

On a loss Unscrew FAILS (tree_failure "bit_disengaged"): the force control stops and the TCP is
held on the impedance; the next attempt lifts the bit straight up to h_above above where the
head last was, moves over the screw axis and descends with Contact again, which hands over to a
fresh constraint-based UFIC, and Unscrew goes on. After ``max_reengagements`` re-seats, one more
loss (or a re-seat that finds no head) fails the skill with "bit_disengaged".
"""

from __future__ import annotations

import math

import numpy as np
import py_trees
from py_trees.common import Status

from core.observation import Observation
from core.skills.constrained import ConstrainedSkill
from core.skills.nodes import FAILURE, RUNNING, SUCCESS, Leaf
from core.skills.primitives import Approach, Contact
from core.skills.unscrewing_params import UnscrewingParams
from models.fixtures import screw_pose

BIT_DISENGAGED = "bit_disengaged"


class Unscrew(Leaf):
    """Hold the axis and push (eq. 27); SUCCESS when the screw is out, FAILURE when the bit has
    lost the head."""

    def __init__(self, ctx, name: str = "Unscrew"):
        super().__init__(name)
        self.ctx = ctx

    def update(self) -> Status:
        c = self.ctx
        c.x_free[:] = 0.0  # eq. 27
        c.f_d = c.params.f_d
        if c.bit_lost():
            c.on_bit_lost()
            return FAILURE
        if c.pushed and c.readout() >= c.params.rise_goal:
            return SUCCESS
        return RUNNING


class BitOnHead(Leaf):
    """SUCCESS unless the bit was found off the head and has not been re-seated."""

    def __init__(self, ctx, name: str = "Bit on head?"):
        super().__init__(name)
        self.ctx = ctx

    def update(self) -> Status:
        return FAILURE if self.ctx.needs_reseat else SUCCESS


class Lift(Approach):
    """Straight back along the tool axis to h_above above where the head last was, so the
    sideways move that follows cannot drag the bit across the head."""

    def __init__(self, ctx, name: str = "Lift"):
        super().__init__(ctx, name)

    def initialise(self) -> None:
        self.ctx.approach_pose = self.ctx.lift_pose()
        super().initialise()


class Reapproach(Approach):
    """Over the screw axis at h_above above where the head last was."""

    def __init__(self, ctx, name: str = "Re-approach"):
        super().__init__(ctx, name)

    def initialise(self) -> None:
        c = self.ctx
        c.approach_pose = c.reseat_pose()
        c.p_start = c.approach_pose[0] + c.h_above * c.axis_in  # Contact's depth reference
        super().initialise()


class Recontact(Contact):
    """Contact again; a descent that meets nothing means the head is not where the bit lost it."""

    def __init__(self, ctx, name: str = "Re-contact"):
        super().__init__(ctx, name)

    def update(self) -> Status:
        s = super().update()
        if s == FAILURE:
            self.ctx.tree_failure = BIT_DISENGAGED
        return s


class UnscrewingSkill(ConstrainedSkill):
    phase_words = ("approach", "contact", "unscrewing")
    readout_key = "screw_rise"
    trace_columns = ConstrainedSkill.trace_columns + ("bit_offset", "plunge", "engaged")

    def __init__(self, params: UnscrewingParams, record: bool = False):
        self.needs_reseat = False
        self.reengagements = 0  # re-seats that found the head again
        self.t_disengaged: list[float] = []  # s since start, one per loss
        self.axis_point: np.ndarray | None = None  # a point of the screw axis (first contact), base, m
        self.s_head = 0.0  # where the head last held the bit, along the tool axis (p · axis_in), m
        self.s_deepest: float | None = None  # the deepest s_head: the head before it rose, m
        self.pushed = False  # the last check found the push held
        self.bit_offset = 0.0  # TCP distance from the screw axis, m
        self.plunge = 0.0  # TCP advance past s_head, m
        p = params
        seated = py_trees.composites.Selector("Seated", memory=True, children=[
            BitOnHead(self),
            py_trees.composites.Sequence("Re-seat", memory=True,
                                         children=[Lift(self), Reapproach(self), Recontact(self)])])
        attempt = py_trees.composites.Sequence("Attempt", memory=True, children=[seated, Unscrew(self)])
        task = py_trees.decorators.Retry("Re-engage", attempt, num_failures=p.max_reengagements + 1)
        super().__init__(params, screw_pose(), task, "unscrewing", record=record)

    @property
    def disengagements(self) -> int:
        """Bit losses detected."""
        return len(self.t_disengaged)

    def goal(self) -> float:
        return self.params.rise_goal

    # ---- bit engagement -----------------------------------------------------------------------
    def on_contact(self) -> None:
        super().on_contact()
        p = self.obs.dyn.p_tcp
        if self.axis_point is None:
            self.axis_point = p.copy()
        self.s_head = float(p @ self.axis_in)
        if self.s_deepest is None:
            self.s_deepest = self.s_head
        if self.needs_reseat:
            self.needs_reseat = False
            self.reengagements += 1

    def _measure(self, obs: Observation) -> None:
        p = obs.dyn.p_tcp
        if self.axis_point is not None:
            r = p - self.axis_point
            r = r - float(r @ self.axis_in) * self.axis_in
            self.bit_offset = math.sqrt(float(r @ r))
        self.plunge = float(p @ self.axis_in) - self.s_head

    def before_tree(self, obs: Observation) -> None:
        super().before_tree(obs)
        self._measure(obs)

    def bit_lost(self) -> bool:
        """True when F/T and kinematics say the bit is off the head (module doc). Also moves
        ``s_head`` with the head while the push is held."""
        p = self.params
        if self.t_engaged is None or self.t - self.t_engaged < p.engage_settle:
            return False  # the push is still building up after (re-)contact
        f_cmd = self.cufic.rho_frc * self.f_d  # commanded push of the last tick, eq. 22–23
        pushed = self.pushed = self.f_meas >= p.force_lost_ratio * f_cmd
        if self.plunge > p.plunge_max:
            return True
        if not pushed and self.bit_offset > p.lateral_max:
            return True
        if pushed:
            self.s_head = float(self.obs.dyn.p_tcp @ self.axis_in)  # the head holds the bit here
            self.s_deepest = max(self.s_deepest, self.s_head)
        return False

    def readout(self) -> float:
        """Sensed screw rise, m: how far the head has pushed the bit back (module doc)."""
        return 0.0 if self.s_deepest is None else max(self.s_deepest - self.s_head, 0.0)

    def on_bit_lost(self) -> None:
        self.release()
        self.needs_reseat = True
        self.t_disengaged.append(self.t)
        self.tree_failure = BIT_DISENGAGED

    def _above_head(self, p: np.ndarray) -> np.ndarray:
        """``p`` moved along the tool axis to h_above above where the head last was."""
        s_clear = self.s_head - self.h_above
        return p + (s_clear - float(p @ self.axis_in)) * self.axis_in

    def lift_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self._above_head(self.obs.dyn.p_tcp.copy()), self.R0

    def reseat_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self._above_head(self.axis_point.copy()), self.R0

    # ---- reporting ----------------------------------------------------------------------------
    def live(self) -> dict[str, float | str]:
        out = super().live()
        n_max = self.params.max_reengagements
        if self.t_engaged is None:  # the dashboard's "contact" field shows this string
            state = "no contact yet"
        elif self.needs_reseat:
            state = f"bit off the head: re-seat {self.reengagements + 1} of {n_max}" \
                if self.reengagements < n_max else "bit off the head: no re-seat left"
        else:
            state = "bit on the head" + (f" (re-seated {self.reengagements}×)" if self.reengagements else "")
        out.update(contact_state=state, bit_engaged=0.0 if self.needs_reseat else 1.0,
                   reengagements=float(self.reengagements), disengagements=float(self.disengagements),
                   bit_offset_mm=1e3 * self.bit_offset)
        return out

    def trace_row(self, obs: Observation) -> tuple[float, ...]:
        return super().trace_row(obs) + (self.bit_offset, self.plunge, 0.0 if self.needs_reseat else 1.0)

    def result(self) -> dict:
        r = super().result()
        r["reengagements"] = self.reengagements
        r["disengagements"] = self.disengagements
        r["t_disengaged"] = list(self.t_disengaged)
        return r
