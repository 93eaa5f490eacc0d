"""Constraint-based unified force-impedance control (A.3 §II-B, eq. 1–24).

The task constrains one EE axis d (A.3 eq. 1–4; d = 3 → z, with the SPEC's typo fix: Y's single 1
in row d). T (6×k) and Y (6×(6−k)) select the free and constrained axes; both are 0/1 selection
matrices, so their pseudo-inverses (eq. 8) are their transposes and

    J_free = Tᵀ R6ᵀ J,   J_con = Yᵀ R6ᵀ J                        (eq. 7)

are rows of the EE-frame Jacobian. The law (eq. 9):

    τ = J_freeᵀ f_imp + ρ_frc J_conᵀ (f_d − λ) + g + τ_null        (eq. 14, 19, 22)
    f_imp = ρ_imp K_max x̃ + D ẋ̃ on the free axes, x̃ = x_d − x    (eq. 13, 16)
    λ = Λ_c [J_con M⁻¹ (τ_imp + τ_null − c + J_freeᵀ f_free) + J̇_con q̇],  Λ_c = (J_con M⁻¹ J_conᵀ)⁻¹   (eq. 21)
    ρ_frc = ρ_imp ρ_c                                               (eq. 23)

λ is the contact force the rest of the controller (impedance, null space, Coriolis, the
measured free-axis forces f_free) makes the robot exert along +d; τ_frc supplies the difference
to f_d. Sign: positive = the robot pushes along +d (into the surface). The printed eq. 21 has
the opposite overall sign (the constraint's force on the robot) with the f_free term flipped;
taken literally, f_frc = f_d − λ would add the impedance's push instead of removing it.
J̇_con q̇ is a backward difference of J_con over the tick.

Telemetry (``info()``, evaluated on demand) also reports ``lambda_model``: the same model
evaluated with the joint torques the robot measured (τ_measured − g, i.e. everything applied,
τ_frc included) — the model-based contact force actually acting, to compare with a force sensor.

The M_C ẍ̃ + C_C ẋ̃ terms of eq. 13 are not applied (the free-axis references are slow); no
damping acts on the constrained axis unless ``damping_constrained`` is set (A.3 has none).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from operator import mul

import numpy as np

from core.control import checks
from core.control.impedance import Vec6
from core.control.limits import MAX_CONTACT_FORCE, check_finite
from core.control.pose import CartesianTarget
from core.control.shaping import ShapingIntegrator, rho_c_a3
from core.control.task_space import (NullSpaceParams, TaskSpaceLaw, base_to_ee, damping_from_ratio, ee_errors,
                                     ee_to_base)
from core.observation import Observation


def selection_matrices(d: int) -> tuple[np.ndarray, np.ndarray]:
    """A.3 eq. 1–4: (T (6×5), Y (6×1)) for the constrained EE axis d ∈ 1..6 (1-based, as printed)."""
    if d not in range(1, 7):
        raise ValueError(f"constrained_axis d must be in [1, 6] (1-based EE axis), got {d!r}")
    Yp = np.zeros((6, 6))
    Yp[d - 1, d - 1] = 1.0  # eq. 2–3
    Tp = np.eye(6) - Yp
    T = Tp[:, [j for j in range(6) if j != d - 1]]  # drop the zero column
    Y = Yp[:, [d - 1]]
    return T, Y


@dataclass(frozen=True)
class ConstrainedUFICParams:
    """Defaults: A.3 §III (levering). Stiffness N/m, Nm/rad; S_t, S_min, δ_c in J."""

    constrained_axis: int = 3
    K_max_trans: float = 1500.0
    K_max_rot: float = 200.0
    damping_ratio: Vec6 = (0.7, 0.7, 0.7, 1.0, 1.0, 1.0)
    S_t: float = 0.5  # eq. 15
    S_min: float = 1e-4  # eq. 24
    delta_c: float = 0.7  # eq. 24
    rho_min: float = 0.001
    rho_imp_0: float = 0.0  # ρ_imp(0) = 0 in A.3
    damping_constrained: float = 0.0  # Ns/m (Nms/rad) along d; not in A.3
    null_space: NullSpaceParams = field(default_factory=NullSpaceParams)
    refresh_ticks: int = 20

    def __post_init__(self):
        if self.constrained_axis not in range(1, 7):
            raise ValueError(f"constrained_axis must be in [1, 6] (1-based EE axis), got {self.constrained_axis!r}")
        checks.in_range("K_max_trans", self.K_max_trans, 0.0, 5000.0, "N/m")
        checks.in_range("K_max_rot", self.K_max_rot, 0.0, 500.0, "Nm/rad")
        checks.each_in_range("damping_ratio", self.damping_ratio, 6, 0.0, 10.0, lo_open=True)
        checks.in_range("S_t", self.S_t, 0.0, 1e3, "J", lo_open=True)
        checks.in_range("S_min", self.S_min, 0.0, 1e3, "J")
        checks.in_range("delta_c", self.delta_c, 0.0, 1e3, "J", lo_open=True)
        checks.in_range("rho_min", self.rho_min, 0.0, 1.0, lo_open=True)
        checks.in_range("rho_imp_0", self.rho_imp_0, 0.0, 1.0)
        checks.in_range("damping_constrained", self.damping_constrained, 0.0, 1000.0, "Ns/m")
        checks.in_range("refresh_ticks", self.refresh_ticks, 1, 1000, "ticks")


class ConstrainedUFIC(TaskSpaceLaw):
    """A.3 controller. ``compute(obs, target) -> τ`` (7,), Nm, gravity included. ``target.f_d`` is
    the EE-frame wrench on the environment; only its component d is used (N, or Nm for d ≥ 4)."""

    name = "constrained_ufic"

    def __init__(self, params: ConstrainedUFICParams | None = None):
        p = self.p = params or ConstrainedUFICParams()
        self.T, self.Y = selection_matrices(p.constrained_axis)
        self.d = p.constrained_axis - 1
        self.free = np.array([j for j in range(6) if j != self.d])
        self._free6 = np.ones(6)
        self._free6[self.d] = 0.0  # T Tᵀ as a vector: 1 on the free axes
        self._K6 = self._free6 * np.array([p.K_max_trans] * 3 + [p.K_max_rot] * 3)  # K_max, free axes
        self._K6l = self._K6.tolist()
        self._zeta6 = np.array(p.damping_ratio, dtype=float)
        self.D6 = [0.0] * 6
        super().__init__(p.refresh_ticks, p.null_space)
        self.rho_imp = ShapingIntegrator(p.rho_imp_0, p.rho_min)
        self._J_con_prev: np.ndarray | None = None
        self._t_prev: float | None = None
        self._model_args = None
        self._i = dict(rho_imp=self.rho_imp.rho, rho_c=1.0, rho_frc=self.rho_imp.rho, lambda_c=0.0,
                       lambda_total=0.0, lambda_model=0.0, f_frc=0.0, f_d=0.0, beta=1.0)

    def start(self, obs: Observation) -> None:
        super().start(obs)
        self._J_con_prev = None

    def compute(self, obs: Observation, target: CartesianTarget) -> np.ndarray:
        if not self._started:
            self.start(obs)
        p, dyn, ts, d = self.p, obs.dyn, self.ts, self.d
        t_prev, self._t_prev = self._t_prev, obs.t
        dt = obs.t - t_prev if t_prev is not None and 0.0 < obs.t - t_prev < 0.1 else 0.001
        if ts.tick(dyn):
            self.D6 = (self._free6 * damping_from_ratio(self._K6, self._zeta6, ts.lam_ee_diag)).tolist()
        xt, xdt, Rl = ee_errors(dyn, target.p, target.R, target.twist)  # EE axes, x̃_ee = x − x_d
        f_ext = base_to_ee(Rl, obs.wrench_ext.tolist())  # environment on tool, EE axes
        J = dyn.J_tcp
        ed = [0.0] * 6  # R6 e_d: the constrained EE axis in base axes
        col = d % 3
        ed[3 * (d // 3):3 * (d // 3) + 3] = [Rl[0][col], Rl[1][col], Rl[2][col]]
        J_con = np.array(ed).dot(J)  # eq. 7: Yᵀ R6ᵀ J (row d of the EE Jacobian)

        # stiffness shaping, eq. 15–18
        beta = 1.0 - abs(sum(map(mul, f_ext, xt))) / p.S_t
        rho_imp = self.rho_imp.step(beta, dt)

        # impedance along the free axes, eq. 13–14, 16 (A.3's x̃ = x_d − x = −x̃_ee); the entry
        # on the constrained axis is zero, so J_eeᵀ f6 = J_freeᵀ f_imp
        f6 = [-(rho_imp * k * x + dd * v) for k, dd, x, v in zip(self._K6l, self.D6, xt, xdt)]
        if p.damping_constrained > 0.0:
            f6[d] = -p.damping_constrained * xdt[d]
        tau_rest = self.with_null_space(np.array(ee_to_base(Rl, f6)).dot(J), obs)  # τ_imp + τ_null

        # model-based contact force, eq. 20–21 (robot-on-environment sign, see module doc)
        Minv_Jc = ts.Minv.dot(J_con)  # M⁻¹ J_conᵀ (M⁻¹ of the last refresh)
        Lam_c = 1.0 / J_con.dot(Minv_Jc)
        prev, self._J_con_prev = self._J_con_prev, J_con
        Jdot_qd = 0.0 if prev is None else (J_con - prev).dot(obs.dq) / dt
        # J_con M⁻¹ J_freeᵀ f_free: the measured environment forces along the free axes
        f_free = list(f_ext)
        f_free[d] = 0.0
        free_term = sum(map(mul, J.dot(Minv_Jc).tolist(), ee_to_base(Rl, f_free)))
        m_c = Minv_Jc.dot(dyn.nle) - Minv_Jc.dot(dyn.g)  # J_con M⁻¹ c, c = nle − g
        lam = Lam_c * (Minv_Jc.dot(tau_rest) - m_c + free_term + Jdot_qd)

        # force control, eq. 19, 22–24
        f_d = 0.0 if target.f_d is None else target.f_d.item(d)
        if abs(f_d) > MAX_CONTACT_FORCE:
            f_d = MAX_CONTACT_FORCE if f_d > 0 else -MAX_CONTACT_FORCE
        rho_c = rho_c_a3(abs(f_d * xt[d]), p.S_min, p.delta_c)
        rho_frc = rho_imp * rho_c  # eq. 23
        f_frc = f_d - lam  # eq. 19
        tau = tau_rest + (rho_frc * f_frc) * J_con + dyn.g  # eq. 9, 22

        # telemetry only, evaluated in info(): the same model on the torques applied last tick
        self._model_args = (Lam_c, Minv_Jc, obs.tau_measured, dyn.nle, free_term + Jdot_qd)
        i = self._i
        i["rho_imp"] = rho_imp
        i["rho_c"] = rho_c
        i["rho_frc"] = rho_frc
        i["lambda_c"] = lam
        i["lambda_total"] = lam + rho_frc * f_frc
        i["f_frc"] = f_frc
        i["f_d"] = f_d
        i["beta"] = beta
        return check_finite(tau, self.name)

    @property
    def rho_frc(self) -> float:
        """ρ_frc of the last tick (eq. 23), without building the whole info dict."""
        return self._i["rho_frc"]

    def info(self) -> dict[str, float]:
        i = dict(self._i)
        if self._model_args is not None:  # λ on τ_measured − g − c = τ_measured − nle
            Lam_c, Minv_Jc, tau_meas, nle, rest = self._model_args
            i["lambda_model"] = Lam_c * (Minv_Jc.dot(tau_meas - nle) + rest)
        return i
