"""Evaluating the exception classifier: k-fold predictions per feature set, accuracy per level,
confusion matrices, magnitude errors. Used by core/experiments/exception_context.py.

Accuracy per level is the fraction of examples whose predicted class at that level is the true
one, the prediction being made top-down (level 2 is chosen among the children of the predicted
level-1 class): level 1 over all examples, levels 2 and 3 over the examples with an error (the
no-error class has no level 2 or 3). The paper's "overall accuracy averaged by support" is not
defined precisely enough to reproduce; this is the plain one.
"""

from __future__ import annotations

import math
import time

import numpy as np
from sklearn.model_selection import KFold

from core.exceptions import labels as L
from core.exceptions.context import Context, PCTEnsemble, label_matrix
from core.exceptions.tasks import PEG, ContextTask


def feature_sets(task: ContextTask = PEG) -> dict[str, np.ndarray]:
    """The modalities' column masks over ``task``'s features: F/T only, vision only, both."""
    fs = task.features
    return {"ft": np.array([n in fs.ft_names for n in fs.names]),
            "vision": np.array([n in fs.image_names for n in fs.names]),
            "both": np.ones(len(fs.names), bool)}


FEATURE_SETS = feature_sets(PEG)


def fit(records, labels, feature_set: str = "both", seed: int = 0, task: ContextTask = PEG) -> PCTEnsemble:
    """Mean masks from the error-free examples, features, and the ensemble on them."""
    fs = task.features
    means = fs.mean_masks([r for r, lab in zip(records, labels) if lab.l1 == "no_error"])
    X = fs.matrix(records, means)
    return PCTEnsemble(seed=seed, feature_mask=feature_sets(task)[feature_set], task=task).fit(
        X, label_matrix(labels, task.hierarchy), means)


def predict(model: PCTEnsemble, records) -> list[Context]:
    X = model.fs.matrix(records, model.means)
    P = model.predict_proba(X)
    return [model.decide(p, x) for p, x in zip(P, X)]


def cross_validate(records, labels, feature_set: str, folds: int = 10, seed: int = 0,
                   task: ContextTask = PEG) -> tuple[list[Context], float]:
    """Out-of-fold predictions for every example (shuffled k-fold) and the wall time, s."""
    t0 = time.perf_counter()
    fs = task.features
    out: list[Context | None] = [None] * len(records)
    X0 = fs.matrix(records, None)  # all but the difference features, which need the fold's means
    Y = label_matrix(labels, task.hierarchy)
    mask = feature_sets(task)[feature_set]
    for k, (tr, te) in enumerate(KFold(folds, shuffle=True, random_state=seed).split(records)):
        means = fs.mean_masks([records[i] for i in tr if labels[i].l1 == "no_error"])
        X = X0.copy()
        X[:, fs.diff_idx] = np.array([fs.diff_features(r, means) for r in records])
        m = PCTEnsemble(seed=seed + k, feature_mask=mask, task=task).fit(X[tr], Y[tr], means)
        P = m.predict_proba(X[te])
        for i, p, x in zip(te, P, X[te]):
            out[i] = m.decide(p, x)
    return out, time.perf_counter() - t0


def accuracy(preds: list[Context], labels) -> dict[str, float]:
    err = [i for i, lab in enumerate(labels) if lab.l2]  # the x and y errors (no_error, bad_part: leaves)
    a1 = np.mean([p.levels[0] == lab.l1 for p, lab in zip(preds, labels)])
    a2 = np.mean([preds[i].levels[1] == labels[i].l2 for i in err]) if err else math.nan
    a3 = np.mean([preds[i].levels[2] == labels[i].l3 for i in err]) if err else math.nan
    a3max = np.mean([_argmax3(preds[i]) == labels[i].l3 for i in err]) if err else math.nan
    out = {"level1": float(a1), "level2": float(a2), "level3": float(a3), "level3_argmax": float(a3max)}
    for axis in ("x", "y"):
        idx = [i for i in err if labels[i].l1 == axis]
        out[f"level3_{axis}"] = float(np.mean([preds[i].levels[2] == labels[i].l3 for i in idx])) if idx else math.nan
    within = [abs(_mm(preds[i]) - _true_mm(labels[i])) <= 1 for i in err if preds[i].levels[0] == labels[i].l1]
    out["level3_within_1mm"] = float(np.sum(within) / len(err)) if err else math.nan
    return out


def _argmax3(c: Context) -> str:
    """The level-3 class of highest probability under the predicted level 2 (the 0-1 loss's
    choice, beside the median the classifier names)."""
    if not c.levels[1]:
        return ""
    kids = [k for k in L.LEVEL3 if L.PARENT[k] == c.levels[1]]
    return max(kids, key=lambda k: c.probabilities.get(k, 0.0))


def _mm(c: Context) -> float:
    return L.signed_mm(c.levels[2])[1] if c.levels[2] else 0.0


def _true_mm(lab: L.Labels) -> float:
    return L.signed_mm(lab.l3)[1] if lab.l3 else 0.0


def magnitude_rmse(preds: list[Context], labels) -> dict[str, float]:
    """RMSE of the continuous magnitude (and of the class's own mm) per axis, mm, over examples
    whose level-1 axis was predicted right."""
    out = {}
    for axis in ("x", "y"):
        idx = [i for i, lab in enumerate(labels) if lab.l1 == axis and preds[i].levels[0] == axis]
        if not idx:
            out[f"rmse_{axis}_mm"] = out[f"rmse_class_{axis}_mm"] = math.nan
            continue
        cont = np.array([preds[i].magnitude_m * 1e3 for i in idx])
        cls = np.array([_mm(preds[i]) for i in idx])
        true = np.array([_true_mm(labels[i]) for i in idx])
        out[f"rmse_{axis}_mm"] = float(np.sqrt(np.mean((cont - true) ** 2)))
        out[f"rmse_class_{axis}_mm"] = float(np.sqrt(np.mean((cls - true) ** 2)))
        out[f"n_{axis}"] = len(idx)
    return out


def confusion(preds: list[Context], labels, level: int, classes: list[str]) -> np.ndarray:
    """Counts [true, predicted] at ``level`` (1-3) over ``classes`` (+ a last column "other")."""
    ix = {c: i for i, c in enumerate(classes)}
    C = np.zeros((len(classes), len(classes) + 1), int)
    for p, lab in zip(preds, labels):
        t = (lab.l1, lab.l2, lab.l3)[level - 1]
        if t not in ix:
            continue
        C[ix[t], ix.get(p.levels[level - 1], len(classes))] += 1
    return C
