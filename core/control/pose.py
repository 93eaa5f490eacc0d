"""Targets and the pose algebra the Cartesian controllers share.

Frames: ``_base`` is the robot base (= world); the EE (tool) frame is the TCP frame, z along the
tool axis, pointing out of the flange (into a surface the tool presses on). Twists and wrenches
are stacked [linear; angular]. Orientation errors are rotation vectors (rad), base axes unless
the name ends in ``_ee``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from core.control.limits import check_force_target
from core.jit import kernel
from core.observation import Observation


@dataclass(frozen=True, slots=True)
class CartesianTarget:
    """Desired TCP state. Construction does no checking (skills build one per tick); a Program
    built from a target calls :meth:`checked` once.

    ``p`` (3,) m and ``R`` (3, 3), base frame. ``twist`` (6,) [v m/s; ω rad/s] and ``accel`` (6,)
    [m/s², rad/s²], base axes, default zero. ``wrench_ff`` (6,) [N; Nm], base axes: the wrench the
    robot should exert in addition (A.1 F_ff). ``f_d`` (6,) [N; Nm] in the EE frame: the wrench the
    robot should exert *on the environment* (A.2/A.3 f_d^ee, e.g. [0, 0, 15, 0, 0, 0]).
    """

    p: np.ndarray
    R: np.ndarray
    twist: np.ndarray | None = None
    accel: np.ndarray | None = None
    wrench_ff: np.ndarray | None = None
    f_d: np.ndarray | None = None

    @staticmethod
    def hold(obs: Observation, **kw) -> "CartesianTarget":
        """The current TCP pose, at rest."""
        return CartesianTarget(p=obs.dyn.p_tcp.copy(), R=obs.dyn.R_tcp.copy(), **kw)

    def checked(self) -> "CartesianTarget":
        """Self if shapes are right, entries finite, R a rotation and f_d exertable; else ValueError."""
        def vec(name, v, n):
            a = np.asarray(v, dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise ValueError(f"target.{name} must be {n} finite numbers, got {v!r}")
        vec("p", self.p, 3)
        R = np.asarray(self.R, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) \
                or np.linalg.det(R) < 0:
            raise ValueError(f"target.R must be a 3x3 rotation matrix, got {self.R!r}")
        for name in ("twist", "accel", "wrench_ff"):
            if getattr(self, name) is not None:
                vec(name, getattr(self, name), 6)
        if self.wrench_ff is not None:
            check_force_target("target.wrench_ff", self.wrench_ff)
        if self.f_d is not None:
            check_force_target("target.f_d", self.f_d)
        return self


def rotation_error(R: np.ndarray, R_d: np.ndarray) -> np.ndarray:
    """Rotation vector φ (base axes, rad) with R = exp(φ) R_d."""
    return pin.log3(R @ R_d.T)


def align_to_normal(R_ee: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """A.2 eq. 24–27: the EE orientation whose z axis is ``normal`` (base frame; the direction the
    tool should point, into the surface) and whose x axis is the current x axis projected onto
    the surface plane. Falls back to the current y axis if x is (nearly) parallel to the normal."""
    rz = normal / np.linalg.norm(normal)  # eq. 24
    rx = R_ee[:, 0] - (R_ee[:, 0] @ rz) * rz  # eq. 25
    n = np.linalg.norm(rx)
    if n < 1e-6:
        rx = np.cross(R_ee[:, 1], rz)
        n = np.linalg.norm(rx)
    rx = rx / n
    ry = np.cross(rz, rx)  # eq. 26
    return np.column_stack((rx, ry, rz))  # eq. 27


@kernel
def pose_along(p0, dp, R0, rot, s, p, R):
    """The pose a fraction ``s`` along the path from (``p0`` m, ``R0``) by (``dp`` m, ``rot`` rad),
    base frame, into ``p`` (3,) and ``R`` (3, 3): p = p0 + s·dp, R = exp3(s·rot)·R0. exp3 in
    pinocchio's form, cos θ I + (1 − cos θ)/θ² ω ωᵀ + sin θ/θ [ω]×, with its Taylor series for
    θ² ≤ 1e-8 (tests/test_tick_kernels.py: within round-off of pinocchio). Compiled: in numpy and
    pinocchio the same took 6–9 µs a tick beside mj_step, every tick of an approach."""
    for i in range(3):
        p[i] = p0[i] + s * dp[i]
    w0, w1, w2 = s * rot[0], s * rot[1], s * rot[2]
    t2 = w0 * w0 + w1 * w1 + w2 * w2
    if t2 > 1e-8:
        t = math.sqrt(t2)
        diag, a_x, a_xx = math.cos(t), math.sin(t) / t, (1.0 - math.cos(t)) / t2
    else:
        diag, a_x, a_xx = 1.0 - 0.5 * t2, 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    E = np.empty((3, 3))
    E[0, 0], E[0, 1], E[0, 2] = diag + a_xx * w0 * w0, a_xx * w0 * w1 - a_x * w2, a_xx * w0 * w2 + a_x * w1
    E[1, 0], E[1, 1], E[1, 2] = a_xx * w1 * w0 + a_x * w2, diag + a_xx * w1 * w1, a_xx * w1 * w2 - a_x * w0
    E[2, 0], E[2, 1], E[2, 2] = a_xx * w2 * w0 - a_x * w1, a_xx * w2 * w1 + a_x * w0, diag + a_xx * w2 * w2
    for i in range(3):
        for j in range(3):
            R[i, j] = E[i, 0] * R0[0, j] + E[i, 1] * R0[1, j] + E[i, 2] * R0[2, j]


def warm_kernels() -> None:
    """Compile or load :func:`pose_along` now, not at an approach's first tick (see
    core.control.task_space.warm_kernels)."""
    pose_along(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3), 0.5, np.empty(3), np.empty((3, 3)))


def blend_rotation(R_init: np.ndarray, R_goal: np.ndarray, zeta: float) -> np.ndarray:
    """A.2 eq. 29: (R_goal R_initᵀ)^ζ R_init, ζ ∈ [0, 1] (geodesic interpolation)."""
    zeta = min(max(zeta, 0.0), 1.0)
    return pin.exp3(zeta * pin.log3(R_goal @ R_init.T)) @ R_init


class Reorientation:
    """A.2 eq. 22–29: turns a reference orientation to a surface normal over ``duration`` s.

    ``start(R_init, normal, t)`` begins a transition (``normal`` in base axes, pointing into the
    surface — what :mod:`core.estimation.surface` reports); ``R_at(t)`` is the reference at time t
    (eq. 28: ζ = (t − t0)/T)."""

    def __init__(self, duration: float = 1.0):
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"reorientation duration must be in (0, inf) s, got {duration!r}")
        self.duration = duration
        self._R_init: np.ndarray | None = None
        self._R_goal: np.ndarray | None = None
        self._t0 = 0.0

    def start(self, R_init: np.ndarray, normal: np.ndarray, t: float) -> np.ndarray:
        self._R_init = R_init.copy()
        self._R_goal = align_to_normal(R_init, normal)
        self._t0 = t
        return self._R_goal

    @property
    def active(self) -> bool:
        return self._R_init is not None

    def zeta(self, t: float) -> float:
        return min(max((t - self._t0) / self.duration, 0.0), 1.0)  # eq. 28

    def R_at(self, t: float) -> np.ndarray:
        if self._R_init is None:
            raise RuntimeError("Reorientation.R_at called before start()")
        return blend_rotation(self._R_init, self._R_goal, self.zeta(t))  # eq. 29
