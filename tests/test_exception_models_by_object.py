"""The server classifies each exception with the context model of its object (issue 20: objects A
and D in the loop): the shipped set holds A's and D's models (core/exceptions/cli.py
SHIPPED_MODELS); an exception of an object no model was trained for keeps its record and
features, unclassified, with the reason in words — not a label from another object's model."""

import pytest

from core.exceptions.cli import D_MODEL, DEFAULT_MODEL
from core.exceptions.context import PCTEnsemble
from core.exceptions.dataset import Case, plan, simulate_case
from core.exceptions.frame import CELL_D435I
from server.services import exceptions as X

#: a fresh fault of D (the key): board −6 mm in x, at a seed none of D's entries used
FRESH_D = (-0.006, 0.0, 9_100_001)


@pytest.fixture(scope="module")
def svc():
    s = X.ExceptionService(door=None, db=None)  # the shipped models
    s.start()
    assert s.model_ready.wait(120)
    yield s
    s.stop()


@pytest.fixture(scope="module")
def d_record():
    dx, dy, seed = FRESH_D
    assert seed not in {c.seed for c in plan("D", 0)}
    rec, lab, outcome, _ = simulate_case(Case(0, "D", "offset", dx, dy, 0, seed, axis="x"), seed)
    assert outcome == "failed"
    return rec, lab


def test_the_shipped_d_model_is_ds_and_keeps_its_recorded_scores():
    """10-fold on D's cell-protocol set when it shipped (2026-12-24): 0.950 / 0.908 / 0.608, within
    ±1 mm 0.825 (reports/exception-context.md); one entry of slack."""
    m = PCTEnsemble.load(D_MODEL, camera=CELL_D435I.name, task="insertion_D")
    cv = m.meta["score_cv10"]
    assert m.meta["across_cv10"]["rmse_mm"] < 0.7 * m.meta["across_cv10"]["zero_rmse_mm"], m.meta["across_cv10"]
    assert m.meta["n_train"] == 180 and m.meta["protocol"] == "cell"
    assert cv["level1"] >= 0.94 and cv["level2"] >= 0.9 and cv["level3_within_1mm"] >= 0.81, cv


def test_a_d_exception_is_classified_by_ds_model_not_as(svc, d_record):
    rec, lab = d_record
    assert svc.model_paths == [DEFAULT_MODEL, D_MODEL]
    ctx, feats, err, ms = svc.classify(rec.to_dict())
    assert err is None and feats and ms > 0
    d_model = svc.model(D_MODEL)
    want = d_model.classify(rec)
    assert ctx["path"] == want.path and ctx["path"].startswith("x / x-"), (ctx["path"], lab.path())
    # the goal across (y for this x fault): the board 0 across, the part centred (± its jitter)
    assert ctx["across_m"] is not None and abs(ctx["across_m"]) < 1.5e-3, ctx["across_m"]
    a_says = svc.model(DEFAULT_MODEL).classify(rec)  # what the server answered before D had a model
    assert abs(ctx["magnitude_m"] - want.magnitude_m) < 1e-12
    assert a_says.magnitude_m != want.magnitude_m


def test_an_object_without_a_model_keeps_its_record_unclassified_and_says_why(svc, d_record):
    rec, _ = d_record
    b = rec.to_dict()
    b["params"] = {**b["params"], "object": "B"}
    ctx, feats, err, _ = svc.classify(b)
    assert ctx is None and feats  # the features are still computed and stored
    assert "no exception-context model for insertion_B" in err and "insertion_A" in err and "insertion_D" in err
    assert "reconcell dataset exceptions --object B" in err


def test_an_explicit_model_file_is_the_only_one(tmp_path, d_record):
    """``exception_model`` set: that file alone (the tests' no-model servers stay without a model)."""
    s = X.ExceptionService(door=None, db=None, model_path=tmp_path / "none.joblib")
    assert s.model_paths == [tmp_path / "none.joblib"]
    ctx, feats, err, _ = s.classify(d_record[0].to_dict())
    assert ctx is None and "none.joblib" in err and feats
