"""Hierarchical multi-label classification of exceptions with an ensemble of predictive
clustering trees (A.4 §3.7), on scikit-learn's trees.

A PCT splits on the variance of the label vectors under the weighted Euclidean distance
d² = Σ_i w(c_i) (l_1,i − l_2,i)², w(c) = w₀^depth(c) (eq. 13–14). scikit-learn's multi-output
``squared_error`` criterion is the mean over outputs of the per-output variance; on label
vectors scaled by √w(c_i) that is Var(E) / L, the same criterion up to a constant factor, so the
same splits (tests/test_exceptions_context.py checks it split by split). The ensemble: 50
trees, each on a bootstrap replica with ⌊√F⌋+1 features tried per split (F features; A.4 calls
the feature count L), the predictions (leaf means of the label vectors, unscaled) averaged.
Leaf means keep the hierarchy (every example of a class is one of its parent's), and the
prediction is clipped so that a child is never more probable than its parent.

Level 3 (:class:`MagnitudeRegression`, issue 19): the trees' leaves hold the three repeats of a
magnitude class at best, and a split between neighbouring magnitudes falls wherever one
repeat's segmentation noise put it, so the ensemble's level-3 distribution is wide (measured:
0.58 at level 3, 0.94 within ±1 mm, both modalities, sensed masks). The magnitudes are ordered,
and the features that resolve them are few (reports/exception-context.md "repeat noise"): within
each level-2 class, every feature gets a quadratic map to the magnitude in mm fitted on that
class's training examples, with its leave-one-out residual σ; the :data:`MAG_TOP_K` maps of least
σ each estimate the magnitude of an exception and the estimates are averaged with weights 1/σ²
(the least-variance combination of independent estimates). Level 3 is the class of the rounded
estimate, its confidence the probability of that class under N(estimate, σ²) with σ the
combination's own leave-one-out error on the class's training examples (the maps' errors are
correlated: 1/√Σw would be optimistic; still optimistic by the choice of the maps), the
continuous magnitude the estimate itself. Everything is fitted on the training examples only (in
cross-validation: inside the fold). Where no map applies (no feature of the class in view), the
ensemble's median class decides, as before.

Levels 1–2 (issue 19): of the 74 features (F/T, pose, eq. 3–10 per part, edges) most say nothing
of the class, and a split tries ⌊√F⌋+1 = 9 of them, so a rare but clear case (a y −1 mm peg that
went in, told from the error-free ones by the TCP's 1 mm lateral offset alone) is isolated by
chance features in some trees and not at all in others (measured: such entries named no_error
at 0.72). So the ensemble is fitted twice on the training examples: once on all the modality's
features, then on the :data:`TREE_FEATURES` of highest mean impurity decrease in the first (⌊√12⌋+1
= 4 tried per split); the selection is part of the fit (inside the fold in cross-validation).
A.4 grows its PCTs on all features; this is the deviation.

Output (:class:`Context`): the label path, the confidence per level (probability of the chosen
class), a continuous magnitude (signed, m) and a novelty flag: a feature outside the training
support (the training range widened by a quarter of it plus a per-kind floor) of the predicted
level-1 class's training examples, a feature missing that training always had
(e.g. the peg not in view), or a level-1/2 confidence below threshold.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from sklearn.ensemble import ExtraTreesRegressor
from sklearn.tree import DecisionTreeRegressor

from core.exceptions import labels as L
from core.exceptions.features import FEATURE_VERSION, IMAGE_PARTS, missing_parts
from core.exceptions.tasks import CONTEXT_TASKS, PEG, ContextTask, context_task

MODEL_VERSION = 2  # 2: level 3 by MagnitudeRegression
W0 = 0.75
N_TREES = 50
CONF_MIN = (0.6, 0.5)  # level 1, level 2: below → novel
SUPPORT_WIDEN = 0.25
PRESENT_MIN = 0.9  # a part in view in this fraction of the training frames is expected in view
#: features the ensemble's trees are grown on: the most important ones (mean impurity decrease) of a
#: first ensemble on all the modality's features, fitted on the same training examples (module docstring)
TREE_FEATURES = 12
MAG_TOP_K = 5  # maps (features) per level-2 class that estimate the magnitude
MAG_DEGREE = 2  # polynomial degree of a feature's map to the magnitude
MAG_MIN_ROWS = 8  # training examples of a class with the feature in view that a map needs
MAG_SIGMA_MIN = 0.05  # mm: floor of a map's leave-one-out σ (no map is trusted to better than this)



class ModelFileError(ValueError):
    """A model file is missing or does not fit this code; the message says what to run."""


def class_weights(w0: float = W0, h: L.Hierarchy = L.PEG) -> np.ndarray:
    """(L,) w(c) = w0^depth(c) over ``h.CLASSES``."""
    return w0 ** h.DEPTH.astype(float)


def _floor(name: str) -> float:
    """Absolute widening of the support per feature kind (SI: m, rad; pixels)."""
    if name.startswith(("ft_", "ftw_")):
        return 1e-3
    if name.startswith("pose_d"):
        return 5e-4
    if name.startswith("pose_r") or name.endswith("phi"):
        return 0.02
    if name.endswith("area"):
        return 20.0
    return 2.0  # pixel positions and sizes


@dataclass
class Context:
    path: str
    levels: tuple[str, str, str]
    confidence: tuple[float, float, float]  # NaN where the level does not apply
    magnitude_m: float | None  # signed board offset along the axis of level 1, m
    novel: bool
    why_novel: list[str] = field(default_factory=list)
    probabilities: dict[str, float] = field(default_factory=dict)
    #: what the classification could not use, in words (a part out of view, another camera)
    notes: list[str] = field(default_factory=list)
    #: where the TCP must go across the axis of level 1, relative to the attempt's target (base,
    #: signed, m; :class:`AcrossRegression`): the board's offset across less the part's offset in
    #: the gripper. None: no estimate (a model without one, no axis, F/T only)
    across_m: float | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["confidence"] = [None if math.isnan(c) else c for c in self.confidence]
        return d


#: trees per forest of the across estimate (AcrossRegression): 100 and 300 measured alike (10-fold
#: RMSE 0.474 / 0.466 mm on A, 0.604 / 0.599 mm on D); the model file grows with them
ACROSS_TREES = 100


class AcrossRegression:
    """The goal across the fault's axis from the features (issue 20): the hierarchy names the
    axis and the magnitude along it, nothing of the other axis — yet the frame shows the peg and
    the hole in both, and the cell-protocol data set (core/exceptions/dataset.py, version 4) moves
    the board ≤ 1 mm across and the part ≤ 2 mm in the gripper. Per fault axis, extremely
    randomised trees (scikit-learn's) regress the goal's other component relative to the target
    (base, m: board offset less the part's offset, the TCP's rotation applied) on that axis's
    offset entries. Measured 10-fold on the shipped sets (2026-12-24): RMSE 0.47 mm on A, 0.60 mm
    on D, against 1.23 mm for predicting 0; one forest for both components was far worse (A 0.84,
    D 1.10 mm: the along component, 1–10 mm, took the splits). `reconcell exceptions
    train` records the 10-fold RMSE in the model's meta as ``across_cv10``. Missing features (a
    part out of view) are filled with the training median."""

    def __init__(self, n_trees: int = ACROSS_TREES, seed: int = 0):
        self.n_trees, self.seed = n_trees, seed
        self.fill: np.ndarray | None = None
        self.forests: dict[int, ExtraTreesRegressor] = {}

    def fit(self, X: np.ndarray, goal_xy: np.ndarray, axes: np.ndarray) -> "AcrossRegression":
        """X (n, F), goal_xy (n, 2) m, axes (n,) the fault's axis (0 = x, 1 = y)."""
        X, goal_xy, axes = np.asarray(X, float), np.asarray(goal_xy, float), np.asarray(axes, int)
        with warnings.catch_warnings():  # a feature missing in every example
            warnings.simplefilter("ignore", RuntimeWarning)
            fill = np.nanmedian(X, axis=0)
        self.fill = np.where(np.isfinite(fill), fill, 0.0)
        Xf = self._filled(X)
        self.forests = {}
        for k in (0, 1):
            rows = axes == k
            if rows.sum() >= 4:
                f = ExtraTreesRegressor(self.n_trees, min_samples_leaf=2, random_state=self.seed)
                self.forests[k] = f.fit(Xf[rows], goal_xy[rows, 1 - k])
        return self

    def _filled(self, X: np.ndarray) -> np.ndarray:
        X = np.array(X, float, copy=True)
        bad = ~np.isfinite(X)
        X[bad] = np.broadcast_to(self.fill, X.shape)[bad]
        return X

    def predict(self, x: np.ndarray, axis: int) -> float | None:
        """The goal across ``axis`` (0: the y component for an x fault), m, of one feature vector
        (the fitted columns); None without a forest for that axis."""
        f = self.forests.get(int(axis))
        if f is None:
            return None
        # the forest's mean over its trees, each tree asked directly: ExtraTreesRegressor.predict
        # dispatches through joblib, measured 28–32 ms for one row against 5.8 ms this way, the
        # same value (100 trees, 2 cores under load, 2026-12-24) — on the exception's clock
        X = self._filled(np.asarray(x, float)[None]).astype(np.float32)
        return float(np.mean([t.predict(X, check_input=False)[0] for t in f.estimators_]))


class MagnitudeRegression:
    """Level 3 from per-feature maps within each level-2 class (module docstring): ``maps[c]`` a
    list of (feature column, mean, sd, polynomial coefficients on the standardised feature, LOO
    σ in mm, standardised training range); features are columns of the matrix given to
    :meth:`fit` and :meth:`predict`."""

    def __init__(self, top_k: int = MAG_TOP_K, degree: int = MAG_DEGREE, h: L.Hierarchy = L.PEG):
        self.top_k, self.degree, self.h = top_k, degree, h
        self.maps: dict[str, list[tuple]] = {}
        #: per level-2 class: the leave-one-out RMS error of the combined estimate on its training examples, mm
        self.sigma: dict[str, float] = {}

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "MagnitudeRegression":
        """X (n, F) features (NaN: missing), Y (n, L) label vectors."""
        X, Y = np.asarray(X, float), np.asarray(Y)
        self.maps, self.sigma = {}, {}
        h = self.h
        for c2 in h.LEVEL2:
            kids = [c for c in h.LEVEL3 if h.PARENT[c] == c2]
            rows = np.flatnonzero(Y[:, [h.INDEX[c] for c in kids]].sum(axis=1) > 0)
            if len(rows) < MAG_MIN_ROWS:
                continue
            mm = np.array([abs(L.signed_mm(kids[int(np.argmax(Y[i, [h.INDEX[c] for c in kids]]))])[1])
                           for i in rows], float)
            fits = [m for m in (self._fit_one(j, X[rows, j], mm) for j in range(X.shape[1])) if m is not None]
            fits = sorted(fits, key=lambda m: m[0][4])[:self.top_k]
            self.maps[c2] = [m for m, _ in fits]
            # the combination's own leave-one-out error: each map's leave-one-out estimate of every
            # example, averaged as predict() does (the maps' errors are correlated, so this is
            # larger than 1/√Σw); the level-3 confidence is computed with it
            num, den = np.zeros(len(rows)), np.zeros(len(rows))
            for m, loo_est in fits:
                ok = np.isfinite(loo_est)
                num[ok] += np.clip(loo_est[ok], 0.5, L.MAGNITUDES_MM[-1] + 0.5) / m[4] ** 2
                den[ok] += 1.0 / m[4] ** 2
            ok = den > 0
            self.sigma[c2] = max(float(np.sqrt(np.mean((num[ok] / den[ok] - mm[ok]) ** 2))), MAG_SIGMA_MIN) \
                if ok.any() else math.nan
        return self

    def _fit_one(self, j: int, f: np.ndarray, mm: np.ndarray) -> tuple[tuple, np.ndarray] | None:
        """One feature's map (the tuple of :attr:`maps`) and its leave-one-out estimate of every
        example (NaN where the feature is missing), mm."""
        ok = np.isfinite(f)
        if ok.sum() < MAG_MIN_ROWS:
            return None
        mu, sd = float(f[ok].mean()), float(f[ok].std())
        if not sd > 0:
            return None
        z = (f[ok] - mu) / sd
        A = np.vander(z, self.degree + 1, increasing=True)
        pinv = np.linalg.pinv(A)
        coef = pinv @ mm[ok]
        lev = np.einsum("ij,ji->i", A, pinv)  # the hat matrix's diagonal
        loo = (mm[ok] - A @ coef) / np.maximum(1.0 - lev, 1e-3)  # leave-one-out residuals, mm
        sigma = max(float(np.sqrt(np.mean(loo ** 2))), MAG_SIGMA_MIN)
        loo_est = np.full(len(f), math.nan)
        loo_est[ok] = mm[ok] - loo
        return (j, mu, sd, coef, sigma, float(z.min()), float(z.max())), loo_est

    def predict(self, x: np.ndarray, c2: str) -> tuple[float, float] | None:
        """(|magnitude| mm, its σ mm: the class's :attr:`sigma`) of one feature vector under
        level-2 class ``c2``; None when no map of the class has its feature."""
        est, w = [], []
        for j, mu, sd, coef, sigma, zlo, zhi in self.maps.get(c2, []):
            if not np.isfinite(x[j]):
                continue
            z = min(max((x[j] - mu) / sd, zlo), zhi)  # no extrapolation beyond the training range
            e = float(np.polyval(coef[::-1], z))
            est.append(min(max(e, 0.5), L.MAGNITUDES_MM[-1] + 0.5))
            w.append(1.0 / sigma ** 2)
        if not est:
            return None
        w = np.array(w)
        sig = self.sigma.get(c2, math.nan)
        return float(np.dot(w, est) / w.sum()), float(sig if np.isfinite(sig) else 1.0 / math.sqrt(w.sum()))


class PCTEnsemble:
    def __init__(self, n_trees: int = N_TREES, w0: float = W0, seed: int = 0, feature_mask=None,
                 task: ContextTask = PEG):
        self.n_trees, self.w0, self.seed = n_trees, w0, seed
        #: the task's hierarchy and feature set (core/exceptions/tasks.py)
        self.task, self.h, self.fs = task, task.hierarchy, task.features
        #: indices of the task's feature names used (F/T only, vision only, both)
        self.feature_idx = np.arange(len(self.fs.names)) if feature_mask is None else np.flatnonzero(feature_mask)
        self.trees: list[DecisionTreeRegressor] = []
        self.means: dict[str, np.ndarray] | None = None
        self.lo = self.hi = None
        self.always_present: np.ndarray | None = None
        #: (F,) fraction of the training examples that had each feature (a part in view)
        self.presence: np.ndarray | None = None
        self.class_support: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.meta: dict = {}
        #: the F/T-only ensemble the model falls back to when image features are missing (a part
        #: out of view, no frame, another camera's frame); None: NaN features go down the trees
        self.fallback: PCTEnsemble | None = None
        #: level 3 (:class:`MagnitudeRegression`, on the ``feature_idx`` columns); None: the median
        self.magnitude: MagnitudeRegression | None = None
        #: positions within ``feature_idx`` of the features the trees use (None: all)
        self.tree_cols: np.ndarray | None = None
        #: the goal across the fault's axis (:class:`AcrossRegression`, ``feature_idx`` columns); None: none
        self.across: AcrossRegression | None = None

    @property
    def max_features(self) -> int:
        n = len(self.feature_idx) if self.tree_cols is None else len(self.tree_cols)
        return int(math.isqrt(n)) + 1

    def fit_across(self, X: np.ndarray, goal_xy: np.ndarray, axes: np.ndarray) -> "PCTEnsemble":
        """Fit :attr:`across` on offset entries: X (n, task features), goal_xy (n, 2) m, base,
        axes (n,) their fault's axis."""
        self.across = AcrossRegression(seed=self.seed).fit(np.asarray(X, float)[:, self.feature_idx], goal_xy, axes)
        return self

    def _grow(self, X: np.ndarray, Ys: np.ndarray) -> list[DecisionTreeRegressor]:
        rng = np.random.default_rng(self.seed)
        n, trees = len(X), []
        for b in range(self.n_trees):
            idx = rng.integers(0, n, n)  # bootstrap replica
            t = DecisionTreeRegressor(criterion="squared_error", max_features=min(self.max_features, X.shape[1]),
                                      random_state=int(rng.integers(2**31)))
            trees.append(t.fit(X[idx], Ys[idx]))
        return trees

    def fit(self, X: np.ndarray, Y: np.ndarray, means: dict[str, np.ndarray] | None = None) -> "PCTEnsemble":
        """X (n, len(task features)) with NaN for missing; Y (n, L) binary label vectors."""
        X = np.asarray(X, float)[:, self.feature_idx]
        Ys = np.asarray(Y, float) * np.sqrt(class_weights(self.w0, self.h))
        self.tree_cols = None
        first = self._grow(X, Ys)  # on all features: which ones matter (module docstring)
        if X.shape[1] > TREE_FEATURES:
            imp = np.mean([t.feature_importances_ for t in first], axis=0)
            self.tree_cols = np.sort(np.argsort(-imp, kind="stable")[:TREE_FEATURES])
            self.trees = self._grow(X[:, self.tree_cols], Ys)
        else:
            self.trees = first
        self.means = means
        self.magnitude = MagnitudeRegression(h=self.h).fit(X, Y)
        with warnings.catch_warnings():  # a feature missing in every example: no support to test
            warnings.simplefilter("ignore", RuntimeWarning)
            lo, hi = np.nanmin(X, axis=0), np.nanmax(X, axis=0)
        self.always_present = ~np.isnan(X).any(axis=0)
        self.presence = (~np.isnan(X)).mean(axis=0)
        self.lo, self.hi = self._widen(lo, hi)
        # the support of each level-1 class: an exception named "x" must also look like the
        # training examples of x (an inserted peg and one resting on the board differ a lot)
        self.class_support = {}
        Y = np.asarray(Y)
        for c in self.h.LEVEL1:
            rows = Y[:, self.h.INDEX[c]] > 0
            if rows.sum() >= 3:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    self.class_support[c] = self._widen(np.nanmin(X[rows], axis=0), np.nanmax(X[rows], axis=0))
        return self

    def _widen(self, lo, hi):
        names = [self.fs.names[i] for i in self.feature_idx]
        pad = SUPPORT_WIDEN * np.nan_to_num(hi - lo) + np.array([_floor(nm) for nm in names])
        return lo - pad, hi + pad

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """(n, L) class probabilities, the hierarchy respected."""
        # trees split on float32 thresholds; validated once here, not once per tree
        X = np.atleast_2d(np.asarray(X, float))[:, self.feature_idx]
        if self.tree_cols is not None:
            X = X[:, self.tree_cols]
        X = np.ascontiguousarray(X, dtype=np.float32)
        P = np.mean([t.predict(X, check_input=False) for t in self.trees], axis=0).reshape(len(X), -1)
        P = P / np.sqrt(class_weights(self.w0, self.h))
        for c, parent in self.h.PARENT.items():  # classes are ordered parents first
            if parent is not None:
                i, j = self.h.INDEX[c], self.h.INDEX[parent]
                P[:, i] = np.minimum(P[:, i], P[:, j])
        return np.clip(P, 0.0, 1.0)

    def decide(self, p: np.ndarray, x: np.ndarray | None = None) -> Context:
        """The label path and the rest of :class:`Context` from one probability vector."""
        h = self.h
        idx1 = [h.INDEX[c] for c in h.LEVEL1]
        l1 = h.LEVEL1[int(np.argmax(p[idx1]))]
        c1 = float(p[h.INDEX[l1]])
        l2 = l3 = ""
        c2 = c3 = math.nan
        mag = None
        if l1 in ("x", "y"):  # no_error and bad_part are leaves
            kids = [c for c in h.LEVEL2 if h.PARENT[c] == l1]
            l2 = kids[int(np.argmax([p[h.INDEX[c]] for c in kids]))]
            c2 = float(p[h.INDEX[l2]])
            kids3 = [c for c in h.LEVEL3 if h.PARENT[c] == l2]  # ordered by magnitude, 1 … 10 mm
            p3 = np.array([p[h.INDEX[c]] for c in kids3])
            # the magnitudes are ordered: the class of least expected |error| in mm is the median of
            # the level-3 distribution (argmax, the 0-1 loss's choice, measured 0.07-0.1 lower at
            # level 3 on the peg A data set: reports/exception-context.md)
            cum = np.cumsum(p3)
            l3 = kids3[int(np.searchsorted(cum, 0.5 * cum[-1]))] if cum[-1] > 0 else kids3[int(np.argmax(p3))]
            c3 = float(p[h.INDEX[l3]])
            if p3.sum() > 0:
                mm = np.array([L.signed_mm(c)[1] for c in kids3])  # signed, mm
                mag = float((p3 * mm).sum() / p3.sum()) * 1e-3
            reg = None
            if self.magnitude is not None and x is not None:
                reg = self.magnitude.predict(np.asarray(x, float)[self.feature_idx], l2)
            if reg is not None:  # the class's feature maps (MagnitudeRegression) decide level 3
                est, sig = reg
                k = int(np.clip(round(est), 1, len(kids3)))
                l3 = kids3[k - 1]
                c3 = float(_normal_cdf((k + 0.5 - est) / sig) - _normal_cdf((k - 0.5 - est) / sig))
                mag = (1.0 if l2[1] == "+" else -1.0) * est * 1e-3
        across = None
        if l1 in ("x", "y") and self.across is not None and x is not None:
            across = self.across.predict(np.asarray(x, float)[self.feature_idx], "xy".index(l1))
        why = []
        if c1 < CONF_MIN[0]:
            why.append(f"level-1 confidence {c1:.2f} < {CONF_MIN[0]}")
        if l2 and c2 < CONF_MIN[1]:
            why.append(f"level-2 confidence {c2:.2f} < {CONF_MIN[1]}")
        if x is not None and self.lo is not None:
            xs = np.asarray(x, float)[self.feature_idx]
            lo, hi = self.class_support.get(l1, (self.lo, self.hi))
            out = np.flatnonzero(~np.isnan(xs) & ((xs < lo) | (xs > hi)))
            for i in out:
                why.append(f"{self.fs.names[self.feature_idx[i]]} = {xs[i]:.4g} outside the training "
                           f"support of {l1} [{lo[i]:.4g}, {hi[i]:.4g}]")
            if self.always_present is not None:
                gone = np.flatnonzero(np.isnan(xs) & self.always_present)
                if len(gone):
                    why.append(f"{len(gone)} feature(s) missing that training always had, e.g. "
                               f"{self.fs.names[self.feature_idx[gone[0]]]}")
        path = " / ".join(v for v in (l1, l2, l3) if v)
        return Context(path, (l1, l2, l3), (c1, c2, c3), mag, bool(why), why,
                       {c: float(p[i]) for i, c in enumerate(h.CLASSES) if p[i] > 0.01}, across_m=across)

    def classify(self, record) -> Context:
        """Features of one :class:`core.exceptions.record.ExceptionRecord` → its context. A frame
        from another camera than the model's, or parts of interest not in view, leave their image
        features missing (the F/T features classify) and :attr:`Context.notes` says so."""
        return self.classify_features(record, self.fs.features(record, self.means))

    def parts_always_seen(self) -> set[str]:
        """The parts of interest that training frames had in view (in ≥ PRESENT_MIN of them: the
        segmentation misses a part now and then): their missing is news."""
        seen = self.presence if self.presence is not None else self.always_present
        if seen is None:
            return set(self.fs.image_parts)
        names = [self.fs.names[i] for i in self.feature_idx]
        return {p for p in self.fs.image_parts if f"{p}_cx" in names and seen[names.index(f"{p}_cx")] >= PRESENT_MIN}

    def classify_features(self, record, x: np.ndarray) -> Context:
        """:meth:`classify` with the record's features ``x`` already computed (changed in place
        where they cannot be used)."""
        notes = observation_notes(record, self.meta.get("camera"), self.parts_always_seen(), self.fs.image_parts)
        fr = record.frame
        if fr is not None and fr.camera != self.meta.get("camera", fr.camera):
            x[[self.fs.names.index(n) for n in self.fs.image_names]] = math.nan
        model = self
        if notes and self.fallback is not None:
            # a part of interest the training frames always had is missing: trees route a missing
            # value to their larger child, which says nothing of this exception; the F/T model decides
            model = self.fallback
        c = model.decide(model.predict_proba(x[None])[0], x)
        c.notes = notes
        if model is not self and self.across is not None and c.levels[0] in ("x", "y"):
            # the F/T model has no across estimate: this one's, its missing features filled
            # with the training median (AcrossRegression) — degraded, not absent
            c.across_m = self.across.predict(np.asarray(x, float)[self.feature_idx], "xy".index(c.levels[0]))
        return c

    # ---- files --------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        import joblib
        import sklearn

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {**self.meta, "version": MODEL_VERSION, "feature_version": FEATURE_VERSION,
                "sklearn": sklearn.__version__, "w0": self.w0,
                "n_trees": self.n_trees, "features": [self.fs.names[i] for i in self.feature_idx],
                "classes": list(self.h.CLASSES), "context_task": self.task.name, "saved": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        tmp = path.with_suffix(path.suffix + ".tmp")
        blob = self._blob(meta)
        if self.fallback is not None:
            blob["fallback"] = self.fallback._blob({**self.fallback.meta, "n_trees": self.fallback.n_trees,
                                                    "w0": self.fallback.w0, "context_task": self.fallback.task.name})
        joblib.dump(blob, tmp, compress=3)
        tmp.replace(path)
        return path

    def _blob(self, meta: dict) -> dict:
        means = None if self.means is None else {k: v.astype(np.float32) for k, v in self.means.items()}
        return {"meta": meta, "trees": self.trees, "means": means, "lo": self.lo, "hi": self.hi,
                "magnitude": self.magnitude, "tree_cols": self.tree_cols, "across": self.across,
                "always_present": self.always_present, "presence": self.presence,
                "class_support": self.class_support, "feature_idx": self.feature_idx, "seed": self.seed}

    @classmethod
    def load(cls, path: str | Path, camera: str | None = None, task: str | None = None) -> "PCTEnsemble":
        """Load a saved model. ``camera`` (a core.exceptions.frame.RecordCamera name) and ``task``
        (e.g. ``insertion_A``): what the caller will classify; a model trained for another, or on
        features of another version, is refused with one :class:`ModelFileError` naming the file
        and what to run."""
        path = Path(path)
        fix = fix_command(task, path)
        if not path.exists():
            raise ModelFileError(f"exception-context model {path} not found; {fix}")
        import joblib
        try:
            blob = joblib.load(path)
            meta = blob["meta"]
        except Exception as e:  # a truncated, foreign or unpicklable file
            raise ModelFileError(f"exception-context model {path} is unreadable ({type(e).__name__}: {e}); "
                                 f"{fix}") from None
        if task is not None and meta.get("task") not in (None, task) and \
                context_task(meta.get("task")) is not context_task(task):
            # a model of another task (the ring's for a peg's, or the reverse): its classes and
            # features differ too; say which task it is for, not just "incompatible"
            raise ModelFileError(f"exception-context model {path} was trained for task {meta.get('task')!r}, "
                                 f"not {task!r}; {fix}")
        ct = CONTEXT_TASKS.get(meta.get("context_task", "peg"))
        if meta.get("version") != MODEL_VERSION or ct is None or meta.get("classes") != list(ct.hierarchy.CLASSES) or \
                not set(meta.get("features", [])) <= set(ct.features.names):
            raise ModelFileError(f"exception-context model {path} is incompatible with this code (model "
                                 f"version {meta.get('version')!r}, this code reads {MODEL_VERSION}; or its "
                                 f"classes/features differ); {fix}")
        if meta.get("feature_version") != FEATURE_VERSION:
            raise ModelFileError(f"exception-context model {path} was trained on features of version "
                                 f"{meta.get('feature_version')!r} (camera {meta.get('camera', 'flange_160x120')!r}); "
                                 f"this code computes version {FEATURE_VERSION}; {fix}")
        if camera is not None and meta.get("camera") != camera:
            raise ModelFileError(f"exception-context model {path} was trained on frames of camera "
                                 f"{meta.get('camera')!r}, this cell records with {camera!r}; {fix}")
        if task is not None and meta.get("task") != task:
            raise ModelFileError(f"exception-context model {path} was trained for task {meta.get('task')!r}, "
                                 f"not {task!r}; {fix}")
        m = cls._from_blob(blob)
        fb = blob.get("fallback")
        m.fallback = None if fb is None else cls._from_blob(fb)
        return m

    @classmethod
    def _from_blob(cls, blob: dict) -> "PCTEnsemble":
        meta = blob["meta"]
        m = cls(meta["n_trees"], meta["w0"], blob["seed"], task=CONTEXT_TASKS[meta.get("context_task", "peg")])
        m.feature_idx = np.asarray(blob["feature_idx"])
        m.trees, m.lo, m.hi, m.meta = blob["trees"], blob["lo"], blob["hi"], meta
        m.always_present = blob.get("always_present")
        m.presence = blob.get("presence")
        m.class_support = blob.get("class_support", {})
        m.magnitude = blob.get("magnitude")
        m.tree_cols = blob.get("tree_cols")
        m.across = blob.get("across")  # None in a model saved before the across estimate
        m.means = None if blob["means"] is None else {k: v.astype(float) for k, v in blob["means"].items()}
        return m


def _normal_cdf(z: float) -> float:
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


def fix_command(task: str | None, path) -> str:
    """What to run for a model of scene task ``task`` (None: insertion_A) saved at ``path``."""
    what = "--task ring" if task == "ring" else f"--object {(task or 'insertion_A').rsplit('_', 1)[-1]}"
    return (f"run `reconcell dataset exceptions --out DATA {what}` then `reconcell exceptions train "
            f"--data DATA --out {path}`")


def observation_notes(record, camera: str | None = None, expected: set[str] | None = None,
                      parts: tuple[str, ...] | None = None) -> list[str]:
    """What of a record's observation the classifier cannot use, in words for the operator;
    ``expected``: the parts whose absence is news (default all parts of interest); ``parts``: the
    task's parts of interest (default the peg-in-hole's)."""
    fr = record.frame
    if fr is None:
        return ["no camera frame: classified on force/torque and pose only"]
    if camera is not None and fr.camera != camera:
        return [f"the frame is from camera {fr.camera!r}, the model's is {camera!r}: image features not used, "
                f"classified on force/torque and pose only"]
    gone = [p for p in missing_parts(record, parts or IMAGE_PARTS) if expected is None or p in expected]
    if not gone:
        return []
    words = ", ".join(gone)
    return [f"{words} not in view of the {fr.camera} camera (out of its view or hidden by the robot): "
            f"image features missing, classified on force/torque and pose only"]


def label_matrix(labels: list[L.Labels], h: L.Hierarchy = L.PEG) -> np.ndarray:
    return np.array([lab.vector(h) for lab in labels]).reshape(len(labels), len(h.CLASSES))


def meta_json(m: PCTEnsemble) -> str:
    return json.dumps(m.meta, indent=1)
