"""Guards on the shipped exception-context model (issue 19): its recorded cross-validation is at
least the paper's, it names fresh simulated exceptions (seeds not in its data set) right, it is
refused for another camera or task, and a part out of view leaves the F/T path classifying with
the exception saying so."""

import math
import shutil
from dataclasses import replace

import joblib
import pytest

from core.exceptions.cli import DEFAULT_MODEL
from core.exceptions.context import ModelFileError, PCTEnsemble
from core.exceptions.dataset import Case, plan, simulate_case
from core.exceptions.frame import CELL_D435I, PART_ID
from core.exceptions.labels import signed_mm

#: A.4 Table 3 (peg-in-hole), levels 1 / 2 / 3: both modalities 0.98 / 1.0 / 0.68 — level 2 is
#: held at 0.98, the issue's figure, as one miss in 120 is within the paper's rounding —; F/T only
#: 0.92 / 0.95 / 0.61
PAPER_BOTH = (0.98, 0.98, 0.68)
PAPER_FT = (0.92, 0.95, 0.61)
#: fresh cases: (board dx, dy m, seed); seeds checked not to be the data set's
FRESH = [(-0.006, 0.0, 9_000_001), (0.0, 0.004, 9_000_002), (0.008, 0.0, 9_000_003)]


@pytest.fixture(scope="module")
def model():
    return PCTEnsemble.load(DEFAULT_MODEL, camera=CELL_D435I.name, task="insertion_A")


def test_shipped_models_recorded_cross_validation_is_at_least_the_papers_both_modalities(model):
    meta = model.meta
    assert meta["camera"] == CELL_D435I.name and meta["task"] == "insertion_A" and meta["n_train"] == 180
    both = meta["score_cv10"]
    for lev, want in zip(("level1", "level2", "level3"), PAPER_BOTH):
        assert both[lev] >= want, (lev, both)


@pytest.mark.xfail(strict=True, reason="issue 19 not reached for F/T only: the shipped model's 10-fold CV is "
                   "0.972 / 0.967 / 0.25 against the paper's 0.92 / 0.95 / 0.61 (both modalities 0.994 / 0.992 "
                   "/ 0.900 pass above) — level 3 from F/T needs a probing motion in the skill and a new data set "
                   "(reports/exception-context.md, r(α)); strict: a model that reaches it turns this into a "
                   "failure until the mark is removed")
def test_shipped_models_recorded_cross_validation_is_at_least_the_papers_ft_only(model):
    ft = model.meta["score_cv10_ft"]
    for lev, want in zip(("level1", "level2", "level3"), PAPER_FT):
        assert ft[lev] >= want, (lev, ft)


def test_shipped_models_recorded_cross_validation_has_not_regressed(model):
    """Below the paper (the test above), but not below what the cell camera's model reached when
    it shipped: levels 1 and 2 ≥ 0.95, level 3 within ±1 mm ≥ 0.9 (both modalities)."""
    both = model.meta["score_cv10"]
    assert both["level1"] >= 0.95 and both["level2"] >= 0.95 and both["level3_within_1mm"] >= 0.9, both
    assert model.meta["dataset_sha256"] and model.fallback is not None


def test_a_model_for_another_camera_or_task_is_refused_with_one_message(tmp_path):
    p = tmp_path / "context_A.joblib"
    shutil.copy(DEFAULT_MODEL, p)
    with pytest.raises(ModelFileError, match=r"context_A\.joblib.*camera 'cell_d435i'.*'flange_160x120'.*"
                                             r"reconcell exceptions train"):
        PCTEnsemble.load(p, camera="flange_160x120")
    with pytest.raises(ModelFileError, match=r"context_A\.joblib.*task 'insertion_A'.*insertion_D.*--object D"):
        PCTEnsemble.load(p, task="insertion_D")
    blob = joblib.load(p)
    blob["meta"]["feature_version"] = 1  # a model of the old bounding-box features on the flange camera
    joblib.dump(blob, p)
    with pytest.raises(ModelFileError, match=r"context_A\.joblib.*features of version 1.*reconcell dataset exceptions"):
        PCTEnsemble.load(p)


@pytest.fixture(scope="module")
def fresh():
    """Fresh failures in the simulator, as the data set makes them (start and grasp jitter, the
    sensor model seeded per attempt) but from seeds none of its entries used."""
    used = {c.seed for c in plan("A", 0)}
    out = []
    for dx, dy, seed in FRESH:
        assert seed not in used
        rec, lab, outcome, _ = simulate_case(Case(0, "A", "offset", dx, dy, 0, seed), seed)
        out.append((rec, lab, outcome))
    return out


def test_fresh_exceptions_get_their_level_3_label(model, fresh):
    for rec, lab, outcome in fresh:
        assert outcome == "failed" and rec.frame.camera == CELL_D435I.name
        c = model.classify(rec)
        assert c.levels[:2] == (lab.l1, lab.l2), (lab.path(), c.path)
        # level 3 to the millimetre, one class either side accepted (the x-5 … x-7 for −6)
        assert abs(signed_mm(c.levels[2])[1] - signed_mm(lab.l3)[1]) <= 1, (lab.path(), c.path)
        assert not c.notes


def test_a_part_out_of_view_leaves_the_ft_path_classifying_and_says_so(model, fresh):
    rec, lab, _ = fresh[0]
    parts = rec.frame.parts.copy()
    parts[parts == PART_ID["peg"]] = PART_ID["tool"]  # the peg hidden (by the gripper, as the network sees it)
    hidden = replace(rec, frame=replace(rec.frame, parts=parts))
    c = model.classify(hidden)
    assert c.levels[0] in ("x", "y", "no_error") and not math.isnan(c.confidence[0])
    assert any("peg not in view" in n and "force/torque" in n for n in c.notes), c.notes
    # no frame at all: every image feature missing, still a context, and the words say why
    c2 = model.classify(replace(rec, frame=None))
    assert c2.levels[0] == lab.l1 and "no camera frame" in c2.notes[0]
