"""Parameter sampling for the insertion experiments (A.1 §III-A): Gaussian around Table I,
box-constrained to each parameter's bounds (eq. 10)."""

from __future__ import annotations

import numpy as np

from core.skills.insertion_params import InsertionParams

#: the parameters of A.1 Table I that are sampled
TABLE_I = ("K_xyz", "K_r", "a_x", "a_y", "a_z", "a_rx", "a_ry", "a_rz", "phi_x", "phi_y", "phi_rx",
           "phi_ry", "phi_rz", "f_x", "f_y", "f_rx", "f_ry", "f_rz")


def bounds(name: str) -> tuple[float, float]:
    lo = hi = None
    for m in InsertionParams.model_fields[name].metadata:
        lo = getattr(m, "ge", None) if getattr(m, "ge", None) is not None else lo
        hi = getattr(m, "le", None) if getattr(m, "le", None) is not None else hi
    return lo, hi


def sample_table_i(n: int, seed: int, rel_sigma: float = 0.3, phase_sigma: float = 0.5) -> list[dict]:
    """``n`` parameter sets: each Table I value v drawn from N(v, (rel_sigma·|v|)²), phases from
    N(φ, phase_sigma²) rad, then clipped to the field's [ge, le] (A.1 eq. 10)."""
    rng = np.random.default_rng(seed)
    base = InsertionParams()
    out = []
    for _ in range(n):
        d = {}
        for k in TABLE_I:
            v = getattr(base, k)
            s = phase_sigma if k.startswith("phi") else rel_sigma * abs(v)
            lo, hi = bounds(k)
            d[k] = float(np.clip(rng.normal(v, s), lo, hi))
        out.append(d)
    return out
