"""The four steps of taking the battery out of a heat-cost allocator (D3.3 §2), each a skill:

    hca_gap      pusher into the gap until it touches the latch pin (pre-contact, contact
                 initiation at the tool's orientation): Approach → Contact → Seat
    hca_pin      push the pin through its detent: Approach → Contact → Push (constrained UFIC)
    hca_lever    lever the lid with the PCB open: Approach → Contact → Lever (constrained UFIC, A.3)
    hca_battery  suction cup on the battery, pull it out of its clips: Approach → Contact → Pull
                 (the skills' Cartesian impedance)

All four are :class:`core.skills.constrained.ConstrainedSkill` s (Approach and Contact on the
skills' impedance, then the task primitive), aimed at the *nominal* device pose of the variant
(models.devices.hca's pose helpers without a config) plus the step's ``aim_dx``/``aim_dy`` (m,
base): the handle a strategy or an operator's correction turns. Each judges its post-condition
on what the robot senses (tool kinematics and the wrist F/T), never the device's true state:

    hca_gap      where the seated tool rests matches the pin's top within ``tol`` (higher: on
                 the rim, ``gap_missed``; lower: on the gap floor beside the pin, ``pin_missed``),
                 or the top of a pin already pushed through (about its travel lower: a tool that
                 slid off the rim into the gap can push it; the pin step then finds it done)
    hca_pin      the tool went ``min_travel`` deeper while still pushing, and then, lifted
                 ``VERIFY_LIFT`` and lowered onto the pin again, touches it at least
                 ``min_travel − VERIFY_TOL`` below where it first did: a push on the pin's edge
                 moves the tool that far while the pin, tilted or slid past, stays higher
                 (``pin_slipped``); ``pin_stuck`` if the push does not get there within
                 ``t_push``; ``pin_slipped`` as well if it plunged past the pin's travel. A pin
                 the tool first meets already about its travel down is done.
    hca_lever    the lid angle from the tip's descent (levering's table, the variant's geometry)
                 passes ``open_angle`` (``latch_stuck`` if not within ``t_lever``; ``slipped_off``
                 if the tip lost the tail)
    hca_battery  the tool rose ``lift`` above the contact and the F/T weighs at least half the
                 battery's nominal weight more than before contact (``battery_stuck`` if the F/T
                 still feels more than half the full pull after ``t_hold``; ``battery_dropped``
                 if it rose without the battery's weight)
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from py_trees.common import Status
from pydantic import BaseModel, ConfigDict, Field

from core.skills.constrained import ConstrainedSkill
from core.skills.constrained_params import (ApproachSpeed, ContactForce, ContactSpeed, ForceLimit, ShapingFloor,
                                           ShapingMargin, ShapingThreshold, StiffnessRot, StiffnessTrans)
from core.skills.nodes import FAILURE, RUNNING, SUCCESS, Leaf
from models.devices.hca import VARIANTS, battery_pose, lever_pose, pin_pose

Variant = Literal["A", "B"]
_G = 9.81
#: m below / above the pin's travel where a touched pin counts as already pushed through (the
#: gap's floor is 10 mm below the pin's top; measured: a pushed B pin rests 4.7–5.3 mm down)
PUSHED_BAND = (0.001, 0.002)
#: the pin step's check by touch: lift (m) and its time (s), the guarded move's time limit (s), and
#: how much shallower than min_travel (m) the pin may be felt. Measured (headless, variant B,
#: 2026-12-24): a push 3.9 mm off the pin's centre, on its edge, went 3.25–3.68 mm down while the
#: pin moved 2.0–2.3 mm and stayed latched; centred pushes moved it 3.5–4.1 mm
VERIFY_LIFT = 0.0015
VERIFY_LIFT_S = 0.2
VERIFY_TOUCH_S = 1.0
VERIFY_TOL = 0.0005
VERIFY_LEAD = 0.002  # m the touch's target may lead the tool before it counts as blocked
#: the push past the detent: below DETENT_DEPTH (m of the tool's descent; the detent gives at
#: 1.3-1.6 mm, measured) the step's f_d, beyond it FOLLOW_FORCE (N; the free pin resists 1-2 N)
DETENT_DEPTH = 0.0018
FOLLOW_FORCE = 4.0


class StepParams(BaseModel):
    """What every HCA step shares (the constrained UFIC's, A.3 eq. 15–26, and Approach/Contact)."""

    model_config = ConfigDict(extra="forbid")

    variant: Variant = Field("A", description="the device variant the step aims at (its nominal geometry)")
    aim_dx: float = Field(0.0, ge=-0.015, le=0.015, description="aim offset along base x from the nominal, m")
    aim_dy: float = Field(0.0, ge=-0.015, le=0.015, description="aim offset along base y from the nominal, m")
    S_t: ShapingThreshold = 0.5
    S_min: ShapingFloor = 1e-4
    delta_c: ShapingMargin = 0.7
    K_max_trans: StiffnessTrans = 1500.0
    K_max_rot: StiffnessRot = 200.0
    h_above: float = Field(0.010, ge=0.002, le=0.05, description="Approach ends this far above the contact point, m")
    v_approach: ApproachSpeed = 0.15
    v_contact: ContactSpeed = 0.01
    f_contact: ContactForce = 2.0
    contact_max_depth: float = Field(0.008, ge=0.001, le=0.03, description="descent past the contact point without contact that fails, m")
    force_limit: ForceLimit = 45.0
    t_max: float = Field(15.0, gt=0.0, le=60.0, description="the step's timeout, s")


class GapParams(StepParams):
    h_above: float = Field(0.016, ge=0.002, le=0.05, description="Approach ends this far above the pin's top (clear of the lid plate), m")
    contact_max_depth: float = Field(0.016, ge=0.001, le=0.03, description="descent past the pin's top without contact that fails, m")
    f_d: float = Field(3.0, ge=0.0, le=20.0, description="seating force on the pin, N")
    t_seat: float = Field(0.3, ge=0.05, le=3.0, description="how long the tool is held seated before judging, s")
    tol: float = Field(0.0015, ge=0.0002, le=0.005, description="contact height tolerance about the pin's top, m")


class PinParams(StepParams):
    f_d: float = Field(15.0, ge=0.0, le=40.0, description="push on the pin along EE z, N")
    min_travel: float = Field(0.0032, ge=0.0005, le=0.004, description="sensed pin travel that counts as pushed, m")
    t_push: float = Field(3.0, ge=0.2, le=20.0, description="the push's time limit, s")


class LeverParams(StepParams):
    B: float = Field(0.012, ge=0.0, le=0.03, description="amplitude of the sweep along EE y, m (A.3 eq. 25)")
    omega: float = Field(0.15, ge=0.01, le=2.0, description="frequency of the sweep, Hz (eq. 25)")
    f_d: float = Field(11.0, ge=0.0, le=40.0, description="desired force along EE z, N (eq. 25); the task sets the variant's")
    open_angle: float = Field(0.35, ge=0.02, le=0.6, description="lid angle that counts as open, rad")
    lever_arm_tolerance: float = Field(0.003, ge=0.0, le=0.01, description="placement tolerance along the lid, m")
    t_lever: float = Field(4.0, ge=0.2, le=30.0, description="the levering's time limit, s")


class BatteryParams(StepParams):
    f_contact: ContactForce = 3.0
    v_pull: float = Field(0.010, gt=0.0, le=0.05, description="pull speed, m/s")
    e_max: float = Field(0.007, ge=0.001, le=0.02, description="how far the pull target may lead the tool, m (× 1500 N/m: the pull, 10.5 N, below the cup's 12.3 N)")
    lift: float = Field(0.015, ge=0.005, le=0.04, description="rise above the contact that takes the battery out, m")
    t_hold: float = Field(1.5, ge=0.2, le=20.0, description="how long the pull may hold a battery that does not come, s")
    t_weigh: float = Field(0.3, ge=0.05, le=2.0, description="how long the lifted battery is weighed, s")


def _aimed(pose, p) -> tuple[np.ndarray, np.ndarray]:
    pos, R = pose
    return pos + np.array([p.aim_dx, p.aim_dy, 0.0]), R


class _Step(ConstrainedSkill):
    """A ConstrainedSkill whose task leaf may fail with a named reason (``tree_failure``)."""

    readout_key = "progress"
    d_unit = "1"

    def goal(self) -> float:
        return 1.0

    def readout(self) -> float:
        return 0.0

    def fail(self, reason: str) -> Status:
        self.tree_failure = reason
        return FAILURE

    def first_residual(self) -> float:
        """First contact's depth past the expected target along the tool axis, m (sensed; > 0
        deeper; NaN before contact)."""
        return float((self.p_contact0 - self.p_start) @ self.axis_in) if self.t_contact is not None else math.nan


def pushed_through(variant: str, depth: float) -> bool:
    """Is a pin touched ``depth`` (m) below its top at rest one that is already pushed through
    (within PUSHED_BAND of the variant's pin travel)?"""
    travel = VARIANTS[variant].pin_travel
    return travel - PUSHED_BAND[0] <= depth <= travel + PUSHED_BAND[1]


# ---- gap --------------------------------------------------------------------------------------


class Seat(Leaf):
    def __init__(self, ctx):
        super().__init__("Seat")
        self.ctx = ctx

    def update(self) -> Status:
        c, p = self.ctx, self.ctx.params
        c.f_d = p.f_d
        if c.t - c.t_contact < p.t_seat:
            return RUNNING
        r = c.resting_residual()  # where the tool rests now: it may have slid off the rim since the touch
        if r < -p.tol:
            return c.fail("gap_missed")
        if pushed_through(p.variant, r):  # on the pin, already pushed through
            c.pin_pushed = True
        elif r > p.tol:
            return c.fail("pin_missed")
        c.seated = True
        return SUCCESS


class GapSkill(_Step):
    phase_words = ("approach", "contact", "seat")

    def __init__(self, params: GapParams, record: bool = False):
        self.seated = False
        self.pin_pushed = False
        super().__init__(params, _aimed(pin_pose(params.variant), params), Seat(self), "hca_gap", record=record)

    def resting_residual(self) -> float:
        """The seated tool's depth past the expected pin top along the tool axis now, m (sensed)."""
        return self.depth() if self.t_contact is not None else math.nan

    def readout(self) -> float:
        return 1.0 if self.seated else 0.0

    def result(self) -> dict:
        r = super().result()
        r["contact_residual"] = self.resting_residual()
        r["first_contact_residual"] = self.first_residual()
        r["pin_found_pushed"] = self.pin_pushed
        return r


# ---- pin --------------------------------------------------------------------------------------


class Push(Leaf):
    """Push the pin ``min_travel``, then check by touch that it went: lift ``VERIFY_LIFT``, lower
    the tool at ``v_contact`` on the skills' impedance until it feels ``f_contact``, and compare
    that depth with the push's."""

    def __init__(self, ctx):
        super().__init__("Push")
        self.ctx = ctx
        self.stage = "push"
        self.t_stage = 0.0
        self.p_from = None

    def update(self) -> Status:
        c, p = self.ctx, self.ctx.params
        travel = VARIANTS[p.variant].pin_travel
        if self.stage == "push":
            if pushed_through(p.variant, c.first_residual()):  # met the pin already down
                c.found_pushed = True
                return SUCCESS
            d = c.descent()
            # past the detent the pin slides freely: push on with a light force, so a tool that
            # slid off the pin's edge does not plunge into the gap (measured at 30.7 N: 10 mm
            # down onto the gap's floor at 73 N, the housing loaded 42-128 N)
            c.f_d = p.f_d if d < DETENT_DEPTH else min(p.f_d, FOLLOW_FORCE)
            if d > travel + 0.003:
                return c.fail("pin_slipped")
            if d >= p.min_travel and c.f_meas > 0.5 * p.f_contact:
                c.pushed = d
                c.release()  # hold on the impedance, then lift off the pin
                c.p_d = c.obs.dyn.p_tcp - VERIFY_LIFT * c.axis_in
                self.stage, self.t_stage = "lift", c.t
                return RUNNING
            if c.t - c.t_contact > p.t_push:
                return c.fail("pin_stuck")
            return RUNNING
        if self.stage == "lift":
            if c.t - self.t_stage >= VERIFY_LIFT_S:
                self.stage, self.t_stage, self.p_from = "touch", c.t, c.p_d.copy()
            return RUNNING
        # touch: a guarded move down the tool axis until the pin is felt again (or the tool is
        # blocked: its target VERIFY_LEAD ahead of it)
        d = c.descent()
        if d > travel + 0.003 or c.t - self.t_stage > VERIFY_TOUCH_S:  # nothing under the tool
            return c.fail("pin_slipped")
        lead = float((c.p_d - c.obs.dyn.p_tcp) @ c.axis_in)
        if c.f_meas > p.f_contact or lead > VERIFY_LEAD:
            f = c.obs.wrench_ext[:3]
            z = c.obs.dyn.R_tcp[:, 2]
            f_lat = float(np.linalg.norm(f - (f @ z) * z))
            c.touched = d
            # on the pin's top the tool feels it along its axis; wedged beside it, sideways
            if c.f_meas <= p.f_contact or f_lat > c.f_meas or d < p.min_travel - VERIFY_TOL:
                return c.fail("pin_slipped")
            return SUCCESS
        c.p_d = self.p_from + p.v_contact * (c.t - self.t_stage) * c.axis_in
        return RUNNING


class PinSkill(_Step):
    phase_words = ("approach", "contact", "push")

    def __init__(self, params: PinParams, record: bool = False):
        self.found_pushed = False
        self.pushed = math.nan  # m, the push's descent when it reached min_travel
        self.touched = math.nan  # m, the check's depth: where the pin was felt again
        super().__init__(params, _aimed(pin_pose(params.variant), params), Push(self), "hca_pin", record=record)

    def readout(self) -> float:
        if self.found_pushed:
            return 1.0
        d = self.touched if math.isfinite(self.touched) else self.descent()
        return min(max(d / self.params.min_travel, 0.0), 1.0)

    def result(self) -> dict:
        r = super().result()
        r["pin_travel_sensed"] = self.touched if math.isfinite(self.touched) else self.descent()
        r["push_descent"] = self.pushed
        r["pin_found_pushed"] = self.found_pushed
        r["contact_residual"] = self.first_residual() if self.t_contact is not None else None
        return r


# ---- lever ------------------------------------------------------------------------------------


class Lever(Leaf):
    def __init__(self, ctx):
        super().__init__("Lever")
        self.ctx = ctx
        self.t_lost = None

    def update(self) -> Status:
        c, p = self.ctx, self.ctx.params
        t = c.t - c.t_contact
        c.x_free[1] = p.B * math.sin(2 * math.pi * p.omega * t)  # A.3 eq. 25
        c.f_d = p.f_d
        following = c.f_meas > 0.5 * p.f_contact
        if following and c.readout() > p.open_angle:
            return SUCCESS
        if not following and t > 0.3:
            self.t_lost = self.t_lost if self.t_lost is not None else c.t
            if c.t - self.t_lost > 0.3 or c.descent() > 0.03:
                return c.fail("slipped_off")
        else:
            self.t_lost = None
        if t > p.t_lever:
            return c.fail("latch_stuck")
        return RUNNING


_THETA = np.linspace(0.0, 0.9, 400)


class LeverSkill(_Step):
    """Levering (A.3 §III-A) on the variant's lid; the sensed angle as core.skills.levering's."""

    phase_words = ("approach", "contact", "levering")
    readout_key = "lid_angle"
    d_unit = "rad"

    def __init__(self, params: LeverParams, record: bool = False):
        v = VARIANTS[params.variant]
        r = v.lever_arm - 0.0015 + params.lever_arm_tolerance  # the blade's hinge-side edge
        self._table = r * np.tan(_THETA) + v.tail_drop * (1.0 / np.cos(_THETA) - 1.0)
        super().__init__(params, _aimed(lever_pose(params.variant), params), Lever(self), "hca_lever", record=record)

    def goal(self) -> float:
        return self.params.open_angle

    def readout(self) -> float:
        return float(np.interp(max(self.descent(), 0.0), self._table, _THETA))


# ---- battery ----------------------------------------------------------------------------------


class Pull(Leaf):
    def __init__(self, ctx):
        super().__init__("Pull")
        self.ctx = ctx

    def initialise(self) -> None:
        c = self.ctx
        c.release()  # hold on the skills' impedance; the pull moves its target
        self.t0 = c.t
        self.z = 0.0
        self.t_up = None
        self.w = []

    def update(self) -> Status:
        c, p = self.ctx, self.ctx.params
        rise = -float((c.obs.dyn.p_tcp - c.p_contact) @ c.axis_in)
        self.z = min(p.v_pull * (c.t - self.t0), rise + p.e_max, p.lift + 0.002)
        c.p_d = c.p_contact - self.z * c.axis_in
        c.R_d, c.twist_d = c.R_contact, None
        pulling = -c.f_meas > 0.5 * p.K_max_trans * p.e_max  # N: the battery holds against the pull
        if pulling and c.t - self.t0 > p.t_hold:
            return c.fail("battery_stuck")
        if rise >= p.lift:
            self.t_up = self.t_up if self.t_up is not None else c.t
            self.w.append(c.f_meas)
            if c.t - self.t_up >= p.t_weigh:
                c.weight = c.f_free - float(np.mean(self.w[len(self.w) // 3:]))
                if c.weight >= 0.5 * VARIANTS[p.variant].battery_mass * _G:
                    c.lifted = True
                    return SUCCESS
                return c.fail("battery_dropped")
        if c.t - self.t0 > p.t_hold + 3.0:
            return c.fail("battery_stuck")
        return RUNNING


class BatterySkill(_Step):
    phase_words = ("approach", "contact", "pull")

    def __init__(self, params: BatteryParams, record: bool = False):
        self.f_free = 0.0
        self.weight = math.nan
        self.lifted = False
        super().__init__(params, _aimed(battery_pose(params.variant), params), Pull(self), "hca_battery",
                         record=record)

    def before_tree(self, obs) -> None:
        super().before_tree(obs)
        if self.t_contact is None and self.phase_index == 1:  # the unloaded tool during the steady
            self.f_free += (self.f_meas - self.f_free) * 0.01  # descent to contact, averaged (τ 0.1 s)

    def readout(self) -> float:
        return 1.0 if self.lifted else 0.0

    def result(self) -> dict:
        r = super().result()
        r["weight_sensed"] = self.weight
        return r


for _name, _model in (("hca_gap", GapParams), ("hca_pin", PinParams), ("hca_lever", LeverParams),
                     ("hca_battery", BatteryParams)):
    _model.step_name = _name  # the registry's factory finds the skill class by it

STEP_DESCRIPTIONS = {
    "hca_gap": "HCA step (i): the pusher into the gap until it touches the latch pin (D3.3 §2)",
    "hca_pin": "HCA step (ii): push the latch pin through its detent (constrained UFIC)",
    "hca_lever": "HCA step (iii): lever the lid with the PCB open (constrained UFIC, A.3)",
    "hca_battery": "HCA step (iv): suction cup on the battery, pull it out of its clips (impedance)",
}

#: the scene (models.workcell.TASK_SCENES) each step runs in: its tool, the device as the earlier steps leave it
STEP_SCENES = {"hca_gap": "hca", "hca_pin": "hca", "hca_lever": "hca_lever", "hca_battery": "hca_battery"}

STEP_SKILLS = {"hca_gap": (GapParams, GapSkill), "hca_pin": (PinParams, PinSkill),
               "hca_lever": (LeverParams, LeverSkill), "hca_battery": (BatteryParams, BatterySkill)}
