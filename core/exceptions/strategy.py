"""Exception strategies from corrections (D3.3 §4, A.4 §1 and §4.3): for a new exception, the
corrections of related contexts (the same level-2 class, e.g. every ``x-``) are combined by
locally weighted regression (LWR, the paper's [6, 43]) over their time-normalised trajectories,
queried with the continuous context — the magnitude estimate and the F/T features, not only the
leaf label — so corrections for −4 mm and −6 mm give a motion for −5 mm. The trajectories are
time-normalised piecewise, retrace and correction each onto its share of u, the share being the
related corrections' mean (core.exceptions.correction.time_normalise).

Query: the kernel distance d² = (Δm / m_scale)² + w_f² · mean_j (Δf_j / f_scale_j)² (m the
magnitude estimate, f the F/T features, f_scale per feature its spread over the related contexts
and the query; w_f = ``feature_weight``, so the features together weigh like w_f of one
magnitude unit). Each demonstration i gets the kernel weight w_i = exp(−d_i² / (2 h²)); the
outputs (the resampled trajectory, the displacement after leaving the path, the end relative to
the skill's target, the resume point, the duration) are fitted by a weighted ridge regression
that is affine in the magnitude (scikit-learn's Ridge with sample weights: local linear
regression) and read at the query. One demonstration reproduces itself; two interpolate along
the line between them. Except for the end along the class's axis (``LWRParams.magnitude_prior``):
a board offset of −8 mm needs the peg 8 mm along −x, so that component is regressed as
sign · magnitude + a residual, and the ridge's shrinkage pulls towards that prior rather than
towards a constant — one −4 mm demonstration then aims a −8 mm fault at ≈ −8 mm (the magnitude
estimate's error, ≈ 0.4–0.5 mm RMS, left to the resumed skill's spiral search), where without
the prior every x− fault went to −4 mm until several magnitudes had been demonstrated (the
first campaign with the spiral search: along-axis RMS error 2.42 mm, max 6.07 mm). The played-back
motion is bent to that end (:func:`anchored_trajectory`).

The residual itself is the kernel-weighted mean of the demonstrations' residuals, not a line in
the magnitude (``LWRParams.residual_slope`` False): what is left after sign · magnitude is the
operator's judgement error and the magnitude estimate's, noise with no trend in m, and a slope
fitted between two noisy residuals a few mm apart extrapolates it. Measured on synthetic
corrections (tests/test_exception_loop_odds.py, 1000 draws: offsets 3–8 mm, an expert's
judgement error σ 0.5 mm, the magnitude's σ 0.45 mm), the end's RMS error along the axis from
2 / 4 / 8 demonstrations: 0.64 / 0.56 / 0.50 mm as the mean, 0.98 / 0.76 / 0.56 mm with the
slope, 0.79 / 0.79 / 0.78 mm from the nearest single demonstration — averaging people's
corrections is what the knowledge base's several demonstrations buy.

Why the features enter only the kernel, not the affine part: measured on 80 simulated
exceptions of A (x and y, 1–10 mm, two repeats each, seed 7), no F/T feature predicts the offset
within a level-2 class better than 0.9 mm (leave-one-out, linear), the magnitude estimate to
0.37–0.49 mm RMS; with few demonstrations a slope on the features fits their noise (one more
column per feature for two or three points). What LWR over the magnitude cannot remove is the
estimate's own error where it is not a smooth function of the offset: on those 80, −4 mm came
out as 4.66 / 4.96 mm, −5 as 4.96 / 5.04, −6 as 6.16 / 6.16, so corrections for −4 and −6 mm
give ≈ −4.3 mm for a −5 mm fault (the resumed skill's search, core.skills.registry.ResumeSearch,
takes up such residuals).

Across the axis (``LWRParams.across_prior``): the class says nothing of the other axis, yet the
board sits up to 1 mm off across it and the part up to 2 mm off in the gripper, different at
every fault; the mean of the demonstrations' ends across carries only what they share (a batch's
systematic grasp offset). The classifier's across estimate (core/exceptions/context.py
AcrossRegression, 0.47 mm RMS 10-fold on A, 0.60 on D) sees each fault's own, so the end across is that
estimate plus the weighted mean of the demonstrations' residuals from their own estimates — the
estimate's bias on this cell, which the operator's corrections carry —, that mean shrunk by
n / (n + k), n the kernel's effective number of demonstrations, k = ``across_shrink`` = 4: the
estimate weighs like four demonstrations, each with a person's judgement error (σ 0.5 mm), so
a few corrections do not pull an unbiased estimate off by their noise, many still find its bias.
Measured on the 43 strategy uses of exception-campaign-batch-AD (A and D, code ccca4cd,
recomputed on the same queries): RMS error across 0.678 mm unshrunk (k = 0, within 1 mm 81 %),
0.576 mm with k = 4 (93 %); the estimate alone 0.591 (93 %), the demonstrations' mean without
the estimate 0.809 (74 %). With n the plain count instead, k = 1 / 2 / 4 / 8 gave 0.590 / 0.577 /
0.575 / 0.579 mm: the choice of k matters little once it is not 0.

Why h = 3 mm: on those 80 exceptions, the end predicted from 3 random demonstrations of the
class, leave-one-out (10 draws each): RMS error 1.04 / 0.53 / 0.68 / 0.56 mm for h = 2 / 3 / 4 /
6 mm, within 1 mm 82 / 94 / 92 / 93 %; from 5: 0.46 / 0.39 / 0.40 / 0.42 mm; from 8: 0.35 / 0.36 /
0.36 / 0.34 mm. A narrow kernel leans on the one nearest demonstration and its estimate's error.

Why the ridge penalty (α = 0.3 query units², i.e. (0.55 mm)²): repeated corrections of one context
lie a hair apart in m and differ by the operator's hand; an unpenalised slope between them
(Δy / δm) would extrapolate that difference many times over for a query 1 mm away. With α ≫ δm²
such slopes vanish, while for demonstrations millimetres apart (δm² ≫ α) the fit interpolates
almost exactly (a slope shrunk by α / (Σ w δm² + α), nothing at the centre). Including the query
in f_scale keeps a feature in which the demonstrations happen to agree from making every other
query look infinitely far.

The end in the fault's frame: the exception pose wanders ~1 mm while the skill searches, the
hole's clearance is 0.1 mm, so where the correction ended is also regressed relative to the
target the demonstration's attempt aimed at (``Demonstration.stop_offset_base`` + its end
relative to the exception pose) and :func:`anchored_trajectory` bends the played-back motion to
end there relative to *this* attempt's target. Only its component along the class's axis (x for
``x-``) is local-linear in the magnitude; across the axis (and in height) it is the kernel-weighted
mean: the magnitude carries no information across, and a residual demonstration (a resumed
attempt that aimed 0.5 mm off across, the resume aim of an earlier version) extrapolated along
m put the end 0.7–1.2 mm across for −7 to −10 mm x faults (the 50-fault campaign's first run).

A demonstration whose goal lies across or against its class's direction (``x-``: toward −x)
is left out (:func:`_agrees`): the classifier filed it under a wrong direction.

A novel context (the classifier's novelty flag: it was not trained on anything like it) draws
only on the corrections of novel contexts of its class, a known one only on known ones: a new
kind of exception is learnt from its own demonstrations — the first time the operator is asked,
as for any context without related corrections — and never mixed into the kinds the classifier
knows. Measured live (2026-12-24): a part held 1.5 mm off along the gripper's x is flagged
novel for y+ faults, labelled y+3, y+6, y+9 with magnitudes within 0.2 mm; the classifier's own
aim then misses by the grasp offset, across the axis, beyond the resumed search.

No strategy (``None``: the operator is asked) for an unclassified exception, for one without
related corrections, and when the nearest related context is farther than ``max_distance`` (in
scaled units) — extrapolating far from what was demonstrated would be a guess.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from core.exceptions.correction import CorrectionSamples, retrace_fraction, summarise, time_normalise

#: a strategy is played over its demonstrations' (regressed) duration, clipped to
#: [MIN_REPLAY_S, MAX_REPLAY_S] s: a correction of any length is usable. The operator's
#: hesitations make a correction long (a new operator's took 145 s, longer than the replay
#: accepts, core.control.replay.MAX_DURATION_S = 120 s), not its path: the path (≈ 10 mm up the
#: rail, ≈ 1–10 mm across) replayed over 60 s is still ≤ 1 mm/s, far inside guidance's speed
#: limit. The floor keeps a ridge extrapolation from asking for a zero-length replay.
MIN_REPLAY_S = 1.0
MAX_REPLAY_S = 60.0


@dataclass(frozen=True)
class ExceptionContext:
    """What the classifier says about an exception (the glue fills it from its output).

    ``label_path`` e.g. ``("x", "x-", "x-6")``; ``confidences`` one per level (0…1);
    ``magnitude_m`` the continuous magnitude estimate (m; the expected value over the magnitude
    classes); ``ft_features`` the F/T feature vector in the task frame; ``novel`` the flag;
    ``across_m`` the classifier's estimate of the goal across the class's axis relative to the
    attempt's target (base, signed, m; core/exceptions/context.py AcrossRegression), NaN if none."""

    label_path: tuple[str, ...]
    magnitude_m: float
    ft_features: np.ndarray = field(default_factory=lambda: np.zeros(0))
    confidences: tuple[float, ...] = ()
    novel: bool = False
    across_m: float = math.nan

    def __post_init__(self):
        if not self.label_path or not all(isinstance(x, str) and x for x in self.label_path):
            raise ValueError(f"label_path must be non-empty labels, got {self.label_path!r}")
        object.__setattr__(self, "label_path", tuple(self.label_path))
        if not math.isfinite(self.magnitude_m):
            raise ValueError(f"magnitude_m must be finite (m), got {self.magnitude_m!r}")
        f = np.asarray(self.ft_features, dtype=float).ravel()
        if not np.isfinite(f).all():
            raise ValueError("ft_features must be finite")
        object.__setattr__(self, "ft_features", f)
        object.__setattr__(self, "confidences", tuple(float(c) for c in self.confidences))
        object.__setattr__(self, "across_m", math.nan if self.across_m is None else float(self.across_m))

    @classmethod
    def from_label(cls, label: str, magnitude_m: float, **kw) -> "ExceptionContext":
        """From the printed label path, ``"x / x- / x-6"``."""
        return cls(tuple(p.strip() for p in label.split("/") if p.strip()), magnitude_m, **kw)

    @property
    def label(self) -> str:
        return " / ".join(self.label_path)

    @property
    def level2(self) -> str:
        """The class corrections are shared within (the level-1 class if the path is that short)."""
        return self.label_path[min(1, len(self.label_path) - 1)]


@dataclass(frozen=True)
class Demonstration:
    """A finished correction with its context (``correction_id`` from the knowledge base)."""

    correction_id: int
    context: ExceptionContext
    samples: CorrectionSamples
    #: the TCP at the demonstration's exception relative to the target its attempt aimed at
    #: (base, m); None if unknown (then the strategy's end is not known in the fault's frame)
    stop_offset_base: np.ndarray | None = None
    exception_id: int | None = None  # the exception it corrected (the cell's record), if known


@dataclass(frozen=True)
class LWRParams:
    n_points: int = 100  # normalised-time samples per trajectory
    magnitude_scale: float = 0.001  # m: 1 mm of magnitude = one unit of query distance
    feature_weight: float = 0.5  # w_f: the F/T block's weight in the kernel distance (module doc)
    bandwidth: float = 3.0  # h, query units (module doc: measured against 2, 4, 6)
    ridge_alpha: float = 0.3  # the slopes' ridge penalty, query units² (the intercept is free)
    max_distance: float = 6.0  # query units to the nearest related context
    min_feature_scale: float = 1e-9  # a feature that does not vary over the demonstrations is dropped
    #: the end along a class's axis (``x-``: −x) is regressed as the signed magnitude plus a
    #: residual (module doc): the ridge shrinks towards a fault that is as far as it is large
    magnitude_prior: bool = True
    #: with the prior, the residual along the axis (the demonstrations' end less their signed
    #: magnitude) is regressed on the magnitude too (True) or is their kernel-weighted mean
    #: (False, the default; module doc: a slope between two noisy residuals extrapolates noise)
    residual_slope: bool = False
    #: the end across a class's axis is the classifier's across estimate of this exception plus
    #: the kernel-weighted mean of the demonstrations' residuals from theirs (module doc), over
    #: those that have one, when the query has one; else the kernel-weighted mean end
    across_prior: bool = True
    #: the across estimate counts as this many demonstrations: the residual is shrunk by
    #: n / (n + k), n the kernel's effective number of demonstrations (module doc)
    across_shrink: float = 4.0

    def __post_init__(self):
        for name, lo in (("magnitude_scale", 0.0), ("bandwidth", 0.0), ("max_distance", 0.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > lo):
                raise ValueError(f"{name} must be a finite number > {lo}, got {v!r}")
        if not (2 <= self.n_points <= 10000):
            raise ValueError(f"n_points must be in [2, 10000], got {self.n_points}")
        if not (math.isfinite(self.ridge_alpha) and self.ridge_alpha >= 0):
            raise ValueError(f"ridge_alpha must be >= 0, got {self.ridge_alpha!r}")
        if not (math.isfinite(self.across_shrink) and self.across_shrink >= 0):
            raise ValueError(f"across_shrink must be >= 0, got {self.across_shrink!r}")
        if not (math.isfinite(self.feature_weight) and self.feature_weight >= 0):
            raise ValueError(f"feature_weight must be >= 0, got {self.feature_weight!r}")


@dataclass(frozen=True)
class Strategy:
    """A corrective motion for one exception (base frame, m).

    ``p_rel_base`` (n_points, 3): the TCP relative to the exception pose over normalised time
    ``u``, retrace then correction; ``duration`` s to play it over; ``resume_s`` the arc length on
    the skill's path where the retrace ends (NaN if a demonstration never retraced: the skill
    resumes from where it stopped); ``displacement_base`` what the correction moves the
    tool by after leaving the path, and ``lateral_displacement_base`` its part across
    ``approach_axis_base`` — the shift of the skill's resume target."""

    level2: str
    u: np.ndarray
    p_rel_base: np.ndarray
    duration: float
    resume_s: float
    displacement_base: np.ndarray
    lateral_displacement_base: np.ndarray
    correction_ids: tuple[int, ...]
    weights: tuple[float, ...]
    nearest_distance: float
    retrace_share: float = 0.0  # u at which the retrace ends and the correction proper begins
    #: where the correction ends relative to the skill's target (base, m), interpolated; None if
    #: a demonstration lacks its stop offset
    end_rel_target_base: np.ndarray | None = None


def _distances(contexts: Sequence[ExceptionContext], query: ExceptionContext,
               p: LWRParams) -> tuple[np.ndarray, np.ndarray, float]:
    """(squared kernel distances (n,), magnitudes (n,), the query's magnitude), query units."""
    m = np.array([c.magnitude_m for c in contexts]) / p.magnitude_scale
    mq = query.magnitude_m / p.magnitude_scale
    d2 = (m - mq) ** 2
    dims = {c.ft_features.size for c in contexts}
    if p.feature_weight > 0 and query.ft_features.size and dims == {query.ft_features.size}:
        F = np.vstack([c.ft_features for c in contexts])
        scale = np.vstack((F, query.ft_features)).std(axis=0)  # the query too: see the module doc
        use = scale > p.min_feature_scale
        if use.any():
            dz = (F[:, use] - query.ft_features[use]) / scale[use]
            d2 = d2 + p.feature_weight ** 2 * (dz ** 2).mean(axis=1)
    return d2, m, mq


def class_axis(level2: str) -> int | None:
    """The base axis a class named axis + sign is about (``x-`` → 0, ``y+`` → 1), else None."""
    if len(level2) == 2 and level2[0] in "xy" and level2[1] in "+-":
        return "xy".index(level2[0])
    return None


def class_sign(level2: str) -> float:
    """+1 for a class named axis + ``+``, −1 for one named axis + ``-`` (the direction the class
    says the goal lies in along :func:`class_axis`)."""
    return 1.0 if level2[1:2] == "+" else -1.0


def classifier_offset_base(level2: str, magnitude_m: float, across_m: float = math.nan) -> np.ndarray | None:
    """Where the classifier alone puts the goal relative to the attempt's target (base x, y, m):
    sign · magnitude along the class's axis, its across estimate across (0 without one); None for
    a class not named axis + sign."""
    k = class_axis(level2)
    if k is None:
        return None
    out = np.zeros(2)
    out[k] = class_sign(level2) * float(magnitude_m)
    if across_m is not None and math.isfinite(across_m):
        out[1 - k] = float(across_m)
    return out


def _agrees(d: Demonstration, level2: str) -> bool:
    """Does the demonstration move the way its class says (``x-``: toward −x, …)? One whose
    goal lies mostly across the class's axis, or against it, was filed under a wrong direction by
    the classifier (measured: a y+ stop of a strategy's probe labelled ``x / x- / x-2``); in the
    class it would pull every strategy across. Classes not named axis + sign are not checked."""
    k = class_axis(level2)
    if k is None:
        return True
    sign = class_sign(level2)
    if d.stop_offset_base is not None:  # the goal relative to the attempt's target
        v = np.asarray(d.stop_offset_base, float).reshape(3) + summarise(d.samples).p_end_rel_base
    else:
        v = summarise(d.samples).displacement_base
    return bool(sign * v[k] > abs(v[1 - k]))


def propose(query: ExceptionContext, demonstrations: Sequence[Demonstration],
            params: LWRParams | None = None,
            approach_axis_base: Sequence[float] = (0.0, 0.0, 1.0)) -> Strategy | None:
    """The strategy for ``query`` from the demonstrations of its level-2 class (novel ones for a
    novel query, known ones for a known one: module doc), or None."""
    p = params or LWRParams()
    if query.label_path == ("unclassified",):
        return None
    demos = [d for d in demonstrations if d.context.level2 == query.level2 and d.context.novel == query.novel
             and _agrees(d, query.level2)]
    if not demos:
        return None
    d2, m, mq = _distances([d.context for d in demos], query, p)
    nearest = float(math.sqrt(d2.min()))
    if nearest > p.max_distance:
        return None
    w = np.exp(-(d2 - d2.min()) / (2 * p.bandwidth ** 2))  # shifted: the nearest gets 1, no underflow
    rows, all_retraced = [], True
    anchored = all(d.stop_offset_base is not None for d in demos)
    # line the corrections up where they left the path: at their mean retrace share of time
    switch = float(np.mean([retrace_fraction(d.samples) for d in demos]))
    for d in demos:
        _, traj = time_normalise(d.samples, p.n_points, switch_at=min(switch, 0.99))
        sm = summarise(d.samples)
        all_retraced &= math.isfinite(sm.resume_s)
        resume = sm.resume_s if math.isfinite(sm.resume_s) else 0.0
        end = (np.asarray(d.stop_offset_base, float).reshape(3) + sm.p_end_rel_base) if anchored else np.zeros(3)
        rows.append(np.concatenate((traj.ravel(), sm.displacement_base, [resume, sm.duration], end)))
    Y = np.array(rows)
    along = class_axis(query.level2)
    j = 3 * p.n_points + 5  # the end relative to the target in Y's columns
    prior = p.magnitude_prior and along is not None and anchored
    if prior:  # the residual of the end along the axis from sign · magnitude (m)
        Y[:, j + along] -= class_sign(query.level2) * m * p.magnitude_scale
    est = np.array([d.context.across_m for d in demos])
    has = np.isfinite(est)
    across_prior = p.across_prior and along is not None and anchored and math.isfinite(query.across_m) and has.any()
    if across_prior:
        # the residual of the end across the axis from each one's estimate (m), over the
        # demonstrations that have one (a model without the estimate filed the others)
        wh = w[has]
        across_residual = float((wh * (Y[has, j + 1 - along] - est[has])).sum() / wh.sum())
        n_eff = float(wh.sum() ** 2 / (wh ** 2).sum())
        across_residual *= n_eff / (n_eff + p.across_shrink)
    if len(demos) == 1:
        y = Y[0].copy()
    else:
        from sklearn.linear_model import Ridge  # here: 3 s of import that the CLI and recorder never need

        y = Ridge(alpha=p.ridge_alpha).fit(m[:, None], Y, sample_weight=w).predict([[mq]])[0]
        if along is not None and anchored:
            # the magnitude says how far along the class's axis, nothing about across it: the end's
            # other components are the kernel-weighted mean, not extrapolated along m (module doc)
            mean_end = (w[:, None] * Y[:, j:j + 3]).sum(axis=0) / w.sum()
            for c in range(3):
                if c != along:
                    y[j + c] = mean_end[c]
    if prior:
        if not p.residual_slope:
            y[j + along] = (w * Y[:, j + along]).sum() / w.sum()
        y[j + along] += class_sign(query.level2) * mq * p.magnitude_scale
    if across_prior:
        y[j + 1 - along] = query.across_m + across_residual
    k = 3 * p.n_points
    disp = y[k:k + 3]
    axis = np.asarray(approach_axis_base, float)
    axis = axis / np.linalg.norm(axis)
    return Strategy(level2=query.level2, u=np.linspace(0.0, 1.0, p.n_points),
                    p_rel_base=y[:k].reshape(p.n_points, 3),
                    duration=float(min(max(y[k + 4], MIN_REPLAY_S), MAX_REPLAY_S)),
                    resume_s=float(y[k + 3]) if all_retraced else float("nan"),
                    displacement_base=disp, lateral_displacement_base=disp - (disp @ axis) * axis,
                    correction_ids=tuple(d.correction_id for d in demos),
                    weights=tuple(float(x) for x in w / w.sum()), nearest_distance=nearest,
                    retrace_share=min(switch, 0.99), end_rel_target_base=y[k + 5:k + 8].copy() if anchored else None)


def anchored_trajectory(st: Strategy, p_exception_base: np.ndarray, p_target_base: np.ndarray,
                        aim_base: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
    """The strategy's trajectory (relative to this exception pose, (K, 3) m), bent so that it
    ends at ``st.end_rel_target_base`` + ``aim_base`` from this attempt's target, across the
    approach axis (base x, y; the height stays the demonstrations'): the exception pose wanders
    ~1 mm while the skill searches, the hole's clearance is 0.1 mm. ``aim_base`` (dx, dy) m: where
    the resumed skill should start its search relative to the estimated goal
    (core.skills.registry.ResumeSearch.aim). The lateral difference is blended in along the
    trajectory by a minimum-jerk ramp, so it starts where the tool is. Without the end in the
    target's frame, only the aim is added to the motion as learnt."""
    rel = np.asarray(st.p_rel_base, float)
    delta = np.zeros(3)
    delta[:2] = np.asarray(aim_base, float).reshape(2)
    if st.end_rel_target_base is not None:
        delta[:2] += (np.asarray(p_target_base, float)[:2] + st.end_rel_target_base[:2]) \
            - (np.asarray(p_exception_base, float)[:2] + rel[-1, :2])
    u = np.asarray(st.u, float)
    ramp = 10 * u**3 - 15 * u**4 + 6 * u**5
    return rel + ramp[:, None] * delta


def direct_strategy(level2: str, end_rel_target_base: Sequence[float], lift: float = 0.012,
                    duration: float = 2.0, n_points: int = 100) -> Strategy:
    """A strategy that draws on no demonstration — the baselines of the exception campaign
    (issue 20): lift ``lift`` m off the stop (in the first 40 % of the time, minimum jerk), and
    end at ``end_rel_target_base`` (base, m) from this attempt's target: the classifier's signed
    magnitude along its axis ("context only"), or (0, 0, 0) — the same target again ("retry",
    "search only"). :func:`anchored_trajectory` carries the motion across to that end."""
    u = np.linspace(0.0, 1.0, n_points)
    a = np.clip(u / 0.4, 0.0, 1.0)
    rel = np.zeros((n_points, 3))
    rel[:, 2] = lift * (10 * a**3 - 15 * a**4 + 6 * a**5)
    end = np.asarray(end_rel_target_base, float).reshape(3)
    lateral = np.array([end[0], end[1], 0.0])
    return Strategy(level2=level2, u=u, p_rel_base=rel, duration=float(duration), resume_s=float("nan"),
                    displacement_base=lateral, lateral_displacement_base=lateral, correction_ids=(), weights=(),
                    nearest_distance=0.0, retrace_share=0.0, end_rel_target_base=end.copy())
