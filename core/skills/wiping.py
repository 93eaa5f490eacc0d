"""Wiping / visuo-tactile exploration of the curved surface (A.2 Alg. 1, §IV) with VA-UFIC.

    Wiping (Sequence, memory) ─ Approach ─ Contact ─ Explore (Parallel, ends with Wipe) ─ Wipe
                                                                                       └ Align

Approach and Contact run the Cartesian impedance of the skills (F_ff = 0): to ``h_above`` over
the start point, then down along the tool axis at ``v_contact`` until ``f_contact`` (switching
to force control in free space, with ρ_align = 0 and only damping, hit the surface at 0.4 m/s
and 360 N, measured). Wipe runs core.control's UFIC (A.2 Table I gains, tanks) with
f_d = [0, 0, f_d, 0, 0, 0] (EE frame) and, in Wipe, x_d(t) = x_0 + R_0 [B sin ωt, B(cos ωt − 1) − v t, 0]
(the EE-frame policy of A.2 §IV). Align processes flange-camera depth frames at ``camera_rate_hz``:
region growing from the contact point, then PCA normal and curvature (eq. 14–16), go to the UFIC, whose contact alignment monitor (eq. 17–21)
shapes the stiffness and re-orients the tool (eq. 22–29).

The wiper has a compliant pad (models.tools: 2.8 kN/m foam): the TCP is the uncompressed pad's
tip, and the contact point the skill uses (the region-growing seed, the z error) is the TCP
moved back along the tool axis by the pad's compression as the robot estimates it (sensed
push / nominal pad stiffness).

Evaluation (ground truth, not seen by the skill): motion error x/y = contact point − x_d in base
axes, z = contact point height − surface height under it; force error = measured − desired
along EE z, raw (the F/T at 1 kHz) and eq. 6-filtered.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import py_trees
from py_trees.common import ParallelPolicy, Status

from core.control.pose import CartesianTarget
from core.control.ufic import UFIC, UFICParams
from core.estimation.filters import BlackmanFilter
from core.estimation.region_growing import RegionGrowingParams
from core.estimation.surface import estimate_surface, estimate_surface_patch
from core.observation import Observation
from core.skills.nodes import RUNNING, SUCCESS, Leaf
from core.skills.primitives import Approach, Contact, skill_impedance
from core.skills.program import SkillProgram
from core.skills.wiping_params import WipingParams
from models.fixtures import surface_height, wipe_start_pose
from models.tools import PAD_STIFFNESS, PAD_TRAVEL


class Wipe(Leaf):
    """The A.2 §IV policy x_d(t) in the start frame; SUCCESS after ``duration`` s."""

    def __init__(self, ctx, name: str = "Wipe"):
        super().__init__(name)
        self.ctx = ctx

    def update(self) -> Status:
        c, p = self.ctx, self.ctx.params
        t = c.t - c.t_wipe0
        B, w = p.amplitude, p.omega
        local = np.array([B * math.sin(w * t), B * (math.cos(w * t) - 1.0) - p.drift * t, 0.0])
        if c.ufic.rho_align.rho < p.rho_anchor:
            # compliant: the actual translational pose is fed back as the desired one and the
            # policy continues from there (A.2 §III-B, Alg. 1 "T_ee,d ← R_ee,d and x_ee,t")
            c.p0 = c.obs.dyn.p_tcp - c.R0 @ local
        c.x_d = c.p0 + c.R0 @ local
        c.v_d = c.R0 @ np.array([B * w * math.cos(w * t), -B * w * math.sin(w * t) - p.drift, 0.0])
        c.wiping = True
        return SUCCESS if t >= p.duration else RUNNING


class Align(Leaf):
    """Feed the camera's surface estimate (eq. 14–16) to the UFIC at ``camera_rate_hz``; never ends.

    The segment is grown from the contact point — the TCP where it was when the frame was
    taken (a frame is ≈ 10–110 ms old when processed; the TCP moves up to ≈ 8 cm/s), hence
    the short history of TCP positions."""

    HISTORY_S = 0.5  # > the camera's frame period (0.1 s) + its chunked ray casting

    def __init__(self, ctx, name: str = "Align"):
        super().__init__(name)
        self.ctx = ctx
        self.t_last = -1e9
        self.frame_t = -1.0
        self._hist: deque[tuple[float, np.ndarray]] = deque(maxlen=int(self.HISTORY_S * 1000))
        p = ctx.params
        self.rg = RegionGrowingParams(radius=p.region_radius)

    def contact_at(self, t: float) -> np.ndarray:
        """TCP (base frame) at the tick nearest to time t."""
        return min(self._hist, key=lambda h: abs(h[0] - t))[1]

    def update(self) -> Status:
        c = self.ctx
        self._hist.append((c.obs.t, c.contact_point()))
        f = c.obs.depth
        # the stream runs at camera_rate_hz; the 1 ms slack keeps a frame that is due from waiting
        if not c.params.use_camera or f is None or f.t == self.frame_t or \
                c.t - self.t_last < 1.0 / c.params.camera_rate_hz - 1e-3:
            return RUNNING
        self.frame_t, self.t_last = f.t, c.t
        contact = self.contact_at(f.t)
        if c.params.region_growing:
            est = estimate_surface(f, contact_base=contact, params=self.rg)
        else:  # the earlier fixed patch around the optical axis, for comparison
            est = estimate_surface_patch(f, radius=c.params.patch_radius)
        if est is not None:
            c.surface_log.append((f.t, *contact, *est.normal_base, est.n_points, est.curvature))
            c.last_surface = est
            c.ufic.set_surface(est.normal_base, est.theta, est.curvature)
            c.theta, c.l_s = est.theta, est.curvature
            c.n_frames += 1
        return RUNNING


def build_tree(ctx) -> py_trees.behaviour.Behaviour:
    explore = py_trees.composites.Parallel(
        "Explore", policy=ParallelPolicy.SuccessOnSelected(children=[], synchronise=False),
        children=[Wipe(ctx), Align(ctx)])
    explore.policy.children = [explore.children[0]]
    return py_trees.composites.Sequence("Wiping", memory=True,
                                        children=[Approach(ctx), Contact(ctx), explore])


class WipingSkill(SkillProgram):
    phase_words = ("approach", "contact", "wiping")
    name = "wiping"
    trace_columns = ("t", "x", "y", "z", "x_d", "y_d", "z_d", "z_surf", "f_meas", "f_filt", "f_des", "rho_align",
                     "rho_frc", "tank_imp", "tank_frc", "theta", "l_s", "wiping")

    def __init__(self, params: WipingParams, record: bool = False):
        self.params = p = params
        #: the image stream this skill asks of the cell, Hz (core.cell.sim.Simulator.set_program)
        self.camera_rate_hz = p.camera_rate_hz if p.use_camera else 0.0
        self.p0, self.R0 = wipe_start_pose()  # nominal
        self.approach_pose = (self.p0 - p.h_above * self.R0[:, 2], self.R0)
        self.K_approach = np.array([1500.0] * 3 + [100.0] * 3)
        self.v_approach = p.v_approach
        # for the Contact primitive: descend along the tool axis
        self.axis_in = self.R0[:, 2].copy()
        self.v_contact, self.f_contact, self.h_above = p.v_contact, p.f_contact, p.h_above
        self.eps_in = math.inf
        self.contact_max_depth = 0.02
        self.impedance = skill_impedance(self.K_approach)  # Approach and Contact (A.1 eq. 2)
        self.p_d, self.R_d, self.twist_d = self.approach_pose[0].copy(), self.R0.copy(), None  # its reference
        self.ufic = UFIC(UFICParams(C_m=p.C_m, xi=p.xi, gamma=p.gamma, K_p=p.K_p, K_i=p.K_i))
        self._ufic_on = False
        self.f_d = np.array([0.0, 0.0, p.f_d, 0.0, 0.0, 0.0])
        self.x_d = self.p0.copy()
        self.v_d = np.zeros(3)
        self.t_wipe0 = 0.0
        self.wiping = False
        self.f_meas = 0.0
        self.theta = self.l_s = 0.0
        self.n_frames = 0
        self.last_surface = None  # the last SurfaceEstimate
        self.surface_log = []  # per estimate: t, contact point (base), normal_base, n_points, l_s
        self.tree_failure = None
        self._err = []  # (ex, ey, ez, ef) per wiping tick
        self._lost = 0
        self._below_1n_raw = 0
        self._f_filter = BlackmanFilter(50)
        self._f_filt = 0.0
        super().__init__(build_tree(self), 2.0 * p.duration + 30.0, p.force_limit, record=record)

    def contact_point(self) -> np.ndarray:
        """Where the pad touches the surface, base frame, m, as the robot knows it: the TCP is the
        uncompressed pad's tip, so the contact is the pad's compression (the sensed push over the
        pad's nominal stiffness, models.tools) back along the tool axis from it."""
        d = self.obs.dyn
        squeeze = min(max(self._f_filt / PAD_STIFFNESS, 0.0), PAD_TRAVEL)
        return d.p_tcp - squeeze * d.R_tcp[:, 2]

    def depth(self) -> float:
        """TCP travel past the start point along the tool axis, m."""
        return float((self.obs.dyn.p_tcp - self.p0) @ self.axis_in)

    def on_contact(self) -> None:
        """Contact made: hand over to the UFIC, start the policy clock."""
        self.ufic.start(self.obs)
        self._ufic_on = True
        self.t_wipe0 = self.t

    def before_tree(self, obs: Observation) -> None:
        self.f_meas = -float(obs.wrench_ext[:3] @ obs.dyn.R_tcp[:, 2])  # robot on surface, EE z, N
        self._f_filt = self._f_filter.update(self.f_meas)

    def control(self, obs: Observation) -> np.ndarray:
        if not self._ufic_on:
            return self.impedance.torque(obs, self.p_d, self.R_d, self.twist_d)
        if self._status != "running":
            self.x_d = obs.dyn.p_tcp.copy() if self.t_exe == self.t else self.x_d
            self.v_d = np.zeros(3)
        twist = np.concatenate((self.v_d, np.zeros(3)))
        tgt = CartesianTarget(p=self.x_d, R=self.R0, twist=twist,
                              f_d=self.f_d if self._status == "running" else None)
        tau = self.ufic.compute(obs, tgt)
        if self.wiping and self._status == "running":
            p = self.contact_point()
            try:
                ez = p[2] - surface_height(p[0], p[1])
            except ValueError:  # off the surface
                ez = float("nan")
            self._err.append((p[0] - self.x_d[0], p[1] - self.x_d[1], ez, self.f_meas - self.params.f_d,
                              self._f_filt - self.params.f_d))
            if self._f_filt < 1.0:  # contact lost: eq. 6-filtered force below 1 N
                self._lost += 1
            if self.f_meas < 1.0:  # the raw F/T below 1 N: the chatter a rigid tip had
                self._below_1n_raw += 1
        return tau

    def guard(self, obs: Observation) -> str | None:
        if self.wiping and len(self._err) > 1000 and self._lost > self.params.contact_loss_max * \
                self.params.duration * 1000:
            return "contact_lost"
        if self._ufic_on and self.ufic.tank_imp.energy <= self.ufic.tank_imp.p.lower + 1e-9 and \
                self.ufic.tank_frc.energy <= self.ufic.tank_frc.p.lower + 1e-9:
            return "tanks_empty"
        return None

    def distance_to_goal(self, obs: Observation) -> float:
        e = obs.dyn.p_tcp - self.x_d
        return math.sqrt(float(e @ e))

    def tanks(self) -> dict[str, float]:
        return {"tank_imp": self.ufic.tank_imp.energy, "tank_frc": self.ufic.tank_frc.energy}

    def live(self) -> dict[str, float | str]:
        i = self.ufic._i
        return {"rho_align": i["rho_align"], "rho_frc": i["rho_frc"], "f_meas": self.f_meas,
                "theta": self.theta, "l_s": self.l_s}

    def trace_row(self, obs: Observation) -> tuple[float, ...]:
        p = self.contact_point()
        try:
            zs = surface_height(p[0], p[1])
        except ValueError:
            zs = float("nan")
        i = self.ufic._i
        return (obs.t, *p, *self.x_d, zs, self.f_meas, self._f_filt, self.params.f_d if self._ufic_on else 0.0,
                i["rho_align"], i["rho_frc"], self.ufic.tank_imp.energy, self.ufic.tank_frc.energy,
                self.theta, self.l_s, float(self.wiping))

    def result(self) -> dict:
        r = super().result()
        e = np.array(self._err).reshape(-1, 5)
        if len(e):
            r["motion_mae"] = np.nanmean(np.abs(e[:, :3]), axis=0).tolist()
            r["motion_rmse"] = np.sqrt(np.nanmean(e[:, :3] ** 2, axis=0)).tolist()
            r["force_mae"] = float(np.abs(e[:, 3]).mean())
            r["force_rmse"] = float(np.sqrt((e[:, 3] ** 2).mean()))
            r["force_mae_filtered"] = float(np.abs(e[:, 4]).mean())  # eq. 6-filtered force
            r["force_rmse_filtered"] = float(np.sqrt((e[:, 4] ** 2).mean()))
        r["contact_lost_fraction"] = self._lost / max(len(e), 1)
        r["below_1N_fraction_raw"] = self._below_1n_raw / max(len(e), 1)
        r["camera_frames_used"] = self.n_frames
        r["surface_log"] = [list(map(float, row)) for row in self.surface_log]
        return r
