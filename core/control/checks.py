"""Validation of controller parameters: every refusal names the parameter and its allowed range."""

from __future__ import annotations

import math
from typing import Sequence


def _fmt(v) -> str:
    return repr(tuple(v)) if isinstance(v, (tuple, list)) else repr(v)


def in_range(name: str, value: float, lo: float, hi: float = math.inf, unit: str = "",
             lo_open: bool = False) -> None:
    """``lo <= value <= hi`` (``lo < value`` if ``lo_open``), finite."""
    ok = isinstance(value, (int, float)) and math.isfinite(value) and value <= hi and (
        value > lo if lo_open else value >= lo)
    if not ok:
        lo_s = "(" if lo_open else "["
        raise ValueError(f"{name} must be in {lo_s}{lo}, {hi}] {unit}".rstrip()
                         + f", got {value!r}")


def each_in_range(name: str, values: Sequence[float], n: int, lo: float, hi: float = math.inf,
                  unit: str = "", lo_open: bool = False) -> None:
    """``n`` numbers, each within the range."""
    if len(values) != n:
        raise ValueError(f"{name} must have {n} entries, got {len(values)}: {_fmt(values)}")
    for i, v in enumerate(values):
        try:
            in_range(f"{name}[{i}]", v, lo, hi, unit, lo_open)
        except ValueError as e:
            raise ValueError(f"{e} (in {name}={_fmt(values)})") from None


def ordered(name_lo: str, lo: float, name_hi: str, hi: float, unit: str = "J") -> None:
    """``lo < hi`` — e.g. a tank's lower limit below its upper limit."""
    if not lo < hi:
        raise ValueError(f"{name_lo} ({lo} {unit}) must be below {name_hi} ({hi} {unit}); "
                         f"allowed range: 0 <= {name_lo} < {name_hi}")
