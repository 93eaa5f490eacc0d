"""Costs of one roll-out (lower is better).

- :func:`eq11_cost`, A.1 eq. 11: J = t_exe/t_max + Φ·e^d, Φ = 0 on success and 1 otherwise, d
  the mean distance to the goal over the run (the skill's ``d_mean``: m for insertion, rad of
  lid angle left for levering). Success costs < 1, failure ≥ 1: 1 is the paper's dashed
  success boundary in Fig. 4. A failure counts t_exe = t_max (the paper's failures are
  timeouts; a guard ending one early must not make it cheaper): J = 1 + e^d. A roll-out that
  never produced a finite d (its cell went unstable at once) takes d = 0: J = 2.
  ``distance="final"`` takes d where the roll-out ended (the skill's ``d_final``) instead of its
  mean: a mean over the whole run is mostly the approach (76 mm for a peg that never enters the
  hole, 63 mm for one jammed 22 mm down it: the same ranking, but a force-limit stop early in
  the insertion phase averaged over fewer ticks cost more than a timeout at the rim), so PI^BB
  learned from the approach (K_xyz 524 → 10 N/m in 5 updates from Table I, measured
  2026-12-24), not from how deep the peg got.
- :func:`energy_cost`, D3.3 §3: J_c = E_tank(t_final), the energy left in the task tank; a
  failure costs E_max + (E_max − E_tank(0)) J, above every success and falling as E_tank(0)
  grows, so a failed sample pushes the distribution towards more energy (D3.3 gives no penalty).
"""

from __future__ import annotations

import math


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


#: eq. 11's d: the run's mean distance to the goal (the paper's), or where the run ended
FAILURE_DISTANCES = ("mean", "final")


def eq11_cost(result: dict, t_max: float, distance: str = "mean") -> float:
    ok = result.get("outcome") == "succeeded"
    t = result.get("t_exe")
    t = float(t) if _finite(t) else t_max
    t = min(max(t, 0.0), t_max)
    if ok:
        return t / t_max
    d = result.get("d_final" if distance == "final" else "d_mean")
    d = abs(float(d)) if _finite(d) else 0.0
    # a failure takes t_max, as the paper's timeouts do: a guard that ends a failing roll-out
    # early (a force limit, A.4's search stop) must not make it cheaper than one that kept trying
    return 1.0 + math.exp(d)


def energy_cost(result: dict, e0: float, e_max: float) -> float:
    if result.get("outcome") == "succeeded" and _finite(result.get("tank_final")):
        return float(result["tank_final"])
    return e_max + (e_max - e0)
