"""``reconcell dataset exceptions`` and ``reconcell exceptions train|classify`` (server/cli.py
registers them with :func:`register`)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from core.exceptions.labels import goal_offset_base

#: the model that ships in the repo (trained on the object A data set, seed 0)
#
# The commands' own imports sit in their functions: server/cli.py builds every command's parser
# from this module, and scikit-learn with the simulator costs 16 s at import, the data set
# module (pyarrow, the simulator) 7.6 s (python -X importtime, 2 cores at load 25).
DEFAULT_MODEL = Path(__file__).resolve().parent / "data" / "context_A.joblib"
#: the copper ring's shipped model (``reconcell exceptions train --data DATA/exceptions_ring.parquet
#: --out`` this), trained on the ring's data set, seed 0
RING_MODEL = Path(__file__).resolve().parent / "data" / "context_ring.joblib"
#: object D's (the key) shipped model: ``reconcell exceptions train --data DATA/exceptions_D.parquet
#: --out`` this, the cell protocol's data set of D, seed 0. The server loads it beside
#: DEFAULT_MODEL and classifies D's exceptions with it (server/services/exceptions.py)
D_MODEL = Path(__file__).resolve().parent / "data" / "context_D.joblib"
#: the peg board's shipped models, by the insertion object they were trained on
SHIPPED_MODELS = (DEFAULT_MODEL, D_MODEL)


def _dataset(args) -> int:
    from core.exceptions.dataset import main  # 7.6 s at import: see DEFAULT_MODEL
    return main(args)


def _across_truth(ds):
    """(indices of the offset entries with a board offset, their goal (n, 2) m base, their fault
    axis (n,) 0 = x, 1 = y): what the across estimate is fitted and scored on."""
    idx, goals, axes = [], [], []
    for i, (rec, lab, kind) in enumerate(zip(ds.records, ds.labels, ds.kind)):
        g = goal_offset_base(rec.faults, rec.R_tcp_base) if kind == "offset" and lab.l1 in ("x", "y") else None
        if g is not None:
            idx.append(i)
            goals.append(g)
            axes.append("xy".index(lab.l1))
    return np.array(idx, int), np.array(goals, float).reshape(-1, 2), np.array(axes, int)


def _across_cv(X, goals, axes, seed: int, folds: int = 10) -> dict:
    """10-fold RMSE (mm) of the across estimate on the fault's own axis, beside predicting 0."""
    from core.exceptions.context import AcrossRegression  # scikit-learn: 16 s at import, see DEFAULT_MODEL

    rng = np.random.default_rng(seed)
    fold = rng.permutation(len(X)) % folds
    err = np.zeros(len(X))
    for k in range(folds):
        te = fold == k
        reg = AcrossRegression(seed=seed).fit(X[~te], goals[~te], axes[~te])
        for i in np.flatnonzero(te):
            err[i] = reg.predict(X[i], axes[i]) - goals[i, 1 - axes[i]]
    zero = goals[np.arange(len(goals)), 1 - axes]
    return {"rmse_mm": round(float(np.sqrt(np.mean(err ** 2))) * 1e3, 3),
            "zero_rmse_mm": round(float(np.sqrt(np.mean(zero ** 2))) * 1e3, 3), "n": int(len(X))}


def train(data: str | Path, out: str | Path, seed: int = 0, test_data: str | Path | None = None) -> dict:
    """Train the PCT ensemble on a data set's entries (A.4's 180 for peg-in-hole, the ring's; novel
    kinds left out) for its task (core/exceptions/tasks.py), save it. ``test_data``: another data
    set of the same task (e.g. ``--protocol paper`` at another seed), classified by the trained
    model and its accuracy recorded as ``score_test`` (a held-out test, not cross-validation)."""
    # scikit-learn, pyarrow, the simulator: 16 s at import (see DEFAULT_MODEL), `train` only
    from core.exceptions.context import PCTEnsemble, label_matrix
    from core.exceptions.dataset import load_dataset
    from core.exceptions.tasks import context_task

    t0 = time.perf_counter()
    ds = load_dataset(data).train_set()
    ct = context_task(ds.task)
    fs = ct.features
    means = fs.mean_masks([r for r, lab in zip(ds.records, ds.labels) if lab.l1 == "no_error"])
    X = fs.matrix(ds.records, means)
    Y = label_matrix(ds.labels, ct.hierarchy)
    m = PCTEnsemble(seed=seed, task=ct).fit(X, Y, means)
    from core.exceptions.evaluate import accuracy, cross_validate, feature_sets  # scikit-learn: as above
    # the F/T-only ensemble for exceptions whose image features are missing (PCTEnsemble.fallback)
    m.fallback = PCTEnsemble(seed=seed, feature_mask=feature_sets(ct)["ft"], task=ct).fit(X, Y, None)
    across_idx, goals, axes = _across_truth(ds)
    if len(across_idx):  # the goal across the fault's axis (AcrossRegression): offset entries only
        m.fit_across(X[across_idx], goals, axes)
    t_fit = time.perf_counter() - t0
    preds, _ = cross_validate(ds.records, ds.labels, "both", folds=10, seed=seed, task=ct)
    cams = {r.frame.camera for r in ds.records if r.frame is not None}
    if len(cams) != 1:
        raise ValueError(f"{data}: frames from cameras {sorted(cams)}; a model is trained on one camera's frames")
    obj = ds.meta.get("reconcell.object")
    m.meta.update(dataset_sha256=ds.sha256, dataset_object=obj, task=ds.task, camera=cams.pop(),
                  n_train=len(ds), train_time_s=round(t_fit, 2), score_cv10=accuracy(preds, ds.labels),
                  score_cv10_ft=accuracy(cross_validate(ds.records, ds.labels, "ft", folds=10, seed=seed,
                                                        task=ct)[0], ds.labels),
                  score_cv10_vision=accuracy(cross_validate(ds.records, ds.labels, "vision", folds=10,
                                                            seed=seed, task=ct)[0], ds.labels))
    if len(across_idx):
        m.meta["across_cv10"] = _across_cv(X[across_idx][:, m.feature_idx], goals, axes, seed)
    if test_data is not None:
        te_all = load_dataset(test_data).train_set()
        # only what the cell would classify: an offset entry whose run succeeded after its 3
        # attempts (a −1 mm board the wiggle found) raised no exception; counted apart
        keep = [(o == "succeeded") == (k == "success") for k, o in zip(te_all.kind, te_all.outcome)]
        te = te_all.select(keep)
        if te.task != ds.task:
            raise ValueError(f"--test-data {test_data}: task {te.task!r}, the model's is {ds.task!r}")
        if te.sha256 == ds.sha256:
            raise ValueError(f"--test-data {test_data} is the training data set itself")
        from core.exceptions.evaluate import predict  # scikit-learn: as above
        m.meta.update(score_test=accuracy(predict(m, te.records), te.labels),
                      score_test_ft=accuracy(predict(m.fallback, te.records), te.labels), test_dataset_sha256=te.sha256,
                      test_protocol=te.meta.get("reconcell.protocol", ""), test_seed=te.meta.get("reconcell.seed"),
                      n_test=len(te), n_test_left_out=len(te_all) - len(te),
                      test_left_out=[lab.path() for lab, k in zip(te_all.labels, keep) if not k])
    m.meta.update(protocol=ds.meta.get("reconcell.protocol", ""))
    path = m.save(out)
    return {"model": str(path), "bytes": path.stat().st_size, **m.meta}


def _train(args) -> int:
    print(json.dumps(train(args.data, args.out, args.seed, args.test_data)))
    return 0


def _classify(args) -> int:
    # scikit-learn, pyarrow, the simulator: 16 s at import (see DEFAULT_MODEL), `classify` only
    from core.exceptions.context import PCTEnsemble
    from core.exceptions.dataset import load_dataset

    ds = load_dataset(args.data)
    m = PCTEnsemble.load(args.model, task=ds.task)
    n = len(ds) if args.limit is None else min(args.limit, len(ds))
    for i in range(n):
        c = m.classify(ds.records[i])
        print(json.dumps({"index": i, "kind": ds.kind[i], "truth": ds.labels[i].path(), **c.to_dict()}))
    return 0


def register(sub) -> None:
    d = sub.add_parser("dataset", help="generate a data set in simulation",
                       description="exceptions: the A.4 §3.2 peg-in-hole exception data set (180 entries "
                                   "+ novel kinds) as Parquet; with --task ring the A.4 §3.3 copper ring's "
                                   "(target errors, bad parts, successes: 180 entries).")
    d.add_argument("what", choices=["exceptions"], help="which data set")
    d.add_argument("--out", required=True, help="output directory")
    d.add_argument("--task", choices=["peg", "ring"], default="peg",
                   help="peg: peg-in-hole on the peg board (default); ring: the copper sliding ring")
    d.add_argument("--object", default=None, help="peg-in-hole object(s), comma-separated (default A)")
    d.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    d.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
    d.add_argument("--novel", type=int, default=None, help="peg-in-hole entries of kinds not trained on (default 12)")
    d.add_argument("--limit", type=int, default=None, help="only the first N cases (quick look)")
    d.add_argument("--protocol", choices=["cell", "paper"], default="cell",
                   help="peg-in-hole: cell (default) moves offset entries across their axis too and grasps "
                        "the peg off centre; paper: A.4 §3.2 as written (on the axis only, centred grasp)")
    d.set_defaults(func=_dataset)

    e = sub.add_parser("exceptions", help="train or apply the exception-context classifier")
    es = e.add_subparsers(dest="action", required=True)
    t = es.add_parser("train", help="train the PCT ensemble on a data set and save it")
    t.add_argument("--data", required=True, help="data set directory or .parquet file")
    t.add_argument("--out", default=str(DEFAULT_MODEL), help=f"model file (default {DEFAULT_MODEL})")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--test-data", default=None,
                   help="a held-out data set of the same task to score the trained model on (recorded as score_test)")
    t.set_defaults(func=_train)
    c = es.add_parser("classify", help="classify a data set's records with a saved model (JSON lines)")
    c.add_argument("--data", required=True)
    c.add_argument("--model", default=str(DEFAULT_MODEL))
    c.add_argument("--limit", type=int, default=None)
    c.set_defaults(func=_classify)


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="reconcell")
    register(p.add_subparsers(dest="command", required=True))
    return p.parse_args(argv)
