"""The PCT ensemble: sklearn's criterion on √w-scaled label vectors is A.4's eq. 13-14 variance
reduction; the hierarchy is respected; magnitude, novelty and model files."""

import math

import numpy as np
import pytest
from sklearn.tree import DecisionTreeRegressor

from core.exceptions import labels as L
from core.exceptions.context import (TREE_FEATURES, MagnitudeRegression, ModelFileError, PCTEnsemble, class_weights,
                                    label_matrix)
from core.exceptions.features import FEATURE_NAMES


def _var_eq13(Y, w):
    """eq. 13-14: mean squared weighted Euclidean distance to the mean label vector."""
    if len(Y) == 0:
        return 0.0
    d = Y - Y.mean(axis=0)
    return float(((d * d) * w).sum(axis=1).mean())


def _synthetic(n=120, seed=0):
    rng = np.random.default_rng(seed)
    labs = []
    X = np.zeros((n, len(FEATURE_NAMES)))
    for k in range(n):
        r = k % 5
        if r == 0:
            labs.append(L.Labels("no_error"))
            off = (0.0, 0.0)
        else:
            axis = "x" if r in (1, 2) else "y"
            mm = int(rng.integers(1, 11)) * (1 if r % 2 else -1)
            labs.append(L.labels_for_offset(mm * 1e-3 if axis == "x" else 0.0, mm * 1e-3 if axis == "y" else 0.0))
            off = (mm, 0) if axis == "x" else (0, mm)
        X[k] = rng.normal(0, 0.2, len(FEATURE_NAMES))
        # the offsets in three features each (of ≈ 70: enough of the ⌊√F⌋+1 tried per split see one)
        X[k, 0:6:2] = off[0] + rng.normal(0, 0.2, 3)
        X[k, 1:6:2] = off[1] + rng.normal(0, 0.2, 3)
    return X, labs


def test_sklearn_split_is_the_pct_variance_reduction_split():
    """Every candidate root split, scored by eq. 13-14 on the raw label vectors, against the split
    sklearn's tree picks on the √w-scaled vectors: the same feature and threshold, and sklearn's
    impurity = Var_eq13 / L."""
    X, labs = _synthetic(60, seed=3)
    X = X[:, [0, 1, 6, 7]]  # one copy of each offset, two noise features
    Y = label_matrix(labs)
    w = class_weights(0.75)
    t = DecisionTreeRegressor(max_depth=1, max_features=None).fit(X, Y * np.sqrt(w))
    assert t.tree_.impurity[0] == pytest.approx(_var_eq13(Y, w) / Y.shape[1], rel=1e-9)
    n = len(X)
    per_feature = {}  # feature → (best reduction, its threshold)
    for f in range(X.shape[1]):
        xs = np.unique(X[:, f])
        for a, b in zip(xs, xs[1:]):
            thr = (a + b) / 2
            left = X[:, f] <= thr
            red = _var_eq13(Y, w) - (left.sum() * _var_eq13(Y[left], w) + (~left).sum() * _var_eq13(Y[~left], w)) / n
            if red > per_feature.get(f, (-1.0, None))[0] + 1e-12:
                per_feature[f] = (red, thr)
    best = max(r for r, _ in per_feature.values())
    # sklearn breaks a tie between equally good features at random: its feature is one of the best
    f = int(t.tree_.feature[0])
    assert per_feature[f][0] == pytest.approx(best, abs=1e-12)
    assert t.tree_.threshold[0] == pytest.approx(per_feature[f][1])
    # and the weights change the chosen split compared to unweighted vectors on some data: the
    # criterion is not a no-op (w0^depth favours the top-level classes)
    assert not np.allclose(w, w[0])


@pytest.fixture(scope="module")
def model():
    X, labs = _synthetic()
    return PCTEnsemble(seed=1).fit(X, label_matrix(labs)), X, labs


def test_ensemble_has_50_trees_sqrt_features_and_respects_hierarchy(model):
    m, X, labs = model
    assert len(m.trees) == 50
    # the trees grow on the TREE_FEATURES most important features of a first ensemble on all of them
    assert len(m.tree_cols) == TREE_FEATURES and m.max_features == math.isqrt(TREE_FEATURES) + 1
    assert all(t.max_features == m.max_features for t in m.trees)
    # the six informative features (0-5: the offsets) are among them, whatever the noise features
    assert set(range(6)) <= set(m.tree_cols.tolist()), m.tree_cols
    P = m.predict_proba(X + np.random.default_rng(5).normal(0, 0.5, X.shape))
    for c, parent in L.PARENT.items():
        if parent is not None:
            assert np.all(P[:, L.INDEX[c]] <= P[:, L.INDEX[parent]] + 1e-12)


def test_classify_gives_path_confidence_magnitude(model):
    m, X, labs = model
    x = np.zeros(len(FEATURE_NAMES))
    x[0:6:2] = -6.0  # like the training x-6 examples
    c = m.decide(m.predict_proba(x[None])[0], x)
    assert c.levels[:2] == ("x", "x-") and c.path.startswith("x / x- / x-")
    assert c.confidence[0] > 0.6 and c.confidence[1] > 0.5
    assert -8e-3 < c.magnitude_m < -4e-3
    assert not c.novel, c.why_novel


def test_features_outside_support_are_novel(model):
    m, X, labs = model
    x = np.zeros(len(FEATURE_NAMES))
    x[0:6:2] = -6.0
    x[12] = 50.0  # far outside anything seen in training
    c = m.decide(m.predict_proba(x[None])[0], x)
    assert c.novel and FEATURE_NAMES[12] in " ".join(c.why_novel)


def test_model_file_round_trip_and_clear_errors(model, tmp_path):
    m, X, labs = model
    m.meta["dataset_sha256"] = "abc"
    p = m.save(tmp_path / "m.joblib")
    m2 = PCTEnsemble.load(p)
    np.testing.assert_allclose(m2.predict_proba(X[:5]), m.predict_proba(X[:5]))
    assert m2.meta["dataset_sha256"] == "abc" and m2.meta["features"] == list(FEATURE_NAMES)
    with pytest.raises(ModelFileError, match=r"not found.*reconcell exceptions train"):
        PCTEnsemble.load(tmp_path / "missing.joblib")
    (tmp_path / "bad.joblib").write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match=r"bad.joblib.*unreadable"):
        PCTEnsemble.load(tmp_path / "bad.joblib")


def test_level_3_is_the_magnitude_maps_estimate_not_the_trees_median():
    """MagnitudeRegression: within x−, a feature that measures the magnitude to 0.1 mm outweighs
    noisy ones; level 3 is the rounded estimate, the continuous magnitude the estimate itself."""
    rng = np.random.default_rng(3)
    n = 60
    mm = np.tile(np.arange(1, 11), n // 10).astype(float)
    labs = [L.labels_for_offset(-m * 1e-3, 0.0) for m in mm]
    X = rng.normal(0, 1, (n, 4))
    X[:, 0] = 2.0 * mm + 5.0 + rng.normal(0, 0.2, n)  # the good feature: 0.1 mm
    X[:, 1] = mm + rng.normal(0, 3.0, n)  # a poor one: 3 mm
    reg = MagnitudeRegression(top_k=2).fit(X, label_matrix(labs))
    assert [m[0] for m in reg.maps["x-"]] == [0, 1] and "x+" not in reg.maps  # by LOO σ; no x+ examples
    assert reg.maps["x-"][0][4] < 0.2 < 2.0 < reg.maps["x-"][1][4]
    est, sig = reg.predict(np.array([2.0 * 6.3 + 5.0, 0.0, 0.0, 0.0]), "x-")
    assert est == pytest.approx(6.3, abs=0.15)  # the poor feature's 0 barely pulls it
    # σ: the combination's leave-one-out error on the training examples, about the good map's
    assert sig == reg.sigma["x-"] and 0.05 <= sig < 0.3
    assert reg.predict(np.array([np.nan, np.nan, 0.0, 0.0]), "x-") is None  # neither feature in view
    # no extrapolation: beyond the training range the map holds its end value
    assert reg.predict(np.array([500.0, np.nan, 0, 0]), "x-")[0] <= 10.5


def test_decide_names_level_3_from_the_maps(model):
    m, X, labs = model
    x = np.zeros(len(FEATURE_NAMES))
    x[0:6:2] = -6.2  # like the training x-6 examples, a little further
    c = m.decide(m.predict_proba(x[None])[0], x)
    assert c.levels == ("x", "x-", "x-6") and c.magnitude_m == pytest.approx(-6.2e-3, abs=0.4e-3)
    assert 0.5 < c.confidence[2] <= 1.0
    x[0:6:2] = -3.0
    assert m.decide(m.predict_proba(x[None])[0], x).levels[2] == "x-3"
    m2 = PCTEnsemble(seed=1).fit(X, label_matrix(labs))
    m2.magnitude = None  # without the maps: the trees' median class, as before
    assert m2.decide(m2.predict_proba(x[None])[0], x).levels[2].startswith("x-")
