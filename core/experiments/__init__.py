"""The experiments harness: ``reconcell experiment NAME`` reproduces a paper experiment in
simulation and writes reports/NAME.md, reports/NAME.json and PNG figures.

OWNERSHIP: this package (core/experiments/), reports/ and tests/test_experiments.py belong to
the experiments helper. Other helpers (skills, control, estimation, models) please leave them
alone and ask for changes in your report; the experiments only *use* core.skills (the registry
and the programs) and core.cell.sim.Simulator, they never change them.

Experiments (see each module's docstring):

- ``bt-vs-fsm``  (bt_vs_fsm.py)   A.1 §III-A: BT insertion vs FSM baseline on object A
  (``bt-vs-fsm-table1``: the same, sampled around Table I exactly)
- ``wiping``     (wiping.py)      A.2 §V: wiping / exploration of the curved surface
- ``levering``   (constrained.py) A.3 §IV: levering a lid, randomised trials
- ``unscrewing`` (constrained.py) A.3 §IV: push-to-start unscrewing, randomised trials

Trials run in worker processes (``--workers``), each on a fresh headless Simulator; all random
choices come from a fixed seed per experiment, so a report is reproducible.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from core.experiments.index import write_index

#: name → (module, function); the function is called as f(trials, workers, out_dir) → dict
EXPERIMENTS: dict[str, tuple[str, str]] = {
    "bt-vs-fsm": ("core.experiments.bt_vs_fsm", "run"),
    "bt-vs-fsm-table1": ("core.experiments.bt_vs_fsm", "run_table1"),
    "bt-vs-fsm-learned-bt": ("core.experiments.bt_vs_fsm", "run_learned_bt"),
    "bt-vs-fsm-learned-fsm": ("core.experiments.bt_vs_fsm", "run_learned_fsm"),
    "wiping": ("core.experiments.wiping", "run"),
    "levering": ("core.experiments.constrained", "run_levering"),
    "unscrewing": ("core.experiments.constrained", "run_unscrewing"),
    "insertion-objects": ("core.experiments.insertion_objects", "run"),
    "exception-context": ("core.experiments.exception_context", "run_context"),
    "exception-generalisation": ("core.experiments.exception_context", "run_generalisation"),
    "exception-context-live": ("core.experiments.exception_context_live", "run_live"),
    "exception-context-ring": ("core.experiments.exception_context_ring", "run_ring"),
    "learning-insertion": ("core.experiments.learning_insertion", "run"),
    "transfer": ("core.experiments.transfer", "run"),
    "clearance-c": ("core.experiments.clearance_c", "run"),
    "task-energy": ("core.experiments.task_energy", "run"),
    "disassembly-hca": ("core.experiments.disassembly_hca", "run"),
}

REPORTS_DIR = Path(__file__).resolve().parents[2] / "reports"
README = REPORTS_DIR.parent / "README.md"


def get_experiment(name: str):
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    mod, fn = EXPERIMENTS[name]
    return getattr(importlib.import_module(mod), fn)


def main(args) -> int:
    """CLI entry (server/cli.py): args.name, args.trials (None: the paper's), args.workers."""
    run = get_experiment(args.name)
    trials = getattr(args, "trials", None)
    workers = getattr(args, "workers", 2) or 1
    if trials is not None and trials < 1:
        raise ValueError(f"--trials must be ≥ 1, got {trials}")
    if workers < 1:
        raise ValueError(f"--workers must be ≥ 1, got {workers}")
    out = Path(getattr(args, "out_dir", None) or REPORTS_DIR)
    run(trials=trials, workers=workers, out_dir=out)
    write_index(out, readme=README if out == REPORTS_DIR else None)
    return 0

