"""Cartesian impedance control with feed-forward wrench (A.1 eq. 2), plus a null-space posture term.

    τ = Jᵀ [F_ff + K e + D ė + Λ ẍ_d] + c(q, q̇) + g(q) + τ_null,   e = x_d − x, ė = ẋ_d − ẋ

K, D diagonal in the EE (tool) frame. The Cartesian Coriolis term C ẋ_d of eq. 2 is realised as
the joint-space Coriolis vector c = nle − g, which equals Jᵀ C ẋ while the robot tracks
(ẋ ≈ ẋ_d) and needs no Cartesian Coriolis matrix — the usual Franka implementation. D is
designed per axis from a damping ratio and the operational-space inertia Λ.

A stiffness isotropic per block (one value for x, y, z and one for the rotations, as every skill
uses) is the same in EE and base axes; only the damping's Λ_ii then depends on the frame.

Two entry points, one law: ``compute(obs, target)`` for a :class:`CartesianTarget` (the
``CartesianController`` protocol) and ``torque(obs, p_d, R_d, ...)`` for skills that move the
reference every tick and would otherwise build a target object per millisecond. ``torque`` also
takes F_ff in EE axes (A.1 eq. 3's wiggle is defined there), added before the one rotation to base.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.control import checks
from core.control.limits import check_finite
from core.control.pose import CartesianTarget
from core.control.task_space import NullSpaceParams, TaskSpaceLaw, damping_rows, impedance_law
from core.observation import Observation

Vec6 = tuple[float, float, float, float, float, float]
_ZERO6 = np.zeros(6)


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


class CartesianImpedance(TaskSpaceLaw):
    """A.1 eq. 2. ``compute(obs, target) -> τ`` (7,), Nm, gravity included.

    ``wrench`` (6,) [N; Nm], base axes: the Cartesian wrench F_ff + K e + D ė commanded on the
    last tick (without Λ ẍ_d, which accelerates the robot's own inertia) — the robot's force on
    the environment in A.1 eq. 8 (F_r)."""

    name = "cartesian_impedance"

    def __init__(self, params: CartesianImpedanceParams | None = None):
        self.p = params or CartesianImpedanceParams()
        super().__init__(self.p.refresh_ticks, self.p.null_space)
        self.K = np.array(self.p.stiffness, dtype=float)
        self._zeta = np.array(self.p.damping_ratio, dtype=float)
        self.D = np.zeros(6)
        self._out = np.zeros(25)  # the last tick's impedance_law output (τ | F | x̃ | ẋ̃)
        self._KD = np.zeros((2, 6))
        self._accel_ff = self.p.inertia_feedforward
        self._coriolis = self.p.coriolis_compensation
        self.wrench = np.zeros(6)

    def set_stiffness(self, stiffness) -> None:
        """K(t) of eq. 2 (EE axes); damping follows the ratio."""
        validate_stiffness("stiffness", stiffness)
        self.K = np.array(stiffness, dtype=float)
        self._update_damping()

    def _update_damping(self) -> None:
        self._KD = np.empty((2, 6))  # new: a reader may keep the last
        damping_rows(self.K, self._zeta, self.ts.lam_ee_diag, self._KD)
        self.D = self._KD[1]

    def compute(self, obs: Observation, target: CartesianTarget) -> np.ndarray:
        # C order: the kernel is compiled for it (pinocchio hands out Fortran-ordered rotations)
        return self.torque(obs, np.ascontiguousarray(target.p, dtype=float), np.ascontiguousarray(target.R, dtype=float),
                           target.twist, wrench_ff=target.wrench_ff, accel=target.accel)

    def torque(self, obs: Observation, p_d: np.ndarray, R_d: np.ndarray, twist: np.ndarray | None = None, *,
               wrench_ff_ee: np.ndarray | list[float] | None = None, wrench_ff: np.ndarray | None = None,
               accel: np.ndarray | None = None) -> np.ndarray:
        """Eq. 2 for x_d = (``p_d`` m, ``R_d``), ẋ_d = ``twist``, ẍ_d = ``accel`` (base axes, None =
        0); F_ff = ``wrench_ff_ee`` (EE axes; an array or a list of 6 floats, which saves the
        skills that build it from scalars two numpy calls a tick) + ``wrench_ff`` (base axes), [N; Nm]."""
        if not self._started:
            self.start(obs)
        dyn, ts = obs.dyn, self.ts
        if ts.tick(dyn):
            self._update_damping()
        # τ = Jᵀ [F_ff + K e + D ė] + c (as c(q, q̇) for C ẋ_d) + g + τ_null, in one compiled call
        f_ee = _ZERO6 if wrench_ff_ee is None else np.asarray(wrench_ff_ee, dtype=float)
        out = np.empty(25)
        finite = impedance_law(dyn.p_tcp, dyn.R_tcp, dyn.v_tcp, dyn.J_tcp, p_d, R_d,
                               _ZERO6 if twist is None else twist, self._KD, f_ee,
                               _ZERO6 if wrench_ff is None else wrench_ff,
                               dyn.nle if self._coriolis else dyn.g, self.null.law_matrix(ts), obs.q_dq, out)
        tau, self.wrench, self._out = out[:7], out[7:13], out
        if accel is not None and self._accel_ff:
            return check_finite(tau + ts.Lam.dot(accel).dot(dyn.J_tcp), self.name)  # + Jᵀ Λ ẍ_d
        return tau if finite else check_finite(tau, self.name)

    @property
    def error_ee(self) -> list[float]:
        """x̃ = x − x_d of the last tick, EE axes (m ×3, rad ×3)."""
        return self._out[13:19].tolist()

    def info(self) -> dict[str, float]:
        xt, xdt = self._out[13:19], self._out[19:25]
        f = self._KD[0] * xt + self._KD[1] * xdt  # K x̃ + D ẋ̃ (no F_ff)
        return {"e_pos": float(np.linalg.norm(xt[:3])), "e_rot": float(np.linalg.norm(xt[3:])),
                "f_imp": float(np.linalg.norm(f[:3])), "k_trans": float(self.K[:3].mean())}
