"""Contact state estimator (A.1 Alg. 1) on synthetic signals."""

import numpy as np
import pytest

from core.estimation.contact_state import ContactState, ContactStateConfig, ContactStateEstimator, PeakDetector
from core.estimation.filters import BlackmanFilter, MovingZScore, blackman_window

DT = 0.001


def test_blackman_window_is_normalised_and_matches_eq4():
    w = blackman_window(50)
    assert w.sum() == pytest.approx(1.0)
    n = np.arange(1, 51)
    raw = 0.42 - 0.5 * np.cos(2 * np.pi * n / 50) + 0.08 * np.cos(4 * np.pi * n / 50)
    np.testing.assert_allclose(w, raw / raw.sum())


def test_incremental_filter_equals_batch_convolution():
    rng = np.random.default_rng(0)
    x = rng.normal(size=300)
    f = BlackmanFilter(50)
    out = np.array([f.update(v) for v in x])
    batch = np.convolve(x, blackman_window(50))[: len(x)]
    np.testing.assert_allclose(out[49:], batch[49:], atol=1e-12)
    g = BlackmanFilter(50)
    assert [g.update(2.5) for _ in range(10)] == pytest.approx([2.5] * 10)  # truncated start


def test_moving_zscore_equals_batch_statistics():
    rng = np.random.default_rng(1)
    x = 0.3 + 1e-5 * rng.normal(size=2500)  # a position near 0.3 m with µm noise
    z = MovingZScore(1000)
    for k, v in enumerate(x):
        if k >= 1000:
            prev = x[k - 1000:k]
            assert z.score(v) == pytest.approx((v - prev.mean()) / prev.std(), rel=1e-6)
        z.push(v)


def _run(est, depth, speed, fres):
    return [est.update(k * DT, d, v, f) for k, (d, v, f) in enumerate(zip(depth, speed, fres))]


def _stuck_then_moving(noise, t_stuck=2.0, t_move=0.5, v=0.005, seed=0):
    """Searching at depth 0 for 0.2 s, the peg drops 1 mm into the hole entry in 50 ms (which ends
    Searching, and — as in the paper — is itself a short Unstuck), sticks for t_stuck, then slides
    at v. Depth noise of std ``noise``; speed noise of std 0.05·noise/dt."""
    rng = np.random.default_rng(seed)
    n0, nd = int(0.2 / DT), int(0.05 / DT)
    n1, n2 = int(t_stuck / DT), int(t_move / DT)
    vd = 1e-3 / (nd * DT)
    depth = np.r_[np.zeros(n0), vd * DT * np.arange(1, nd + 1), np.full(n1, 1e-3),
                  1e-3 + v * DT * np.arange(1, n2 + 1)]
    speed = np.r_[np.zeros(n0), np.full(nd, vd), np.zeros(n1), np.full(n2, v)]
    depth = depth + noise * rng.normal(size=depth.size)
    speed = speed + noise / DT * 0.05 * rng.normal(size=speed.size)
    return depth, speed, np.full(depth.size, 2.0), (n0 + nd + n1) * DT


def _events_after(est, t0, state):
    return [t for t, s in est.events if s == state and t > t0]


@pytest.mark.parametrize("v", [0.002, 0.01])
def test_stuck_to_unstuck_detected_within_bounded_delay(v):
    cfg = ContactStateConfig()
    est = ContactStateEstimator(cfg)
    depth, speed, fres, t_release = _stuck_then_moving(cfg.position_noise, v=v)
    _run(est, depth, speed, fres)
    assert est.events[0][1] == ContactState.STUCK and est.events[0][0] < 0.26  # searching ended
    settled = 0.5  # s: the drop is over and the peg rests
    assert est.events and [s for t, s in est.events if settled < t < t_release] == []
    assert (est.events[-1][1] if est.events[-1][0] < t_release else None) in (None, ContactState.STUCK)
    t_unstuck = _events_after(est, settled, ContactState.UNSTUCK)
    assert t_unstuck, est.events
    # filter lag (≈ N/2 ms) + time to move 3σ_floor: well under 60 ms
    assert 0.0 <= t_unstuck[0] - t_release < 0.060


@pytest.mark.parametrize("seed", range(4))
def test_configured_noise_gives_no_false_unstuck(seed):
    cfg = ContactStateConfig()
    est = ContactStateEstimator(cfg)
    depth, speed, fres, _ = _stuck_then_moving(cfg.position_noise, t_stuck=8.0, t_move=0.0, seed=seed)
    states = _run(est, depth, speed, fres)
    assert states[-1] == ContactState.STUCK
    assert all(s == ContactState.STUCK for s in states[500:]), est.events  # after 0.5 s


def test_unfloored_zscore_would_fire_on_that_noise():
    """The test above is meaningful: without the σ floor the same noise does trigger."""
    cfg = ContactStateConfig(position_noise=0.0)
    est = ContactStateEstimator(cfg)
    depth, speed, fres, _ = _stuck_then_moving(5e-6, t_stuck=8.0, t_move=0.0, seed=0)
    _run(est, depth, speed, fres)
    assert _events_after(est, 0.5, ContactState.UNSTUCK)


def test_aligned_at_resistance_peak_then_stuck_when_slowing():
    cfg = ContactStateConfig()
    est = ContactStateEstimator(cfg)
    depth, speed, _, t_release = _stuck_then_moving(0.0, t_stuck=1.5, t_move=1.0, v=0.004)
    t = np.arange(depth.size) * DT
    t_peak = t_release + 0.3
    fres = 2.0 + 1.5 * np.exp(-((t - t_peak) / 0.05) ** 2)  # F_res peaks: least resistance
    # the peg slows to a stop after t_peak + 0.4 s
    slow = t > t_peak + 0.4
    speed = np.where(slow, speed * np.exp(-(t - t_peak - 0.4) / 0.05), speed)
    _run(est, depth, speed, fres)
    aligned = _events_after(est, t_release, ContactState.ALIGNED)
    assert len(aligned) == 1
    # filter lag ≈ 25 ms, detector lag = half window 15 ms
    assert 0.0 < aligned[0] - t_peak < 0.08
    assert est.v_ref == pytest.approx(0.1 * 0.004, rel=0.05)
    assert est.events[-1][1] == ContactState.STUCK and est.events[-1][0] > t_peak + 0.4


def test_no_alignment_without_a_peak():
    est = ContactStateEstimator()
    depth, speed, fres, _ = _stuck_then_moving(0.0, t_stuck=1.5, t_move=1.0)
    _run(est, depth, speed, fres)  # flat F_res
    assert ContactState.ALIGNED not in [s for _, s in est.events]
    assert est.state == ContactState.UNSTUCK


def test_incremental_filter_stays_exact_over_a_long_run_and_per_channel():
    # the O(1) sliding form must not drift: compare with the direct convolution after 10⁵ samples
    rng = np.random.default_rng(3)
    x = 0.3 + 1e-3 * rng.normal(size=100_007)
    f = BlackmanFilter(50)
    out = [f.update(v) for v in x]
    w = blackman_window(50)
    for k in (60, 5_000, 100_006):
        assert out[k] == pytest.approx(float(w[::-1] @ x[k - 49:k + 1]), abs=1e-13)
    g = BlackmanFilter(50, channels=2)
    two = [g.update((a, -2 * a)) for a in x[:500]]
    np.testing.assert_allclose([t[0] for t in two], out[:500], atol=1e-13)
    np.testing.assert_allclose([t[1] for t in two], -2 * np.array(out[:500]), atol=1e-13)


@pytest.mark.parametrize("half_window", [1, 2, 15])
def test_peak_detector_reports_what_a_full_scan_finds(half_window):
    """The neighbour pre-check is a shortcut only: every report equals the full-window test."""
    rng = np.random.default_rng(half_window)
    x = np.concatenate([np.cumsum(rng.normal(0, 0.02, 3000)),  # smooth-ish: few local maxima
                        rng.normal(0, 0.1, 3000), np.repeat(rng.normal(0, 1, 300), 10)])  # noise, plateaus
    det, n, found = PeakDetector(half_window, 0.05), 2 * half_window + 1, 0
    for k, v in enumerate(x):
        got = det.update(float(v))
        want = False
        if k >= n:  # the detector reports once its window is full, m samples late
            w = x[k - n + 1:k + 1]
            c = w[half_window]
            want = bool(c >= w.max() and c - w.min() >= 0.05)
        assert got == want, k
        found += got
    assert found > 20
