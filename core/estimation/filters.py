"""Incremental filters for 1 kHz signals: a causal Blackman FIR and a moving z-score.

Both keep ring buffers and cost O(N) resp. O(1) per sample; nothing re-filters the history.
"""

from __future__ import annotations

import math

import numpy as np

from core.jit import kernel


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
        self._channels = channels
        self._buf = np.zeros((2 * n, channels) if channels else 2 * n)
        self._pos = np.zeros(2, dtype=np.int64)  # [next write position in [0, n), samples so far ≤ n]

    def update(self, x):
        """Feed one sample (float, or (channels,) array); returns the filtered sample."""
        if not self._channels:
            return _fir_step(self._buf, self._w_rev, self._cum, self._pos, float(x))
        y = np.empty(self._channels)
        _fir_step_channels(self._buf, self._w_rev, self._cum, self._pos, np.asarray(x, dtype=float), y)
        return y


# compiled: a Python/numpy step cost 2–3 µs beside mj_step and the loop runs three filters a tick
@kernel
def _fir_step(buf, w_rev, cum, pos, x):
    """One sample ``x`` into the doubled ring ``buf`` (2n,); the filtered sample (eq. 6)."""
    n = w_rev.shape[0]
    i = pos[0]
    buf[i] = x
    buf[i + n] = x
    pos[0] = i + 1 if i + 1 < n else 0
    if pos[1] < n:
        pos[1] += 1
    k = pos[1]  # the newest k samples end at buf[i + n]
    acc = 0.0
    for j in range(k):
        acc += w_rev[n - k + j] * buf[i + n + 1 - k + j]
    return acc / cum[k - 1] if k < n else acc


@kernel
def _fir_step_channels(buf, w_rev, cum, pos, x, y):
    """:func:`_fir_step` per channel: ``x`` (c,) into ``buf`` (2n, c), the filtered sample into ``y``."""
    n = w_rev.shape[0]
    i = pos[0]
    for c in range(x.shape[0]):
        buf[i, c] = x[c]
        buf[i + n, c] = x[c]
    pos[0] = i + 1 if i + 1 < n else 0
    if pos[1] < n:
        pos[1] += 1
    k = pos[1]
    for c in range(x.shape[0]):
        acc = 0.0
        for j in range(k):
            acc += w_rev[n - k + j] * buf[i + n + 1 - k + j, c]
        y[c] = acc / cum[k - 1] if k < n else acc


def warm_kernels() -> None:
    """Compile or load the filter's kernels now, not at a skill's first tick (see
    core.control.task_space.warm_kernels)."""
    BlackmanFilter(2).update(0.0)
    BlackmanFilter(2, channels=1).update(np.zeros(1))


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
