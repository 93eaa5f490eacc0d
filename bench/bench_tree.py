"""``reconcell bench tree``: what one tick of the insertion behaviour tree costs in py_trees, built
of the library's Behaviour and Repeat and of core.skills.nodes' Leaf and Repeat.

The tree is A.1 Fig. 2's as the skill builds it (core.skills.insertion.insertion_tree:
Insertion ─ Approach, Contact, Repeat ─ Loop ─ Fallback[Aligned?, Wiggle], Push) in the state
that takes most of a trial: Approach and Contact done, Aligned? failing, Wiggle running. The leaves' updates return a constant, so the figures are the tree's
own machinery, not the skill's work. The two kinds alternate in rounds (this machine's speed
varies from one second to the next); medians over the rounds. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import py_trees
from py_trees.common import Status

from core.skills.insertion import insertion_tree
from core.skills.nodes import FAILURE, RUNNING, SUCCESS, Leaf, Repeat


def _tree(base: type, repeat_cls: type) -> py_trees.behaviour.Behaviour:
    class Const(base):
        def __init__(self, name: str, result: Status):
            super().__init__(name)
            self.result = result

        def update(self) -> Status:
            return self.result

    root = insertion_tree([Const("Approach", SUCCESS), Const("Contact", SUCCESS)], Const("Aligned?", FAILURE),
                          Const("Wiggle", RUNNING), Const("Push", RUNNING), repeat_cls)
    root.setup_with_descendants()
    for _ in range(3):
        root.tick_once()
    return root


def _us_per_tick(root: py_trees.behaviour.Behaviour, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        root.tick_once()
    return (time.perf_counter() - t) / n * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="reconcell bench tree", description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9, help="alternating rounds (default 9)")
    ap.add_argument("--ticks", type=int, default=20000, help="ticks per round and kind (default 20000)")
    a = ap.parse_args(argv)
    if a.rounds < 1 or a.ticks < 1:
        ap.error("--rounds and --ticks must be at least 1")
    kinds = {"py_trees": _tree(py_trees.behaviour.Behaviour, py_trees.decorators.Repeat), "nodes": _tree(Leaf, Repeat)}
    us: dict[str, list[float]] = {k: [] for k in kinds}
    for _ in range(a.rounds):
        for k, root in kinds.items():
            us[k].append(_us_per_tick(root, a.ticks))
    med = {k: statistics.median(v) for k, v in us.items()}
    for k, v in us.items():
        print(f"{k:10s} {med[k]:6.2f} µs per tick (min {min(v):.2f}, max {max(v):.2f})")
    ratios = [b / a_ for a_, b in zip(us["py_trees"], us["nodes"])]
    print(f"nodes / py_trees, per round: median {statistics.median(ratios):.3f}")
    print(json.dumps({"tree_tick_us_py_trees": round(med["py_trees"], 2), "tree_tick_us_nodes": round(med["nodes"], 2),
                      "nodes_ratio": round(statistics.median(ratios), 3), "rounds": a.rounds}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
