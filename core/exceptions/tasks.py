"""The tasks whose exceptions are classified (A.4 §3.2, §3.3): each one's class hierarchy
(core/exceptions/labels.py) and feature set (core/exceptions/features.py), by name.

``peg``: peg-in-hole on the peg board (scene tasks ``insertion_A`` … ``insertion_D``, the
``insertion`` skill); ``ring``: the copper sliding ring into its pallet (scene task ``ring``, the
``ring_insertion`` skill). A model is trained for one scene task (its metadata's ``task``) and
refused for another (core/exceptions/context.py ``PCTEnsemble.load``).
"""

from __future__ import annotations

from dataclasses import dataclass

from core.exceptions import labels as L
from core.exceptions.features import PEG_FEATURES, RING_FEATURES, FeatureSet


@dataclass(frozen=True)
class ContextTask:
    name: str
    hierarchy: L.Hierarchy
    features: FeatureSet
    skill: str


PEG = ContextTask("peg", L.PEG, PEG_FEATURES, "insertion")
RING = ContextTask("ring", L.RING, RING_FEATURES, "ring_insertion")
CONTEXT_TASKS = {t.name: t for t in (PEG, RING)}


def context_task(scene_task: str | None) -> ContextTask:
    """The context task of a scene task (``insertion_A`` → peg, ``ring`` → ring); None: peg."""
    if scene_task is None or scene_task.startswith("insertion"):
        return PEG
    if scene_task == "ring":
        return RING
    raise ValueError(f"no exception-context task for scene task {scene_task!r}; known: insertion_A…D, ring")
