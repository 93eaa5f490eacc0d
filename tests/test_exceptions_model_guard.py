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
from server.loop_experiments import hard_faults

#: A.4 Table 3 (peg-in-hole), levels 1 / 2 / 3: both modalities 0.98 / 1.0 / 0.68 — level 2 is
#: held at 0.98, the issue's figure, as one miss in 120 is within the paper's rounding —; F/T only
#: 0.92 / 0.95 / 0.61
PAPER_BOTH = (0.98, 0.98, 0.68)
PAPER_FT = (0.92, 0.95, 0.61)
#: fresh cases: (board dx, dy m, seed); seeds checked not to be the data set's
FRESH = [(-0.006, 0.0, 9_000_001), (0.0, 0.004, 9_000_002), (0.008, 0.0, 9_000_003)]
#: faults of the hard campaign (server/loop_experiments.py hard_faults(50, bias=True)) that the
#: model trained on the paper's protocol named ``y / y+ / y+1`` (2026-12-24: 12 of the 50; on all
#: 50, simulated offline at seeds 7_000_000 + i, level 2 right 37/50 with that model, 50/50 with
#: the cell protocol's)
CAMPAIGN_FAULTS = (6, 8, 13, 18)


@pytest.fixture(scope="module")
def model():
    return PCTEnsemble.load(DEFAULT_MODEL, camera=CELL_D435I.name, task="insertion_A")


def test_shipped_model_is_at_least_the_paper_on_the_papers_protocol_both_modalities(model):
    """Trained on the cell protocol (across-axis and grasp offsets, core/exceptions/dataset.py),
    scored on a held-out data set of A.4 §3.2 as written (``--protocol paper``, another seed)."""
    meta = model.meta
    assert meta["camera"] == CELL_D435I.name and meta["task"] == "insertion_A" and meta["n_train"] == 180
    assert meta["protocol"] == "cell" and meta["test_protocol"] == "paper"
    # an offset run that succeeded raised no exception: left out of the test (3 of seed 1's, y−1)
    assert meta["n_test"] + meta["n_test_left_out"] == 180 and meta["n_test_left_out"] <= 6
    assert meta["test_seed"] != "0" and meta["test_dataset_sha256"] != meta["dataset_sha256"]
    both = meta["score_test"]
    for lev, want in zip(("level1", "level2", "level3"), PAPER_BOTH):
        assert both[lev] >= want, (lev, both)


@pytest.mark.xfail(strict=True, reason="issue 19 not reached for F/T only: level 3 from F/T needs a probing "
                   "motion in the skill and a new data set (reports/exception-context.md, r(α)); strict: a "
                   "model that reaches it turns this into a failure until the mark is removed")
def test_shipped_model_is_at_least_the_paper_on_the_papers_protocol_ft_only(model):
    ft = model.meta["score_test_ft"]
    for lev, want in zip(("level1", "level2", "level3"), PAPER_FT):
        assert ft[lev] >= want, (lev, ft)


def test_shipped_models_recorded_cross_validation_has_not_regressed(model):
    """On its own (cell) protocol, 10-fold: not below what it reached when it shipped (2026-12-24:
    0.972 / 0.950 / 0.775, within ±1 mm 0.942), less one entry of slack at levels 1 and 2."""
    both = model.meta["score_cv10"]
    assert both["level1"] >= 0.96 and both["level2"] >= 0.94 and both["level3_within_1mm"] >= 0.9, both
    assert model.meta["dataset_sha256"] and model.fallback is not None


def test_the_across_estimate_beats_predicting_zero(model):
    """The goal across the fault's axis (AcrossRegression), 10-fold on the cell protocol's offset
    entries (board ≤ 1 mm across, part ≤ 2 mm off in the gripper): measured 0.47 mm against 1.23 mm
    for 0 when it shipped (2026-12-24)."""
    cv = model.meta["across_cv10"]
    assert cv["n"] >= 100 and cv["rmse_mm"] < 0.6 * cv["zero_rmse_mm"], cv
    assert model.across is not None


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


def test_campaign_faults_off_their_axis_and_off_centre_get_their_level_2_label(model):
    """The hard campaign's faults (board ±1 mm across the axis, the peg 1.5 ± 0.3 mm off centre in
    the gripper) that the paper-protocol model named ``y / y+ / y+1``, simulated as the data set
    does, at seeds none of its entries used."""
    used = {c.seed for c in plan("A", 0)}
    faults = hard_faults(50, bias=True)
    seen = 0
    for i in CAMPAIGN_FAULTS:
        f = faults[i]
        axis = "x" if abs(f["dx"]) > abs(f["dy"]) else "y"
        main = f["dx"] if axis == "x" else f["dy"]
        seed = 7_000_000 + i
        assert seed not in used
        case = Case(i, "A", "offset", f["dx"], f["dy"], 0, seed, (f["grasp_dx"], f["grasp_dy"], 0.0, 0.0, 0.0), axis=axis)
        rec, lab, outcome, _ = simulate_case(case, seed)
        c = model.classify(rec)
        assert outcome == "failed" and c.levels[:2] == (axis, axis + ("+" if main > 0 else "-")), (i, f, c.path)
        if c.notes:  # a part the segmentation missed (2 %, core/cell/sensors.py): F/T's magnitude, coarse
            continue
        seen += 1
        assert abs(c.magnitude_m - main) < 1.5e-3, (i, f, c.magnitude_m)
    assert seen >= 3  # fault 8's frame lost a part at this seed (2026-12-24): classified on F/T, x− right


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
