"""A context model per HCA step: which kind of failure an attempt met, from what the robot sensed,
trained on a generated data set (issue 22; A.4's idea of a context per exception, for task steps).

Data set (:func:`generate`): each step run alone, headless, on devices drawn with the step's
faults at random (the device in the state the earlier steps leave it), ``n`` attempts per step.
Features: the attempt's sensed result (:data:`FEATURES`: contact height against the pin's top,
the filtered F/T peak, the step's time, the phase it stopped in, the sensed readouts); label:
the kind, judged on the device's true state after the attempt (ok, or the step's contexts).
Model: a scikit-learn decision tree per step (depth ≤ 4), with its 5-fold cross-validated
accuracy beside that of the rule :func:`core.tasks.hca.context_of` on the same attempts; the task
uses a step's tree only where it beats the rule (:func:`load`). Generated with
``python -m core.tasks.context 30`` (30 attempts per step, seed 7; 1720 s wall at load 10-14):
CV accuracy tree / rule — gap 0.53 / 0.67, pin 0.90 / 0.97, lever 0.83 / 0.90, battery 1.00 / 0.77,
so only the battery step's tree is used (core/tasks/data/hca_context_models.json). The gap and pin
rows were generated before those steps' sensed checks changed (the gap's ``contact_residual`` is
now where the seated tool rests, the pin's ``pin_travel_sensed`` the touch's depth): their trees,
not used, would need the data set generated again.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from sklearn.model_selection import cross_val_score
from sklearn.tree import DecisionTreeClassifier

from core.tasks.hca import STEPS, HeadlessExecutor, base_params, context_of, step_of
from models.devices.hca import VARIANTS, DeviceConfig, randomise

FEATURES = ("contact_residual", "max_force_filtered", "t_exe", "phase", "pin_travel_sensed", "lid_angle_sensed",
            "weight_sensed")
DATA = Path(__file__).resolve().parent / "data"


def vector(result: dict) -> np.ndarray:
    """The sensed features of a step's result (NaN-free: absent = 0, the phase as its index)."""
    phases = result.get("phases") or []
    out = []
    for k in FEATURES:
        if k == "phase":
            v = float(phases.index(result["phase_reached"])) if result.get("phase_reached") in phases else -1.0
        else:
            v = result.get(k)
            v = float(v) if isinstance(v, (int, float)) and math.isfinite(v) else 0.0
        out.append(v)
    return np.array(out)


def _device(step: str, rng: np.random.Generator) -> DeviceConfig:
    d = randomise(str(rng.choice(list(VARIANTS))), rng)
    u = rng.random()
    phi = rng.uniform(0, 2 * math.pi)
    if step == "gap" and u < 0.7:
        r = rng.uniform(0.003, 0.009)
        d = d.with_(misplaced=(r * math.cos(phi), r * math.sin(phi)))
    elif step == "pin" and u < 0.5:
        d = d.with_(pin_jammed=True)
    elif step == "lever" and u < 0.6:
        d = d.with_(latch_stuck=True) if u < 0.35 else d.with_(misplaced=(rng.choice([-1, 1]) * rng.uniform(0.004, 0.008), 0.0))
    elif step == "battery" and u < 0.6:
        d = d.with_(battery_glued=True) if u < 0.35 else d.with_(misplaced=(0.0, rng.choice([-1, 1]) * rng.uniform(0.005, 0.008)))
    if step in ("lever", "battery"):
        d = d.with_(pin_released=True)
    if step == "battery":
        d = d.with_(lid_off=True)
    return d


def _label(step: str, ok: bool, truth: dict, dev: DeviceConfig) -> str:
    """The kind, from the device's true state (for judging and training only)."""
    if step == "gap":
        if ok:
            return "ok"
        dx, dy = dev.misplaced
        return "pin_missed" if abs(dx) < 0.007 - 0.002 and abs(dy) < 0.006 - 0.002 else "gap_missed"
    if step == "pin":
        return "ok" if truth.get("pin_released") else ("pin_stuck" if dev.pin_jammed else "pin_slipped")
    if step == "lever":
        return "ok" if truth.get("lid_angle", 0.0) > 0.35 else ("latch_stuck" if dev.latch_stuck else "slipped_off")
    return "ok" if truth.get("battery_out") else ("battery_stuck" if dev.battery_glued else "battery_dropped")


def generate(n: int = 12, seed: int = 7) -> list[dict]:
    rng = np.random.default_rng(seed)
    rows = []
    for s in STEPS:
        for i in range(n):
            dev = _device(s.name, rng)
            ex = HeadlessExecutor(dev, seed=seed + i)
            ex.mount(s.tool)
            if s.name == "pin":
                ex.begin("hca_gap", base_params("gap", dev.variant, {"aim_dx": 0.0}))
            r = ex.begin(s.skill, base_params(s.name, dev.variant))
            truth = ex.truth()
            rows.append({"step": s.name, "x": vector(r).tolist(), "label": _label(s.name, r["outcome"] == "succeeded", truth, dev),
                         "rule": "ok" if r["outcome"] == "succeeded" else context_of(s.name, r),
                         "device": dev.to_dict()})
    return rows


def train(rows: list[dict]) -> dict:
    """Per step: a depth-4 tree, its CV accuracy and the rule's accuracy on the same attempts."""
    out = {}
    for s in STEPS:
        sub = [r for r in rows if r["step"] == s.name]
        X = np.array([r["x"] for r in sub])
        y = np.array([r["label"] for r in sub])
        tree = DecisionTreeClassifier(max_depth=4, random_state=0)
        k = min(5, min(np.unique(y, return_counts=True)[1])) if len(set(y)) > 1 else 0
        cv = float(np.mean(cross_val_score(tree, X, y, cv=k))) if k >= 2 else float("nan")
        tree.fit(X, y)
        rule = float(np.mean([r["rule"] == r["label"] for r in sub]))
        out[s.name] = {"model": tree, "cv_accuracy": cv, "rule_accuracy": rule, "n": len(sub),
                       "labels": {str(c): int((y == c).sum()) for c in np.unique(y)}}
    return out


class ContextModel:
    """The trained trees per step; ``predict(step, result)`` → a context of the step (or None when
    the tree says ok, i.e. it cannot tell: the caller falls back on the rule)."""

    def __init__(self, trees: dict[str, DecisionTreeClassifier]):
        self.trees = trees

    def predict(self, step: str, result: dict) -> str | None:
        t = self.trees.get(step)
        if t is None:
            return None
        c = str(t.predict(vector(result)[None, :])[0])
        return c if c in step_of(step).contexts else None


def save(rows: list[dict], trained: dict, path: Path = DATA) -> None:
    path.mkdir(parents=True, exist_ok=True)
    (path / "hca_context_dataset.json").write_text(json.dumps(rows) + "\n")
    summary = {k: {kk: vv for kk, vv in v.items() if kk != "model"} for k, v in trained.items()}
    (path / "hca_context_models.json").write_text(json.dumps(summary, indent=1) + "\n")


def load(path: Path = DATA) -> ContextModel | None:
    """Retrain the trees from the stored data set (a few ms; no pickles in the tree), keeping a
    step's tree only where its cross-validated accuracy beats the rule's on the same attempts
    (elsewhere the rule decides); None without a data set or without such a step."""
    f = path / "hca_context_dataset.json"
    if not f.exists():
        return None
    trained = train(json.loads(f.read_text()))
    better = {k: v["model"] for k, v in trained.items() if v["cv_accuracy"] > v["rule_accuracy"]}
    return ContextModel(better) if better else None


if __name__ == "__main__":
    import sys
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 12
    rows = generate(n)
    trained = train(rows)
    save(rows, trained)
    for k, v in trained.items():
        print(k, {kk: vv for kk, vv in v.items() if kk != "model"})
