"""Incremental filters for 1 kHz signals: a causal Blackman FIR and a moving z-score.

Both keep ring buffers and cost O(N) resp. O(1) per sample; nothing re-filters the history.
"""

from __future__ import annotations

import math

import numpy as np


def blackman_window(n: int) -> np.ndarray:
    """Normalised Blackman window of length ``n`` (A.1 eq. 4–5), samples n = 1..N."""
    k = np.arange(1, n + 1)
    w = 0.42 - 0.5 * np.cos(2 * np.pi * k / n) + 0.08 * np.cos(4 * np.pi * k / n)  # eq. 4
    return w / w.sum()  # eq. 5


def blackman_smooth(x: np.ndarray, n: int = 50) -> np.ndarray:
    """The A.1 eq. 6 filter applied to a whole recorded series at once (for figures and reports;
    the loop uses :class:`BlackmanFilter`). Causal; the first n−1 samples are left as they are."""
    if len(x) < n:
        return x
    y = np.convolve(x, blackman_window(n))[: len(x)]
    y[: n - 1] = x[: n - 1]
    return y


class BlackmanFilter:
    """Causal convolution X̃ = X * w (A.1 eq. 6) of a scalar stream, O(N) per sample.

    Until N samples have arrived the window is truncated and re-normalised, so a constant input
    gives that constant from the first sample on. The output lags the input by about N/2 samples.
    """

    def __init__(self, n: int = 50, channels: int = 0):
        if n < 2:
            raise ValueError(f"Blackman window length must be ≥ 2, got {n}")
        self.w = blackman_window(n)
        self._w_rev = self.w[::-1].copy()  # oldest sample first, newest last
        self._cum = np.cumsum(self.w)  # Σ of the first k weights, for the truncated start
        # each sample is written twice, at i and i+n, so the last n are one contiguous slice;
        # channels = 0: scalar samples, else vectors of that many channels filtered at once
        self._buf = np.zeros((2 * n, channels) if channels else 2 * n)
        self._i = 0  # next write position in [0, n)
        self._count = 0

    def update(self, x):
        """Feed one sample (float, or (channels,) array); returns the filtered sample."""
        n = len(self.w)
        i = self._i
        self._buf[i] = x
        self._buf[i + n] = x
        self._i = i + 1 if i + 1 < n else 0
        if self._count < n:
            self._count += 1
            k = self._count  # newest k samples end at buf[i+n] inclusive
            y = self._w_rev[n - k:].dot(self._buf[i + n + 1 - k:i + n + 1]) / self._cum[k - 1]
        else:  # .dot, not @: numpy's matmul costs twice as much on arrays this small
            y = self._w_rev.dot(self._buf[i + 1:i + n + 1])
        return y if self._buf.ndim == 2 else float(y)


class MovingZScore:
    """z = (x − μ)/σ (A.1 eq. 7), μ and σ over the previous ``n`` samples (not including x).

    Running sums of the samples relative to the first one keep it O(1) and well conditioned; the
    sums are recomputed exactly every ``n`` pushes so that round-off cannot drift. ``sigma_floor``
    (same unit as x) bounds σ from below, so a perfectly still signal does not turn every
    micro-motion into an anomaly. Plain Python floats: cheaper than numpy for scalars.
    """

    def __init__(self, n: int, sigma_floor: float = 0.0):
        if n < 2:
            raise ValueError(f"z-score window must hold ≥ 2 samples, got {n}")
        self.n = n
        self.sigma_floor = sigma_floor
        self._buf = [0.0] * n
        self._i = 0
        self._count = 0
        self._ref: float | None = None
        self._s1 = 0.0
        self._s2 = 0.0
        self._since_exact = 0

    @property
    def count(self) -> int:
        return self._count

    def mean_std(self) -> tuple[float, float]:
        """μ and σ (floored) of the buffered samples; (nan, nan) when fewer than 2."""
        if self._count < 2:
            return math.nan, math.nan
        m = self._s1 / self._count
        var = self._s2 / self._count - m * m
        sd = math.sqrt(var) if var > 0.0 else 0.0
        return m + self._ref, (sd if sd > self.sigma_floor else self.sigma_floor)

    def score(self, x: float) -> float:
        """z-score of ``x`` against the buffer (0 while fewer than 2 samples are buffered)."""
        if self._count < 2:
            return 0.0
        mu, sd = self.mean_std()
        if sd <= 0.0:
            return 0.0 if x == mu else math.copysign(math.inf, x - mu)
        return (x - mu) / sd

    def push(self, x: float) -> None:
        if self._ref is None:
            self._ref = x
        y = x - self._ref
        buf, i = self._buf, self._i
        if self._count == self.n:
            old = buf[i]
            self._s1 -= old
            self._s2 -= old * old
        else:
            self._count += 1
        buf[i] = y
        self._s1 += y
        self._s2 += y * y
        self._i = i + 1 if i + 1 < self.n else 0
        self._since_exact += 1
        if self._since_exact >= self.n:
            live = buf[: self._count]
            self._s1 = math.fsum(live)
            self._s2 = math.fsum(v * v for v in live)
            self._since_exact = 0
