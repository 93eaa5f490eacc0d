"""The optimised per-tick code equals the readable matrix form of each law, on real states.

The controllers do their per-axis algebra on Python floats for speed; here every law is
re-evaluated with full matrices straight from the papers' equations (R6, T, Y, J_free, J_con,
np.linalg.solve) for states recorded on the simulator, and the torques must agree to 1e-9 Nm."""

import numpy as np
import pinocchio as pin
import pytest

from core.control.constrained_ufic import ConstrainedUFIC, ConstrainedUFICParams, selection_matrices
from core.control.impedance import CartesianImpedance, CartesianImpedanceParams
from core.control.pose import CartesianTarget
from core.control.task_space import NullSpaceParams, TaskSpace
from core.control.ufic import UFIC, UFICParams
from test_control_support import PLATE_CENTRE, make_sim, place_tcp

NO_NULL = NullSpaceParams(stiffness=0.0, damping=0.0)


@pytest.fixture(scope="module")
def contact_states():
    """Observations of the wiper pressing on the plate and moving (a few hundred ticks)."""
    sim = make_sim()
    R0 = place_tcp(sim, PLATE_CENTRE + [0, 0, 0.001])
    ctl = UFIC(UFICParams(rho_align_0=1.0))
    tgt = CartesianTarget(p=PLATE_CENTRE + [0.01, 0.02, 0.0], R=R0, f_d=np.array([0, 0, 15.0, 0, 0, 0]))

    class Rec:
        name = "rec"
        obs = []

        def start(self, o): pass

        def tick(self, o):
            self.obs.append(o)
            return ctl.compute(o, tgt)

        def status(self): return "running"

        def info(self): return {}

    rec = Rec()
    sim.set_program(rec)
    sim.run(400)
    return rec.obs[::40], R0


def _R6(R):
    R6 = np.zeros((6, 6))
    R6[:3, :3] = R6[3:, 3:] = R
    return R6


def _xt_base(dyn, p_d, R_d):
    return np.concatenate((dyn.p_tcp - p_d, pin.log3(dyn.R_tcp @ R_d.T)))  # x̃ = x − x_d, base axes


def test_impedance_matches_eq2(contact_states):
    states, R0 = contact_states
    ctl = CartesianImpedance(CartesianImpedanceParams(null_space=NO_NULL, refresh_ticks=1))
    tw, acc, ff = np.array([0.01, -0.02, 0.0, 0.0, 0.1, 0.0]), np.array([0.1, 0, 0.2, 0, 0, 0.3]), np.array([1.0, 2, 3, 0.1, 0.2, 0.3])
    for o in states:
        tgt = CartesianTarget(p=PLATE_CENTRE + [0, 0, 0.01], R=R0, twist=tw, accel=acc, wrench_ff=ff)
        tau = ctl.compute(o, tgt)
        d = o.dyn
        R6 = _R6(d.R_tcp)
        K, D = R6 @ np.diag(ctl.K) @ R6.T, R6 @ np.diag(ctl.D) @ R6.T  # EE-diagonal gains in base axes
        e, e_dot = -_xt_base(d, tgt.p, tgt.R), tw - d.v_tcp
        Lam = np.linalg.inv(d.J_tcp @ np.linalg.solve(d.M, d.J_tcp.T))
        ref = d.J_tcp.T @ (ff + K @ e + D @ e_dot + Lam @ acc) + d.nle  # A.1 eq. 2
        np.testing.assert_allclose(tau, ref, atol=1e-9)
        np.testing.assert_allclose(ctl.wrench, ff + K @ e + D @ e_dot, atol=1e-9)  # F_r: without Λ ẍ_d
        # the same law without a target object, F_ff given in EE axes (A.1 eq. 3's frame)
        tau2 = ctl.torque(o, tgt.p, tgt.R, tw, wrench_ff_ee=R6.T @ ff, accel=acc)
        np.testing.assert_allclose(tau2, ref, atol=1e-9)


def test_null_space_projectors(contact_states):
    """dynamic: no task acceleration from τ_null (J M⁻¹ N = 0); static: no task force at rest
    ((J Jᵀ)⁻¹ J N = 0, i.e. J N = 0)."""
    states, _ = contact_states
    for o in states:
        d = o.dyn
        for projector in ("dynamic", "static"):
            ts = TaskSpace(1, projector)
            ts.tick(d)
            lhs = d.J_tcp @ np.linalg.solve(d.M, ts.N) if projector == "dynamic" else d.J_tcp @ ts.N
            np.testing.assert_allclose(lhs, 0.0, atol=1e-9)


def test_ufic_without_tanks_matches_eq7_13_31(contact_states):
    states, R0 = contact_states
    p = UFICParams(rho_align_0=0.6, use_tanks=False, null_space=NO_NULL, K_const_trans=(50.0, 60.0, 70.0))
    ctl = UFIC(p)
    f_d = np.array([0, 0, 15.0, 0, 0, 0])
    tgt = CartesianTarget(p=PLATE_CENTRE + [0.005, 0.0, 0.002], R=R0, f_d=f_d)
    for o in states:
        integral = np.array(ctl.integral)  # ∫ f̃ before this tick's update
        tau = ctl.compute(o, tgt)
        i = ctl.info()
        d = o.dyn
        R6 = _R6(d.R_tcp)
        xt_ee = R6.T @ _xt_base(d, tgt.p, tgt.R)
        xdt_ee = R6.T @ d.v_tcp
        K_C = np.diag(np.r_[p.K_const_trans, p.K_max[3:]]) + i["rho_align"] * np.diag(np.r_[p.K_max[:3], 0, 0, 0])
        f_i = -K_C @ xt_ee - np.diag(ctl.D) @ xdt_ee  # eq. 8 (EE axes)
        f_err = np.diag(p.force_axes).astype(float) @ (f_d - (-(R6.T @ o.wrench_ext)))  # f̃ on the force axes
        f_f = f_d + p.K_p * f_err + p.K_i * integral  # eq. 11 (before the R_ee^0 rotation)
        ref = d.J_tcp.T @ (R6 @ (f_i + i["rho_frc"] * f_f)) + d.g  # eq. 9–10, 13, 31
        np.testing.assert_allclose(tau, ref, atol=1e-9)


def test_constrained_ufic_matches_eq7_9_21(contact_states):
    states, R0 = contact_states
    p = ConstrainedUFICParams(rho_imp_0=0.8, null_space=NO_NULL, refresh_ticks=1)
    ctl = ConstrainedUFIC(p)
    T, Y = selection_matrices(3)
    f_d = 12.0
    tgt = CartesianTarget(p=PLATE_CENTRE + [0.0, 0.01, 0.0], R=R0, twist=np.array([0, 0.02, 0, 0, 0, 0]),
                          f_d=np.array([0, 0, f_d, 0, 0, 0]))
    J_con_prev = None
    for k, o in enumerate(states):
        tau = ctl.compute(o, tgt)
        i = ctl.info()
        d = o.dyn
        R6 = _R6(d.R_tcp)
        J_free, J_con = T.T @ R6.T @ d.J_tcp, (Y.T @ R6.T @ d.J_tcp)  # eq. 7 (T# = Tᵀ, Y# = Yᵀ)
        x_tilde = T.T @ (-(R6.T @ _xt_base(d, tgt.p, tgt.R)))  # x_d − x on the free axes
        xd_tilde = T.T @ (R6.T @ (tgt.twist - d.v_tcp))
        f_imp = i["rho_imp"] * (T.T @ np.r_[[p.K_max_trans] * 3, [p.K_max_rot] * 3]) * x_tilde \
            + (T.T @ np.array(ctl.D6)) * xd_tilde  # eq. 13, 16
        tau_imp = J_free.T @ f_imp  # eq. 14
        f_free = T.T @ (R6.T @ o.wrench_ext)
        Minv_Jc = np.linalg.solve(d.M, J_con.T)
        Lam_c = np.linalg.inv(J_con @ Minv_Jc)
        # Jdot_qd: the controller differentiates J_con between its ticks; states here are 40
        # ticks apart, so use its own value (telemetry) rather than re-deriving it
        c = d.nle - d.g
        lam_wo_jdot = Lam_c @ (J_con @ np.linalg.solve(d.M, tau_imp - c + J_free.T @ f_free))  # eq. 21
        rho_frc = i["rho_imp"] * i["rho_c"]  # eq. 23
        lam = i["lambda_c"]
        ref = tau_imp + rho_frc * J_con.T @ (np.array([f_d]) - lam) + d.g  # eq. 9, 19, 22
        np.testing.assert_allclose(tau, ref, atol=1e-9)
        if k == 0:  # first tick: no J̇ estimate yet, λ is exactly eq. 21
            assert lam == pytest.approx(float(lam_wo_jdot[0]), abs=1e-9)
        else:  # later ticks differ from eq. 21 only by Λ_c J̇_con q̇ (small at these speeds)
            assert abs(lam - float(lam_wo_jdot[0])) < 0.5
