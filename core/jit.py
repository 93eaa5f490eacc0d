"""Compiled kernels for the 1 kHz tick (numba).

Why compiled: the tick's own arithmetic is a few hundred flops on 6- and 7-vectors, but done
with numpy it took ≈ 40 calls, each 0.3–1 µs of dispatch, and twice that beside ``mj_step``
(which evicts the interpreter's caches). One compiled call per concept — sense, the TCP
kinematics and dynamics, the contact wrench, a control law, the limits, the guard, the telemetry
row — does the same arithmetic for 1–3 µs of dispatch each (≈ 0.15 µs per array argument).
Measured on this machine, 2026-12-22, quiet, each tree's benchmark run alternately (README,
"Eighth session"): ``reconcell bench loop`` pressing peg A, camera off, loop beside a bare
mj_step (interleaved) 2.41–2.52× with the numpy tick (35043fd), 0.92–0.99× with the kernels;
``reconcell bench skill`` one insertion of A, BT 6.2× → 8.2–9.0× real time, FSM 6.7× → 9.5–10.4×.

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
