"""Virtual energy tank (A.2 §III-C): a lossless store the controller's non-passive parts draw from.

State x_t with S_t = ½ x_t² (eq. 41 / 59), J. The tank is integrated in energy, S_{k+1} = S_k +
P dt, which is eq. 39/57 multiplied by x_t: the 1/x_t of the state equation cancels and no
singularity exists near empty. Its two limits:

* valve σ(S) (eq. 44 / 63): 1 above ``lower + valve_width``, falling linearly to 0 at ``lower``
  (the "(0, 1]" of the paper made continuous, so the controller output does not jump). On top,
  :meth:`drain_scale` shrinks the valve so that one tick never draws more than the tank holds
  above ``lower``: the tank cannot go below its lower limit, so never below zero.
* upper limit β (eq. 45 / 60): 1 below ``upper − fill_width``, falling linearly to 0 at
  ``upper``; whatever would still overfill it is discarded, which is dissipation and so keeps
  the system passive. The tank never holds more than ``upper``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.control import checks


@dataclass(frozen=True)
class TankParams:
    """Energies in J. ``x0`` is the initial state x_t(0) (S(0) = ½ x0²), as A.2 Table I gives it."""

    x0: float
    upper: float
    lower: float
    valve_width: float = 0.1
    fill_width: float = 0.1

    def __post_init__(self):
        checks.in_range("tank lower limit", self.lower, 0.0, unit="J")
        checks.in_range("tank upper limit", self.upper, 0.0, unit="J", lo_open=True)
        checks.ordered("tank lower limit", self.lower, "tank upper limit", self.upper)
        checks.in_range("tank x0", self.x0, 0.0, math.sqrt(2 * self.upper), unit="(S(0) = x0²/2 J)")
        checks.in_range("tank valve_width", self.valve_width, 0.0, self.upper - self.lower, unit="J",
                        lo_open=True)
        checks.in_range("tank fill_width", self.fill_width, 0.0, self.upper - self.lower, unit="J",
                        lo_open=True)

    @property
    def S0(self) -> float:
        return 0.5 * self.x0 * self.x0


#: A.2 Table I: impedance tank x_t,i(0) = 7 (24.5 J), S̄ = 32 J, S_low = 1 J.
IMPEDANCE_TANK = TankParams(x0=7.0, upper=32.0, lower=1.0)
#: A.2 Table I: force tank x_t,f(0) = 2 (2 J), S̄ = 2 J, S_low = 1 J.
FORCE_TANK = TankParams(x0=2.0, upper=2.0, lower=1.0)


class EnergyTank:
    """One tank. ``energy`` S_t (J); ``x`` its state √(2S). Telemetry: ``discarded`` (J) energy
    refused at the upper limit, ``drawn``/``stored`` (J) totals."""

    __slots__ = ("p", "energy", "discarded", "drawn", "stored")

    def __init__(self, params: TankParams):
        self.p = params
        self.energy = params.S0
        self.discarded = 0.0
        self.drawn = 0.0
        self.stored = 0.0

    @property
    def x(self) -> float:
        return math.sqrt(2.0 * self.energy)

    def sigma(self) -> float:
        """Valve σ(S_t) ∈ [0, 1] (eq. 44 / 63)."""
        s = (self.energy - self.p.lower) / self.p.valve_width
        return 1.0 if s >= 1.0 else (s if s > 0.0 else 0.0)

    def beta(self) -> float:
        """Upper-limit factor β ∈ [0, 1] (eq. 45 / 60, the smooth κ)."""
        s = (self.p.upper - self.energy) / self.p.fill_width
        return 1.0 if s >= 1.0 else (s if s > 0.0 else 0.0)

    def valves(self) -> tuple[float, float]:
        """(σ, β) in one call (the per-tick path)."""
        e, p = self.energy, self.p
        s = (e - p.lower) / p.valve_width
        b = (p.upper - e) / p.fill_width
        return (1.0 if s >= 1.0 else (s if s > 0.0 else 0.0)), (1.0 if b >= 1.0 else (b if b > 0.0 else 0.0))

    def drain_scale(self, power: float, dt: float) -> float:
        """Factor in [0, 1] on a draining port of ``power`` W (> 0 = out of the tank) so that this
        tick cannot take the tank below its lower limit."""
        if power <= 0.0:
            return 1.0
        avail = self.energy - self.p.lower
        need = power * dt
        if avail <= 0.0:
            return 0.0
        return 1.0 if need <= avail else avail / need

    def step(self, power_in: float, dt: float) -> float:
        """Add ``power_in`` W (negative: drawn) over ``dt`` s; returns the new energy, J."""
        dE = power_in * dt
        if dE >= 0.0:
            room = self.p.upper - self.energy
            if dE > room:
                self.discarded += dE - room
                dE = room if room > 0.0 else 0.0
            self.stored += dE
        else:
            self.drawn -= dE
        e = self.energy + dE
        # drain_scale keeps e >= lower up to round-off; never let round-off make it negative
        self.energy = e if e > 0.0 else 0.0
        return self.energy
