"""Real-time contact state estimation for insertion (A.1 §II-C, Alg. 1, eq. 4–9).

Signals, all along the insertion axis of the task frame (the hole's axis, pointing INTO the hole):

- ``depth``  x_z, m — TCP position along the insertion axis (grows as the peg goes in);
- ``speed``  v, m/s — its rate;
- ``f_res``  F_res = F_r − F_ext, N (eq. 9) — F_r the force the robot's command exerts on the
  object along the axis (eq. 8), F_ext the environment's force *against* the insertion
  direction (positive when the hole resists). F_res is what is left to accelerate the peg, so its
  local maximum marks the least resistance: the aligned moment.

Every input is filtered by a causal, normalised Blackman window (eq. 4–6, N = 50). The "Unstuck"
event is a moving z-score (eq. 7) of the filtered depth against the previous 1 s exceeding 3.
Because a simulated peg can sit perfectly still (σ → 0), σ is floored at ``position_noise``, the
configured noise level of the depth signal: no depth excursion smaller than
``z_threshold · position_noise`` is ever an anomaly.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from core.estimation.filters import BlackmanFilter, MovingZScore


class ContactState(str, Enum):
    SEARCHING = "Searching"
    STUCK = "Stuck"
    UNSTUCK = "Unstuck"
    ALIGNED = "Aligned"


#: the states as module constants for the 1 kHz update: an Enum member lookup costs 0.13 µs on
#: Python 3.11, a global 0.01 µs
SEARCHING, STUCK, UNSTUCK, ALIGNED = ContactState


@dataclass(frozen=True)
class ContactStateConfig:
    dt: float = 0.001  # s, sample period
    window_n: int = 50  # Blackman window length (eq. 4)
    zscore_window: float = 1.0  # s of history for μ, σ (A.1 footnote 1)
    z_threshold: float = 3.0  # eq. 7 anomaly level
    search_eps: float = 0.5e-3  # m of depth gained over the start that ends Searching (Alg. 1)
    position_noise: float = 5e-6  # m, σ floor of the depth signal
    alpha: float = 0.1  # v_ref = α·v discount (§II-C.3)
    peak_half_window: int = 15  # samples each side for a local maximum of F_res
    peak_prominence: float = 0.05  # N above the window's lowest value for a local maximum


class PeakDetector:
    """Local maximum of a stream: the sample m steps back is a maximum of the last 2m+1 samples
    and stands ``prominence`` above their minimum. Reports it m samples late; O(m) per sample."""

    def __init__(self, half_window: int, prominence: float):
        self.m = half_window
        self.prominence = prominence
        self._buf = [0.0] * (2 * half_window + 1)  # Python floats: max/min of 31 are cheaper than numpy's
        self._i = 0
        self._count = 0

    def reset(self) -> None:
        self._i = 0
        self._count = 0

    def update(self, x: float) -> bool:
        buf = self._buf
        n = len(buf)
        buf[self._i] = x
        self._i = (self._i + 1) % n
        if self._count < n:
            self._count += 1
            return False
        j = (self._i + self.m) % n  # oldest is at _i; the centre is m after it
        centre = buf[j]
        # its two neighbours first: a smooth signal is rarely above both, and the scans of all
        # 2m+1 samples cost 1.2 µs a tick (the answer is the same: a maximum of all is one of 3)
        if centre < buf[j - 1] or centre < buf[j + 1 - n]:
            return False
        return centre >= max(buf) and centre - min(buf) >= self.prominence


class ContactStateEstimator:
    """Alg. 1 of A.1, one ``update`` per control tick.

    The first ``update`` records x_z0. Searching → Stuck when the filtered depth exceeds x_z0 by
    ``search_eps``; Stuck → Unstuck when its z-score exceeds 3; Unstuck → Aligned at a local maximum
    of filtered F_res, setting v_ref = α·v; Unstuck/Aligned → Stuck when the filtered speed drops
    below v_ref (v_ref = 0 on entering Unstuck: before an alignment only moving back counts). ``events`` lists (t, state) transitions.
    """

    def __init__(self, config: ContactStateConfig | None = None):
        c = config or ContactStateConfig()
        self.config = c
        self._filter = BlackmanFilter(c.window_n, channels=3)  # depth, speed, F_res
        self._sample = np.zeros(3)
        self._z = MovingZScore(max(2, int(round(c.zscore_window / c.dt))), c.position_noise)
        self._peak = PeakDetector(c.peak_half_window, c.peak_prominence)
        self.state = ContactState.SEARCHING
        self.zscore = 0.0
        self.v_ref = 0.0
        self.depth0: float | None = None
        self.filtered = (0.0, 0.0, 0.0)  # (depth m, speed m/s, f_res N) after eq. 6
        self.events: list[tuple[float, ContactState]] = []

    def _set(self, t: float, s: ContactState) -> None:
        if s != self.state:
            self.state = s
            self.events.append((t, s))

    def update(self, t: float, depth: float, speed: float, f_res: float) -> ContactState:
        c = self.config
        smp = self._sample
        smp[0], smp[1], smp[2] = depth, speed, f_res
        x, v, f = self.filtered = tuple(self._filter.update(smp).tolist())  # eq. 6
        if self.depth0 is None:
            self.depth0 = depth
        # maxima only count after the peg came loose, so the detector runs in Unstuck only
        peak = self._peak.update(f) if self.state == UNSTUCK else False
        if self.state == SEARCHING:
            if x - self.depth0 > c.search_eps:
                self._set(t, STUCK)  # searching success
                self.zscore = self._z.score(x)
        else:
            self.zscore = self._z.score(x)  # eq. 7
            if self.state == STUCK and self.zscore > c.z_threshold:
                self._set(t, UNSTUCK)
                self.v_ref = 0.0  # until aligned: stuck again only if the peg moves back
                self._peak.reset()
            elif self.state == UNSTUCK and peak:
                self._set(t, ALIGNED)
                self.v_ref = c.alpha * v
            elif self.state != STUCK and v < self.v_ref:
                self._set(t, STUCK)  # got stuck
        self._z.push(x)  # add x_z into the z-score buffer
        return self.state

    @property
    def aligned(self) -> bool:
        return self.state == ContactState.ALIGNED
