"""A.4 §3.3, §4.2 (Fig. 14) in simulation: the exception context of the copper sliding ring.

``exception-context-ring``: on the ring's data set (core/exceptions/dataset.py ``--task ring``:
target errors −10…10 mm in x or y, bad parts, successes), the PCT ensemble's accuracy at levels
1/2/3 for F/T only, vision only and both modalities, beside the paper's (Fig. 14: both 0.88 /
0.88 / 0.81, vision 0.85 / 0.85 / 0.62, F/T 0.81 / 0.77 / 0.77). Two protocols: 10-fold
cross-validation (every entry predicted once, out of fold; the repository's protocol for the
peg) and the paper's single 80 % / 20 % split (seed 0, stratified by level-3 class where it can
be); and 10-fold on the paper's range alone (errors of 1–3 mm, the successes and bad parts:
level 3 then has 3 magnitudes per sign, not 10). Accuracy as core/exceptions/evaluate.py: plain, top-down, levels 2 and 3 over the entries
with an x or y error; also "over all entries" (a leaf class — no error, bad part — counts as
right at levels 2 and 3 when level 1 is), which is one reading of the paper's equal level-1 and
level-2 figures. Confusion matrices of "both" as a figure.

The data set is read from ``data/exceptions/exceptions_ring.parquet`` (``RECONCELL_EXCEPTION_DATA``
overrides the directory) and generated there first when missing. ``--trials`` is ignored.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from core.cell.sensors import describe_sensing
from core.exceptions import labels as L
from core.exceptions.dataset import RING, generate, load_dataset
from core.exceptions.evaluate import accuracy, cross_validate, fit, predict
from core.exceptions.tasks import RING as RING_TASK
from core.experiments.exception_context import DATA_DIR, SEED, _fig_confusion, _provenance
from core.experiments.report import write

#: A.4 §4.2, Fig. 14, levels 1/2/3 (and level 3 per axis x, y)
PAPER = {"both": (0.88, 0.88, 0.81, 0.67, 0.9), "vision": (0.85, 0.85, 0.62, 0.5, 0.6),
         "ft": (0.81, 0.77, 0.77, 0.58, 0.9)}
SETS = ("ft", "vision", "both")


def accuracy_all(preds, labels) -> dict[str, float]:
    """Levels 2 and 3 over all entries: a leaf class (no_error, bad_part) is right at the lower
    levels when it is right at level 1 (the module docstring)."""
    out = {}
    for lev in (2, 3):
        ok = []
        for p, lab in zip(preds, labels):
            t = (lab.l1, lab.l2, lab.l3)[lev - 1]
            ok.append(p.levels[0] == lab.l1 if not t else p.levels[lev - 1] == t)
        out[f"level{lev}_all"] = float(np.mean(ok))
    return out


def split_80_20(labels, seed: int = SEED) -> tuple[np.ndarray, np.ndarray]:
    """The paper's protocol: 20 % of the entries held out, drawn per level-3 class (per level-1
    class for the leaves), so that every class with ≥ 5 entries has one in the test part."""
    rng = np.random.default_rng(seed)
    key = np.array([lab.l3 or lab.l1 for lab in labels])
    test = []
    for k in sorted(set(key)):
        idx = np.flatnonzero(key == k)
        rng.shuffle(idx)
        test.extend(idx[:max(1, round(0.2 * len(idx)))] if len(idx) >= 3 else [])
    test = np.array(sorted(test))
    train = np.setdiff1d(np.arange(len(labels)), test)
    return train, test


def run_ring(trials=None, workers: int = 2, out_dir: Path | None = None) -> dict:
    name = "exception-context-ring"
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    p = DATA_DIR / f"exceptions_{RING}.parquet"
    if not p.exists():
        print(f"generating the ring's data set in {DATA_DIR} ...")
        generate(DATA_DIR, RING, seed=SEED, workers=workers, novel=0)
    ds = load_dataset(p)
    tr = ds.train_set()
    kinds = {k: tr.kind.count(k) for k in sorted(set(tr.kind))}
    outcomes = {o: tr.outcome.count(o) for o in sorted(set(tr.outcome))}
    odd = [f"{lab.path()} {o} ({rec.reason})" for lab, o, rec in zip(tr.labels, tr.outcome, tr.records)
           if (o == "succeeded") != (lab.l1 == "no_error")]
    res: dict = {"n": len(tr), "kinds": kinds, "outcomes": outcomes, "outcome_contradicts_label": odd,
                 "paper": {k: dict(zip(("level1", "level2", "level3", "level3_x", "level3_y"), v)) for k, v in PAPER.items()},
                 "cv10": {}, "split_80_20": {}}
    md = [f"# {name}: exception context of the copper sliding ring (A.4 §3.3, §4.2 Fig. 14), in simulation", "",
          f"Data set: {len(tr)} entries, kinds {kinds}, outcomes {outcomes}. Entries whose outcome contradicts their "
          f"label after up to 3 attempts (kept, labelled by the injected fault): {', '.join(odd) if odd else 'none'}.", "",
          "## 10-fold cross-validation", "",
          "| features | level 1 | level 2 | level 3 | level 3 x | level 3 y | level 2 / 3 over all entries | "
          "level 3 within ±1 mm | paper level 1 / 2 / 3 (3 x, 3 y) |", "|---|---|---|---|---|---|---|---|---|"]
    for fs in SETS:
        preds, wall = cross_validate(tr.records, tr.labels, fs, folds=10, seed=SEED, task=RING_TASK)
        acc = {**accuracy(preds, tr.labels), **accuracy_all(preds, tr.labels)}
        res["cv10"][fs] = {"accuracy": acc, "cv_wall_s": wall,
                           "novel_rate_in_distribution": float(np.mean([q.novel for q in preds]))}
        md.append(_row(fs, acc))
        if fs == "both":
            fig = out_dir / f"{name}.png"
            _fig_confusion(preds, tr.labels, fig, "copper ring: out-of-fold predictions, both modalities",
                           level1=list(L.RING.LEVEL1))
            res["figure"] = fig.name
            res["confusion_level1"] = _confusion1(preds, tr.labels)
    # the paper's range: its failures were 1–3 mm (A.4 §3.3), so level 3 had 3 magnitudes per sign, not 10
    near = tr.select([k != "offset" or max(abs(dx), abs(dy)) <= 3.5e-3 for k, (dx, dy) in zip(tr.kind, tr.offsets_m)])
    md += ["", f"## 10-fold cross-validation on the paper's range: errors of 1–3 mm only ({len(near)} entries: "
           f"{sum(k == 'offset' for k in near.kind)} target errors, the same successes and bad parts)", "",
           "| features | level 1 | level 2 | level 3 | level 3 x | level 3 y | level 2 / 3 over all entries | "
           "level 3 within ±1 mm | paper level 1 / 2 / 3 (3 x, 3 y) |", "|---|---|---|---|---|---|---|---|---|"]
    res["cv10_1_to_3mm"] = {"n": len(near)}
    for fs in SETS:
        preds, wall = cross_validate(near.records, near.labels, fs, folds=10, seed=SEED, task=RING_TASK)
        acc = {**accuracy(preds, near.labels), **accuracy_all(preds, near.labels)}
        res["cv10_1_to_3mm"][fs] = {"accuracy": acc, "cv_wall_s": wall}
        md.append(_row(fs, acc))
    train, test = split_80_20(tr.labels)
    md += ["", f"## The paper's protocol: one 80 % / 20 % split ({len(train)} / {len(test)} entries, seed {SEED})", "",
           "| features | level 1 | level 2 | level 3 | level 3 x | level 3 y | level 2 / 3 over all entries | "
           "level 3 within ±1 mm | paper level 1 / 2 / 3 (3 x, 3 y) |", "|---|---|---|---|---|---|---|---|---|"]
    for fs in SETS:
        m = fit([tr.records[i] for i in train], [tr.labels[i] for i in train], fs, SEED, task=RING_TASK)
        preds = predict(m, [tr.records[i] for i in test])
        labs = [tr.labels[i] for i in test]
        acc = {**accuracy(preds, labs), **accuracy_all(preds, labs)}
        res["split_80_20"][fs] = {"accuracy": acc, "n_test": len(test)}
        md.append(_row(fs, acc))
    res["feature_rank"] = _feature_rank(tr)
    md += ["", "## Which features carry the error (Spearman's ρ against the signed target error)", "",
           "Per axis over its 60 failed entries, the three features of each modality with the largest |ρ| "
           "(all entries, no fitting). The ring's place in the image follows the target error monotonically (≈ 2 px "
           "per mm against the fixed mold); a ring with a target error rests on the seat's rim under a vertical push, "
           "and the F/T modality sees how far through the contact point r(α) of eq. 1–2 and the pose in the (wrong) "
           "task frame, the values below.", "",
           "| axis | vision (ρ) | F/T and pose (ρ) |", "|---|---|---|"]
    for axis, v in res["feature_rank"].items():
        md.append(f"| {axis} | " + ", ".join(f"`{n}` {r:+.2f}" for n, r in v["vision"]) + " | " +
                  ", ".join(f"`{n}` {r:+.2f}" for n, r in v["ft"]) + " |")
    res["wall_time_s"] = time.perf_counter() - t0
    md += ["", "Level-1 confusion (10-fold, both; rows true, columns predicted): " +
           "; ".join(f"{t}: {row}" for t, row in res["confusion_level1"].items()) + ".", "",
           f"![confusion matrices, copper ring]({name}.png)", "", NOTES, "",
           *_provenance(name, ds, workers), "",
           describe_sensing(per_trial=True).replace("per trial from the experiment's seed and the trial's index, "
                                                   "`sensor_seed` in each trial's record", "per attempt"), "",
           f"Experiment wall time (data set already generated): {res['wall_time_s']:.0f} s."]
    write(out_dir, name, md, res)
    return res


def _row(fs: str, a: dict) -> str:
    pap = PAPER[fs]
    return (f"| {fs} | {a['level1']:.3f} | {a['level2']:.3f} | {a['level3']:.3f} | {a['level3_x']:.3f} | "
            f"{a['level3_y']:.3f} | {a['level2_all']:.3f} / {a['level3_all']:.3f} | {a['level3_within_1mm']:.3f} | "
            f"{pap[0]:.2f} / {pap[1]:.2f} / {pap[2]:.2f} ({pap[3]:.2f}, {pap[4]:.2f}) |")


def _feature_rank(tr) -> dict:
    from scipy.stats import spearmanr

    fs = RING_TASK.features
    X = fs.matrix(tr.records, None)
    out = {}
    for k, axis in enumerate(("x", "y")):
        rows = np.array([lab.l1 == axis and o == "failed" for lab, o in zip(tr.labels, tr.outcome)])
        off = tr.offsets_m[rows, k]
        ranks = {"vision": [], "ft": []}
        for j, n in enumerate(fs.names):
            v = X[rows, j]
            ok = np.isfinite(v)
            if ok.sum() < 20 or np.ptp(v[ok]) == 0:
                continue
            rho = float(spearmanr(off[ok], v[ok]).statistic)
            if np.isfinite(rho):
                ranks["ft" if n in fs.ft_names else "vision"].append((n, rho))
        out[axis] = {m: sorted(r, key=lambda t: -abs(t[1]))[:3] for m, r in ranks.items()}
    return out


def _confusion1(preds, labels) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    for p, lab in zip(preds, labels):
        row = out.setdefault(lab.l1, {})
        row[p.levels[0]] = row.get(p.levels[0], 0) + 1
    return out


NOTES = """## How to read this

- Simulation, not the paper's cell. The ring (models/parts.py `RING`, models/tools.py
  `ring_builder`): a rigid base Ø28 × 8 mm, two wings, two lugs on hinges with the copper strip's
  bending stiffness; its pallet (models/fixtures.py `ring_pallet`): a round seat 6 mm deep and two lug
  holes, 0.3 mm clearance per side, four screw heads. The skill (core/skills/ring_insertion.py):
  Approach, Contact, Seat on the skills' impedance law; success = depth within 0.5 mm of the seat
  and ≥ 5 N axial contact force for 50 ms; failure = the A.4 10 N stop while not seated.
- Faults: the robot's target displaced by −10…10 mm in x or y (1 mm steps, 3 repeats each; the
  paper's 1–3 mm, 4+ repeats, widened to the peg-in-hole's range) and a bad part (one lug bent
  outward by 0.12–0.3 rad). The record's task frame is the skill's (wrong) target. Paper: twelve
  insertion cases, four slots, at least four attempts each; here one slot.
- The frame: the fixed cell camera (models/cell_camera.py, the peg board's D435i pose; the pallet
  lies in its view), a 320 × 240 region of interest around the target, not the paper's 221 × 381 crop.
  Masks of gripper, mold, screws, ring base, wings, ears come from the simulator's labels through
  the segmentation stand-in for YOLACT (core/cell/sensors.py: misses, ±1 px boundary); the ears are in
  view only while the ring is not seated, as in A.4 Fig. 8. Image features: eq. 3–10 per part, the
  four parts of interest relative to the mold, the ring base's and wings' edges (core/exceptions/features.py
  `RING_FEATURES`). F/T: eq. 1–2 at the stop and over the last second, and the TCP pose in the task frame.
- The classifier is the peg-in-hole's (core/exceptions/context.py) on the ring's hierarchy
  (level 1: no error, bad part, x, y)."""
