"""The odds behind "resolved within N tries" (issue 20), without a server: corrections shaped like
an operator's, each demonstrated where a person judged the goal (the expert's error, σ 0.5 mm,
server/operator.py) for a context whose magnitude the classifier estimated (σ 0.45 mm, the
shipped model's 0.37–0.49 mm RMS, core/exceptions/strategy.py); the strategy's end must fall
within the resumed attempt's spiral search (1.2 mm, core/skills/insertion_params.py) for the
attempt to find the hole. Rates measured on 2026-12-23 (1000 draws each, seed 0):

    demonstrations in the class      1      2      4      8
    LWR (the loop's) within 1.2 mm   0.868  0.940  0.961  0.983   RMS 0.81 0.64 0.56 0.50 mm
    nearest single correction        0.868  0.882  0.873  0.864   RMS 0.81 0.79 0.79 0.78 mm
    LWR with a slope on the residual —      0.820  0.893  0.965   RMS —    0.98 0.76 0.56 mm

The tests assert those rates over fresh sets of 300 draws (another seed) with a binomial bound
(one-sided, odds 1e-4 of a false failure at the measured rate), and that LWR beats the nearest
single correction once the class holds 2 or more.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binom

from core.exceptions.strategy import Demonstration, ExceptionContext, LWRParams, propose
from loop_support import context, correction

SIGMA_JUDGE = 0.0005  # m, the expert's judgement error (server/operator.py PROFILES)
SIGMA_MAG = 0.00045  # m, the classifier's magnitude error
SEARCH = 0.0012  # m, the resumed attempt's spiral radius
MEASURED = {1: 0.868, 2: 0.940, 4: 0.961, 8: 0.983}  # LWR within SEARCH, 2026-12-23 (module doc)
N_DRAWS = 300


def _ctx(offset: float, rng) -> ExceptionContext:
    return ExceptionContext(("x", "x-", "x-5"), abs(offset) + rng.normal(0, SIGMA_MAG), context(offset).ft_features)


def _draw(rng, n_demos: int, params: LWRParams | None = None) -> tuple[float, float]:
    """(LWR's end error, the nearest single correction's), along x, m, for one random query."""
    demos = []
    for i in range(n_demos):
        off = -rng.uniform(0.003, 0.008)
        demos.append(Demonstration(i + 1, _ctx(off, rng), correction(off + rng.normal(0, SIGMA_JUDGE), rate_hz=50.0),
                                   stop_offset_base=np.zeros(3)))
    q = -rng.uniform(0.003, 0.008)
    qc = _ctx(q, rng)
    st = propose(qc, demos, params)
    near = min(demos, key=lambda d: abs(d.context.magnitude_m - qc.magnitude_m))
    if st is None:  # too far from every demonstration: the operator (a failure here)
        return np.inf, np.inf
    return st.end_rel_target_base[0] - q, propose(qc, [near], params).end_rel_target_base[0] - q


@pytest.mark.parametrize("n_demos", [1, 2, 4, 8])
def test_lwr_puts_the_end_within_the_search_at_the_measured_rate(n_demos):
    rng = np.random.default_rng(100 + n_demos)
    e = np.array([_draw(rng, n_demos) for _ in range(N_DRAWS)])
    hits = int((np.abs(e[:, 0]) < SEARCH).sum())
    floor = int(binom.ppf(1e-4, N_DRAWS, MEASURED[n_demos]))
    assert hits >= floor, f"{hits}/{N_DRAWS} within {SEARCH * 1e3} mm; measured rate {MEASURED[n_demos]} → ≥ {floor}"
    if n_demos >= 2:  # more demonstrations average the people's and the classifier's errors out
        finite = np.isfinite(e).all(axis=1)
        rms = np.sqrt((e[finite] ** 2).mean(axis=0))
        assert rms[0] < 0.9 * rms[1], f"LWR RMS {rms[0] * 1e3:.2f} mm, nearest {rms[1] * 1e3:.2f} mm"


def test_a_slope_on_the_residual_extrapolates_noise_with_two_demonstrations():
    rng = np.random.default_rng(7)
    mean = np.array([_draw(rng, 2)[0] for _ in range(N_DRAWS)])
    rng = np.random.default_rng(7)  # the same draws
    slope = np.array([_draw(rng, 2, LWRParams(residual_slope=True))[0] for _ in range(N_DRAWS)])
    assert np.sqrt((mean ** 2).mean()) < 0.8 * np.sqrt((slope ** 2).mean())


#: the end within the spiral, LWR then the classifier's own aim (server.services.strategies
#: CLASSIFIER_AIM_MIN), 2 demonstrations, 400 draws, 2026-12-24: without a systematic error
#: 0.980 (the classifier alone 0.993); with the classifier 1.5 mm off along the axis 0.955 (alone 0.278).
#: Measured with the person's judgement error across the axis too (within 1.2 mm in x and y); the
#: test judges the end along the axis only, so its rates are at least these
MEASURED_SECOND_AIM = {0.0: (0.980, 0.993), 0.0015: (0.955, 0.278)}


@pytest.mark.parametrize("bias", sorted(MEASURED_SECOND_AIM))
def test_the_classifiers_aim_after_the_strategys_keeps_both_cases(bias):
    """Whether the class has a systematic error (here the classifier's magnitude ``bias`` too
    large, which only the corrections carry) is not known in advance: the loop aims at LWR's end
    and, if that misses, at the classifier's own. Over fresh draws it keeps the classifier's rate
    where there is no systematic error and LWR's where there is, each at its measured rate (binomial
    bound as above) — the classifier alone falls to ~0.3 with the error."""
    from server.services.strategies import CLASSIFIER_AIM_MIN
    rng = np.random.default_rng(500)
    both = alone_hits = 0
    for _ in range(N_DRAWS):
        demos = []
        for i in range(2):
            off = -rng.uniform(0.003, 0.008)
            c = ExceptionContext(("x", "x-", "x-5"), abs(off) + bias + rng.normal(0, SIGMA_MAG), context(off).ft_features)
            demos.append(Demonstration(i + 1, c, correction(off + rng.normal(0, SIGMA_JUDGE), rate_hz=50.0),
                                       stop_offset_base=np.zeros(3)))
        q = -rng.uniform(0.003, 0.008)
        qc = ExceptionContext(("x", "x-", "x-5"), abs(q) + bias + rng.normal(0, SIGMA_MAG), context(q).ft_features)
        lwr = propose(qc, demos).end_rel_target_base[0]
        alone = -qc.magnitude_m
        hit_alone = abs(alone - q) < SEARCH
        alone_hits += hit_alone
        both += abs(lwr - q) < SEARCH or (abs(lwr - alone) > CLASSIFIER_AIM_MIN and hit_alone)
    want, want_alone = MEASURED_SECOND_AIM[bias]
    assert both >= binom.ppf(1e-4, N_DRAWS, want), (both, want)
    assert abs(alone_hits / N_DRAWS - want_alone) < 0.1, alone_hits


SIGMA_ACROSS = 0.00047  # m, the classifier's across estimate (AcrossRegression, 10-fold on A, 2026-12-24)


def _draw_across(rng, n_demos: int, params: LWRParams | None = None) -> float:
    """The end's error across the axis (y for an x− class), m: each fault's goal across is its own
    (board ±1 mm, part ±0.3 mm about a batch's 1.5 mm, as the hard campaign draws it), the
    operator judges it with σ 0.5 mm, the classifier estimates it with SIGMA_ACROSS."""
    demos = []

    def fault():
        return -rng.uniform(0.003, 0.008), rng.uniform(-0.001, 0.001) + 0.0015 + rng.uniform(-0.0003, 0.0003)
    for i in range(n_demos):
        off, cross = fault()
        c = ExceptionContext(("x", "x-", "x-5"), abs(off) + rng.normal(0, SIGMA_MAG), context(off).ft_features,
                             across_m=cross + rng.normal(0, SIGMA_ACROSS))
        demos.append(Demonstration(i + 1, c, correction(off + rng.normal(0, SIGMA_JUDGE), cross + rng.normal(0, SIGMA_JUDGE),
                                                        rate_hz=50.0), stop_offset_base=np.zeros(3)))
    off, cross = fault()
    q = ExceptionContext(("x", "x-", "x-5"), abs(off) + rng.normal(0, SIGMA_MAG), context(off).ft_features,
                         across_m=cross + rng.normal(0, SIGMA_ACROSS))
    return propose(q, demos, params).end_rel_target_base[1] - cross


@pytest.mark.parametrize("n_demos", [2, 4])
def test_the_across_estimate_puts_the_end_across_nearer_than_the_demonstrations_mean(n_demos):
    """Across the axis the class's demonstrations share only the batch's offset: their mean misses
    each fault's own; the classifier's estimate plus their mean residual follows it. Measured on
    these draws (2026-12-24): RMS 0.73 against 0.81 mm from 2 demonstrations, 0.61 against 0.71
    from 4; the gain shrinks as the estimate's σ nears the faults' own spread (0.6 mm here: at
    σ 0.52 mm it was 0.78 against 0.81). Paired on the same draws."""
    rng = np.random.default_rng(900 + n_demos)
    prior = np.array([_draw_across(rng, n_demos) for _ in range(N_DRAWS)])
    rng = np.random.default_rng(900 + n_demos)
    mean = np.array([_draw_across(rng, n_demos, LWRParams(across_prior=False)) for _ in range(N_DRAWS)])
    rms_p, rms_m = np.sqrt((prior ** 2).mean()), np.sqrt((mean ** 2).mean())
    assert rms_p < 0.9 * rms_m, f"across RMS with the estimate {rms_p * 1e3:.2f} mm, the mean {rms_m * 1e3:.2f} mm"
