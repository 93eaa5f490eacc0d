"""Per-tick task-space quantities shared by the Cartesian controllers.

Everything is expressed in the EE (tool/TCP) frame: with R6 = blockdiag(R, R), J_ee = R6ᵀ J and
a base-axes wrench f = R6 f_ee, so a diagonal stiffness in tool axes costs one elementwise
product instead of building R K Rᵀ. τ = Jᵀ f = J_eeᵀ f_ee.

The operational-space inertia Λ = (J M⁻¹ Jᵀ)⁻¹ (for damping design, acceleration feed-forward
and the dynamically consistent null-space projector) changes with the configuration only, i.e.
slowly next to the 1 ms tick; it is refreshed every ``refresh_ticks`` ticks (1 = every tick)
instead of costing two 7×7 inversions each millisecond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from core.control import checks
from core.robot_model import Dynamics

_I7 = np.eye(7)


@dataclass(frozen=True)
class NullSpaceParams:
    """Posture spring in the null space: τ_null = N (K_n (q_n − q) − D_n q̇). Nm/rad, Nms/rad.
    ``q_posture`` None: the configuration at start. Stiffness 0 and damping 0 turn it off."""

    stiffness: float = 10.0
    damping: float = 2.0
    q_posture: tuple[float, ...] | None = None

    def __post_init__(self):
        checks.in_range("null_space.stiffness", self.stiffness, 0.0, 500.0, "Nm/rad")
        checks.in_range("null_space.damping", self.damping, 0.0, 100.0, "Nms/rad")
        if self.q_posture is not None:
            checks.each_in_range("null_space.q_posture", self.q_posture, 7, -3.0, 3.0, "rad")

    @property
    def active(self) -> bool:
        return self.stiffness > 0.0 or self.damping > 0.0


def damping_from_ratio(stiffness: np.ndarray, ratio: np.ndarray, lam_diag: np.ndarray) -> np.ndarray:
    """D_ii = 2 ζ_i √(K_i Λ_ii): the critical-damping scale per EE axis (Ns/m, Nms/rad)."""
    return 2.0 * ratio * np.sqrt(stiffness * lam_diag)


class TaskSpace:
    """Buffers and per-tick EE-frame errors. After :meth:`update`: ``J_ee`` (6, 7), ``xt`` x − x_d
    (6, base axes: m, rad), ``xt_ee``, ``xdt_ee`` ẋ − ẋ_d (EE axes), ``R6``."""

    def __init__(self, refresh_ticks: int = 10):
        self.refresh_ticks = refresh_ticks
        self.R6 = np.zeros((6, 6))
        self.xt = np.zeros(6)
        self.xt_ee = np.zeros(6)
        self.xdt_ee = np.zeros(6)
        self.J_ee = np.zeros((6, 7))
        self.lam_ee_diag = np.ones(6)  # diag of Λ in EE axes, kg / kg m²
        self.N = _I7.copy()  # dynamically consistent null-space projector (7, 7)
        self.Lam = np.eye(6)  # Λ, base axes
        self._count = 0

    def update(self, dyn: Dynamics, p_d: np.ndarray, R_d: np.ndarray, twist_d) -> None:
        R = dyn.R_tcp
        R6 = self.R6
        R6[:3, :3] = R
        R6[3:, 3:] = R
        R6T = R6.T
        self.J_ee = R6T @ dyn.J_tcp
        xt = self.xt
        xt[:3] = dyn.p_tcp - p_d  # A.2 eq. 7: x̃ = x − x_d
        xt[3:] = pin.log3(R @ R_d.T)
        self.xt_ee = R6T @ xt
        self.xdt_ee = R6T @ (dyn.v_tcp if twist_d is None else dyn.v_tcp - twist_d)
        if self._count % self.refresh_ticks == 0:
            self.refresh_inertia(dyn)
        self._count += 1

    def refresh_inertia(self, dyn: Dynamics) -> None:
        J = dyn.J_tcp
        Minv = np.linalg.inv(dyn.M)
        Lam = np.linalg.inv(J @ Minv @ J.T)
        self.Lam = Lam
        self.lam_ee_diag = np.einsum("ij,ik,kj->j", self.R6, Lam, self.R6)  # diag(R6ᵀ Λ R6)
        self.N = _I7 - J.T @ (Lam @ (J @ Minv))  # N = I − Jᵀ Λ J M⁻¹
        self._inertia_changed = True

    def reset(self) -> None:
        self._count = 0


class NullSpace:
    """τ_null = N (K_n (q_n − q) − D_n q̇), N from :class:`TaskSpace` (Nm)."""

    def __init__(self, params: NullSpaceParams):
        self.p = params
        self.q_n: np.ndarray | None = None if params.q_posture is None else np.array(params.q_posture)

    def start(self, q: np.ndarray) -> None:
        if self.p.q_posture is None:
            self.q_n = q.copy()

    def torque(self, ts: TaskSpace, q: np.ndarray, dq: np.ndarray) -> np.ndarray | None:
        if not self.p.active:
            return None
        return ts.N @ (self.p.stiffness * (self.q_n - q) - self.p.damping * dq)
