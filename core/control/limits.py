"""Output limits of every controller, in one place.

The loop calls :func:`apply_limits` on whatever a Program returns, every tick:
first the Panda's torque-rate limit (1000 Nm/s, i.e. 1 Nm per 1 ms tick), then its torque
limit. Rate first, magnitude second: the previous command is inside the magnitude box, so
clipping to the box afterwards never leaves the rate band. A non-finite command is never
clipped into something "valid" — it raises :class:`NonFiniteCommand` so the loop holds position
and reports which controller failed.

Also here: the bounds a force *target* must respect (checked when a controller or target is
built) and small saturation helpers the controllers share.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from core.jit import kernel
from models.panda import TORQUE_LIMITS, TORQUE_RATE_LIMITS

#: Largest contact force, N, and moment, Nm, a force target may ask of the tool. The Panda's
#: datasheet gives no Cartesian force limit; 60 N is what joints 1–4 (87 Nm) sustain with
#: margin at the ~0.6 m reach of the workcell, and 10 Nm what the wrist (12 Nm) sustains with
#: the tool's lever arm. Targets beyond these are refused at construction; at run time the
#: torque limits below still apply.
MAX_CONTACT_FORCE = 60.0
MAX_CONTACT_MOMENT = 10.0

_TAU_MAX = TORQUE_LIMITS.astype(float)
_NO_RATE_LIMIT = np.full(7, np.inf)


class ControllerError(RuntimeError):
    """A controller cannot produce a command; the loop must hold position."""


class NonFiniteCommand(ControllerError):
    """The command (or an input it needs) is NaN/inf."""


def is_finite(x: np.ndarray) -> bool:
    """True if every entry of the vector ``x`` is finite: NaN stays NaN in the sum of its entries
    and an infinite one makes it ±inf or NaN. It only misreports finite entries whose sum
    overflows (beyond 1.8e308), which no torque (Nm) does. The sum of ``tolist()`` in Python
    floats: 1.6k instructions (callgrind) less than x.dot(x), which goes through BLAS."""
    return math.isfinite(sum(x.tolist()))


def check_finite(tau: np.ndarray, who: str = "controller") -> np.ndarray:
    """Return ``tau`` if finite, else raise :class:`NonFiniteCommand` naming ``who``."""
    if not is_finite(tau):
        raise NonFiniteCommand(f"{who}: non-finite torque command {np.asarray(tau).tolist()}")
    return tau


@functools.lru_cache(maxsize=8)
def _rate_step(dt: float) -> np.ndarray:
    """The largest change of the command in one tick of ``dt`` s, Nm (one array per tick length)."""
    step = TORQUE_RATE_LIMITS * dt
    step.setflags(write=False)
    return step


def apply_limits(tau: np.ndarray, tau_prev: np.ndarray | None, dt: float) -> np.ndarray:
    """Joint torque command (7,), Nm → the command the Panda accepts (a new array).

    ``tau_prev`` is the command applied on the previous tick (None on the first tick: only the
    magnitude limit applies); ``dt`` the tick, s. Raises :class:`NonFiniteCommand` on NaN/inf.
    """
    if tau_prev is None:  # the magnitude box alone: the rate band ±inf around any command
        return limit_command(tau, _TAU_MAX, _NO_RATE_LIMIT)
    return limit_command(tau, tau_prev, _rate_step(dt))


def limit_command(tau: np.ndarray, tau_prev: np.ndarray, step: np.ndarray) -> np.ndarray:
    """:func:`apply_limits` with the rate step per tick ``step`` (7,) Nm given (the loop's is
    fixed: TORQUE_RATE_LIMITS × dt)."""
    out = np.empty(7)
    if not _limit(tau, tau_prev, step, _TAU_MAX, out):
        raise NonFiniteCommand(f"non-finite torque command {np.asarray(tau).tolist()}")
    return out


@kernel
def _limit(tau, tau_prev, step, tau_max, out):
    """``out`` ← ``tau`` within ``tau_prev`` ± ``step``, then within ±``tau_max``;
    False (and ``out`` untouched) if ``tau`` is not finite. min(max(x, lo), hi): np.clip's numbers."""
    acc = 0.0
    for j in range(7):
        acc += tau[j]
    if not math.isfinite(acc):  # NaN stays NaN in the sum; ±inf makes it ±inf or NaN
        return False
    for j in range(7):
        x = min(max(tau[j], tau_prev[j] - step[j]), tau_prev[j] + step[j])
        out[j] = min(max(x, -tau_max[j]), tau_max[j])
    return True


def clamp_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """``v`` scaled down to Euclidean norm ``limit`` if longer (direction kept)."""
    n2 = float(v @ v)
    if n2 > limit * limit:
        return v * (limit / math.sqrt(n2))
    return v


def check_force_target(name: str, f_d) -> None:
    """Raise ValueError if a desired wrench [f (N); m (Nm)] is beyond what the robot can exert."""
    f = np.asarray(f_d, dtype=float).reshape(-1)
    if f.shape != (6,) or not np.all(np.isfinite(f)):
        raise ValueError(f"{name} must be 6 finite numbers [f (N); m (Nm)], got {f_d!r}")
    fn, mn = float(np.linalg.norm(f[:3])), float(np.linalg.norm(f[3:]))
    if fn > MAX_CONTACT_FORCE:
        raise ValueError(f"{name}: force {fn:.1f} N is beyond what the Panda can exert; "
                         f"allowed range |f| <= {MAX_CONTACT_FORCE} N")
    if mn > MAX_CONTACT_MOMENT:
        raise ValueError(f"{name}: moment {mn:.1f} Nm is beyond what the Panda can exert; "
                         f"allowed range |m| <= {MAX_CONTACT_MOMENT} Nm")
