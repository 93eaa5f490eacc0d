"""py_trees nodes for a tree ticked at 1 kHz: ``Leaf``, the base of the skills' actions and
conditions, and the ``Repeat`` decorator, whose ``tick`` / ``stop`` / ``update`` skip the strings
py_trees builds on every call.

py_trees 2.6 formats a debug message in every ``tick`` and ``stop``, builds ``list(Status)`` to
check each result, and ``Repeat.update`` writes a feedback message, whatever the log level. In
the insertion tree (A.1 Fig. 2) that is 8 µs of its 15 µs a tick (``reconcell bench tree``, side
by side, 2026-12-22, quiet); a whole trial ticks in ≈ 100 µs and its goal is 10× real time. The lifecycle is
py_trees' own: ``initialise`` when not RUNNING, ``update``, ``stop`` (→ ``terminate``) on a
terminal status, then yield; ``tests/test_skills_nodes.py`` drives both kinds through the same
random results and compares every call and status. With py_trees' log level at DEBUG the
library's methods run, messages and all. ``feedback_message`` is not written at INFO level
(nothing here reads it).
"""

from __future__ import annotations

import typing

import py_trees
from py_trees import logging as _log
from py_trees.common import Status

#: the statuses as module constants, for the code that runs every tick: looking up an Enum's
#: member costs 0.13 µs on Python 3.11, a global 0.01 µs (measured)
RUNNING, SUCCESS, FAILURE, INVALID = Status.RUNNING, Status.SUCCESS, Status.FAILURE, Status.INVALID
_INFO = _log.Level.INFO


def _settle(node: py_trees.behaviour.Behaviour) -> None:
    """The end of a tick, as py_trees': ``update``; a result that is not a Status makes the node
    INVALID (a type test, as an Enum with members has no subclasses; membership in a set of them
    hashes in Python); ``stop`` on a terminal status; then the status."""
    status = node.update()
    if type(status) is not Status:
        node.logger.error(f"A behaviour returned an invalid status, setting to INVALID [{status}][{node.name}]")
        status = INVALID
    if status != RUNNING:
        node.stop(status)
    node.status = status


class Leaf(py_trees.behaviour.Behaviour):
    """An action or condition of a skill's tree: subclasses implement ``update`` (and optionally
    ``initialise`` / ``terminate``) as for any py_trees behaviour."""

    def tick(self) -> typing.Iterator[py_trees.behaviour.Behaviour]:
        if _log.level < _INFO:  # py_trees' own test for its debug messages
            yield from super().tick()
            return
        if self.status != RUNNING:
            self.initialise()
        _settle(self)
        yield self

    def stop(self, new_status: Status) -> None:
        if _log.level < _INFO:
            super().stop(new_status)
            return
        self.terminate(new_status)
        self.status = new_status
        self.iterator = self.tick()


class Repeat(py_trees.decorators.Repeat):
    """py_trees' Repeat: RUNNING until the child's ``num_success``-th success (SUCCESS), FAILURE
    as soon as the child fails."""

    def tick(self) -> typing.Iterator[py_trees.behaviour.Behaviour]:
        if _log.level < _INFO:
            yield from super().tick()
            return
        if self.status != RUNNING:
            self.initialise()
        yield from self.decorated.tick()
        _settle(self)
        yield self

    def update(self) -> Status:
        if _log.level < _INFO:
            return super().update()
        child = self.decorated.status
        if child == FAILURE:
            return FAILURE
        if child == SUCCESS:
            self.success += 1
            return SUCCESS if self.success == self.num_success else RUNNING
        return RUNNING
