"""Compiled kernels for the 1 kHz tick (numba).

Why compiled: the tick's own arithmetic is a few hundred flops on 6- and 7-vectors, but done
with numpy it took ≈ 40 calls, each 0.3–1 µs of dispatch, and twice that beside ``mj_step``
(which evicts the interpreter's caches). One compiled call per concept — sense, the TCP twist
and contact wrench, a control law, the limits, the guard, the telemetry row — does the same
arithmetic for 0.5–1 µs of dispatch each. ``reconcell bench loop`` (press, camera off,
alternating with a bare mj_step, the same run) measured the tick's overhead over mj_step at
2.45–2.72× with the numpy tick and 1.34–1.44× with the kernels (prototype, 2026-12-22).

A kernel does the same floating-point operations in the same order as the numpy expression it
replaced wherever that had no reduction (sums of products are written left to right, where
numpy's BLAS may have added in another order: those differ by round-off); each kernel's test
checks it against plain numpy.

``cache=True``: compiled once per machine into ``__pycache__`` (the first call after a change
compiles, ≈ 0.3–1 s a kernel); ``error_model="numpy"``: a division by zero gives inf/NaN as in
numpy, with no exception check compiled into each division.
"""

from __future__ import annotations

from typing import Callable, TypeVar

import numba

F = TypeVar("F", bound=Callable)


def kernel(fn: F) -> F:
    """``fn`` compiled by numba (nopython, cached)."""
    return numba.njit(cache=True, error_model="numpy")(fn)
