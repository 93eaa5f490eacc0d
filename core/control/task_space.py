"""Per-tick task-space quantities shared by the Cartesian controllers.

Everything is expressed in the EE (tool/TCP) frame: with R6 = blockdiag(R, R), a base-axes
twist v gives v_ee = R6ᵀ v, and an EE-frame wrench f_ee acts as τ = Jᵀ R6 f_ee, so a diagonal
stiffness in tool axes costs one product per axis instead of building R K Rᵀ.

Cost matters (this runs every 1 ms beside a ~10–20 µs mj_step): numpy's per-call overhead
(~0.5 µs) exceeds the arithmetic on 3- and 6-vectors many times over, so the per-axis algebra is
done on Python floats (``tolist()`` is one cheap call) and numpy is kept for the products with
the 6×7 Jacobian and 7×7 matrices, written ``w.dot(J)`` (= Jᵀ w, ~3× cheaper than ``J.T @ w``).

The operational-space inertia Λ = (J M⁻¹ Jᵀ)⁻¹ (for damping design, acceleration feed-forward
and the dynamically consistent null-space projector) depends on the configuration only, i.e.
changes slowly next to the 1 ms tick; it is refreshed every ``refresh_ticks`` ticks (1 = every
tick) instead of costing two 7×7 inversions each millisecond.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from core.control import checks
from core.jit import kernel
from core.observation import Observation
from core.robot_model import Dynamics

_I7 = np.eye(7)
_NO_NULL = np.zeros((7, 15))
_log3 = pin.log3


@dataclass(frozen=True)
class NullSpaceParams:
    """Posture spring in the null space: τ_null = N (K_n (q_n − q) − D_n q̇). Nm/rad, Nms/rad.
    ``q_posture`` None: the configuration at start. Stiffness 0 and damping 0 turn it off.

    ``projector``: "dynamic", N = I − Jᵀ Λ J M⁻¹ (dynamically consistent: τ_null causes no task
    acceleration, but at rest it leaves the task force −(J Jᵀ)⁻¹ J N τ_null, i.e. a pose error
    of that over K, growing as the posture drifts from q_n), or "static", N = I − Jᵀ (J Jᵀ)⁻¹ J
    (no task force at rest: for positioning to a tenth of a millimetre, e.g. a peg over a
    0.1 mm-clearance hole)."""

    stiffness: float = 10.0
    damping: float = 2.0
    q_posture: tuple[float, ...] | None = None
    projector: Literal["dynamic", "static"] = "dynamic"

    def __post_init__(self):
        checks.in_range("null_space.stiffness", self.stiffness, 0.0, 500.0, "Nm/rad")
        checks.in_range("null_space.damping", self.damping, 0.0, 100.0, "Nms/rad")
        if self.q_posture is not None:
            checks.each_in_range("null_space.q_posture", self.q_posture, 7, -3.0, 3.0, "rad")
        if self.projector not in ("dynamic", "static"):
            raise ValueError(f"null_space.projector must be 'dynamic' or 'static', got {self.projector!r}")

    @property
    def active(self) -> bool:
        return self.stiffness > 0.0 or self.damping > 0.0


def damping_from_ratio(stiffness: np.ndarray, ratio: np.ndarray, lam_diag: np.ndarray) -> np.ndarray:
    """D_ii = 2 ζ_i √(K_i Λ_ii): the critical-damping scale per EE axis (Ns/m, Nms/rad)."""
    return 2.0 * ratio * np.sqrt(stiffness * lam_diag)


@kernel
def damping_rows(K, zeta, lam_diag, KD):
    """``KD`` (2, 6) = [K; D] with D as :func:`damping_from_ratio` (bit for bit: the same
    operations in the same order). Compiled for the laws' refresh every 10–20 ticks, where the
    numpy expression and its vstack cost 5 µs (measured, quiet)."""
    for i in range(K.shape[0]):
        KD[0, i] = K[i]
        KD[1, i] = 2.0 * zeta[i] * math.sqrt(K[i] * lam_diag[i])


@kernel
def _null_law(N, k, d, q_n, law):
    """``law`` (7, 15) = [−k N, −d N | N (k q_n)] (NullSpace.law_matrix); the sum left to right."""
    for i in range(7):
        acc = 0.0
        for j in range(7):
            law[i, j] = -(k * N[i, j])
            law[i, 7 + j] = -(d * N[i, j])
            acc += N[i, j] * (k * q_n[j])
        law[i, 14] = acc


def ee_errors(dyn: Dynamics, p_d: np.ndarray, R_d: np.ndarray, twist_d) -> tuple[list, list, list]:
    """(x̃_ee, ẋ̃_ee, R) as Python lists: x̃ = x − x_d (A.2 eq. 7) and ẋ̃ = ẋ − ẋ_d in EE axes
    (m, rad; m/s, rad/s), and the rows of R_tcp. The rotation error in EE axes is
    log(R_dᵀ R) = Rᵀ log(R R_dᵀ)."""
    Rl = dyn.R_tcp.tolist()
    (a, b, c), (d, e, f), (g, h, i) = Rl
    px, py, pz = dyn.p_tcp.tolist()
    qx, qy, qz = p_d.tolist()
    px, py, pz = px - qx, py - qy, pz - qz
    vx, vy, vz, wx, wy, wz = (dyn.v_tcp if twist_d is None else dyn.v_tcp - twist_d).tolist()
    xt = [a * px + d * py + g * pz, b * px + e * py + h * pz, c * px + f * py + i * pz]  # Rᵀ (p − p_d)
    xt += _log3(R_d.T.dot(dyn.R_tcp)).tolist()
    xdt = [a * vx + d * vy + g * vz, b * vx + e * vy + h * vz, c * vx + f * vy + i * vz,
           a * wx + d * wy + g * wz, b * wx + e * wy + h * wz, c * wx + f * wy + i * wz]  # R6ᵀ (ẋ − ẋ_d)
    return xt, xdt, Rl


@kernel
def rotation_log(E, out, k):
    """``out[k:k+3]`` = log(E) (rad), the rotation vector of the rotation matrix ``E`` — pinocchio's
    log3 within round-off (tests/test_tick_kernels.py), for the compiled laws. θ/(2 sin θ)·vee(E − Eᵀ)
    away from 0 and π; its Taylor series near 0; near π (where E − Eᵀ vanishes) the axis from the
    diagonal, E_ii = cos θ + (1 − cos θ) u_i², signed by the antisymmetric part."""
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    c = 1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)
    th = math.acos(c)
    a0, a1, a2 = E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]
    if th > math.pi - 1e-3:
        ws = (a0, a1, a2)
        for i in range(3):
            u2 = (E[i, i] - c) / (1.0 - c)
            u = math.sqrt(u2 if u2 > 0.0 else 0.0) * th
            out[k + i] = -u if ws[i] < 0.0 else u
        return
    t = 0.5 + th * th / 12.0 if th < 1e-4 else 0.5 * th / math.sin(th)
    out[k], out[k + 1], out[k + 2] = t * a0, t * a1, t * a2


@kernel
def impedance_law(p, R, v, J, p_d, R_d, twist_d, KD, f_ee, w_base, bias, null, q_dq, out):
    """A.1 eq. 2 without Λ ẍ_d, in one compiled call (the numpy/Python version cost ≈ 30 µs a tick
    beside mj_step in a BT insertion, this one ≈ 2). TCP at (``p`` m, ``R``) with twist ``v`` (6,)
    and Jacobian ``J`` (6, 7), base axes; x_d = (``p_d``, ``R_d``), ẋ_d = ``twist_d`` (base);
    ``KD`` (2, 6) stiffness and damping per EE axis; F_ff = ``f_ee`` (EE axes) + ``w_base``
    (base), N / Nm; ``bias`` (7,) c + g (or g), Nm; ``null`` (7, 15) [−K_n N, −D_n N | N K_n q_n]
    (:class:`NullSpace`, zeros when off) applied to ``q_dq`` (14,). Writes ``out`` (25,):
    τ (7) Nm | F = F_ff + K e + D ė (6), base axes | x̃ = x − x_d (6) | ẋ̃ (6), EE axes. Returns
    whether τ is finite."""
    d0, d1, d2 = p[0] - p_d[0], p[1] - p_d[1], p[2] - p_d[2]
    for a in range(3):  # Rᵀ (p − p_d)
        out[13 + a] = R[0, a] * d0 + R[1, a] * d1 + R[2, a] * d2
    E = np.empty((3, 3))  # R_dᵀ R: log(R_dᵀ R) = Rᵀ log(R R_dᵀ), the rotation error in EE axes
    for a in range(3):
        for b in range(3):
            E[a, b] = R_d[0, a] * R[0, b] + R_d[1, a] * R[1, b] + R_d[2, a] * R[2, b]
    rotation_log(E, out, 16)
    e0, e1, e2 = v[0] - twist_d[0], v[1] - twist_d[1], v[2] - twist_d[2]
    w0, w1, w2 = v[3] - twist_d[3], v[4] - twist_d[4], v[5] - twist_d[5]
    for a in range(3):  # R6ᵀ (ẋ − ẋ_d)
        out[19 + a] = R[0, a] * e0 + R[1, a] * e1 + R[2, a] * e2
        out[22 + a] = R[0, a] * w0 + R[1, a] * w1 + R[2, a] * w2
    F = np.empty(6)
    for i in range(6):  # F_ff + K e + D ė per EE axis (e = −x̃)
        F[i] = f_ee[i] - KD[0, i] * out[13 + i] - KD[1, i] * out[19 + i]
    for a in range(3):  # R6 F, base axes, + the base-axes feed-forward
        out[7 + a] = R[a, 0] * F[0] + R[a, 1] * F[1] + R[a, 2] * F[2] + w_base[a]
        out[10 + a] = R[a, 0] * F[3] + R[a, 1] * F[4] + R[a, 2] * F[5] + w_base[3 + a]
    ok = True
    for j in range(7):  # τ = Jᵀ F + c + g + τ_null
        s = bias[j] + null[j, 14]
        for i in range(6):
            s += J[i, j] * out[7 + i]
        for i in range(14):
            s += null[j, i] * q_dq[i]
        out[j] = s
        ok = ok and math.isfinite(s)
    return ok


def ee_to_base(Rl: list, w: list) -> list:
    """R6 w: an EE-axes 6-vector [f; m] in base axes (list in, list out)."""
    (a, b, c), (d, e, f), (g, h, i) = Rl
    fx, fy, fz, mx, my, mz = w
    return [a * fx + b * fy + c * fz, d * fx + e * fy + f * fz, g * fx + h * fy + i * fz,
            a * mx + b * my + c * mz, d * mx + e * my + f * mz, g * mx + h * my + i * mz]


def base_to_ee(Rl: list, w: list) -> list:
    """R6ᵀ w: a base-axes 6-vector in EE axes."""
    (a, b, c), (d, e, f), (g, h, i) = Rl
    fx, fy, fz, mx, my, mz = w
    return [a * fx + d * fy + g * fz, b * fx + e * fy + h * fz, c * fx + f * fy + i * fz,
            a * mx + d * my + g * mz, b * mx + e * my + h * mz, c * mx + f * my + i * mz]


@kernel
def _spd_inverse(A, out):
    """``out`` = A⁻¹ for a symmetric positive definite ``A`` (n, n), by Cholesky A = L Lᵀ.

    Written here, not numba's np.linalg.inv: that one compiled for ≈ 17 s on first use (measured),
    a pause the first skill on a fresh machine took in its 1 kHz loop; this compiles in well under
    a second and is LAPACK's inverse within round-off (tests/test_tick_kernels.py)."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(d)  # NaN if A is not positive definite: the laws' finite check reports it
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    Li = np.zeros((n, n))  # L⁻¹, lower triangular
    for j in range(n):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    for i in range(n):  # A⁻¹ = L⁻ᵀ L⁻¹
        for j in range(i + 1):
            s = 0.0
            for k in range(i, n):
                s += Li[k, i] * Li[k, j]
            out[i, j] = out[j, i] = s


@kernel
def _mm(A, B):
    """A B, with loops: numba's ``@`` links BLAS, which costs seconds to compile and ≈ 0.2 s to
    load per process (measured), for 6×7 products that take nanoseconds."""
    n, m, p = A.shape[0], A.shape[1], B.shape[1]
    C = np.zeros((n, p))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            for j in range(p):
                C[i, j] += a * B[k, j]
    return C


@kernel
def _inertia_terms(M, J, R, static, Minv, Lam, lam_ee_diag, N):
    """M⁻¹, Λ = (J M⁻¹ Jᵀ)⁻¹ (base axes), diag(R6ᵀ Λ R6) (EE axes) and the null-space projector
    N — I − Jᵀ (J Jᵀ)⁻¹ J if ``static``, else I − Jᵀ Λ J M⁻¹ — written into the last four
    arrays: one compiled call (the numpy version cost ≈ 80 µs per refresh beside mj_step)."""
    _spd_inverse(M, Minv)
    JT = J.T.copy()
    JMinv = _mm(J, Minv)  # used twice
    _spd_inverse(_mm(JMinv, JT), Lam)
    for i in range(6):  # (R6ᵀ Λ R6)_ii, R6 = blockdiag(R, R)
        b, c = 3 * (i // 3), i % 3
        acc = 0.0
        for k in range(3):
            for m in range(3):
                acc += R[k, c] * Lam[b + k, b + m] * R[m, c]
        lam_ee_diag[i] = acc
    if static:
        G = np.empty((6, 6))
        _spd_inverse(_mm(J, JT), G)
        P = _mm(JT, _mm(G, J))
    else:
        P = _mm(JT, _mm(Lam, JMinv))
    for a in range(7):
        for b in range(7):
            N[a, b] = (1.0 if a == b else 0.0) - P[a, b]


class TaskSpace:
    """Refresh schedule of the model-based quantities: call :meth:`tick` once per control tick; it
    returns True on the ticks that refreshed ``lam_ee_diag`` (diag of Λ in EE axes), ``Lam``
    (Λ, base axes), ``Minv`` and ``N`` (the null-space projector, ``projector`` as in
    :class:`NullSpaceParams`)."""

    def __init__(self, refresh_ticks: int = 10, projector: str = "dynamic"):
        self.refresh_ticks = refresh_ticks
        self._static = projector == "static"
        self.lam_ee_diag = np.ones(6)  # kg / kg m²
        self.N = _I7.copy()
        self.Lam = np.eye(6)
        self.Minv = _I7.copy()
        self._count = 0

    def tick(self, dyn: Dynamics) -> bool:
        refresh = self._count % self.refresh_ticks == 0
        if refresh:
            self.refresh_inertia(dyn)
        self._count += 1
        return refresh

    def refresh_inertia(self, dyn: Dynamics) -> None:
        # new arrays each refresh: NullSpace sees a refresh by N's identity
        self.Minv, self.Lam, self.lam_ee_diag, self.N = np.empty((7, 7)), np.empty((6, 6)), np.empty(6), np.empty((7, 7))
        _inertia_terms(dyn.M, dyn.J_tcp, dyn.R_tcp, self._static, self.Minv, self.Lam, self.lam_ee_diag, self.N)

    def reset(self) -> None:
        self._count = 0


class NullSpace:
    """τ_null = N (K_n (q_n − q) − D_n q̇), N from :class:`TaskSpace` (Nm).

    Evaluated as [−K_n N, −D_n N] [q; q̇] + N K_n q_n with the matrix rebuilt (one compiled call,
    :func:`_null_law`; in numpy 9 µs) when N is refreshed: two numpy calls per tick, not five."""

    def __init__(self, params: NullSpaceParams):
        self.p = params
        self.active = params.active
        self._k, self._d = float(params.stiffness), float(params.damping)
        self.q_n: np.ndarray | None = None if params.q_posture is None else np.array(params.q_posture)

        self._N_id = None

    def start(self, q: np.ndarray) -> None:
        if self.p.q_posture is None:
            self.q_n = q.copy()
        self._N_id = None

    def torque(self, ts: TaskSpace, q_dq: np.ndarray) -> np.ndarray:
        """``q_dq`` (14,): [q rad; q̇ rad/s] (Observation.q_dq)."""
        self._refresh(ts)
        return self._minus_A.dot(q_dq) + self._c0

    def law_matrix(self, ts: TaskSpace) -> np.ndarray:
        """(7, 15) [−K_n N, −D_n N | N K_n q_n], τ_null = it · [q; q̇; 1], for the compiled laws
        (:func:`impedance_law`); zeros when the posture term is off."""
        if not self.active:
            return _NO_NULL
        self._refresh(ts)
        return self._law

    def _refresh(self, ts: TaskSpace) -> None:
        if ts.N is not self._N_id:  # N was refreshed
            self._N_id = ts.N
            self._law = np.empty((7, 15))
            _null_law(ts.N, self._k, self._d, self.q_n, self._law)
            self._minus_A, self._c0 = self._law[:, :14].copy(), self._law[:, 14].copy()  # contiguous for dot


class TaskSpaceLaw:
    """What the Cartesian laws (impedance, UFIC, constrained UFIC) share: the refresh schedule
    ``ts``, the null-space posture term ``null``, and starting both on the first tick (a law may
    be handed over to mid-run, so "first tick" is its own, not the program's)."""

    def __init__(self, refresh_ticks: int, null_space: NullSpaceParams):
        self.ts = TaskSpace(refresh_ticks, null_space.projector)
        self.null = NullSpace(null_space)
        self._started = False

    def start(self, obs: Observation) -> None:
        self.ts.reset()
        self.null.start(obs.q)
        self._started = True

    def with_null_space(self, tau: np.ndarray, obs: Observation) -> np.ndarray:
        """τ + τ_null, or τ when the posture term is off."""
        return tau + self.null.torque(self.ts, obs.q_dq) if self.null.active else tau


def warm_kernels() -> None:
    """Compile (first use on a machine: ≈ 3 s) or load from numba's cache (≈ 10 ms) this
    module's kernels now, so that the 1 kHz loop does not pause for it at a skill's first tick
    (measured 2026-12-22). The Simulator calls it once per process."""
    J = np.hstack((np.eye(6), np.zeros((6, 1))))
    for static in (False, True):
        _inertia_terms(np.eye(7), J, np.eye(3), static, np.empty((7, 7)), np.empty((6, 6)), np.empty(6),
                       np.empty((7, 7)))
    z6 = np.zeros(6)
    impedance_law(np.zeros(3), np.eye(3), z6, J, np.zeros(3), np.eye(3), z6, np.zeros((2, 6)), z6, z6,
                  np.zeros(7), _NO_NULL, np.zeros(14), np.empty(25))
    damping_rows(np.ones(6), np.ones(6), np.ones(6), np.empty((2, 6)))
    _null_law(np.eye(7), 1.0, 1.0, np.zeros(7), np.empty((7, 15)))
