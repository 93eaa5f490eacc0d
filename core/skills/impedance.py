"""Cartesian impedance with a feed-forward wrench (A.1 eq. 2), the law every insertion primitive
runs. A minimal stand-in kept inside the skills while core/control has no such controller.

τ = Jᵀ[F_ff + K e + D ė] + τ_null + c(q, q̇) + g(q): e = x_d − x in base axes (position, and the
rotation vector of R_d Rᵀ), ė = ẋ_d − ẋ, D = 2ζ√(K Λ_ii) with Λ the Cartesian inertia, the
null-space term pulls the elbow towards a rest posture. The M ẍ_d term of eq. 2 is dropped:
the desired trajectories here are slow min-jerk or ramp profiles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from core.robot_model import Dynamics


@dataclass
class CartesianCommand:
    """The primitives' output each tick. Base frame, SI: ``p_d`` m, ``R_d``, ``v_d`` (6,) m/s and
    rad/s, ``K`` (6,) N/m and Nm/rad (assign a new array to change it: the controller caches its
    damping per K object), ``F_ff`` (6,) N and Nm in base axes at the TCP."""

    p_d: np.ndarray
    R_d: np.ndarray
    K: np.ndarray
    v_d: np.ndarray = field(default_factory=lambda: np.zeros(6))
    F_ff: np.ndarray = field(default_factory=lambda: np.zeros(6))


@dataclass
class ImpedanceController:
    zeta: np.ndarray = field(default_factory=lambda: np.array([0.7, 0.7, 0.7, 1.0, 1.0, 1.0]))
    q_rest: np.ndarray | None = None  # rad; None: q at the first call
    k_null: float = 10.0  # Nm/rad
    d_null: float = 3.0  # Nms/rad
    lambda_every: int = 20  # ticks between updates of Λ and the null-space projector

    def __post_init__(self):
        self._n = 0
        self._lam = np.ones(6)
        self.wrench = np.zeros(6)  # the last commanded Cartesian wrench (A.1 eq. 8's F_r, τ_r)

    def error(self, dyn: Dynamics, cmd: CartesianCommand) -> np.ndarray:
        """e = x_d − x (6,), m and rad, base axes."""
        e = np.empty(6)
        e[:3] = cmd.p_d - dyn.p_tcp
        e[3:] = pin.log3(cmd.R_d @ dyn.R_tcp.T)
        return e

    def torque(self, q: np.ndarray, dq: np.ndarray, dyn: Dynamics, cmd: CartesianCommand) -> np.ndarray:
        J = dyn.J_tcp
        if self.q_rest is None:
            self.q_rest = q.copy()
        if self._n % self.lambda_every == 0:  # Λ and the null-space projector change slowly
            Minv_Jt = np.linalg.solve(dyn.M, J.T)
            self._lam = np.diag(np.linalg.inv(J @ Minv_Jt)).clip(1e-3)
            self._N = np.eye(7) - J.T @ np.linalg.solve(J @ J.T, J)  # I − Jᵀ (J⁺)ᵀ, (7, 7)
            self._D_unit = 2.0 * self.zeta * np.sqrt(self._lam)
            self._K_key = None
        self._n += 1
        if cmd.K is not self._K_key:  # D = 2ζ√(K Λ_ii), recomputed when K changes
            self._K_key = cmd.K
            self._D = self._D_unit * np.sqrt(cmd.K)
        F = cmd.F_ff + cmd.K * self.error(dyn, cmd) + self._D * (cmd.v_d - dyn.v_tcp)  # eq. 2
        self.wrench = F
        tau_n = self.k_null * (self.q_rest - q) - self.d_null * dq
        return J.T @ F + self._N @ tau_n + dyn.nle
