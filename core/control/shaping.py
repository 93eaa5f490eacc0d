"""Controller shaping functions: ρ_align (A.2 eq. 17–21), ρ_frc (A.2 eq. 30), ρ_imp (A.3 eq.
15–18) and ρ_c (A.3 eq. 24). Scalars; plain Python floats (this runs every tick and numpy's
per-call overhead on scalars is larger than the arithmetic)."""

from __future__ import annotations

import math


class ShapingIntegrator:
    """The bounded shaping dynamics shared by ρ_align (A.2 eq. 20–21) and ρ_imp (A.3 eq. 17–18):

        ρ_r = h ρ + ρ_min,   ρ̇ = ρ_r inside (0, 1); at ρ = 1 only decreases, at ρ = 0 only increases.

    ``h`` is the normalised alignment (A.2 eq. 18, h = 1 − C/C_m) or β (A.3 eq. 15). Integrated
    with explicit Euler over the tick and clipped to [0, 1], which is what the three cases of
    eq. 20 amount to in discrete time. Healthy contact (h ≈ 1) stiffens exponentially from
    ρ_min: 0 → 1 in about ln(1/ρ_min) s (7 s for ρ_min = 0.001, as in A.2 Fig. 5a)."""

    __slots__ = ("rho", "rho_min", "rate")

    def __init__(self, rho0: float, rho_min: float):
        self.rho = float(rho0)
        self.rho_min = float(rho_min)
        self.rate = 0.0

    def step(self, h: float, dt: float) -> float:
        r = h * self.rho + self.rho_min  # eq. 21 / A.3 eq. 18
        rho = self.rho + r * dt
        self.rate = r
        self.rho = 1.0 if rho > 1.0 else (0.0 if rho < 0.0 else rho)  # eq. 20 / A.3 eq. 17
        return self.rho


def alignment_h(f_ext_dot_xt: float, theta: float, l_s: float, alpha: float, xi: float,
                gamma: float, C_m: float) -> tuple[float, float]:
    """A.2 eq. 17–18: (C, h). ``f_ext_dot_xt`` = f_extᵀ x̃ (J): the environment's wrench on the
    tool times the pose error x − x_d — positive when a contact pushes the tool off its path."""
    C = abs(alpha) * f_ext_dot_xt + xi * theta + gamma * l_s  # eq. 17
    return C, 1.0 - C / C_m  # eq. 18


def rho_frc_a2(fd_dot_xt: float, xt_z: float, delta_c: float) -> float:
    """A.2 eq. 30. ``fd_dot_xt`` = f_d^eeᵀ x̃^ee (J), ``xt_z`` = x̃_z^ee (m, EE z, positive when the
    tool is past its desired pose along the push direction), ``delta_c`` the margin, m."""
    if fd_dot_xt <= 0.0:
        return 1.0
    if 0.0 < xt_z <= delta_c:
        return 0.5 * (1.0 + math.cos(math.pi * xt_z / delta_c))
    return 0.0


def rho_c_a3(fd_dot_xt_abs: float, S_min: float, delta_c: float) -> float:
    """A.3 eq. 24. ``fd_dot_xt_abs`` = ‖f_d^ee · x̃^ee‖ (J); S_min, δ_c in J."""
    if fd_dot_xt_abs <= S_min:
        return 1.0
    if fd_dot_xt_abs <= S_min + delta_c:
        return 0.5 * (1.0 + math.cos(math.pi * (fd_dot_xt_abs - S_min) / delta_c))
    return 0.0
