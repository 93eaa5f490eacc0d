"""Cartesian impedance control with feed-forward wrench (A.1 eq. 2), plus a null-space posture term.

    τ = Jᵀ [F_ff + K e + D ė + Λ ẍ_d] + c(q, q̇) + g(q) + τ_null,   e = x_d − x, ė = ẋ_d − ẋ

K, D diagonal in the EE (tool) frame. The Cartesian Coriolis term C ẋ_d of eq. 2 is realised as
the joint-space Coriolis vector c = nle − g, which equals Jᵀ C ẋ while the robot tracks
(ẋ ≈ ẋ_d) and needs no Cartesian Coriolis matrix — the usual Franka implementation. D is
designed per axis from a damping ratio and the operational-space inertia Λ.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.control import checks
from core.control.limits import check_finite
from core.control.pose import CartesianTarget
from core.control.task_space import (NullSpace, NullSpaceParams, TaskSpace, damping_from_ratio, ee_errors,
                                     ee_to_base)
from core.observation import Observation

Vec6 = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class CartesianImpedanceParams:
    """``stiffness`` EE axes [N/m ×3, Nm/rad ×3]; ``damping_ratio`` ζ per axis (> 0)."""

    stiffness: Vec6 = (1000.0, 1000.0, 1000.0, 200.0, 200.0, 200.0)
    damping_ratio: Vec6 = (0.7, 0.7, 0.7, 1.0, 1.0, 1.0)
    null_space: NullSpaceParams = field(default_factory=NullSpaceParams)
    inertia_feedforward: bool = True  # the Λ ẍ_d term
    coriolis_compensation: bool = True  # the C ẋ_d term (as c(q, q̇))
    refresh_ticks: int = 20  # Λ / null-space projector refresh, ticks

    def __post_init__(self):
        validate_stiffness("stiffness", self.stiffness)
        checks.each_in_range("damping_ratio", self.damping_ratio, 6, 0.0, 10.0, lo_open=True)
        checks.in_range("refresh_ticks", self.refresh_ticks, 1, 1000, "ticks")


def validate_stiffness(name: str, k) -> None:
    if len(k) != 6:
        raise ValueError(f"{name} must have 6 entries [N/m x3, Nm/rad x3], got {len(k)}")
    checks.each_in_range(f"{name} (translational)", k[:3], 3, 0.0, 5000.0, "N/m")
    checks.each_in_range(f"{name} (rotational)", k[3:], 3, 0.0, 500.0, "Nm/rad")


class CartesianImpedance:
    """A.1 eq. 2. ``compute(obs, target) -> τ`` (7,), Nm, gravity included."""

    name = "cartesian_impedance"

    def __init__(self, params: CartesianImpedanceParams | None = None):
        self.p = params or CartesianImpedanceParams()
        self.ts = TaskSpace(self.p.refresh_ticks)
        self.null = NullSpace(self.p.null_space)
        self.K = np.array(self.p.stiffness, dtype=float)
        self._zeta = np.array(self.p.damping_ratio, dtype=float)
        self.D = np.zeros(6)
        self._f_ee = [0.0] * 6
        self._xt = [0.0] * 6
        self._KD = []
        self._accel_ff = self.p.inertia_feedforward
        self._coriolis = self.p.coriolis_compensation
        self._started = False

    def set_stiffness(self, stiffness) -> None:
        """K(t) of eq. 2 (EE axes); damping follows the ratio."""
        validate_stiffness("stiffness", stiffness)
        self.K = np.array(stiffness, dtype=float)
        self.D = damping_from_ratio(self.K, self._zeta, self.ts.lam_ee_diag)
        self._KD = list(zip(self.K.tolist(), self.D.tolist()))

    def start(self, obs: Observation) -> None:
        self.ts.reset()
        self.null.start(obs.q)
        self._started = True

    def compute(self, obs: Observation, target: CartesianTarget) -> np.ndarray:
        if not self._started:
            self.start(obs)
        dyn, ts = obs.dyn, self.ts
        if ts.tick(dyn):
            self.D = damping_from_ratio(self.K, self._zeta, ts.lam_ee_diag)
            self._KD = list(zip(self.K.tolist(), self.D.tolist()))
        xt, xdt, Rl = ee_errors(dyn, target.p, target.R, target.twist)
        self._xt = xt
        f_ee = [k * x + d * v for (k, d), x, v in zip(self._KD, xt, xdt)]  # −(K e + D ė), e = −x̃ (eq. 2)
        self._f_ee = f_ee
        f = np.array(ee_to_base(Rl, f_ee))  # base axes
        # F_ff and Λ ẍ_d: base-axes wrenches (eq. 2)
        if target.wrench_ff is not None:
            f = f - target.wrench_ff
        if target.accel is not None and self._accel_ff:
            f = f - ts.Lam.dot(target.accel)
        # τ = Jᵀ [F_ff + K e + D ė + Λ ẍ_d] + c (as c(q, q̇) for C ẋ_d) + g
        tau = (dyn.nle if self._coriolis else dyn.g) - f.dot(dyn.J_tcp)
        if self.null.active:
            tau = tau + self.null.torque(ts, obs.q, obs.dq)
        return check_finite(tau, self.name)

    def info(self) -> dict[str, float]:
        ts = self.ts
        xt, f = self._xt, self._f_ee
        return {"e_pos": (xt[0] ** 2 + xt[1] ** 2 + xt[2] ** 2) ** 0.5,
                "e_rot": (xt[3] ** 2 + xt[4] ** 2 + xt[5] ** 2) ** 0.5,
                "f_imp": (f[0] ** 2 + f[1] ** 2 + f[2] ** 2) ** 0.5, "k_trans": float(self.K[:3].mean())}
