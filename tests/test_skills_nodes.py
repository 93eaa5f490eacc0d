"""core.skills.nodes' Leaf and Repeat tick as py_trees' own Behaviour and Repeat do: the same
initialise / update / terminate calls in the same order and the same statuses in every node, in
the insertion tree's shape (A.1 Fig. 2) driven by random leaf results, invalid results included;
at py_trees' DEBUG level it is the library's own methods that run."""

import random

import py_trees
import pytest
from py_trees.common import Status

from core.skills.nodes import Leaf, Repeat

LIBRARY = (py_trees.behaviour.Behaviour, py_trees.decorators.Repeat)
OURS = (Leaf, Repeat)

RESULTS = (Status.RUNNING, Status.SUCCESS, Status.FAILURE)


def _scripted(base):
    class Scripted(base):
        def __init__(self, name, script, log):
            super().__init__(name)
            self.script, self.log = script, log

        def initialise(self):
            self.log.append((self.name, "initialise"))

        def update(self):
            s = self.script.pop()
            self.log.append((self.name, "update", s))
            return s

        def terminate(self, new_status):
            self.log.append((self.name, "terminate", new_status))

    return Scripted


def _fig2_tree(kinds, seed: int, n_ticks: int, log: list, invalid_every: int = 0):
    rng = random.Random(seed)
    base, repeat_cls = kinds
    Scripted = _scripted(base)

    def script(name):
        out = []
        for k in range(4 * n_ticks):
            s = rng.choice(RESULTS)
            out.append("not a status" if invalid_every and k % invalid_every == 3 else s)
        return out

    leaves = {n: Scripted(n, script(n), log) for n in ("Approach", "Contact", "Aligned?", "Wiggle", "Push")}
    fallback = py_trees.composites.Selector("Fallback", memory=False,
                                            children=[leaves["Aligned?"], leaves["Wiggle"]])
    loop = py_trees.composites.Sequence("Loop", memory=False, children=[fallback, leaves["Push"]])
    repeat = repeat_cls("Repeat", child=loop, num_success=3)
    root = py_trees.composites.Sequence("Insertion", memory=True,
                                        children=[leaves["Approach"], leaves["Contact"], repeat])
    root.setup_with_descendants()
    return root


def _run(kinds, seed, invalid_every=0, n_ticks=300):
    log: list = []
    root = _fig2_tree(kinds, seed, n_ticks, log, invalid_every)
    statuses = []
    for _ in range(n_ticks):
        if root.status in (Status.SUCCESS, Status.FAILURE):
            root.stop(Status.INVALID)  # start over, as a resumed run does
        root.tick_once()
        statuses.append(tuple((n.name, n.status) for n in root.iterate()))
    return log, statuses


@pytest.mark.parametrize("seed", range(8))
def test_leaf_lifecycle_is_py_trees_own(seed):
    log_lib, st_lib = _run(LIBRARY, seed)
    log_leaf, st_leaf = _run(OURS, seed)
    assert len(log_lib) > 500
    assert {e[1] for e in log_lib} == {"initialise", "update", "terminate"}
    if seed != 1:  # the Repeat counts to its third success and ends there, or fails first
        assert {dict(s)["Repeat"] for s in st_lib} == set(Status)
    assert log_leaf == log_lib
    assert st_leaf == st_lib


def test_an_invalid_result_makes_the_leaf_invalid_as_in_py_trees():
    log_lib, st_lib = _run(LIBRARY, 11, invalid_every=5)
    log_leaf, st_leaf = _run(OURS, 11, invalid_every=5)
    assert any(e[1] == "update" and e[2] == "not a status" for e in log_lib)
    assert any(dict(s).get("Wiggle") == Status.INVALID or dict(s).get("Approach") == Status.INVALID
               for s in st_lib)
    assert (log_leaf, st_leaf) == (log_lib, st_lib)


def test_at_debug_level_the_library_methods_run(monkeypatch, capsys):
    monkeypatch.setattr(py_trees.logging, "level", py_trees.logging.Level.DEBUG)
    log_lib, st_lib = _run(LIBRARY, 3, n_ticks=20)
    lib_out = capsys.readouterr()
    log_leaf, st_leaf = _run(OURS, 3, n_ticks=20)
    leaf_out = capsys.readouterr()
    assert (log_leaf, st_leaf) == (log_lib, st_lib)
    text = leaf_out.out + leaf_out.err
    assert "Scripted.tick()" in text and "Scripted.stop(" in text
    assert text == lib_out.out + lib_out.err
