"""The class hierarchies of exceptions (A.4 §3.7: peg-in-hole and the copper ring) and binary
label vectors.

Level 1: ``no_error``, ``x``, ``y`` (the axis of the error); level 2: ``x+ x- y+ y-`` (its
sign); level 3: ``x+1`` … ``y-10`` (its magnitude in mm). Axes and signs are those of the peg
board's offset in the robot base frame: ``x+6`` = the board sits 6 mm in +x of where the skill
believes it is. An example of class c also belongs to every ancestor of c.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEVEL2 = ("x+", "x-", "y+", "y-")
MAGNITUDES_MM = tuple(range(1, 11))
LEVEL3 = tuple(f"{s}{m}" for s in LEVEL2 for m in MAGNITUDES_MM)


class Hierarchy:
    """One task's class hierarchy: level 1 ``level1`` (the error-free class, the axes x and y,
    and for the ring a ``bad_part`` leaf), levels 2 and 3 the sign and the magnitude of an x or
    y error, the same for every task; ``CLASSES`` in label-vector order (parents first)."""

    def __init__(self, name: str, level1: tuple[str, ...]):
        self.name = name
        self.LEVEL1, self.LEVEL2, self.LEVEL3 = tuple(level1), LEVEL2, LEVEL3
        self.CLASSES = self.LEVEL1 + LEVEL2 + LEVEL3
        self.DEPTH = np.array([1] * len(self.LEVEL1) + [2] * len(LEVEL2) + [3] * len(LEVEL3))
        self.INDEX = {c: i for i, c in enumerate(self.CLASSES)}
        self.PARENT = {**{c: None for c in self.LEVEL1}, **{c: c[0] for c in LEVEL2}, **{c: c[:2] for c in LEVEL3}}

    def vector(self, lab: "Labels") -> np.ndarray:
        v = np.zeros(len(self.CLASSES))
        for c in (lab.l1, lab.l2, lab.l3):
            if c:
                if c not in self.INDEX:
                    raise ValueError(f"class {c!r} is not in the {self.name} hierarchy")
                v[self.INDEX[c]] = 1.0
        return v

    def __reduce__(self):  # pickles (models, worker processes) refer to the one instance by name
        return (hierarchy, (self.name,))


#: peg-in-hole (A.4 §3.2): no error, x, y
PEG = Hierarchy("peg-in-hole", ("no_error", "x", "y"))
#: the copper sliding ring (A.4 §3.3, §3.7): no error, bad part, x, y
RING = Hierarchy("ring", ("no_error", "bad_part", "x", "y"))
HIERARCHIES = {h.name: h for h in (PEG, RING)}


def hierarchy(name: str) -> Hierarchy:
    return HIERARCHIES[name]


# the peg-in-hole's, as module constants (the code written for it reads these)
LEVEL1, CLASSES, DEPTH, INDEX, PARENT = PEG.LEVEL1, PEG.CLASSES, PEG.DEPTH, PEG.INDEX, PEG.PARENT


@dataclass(frozen=True)
class Labels:
    l1: str
    l2: str = ""  # "" below a leaf (no_error has no sign) or for unknown kinds
    l3: str = ""

    def path(self) -> str:
        return " / ".join(x for x in (self.l1, self.l2, self.l3) if x)

    def vector(self, h: Hierarchy = PEG) -> np.ndarray:
        """(L,) binary label vector l_k (A.4 §3.7) over ``h.CLASSES`` (default the peg-in-hole's)."""
        return h.vector(self)


def labels_for_offset(dx: float, dy: float, along: str | None = None) -> Labels:
    """Labels of a board offset (dx, dy) in m, |·| rounded to whole mm: one of them zero, or
    ``along`` ("x" | "y") names the fault's axis and the other is a smaller offset across it
    (the data set's across-axis offset, which no class names)."""
    if along not in (None, "x", "y"):
        raise ValueError(f"along must be 'x', 'y' or None, got {along!r}")
    if along is not None:
        dx, dy = (dx, 0.0) if along == "x" else (0.0, dy)
    mx, my = round(dx * 1e3), round(dy * 1e3)
    if mx and my:
        raise ValueError(f"offset in both x and y ({dx}, {dy}) has no class in the hierarchy")
    if not mx and not my:
        return Labels("no_error")
    axis, mm = ("x", mx) if mx else ("y", my)
    if abs(mm) > MAGNITUDES_MM[-1]:
        raise ValueError(f"offset {mm} mm beyond the hierarchy's ±{MAGNITUDES_MM[-1]} mm")
    sign = "+" if mm > 0 else "-"
    return Labels(axis, axis + sign, f"{axis}{sign}{abs(mm)}")


def signed_mm(l3: str) -> tuple[str, int]:
    """``x-6`` → ("x", -6)."""
    return l3[0], int(l3[1:])


def estimated_offset(label_path: str | None, magnitude_m: float | None) -> np.ndarray | None:
    """The board offset (dx, dy, 0) m, base frame, the classifier's answer stands for: level 1
    names the axis (x or y), ``magnitude_m`` the signed offset along it (the continuous estimate).
    None when there is no such answer (no label, no_error, an unknown kind, no magnitude)."""
    axis = str(label_path or "").split(" / ")[0].strip()
    if axis not in ("x", "y") or magnitude_m is None or not np.isfinite(magnitude_m):
        return None
    out = np.zeros(3)
    out["xy".index(axis)] = float(magnitude_m)
    return out



def goal_base(board_xy, part_tool_xy, R_tcp_base: np.ndarray) -> np.ndarray:
    """Ground truth of where the TCP must go relative to the nominal target (x, y) m, base: the
    board's offset ``board_xy`` less the part's offset in the gripper ``part_tool_xy`` (tool x,
    y, turned into base axes by the TCP's rotation ``R_tcp_base``). For training and judging
    outcomes, never for deciding."""
    part = np.asarray(R_tcp_base, float).reshape(3, 3) @ np.array([part_tool_xy[0], part_tool_xy[1], 0.0])
    return np.asarray(board_xy, float)[:2] - part[:2]


def goal_offset_base(faults: dict | None, R_tcp_base: np.ndarray) -> np.ndarray | None:
    """:func:`goal_base` of an exception record's ``faults`` (the scene's fixture offsets and tool
    fault), for training the across estimate (core/exceptions/context.py AcrossRegression). None
    without a board offset."""
    offs = (faults or {}).get("fixture_offsets") or {}
    if "peg_board" not in offs:
        return None
    tf = (faults or {}).get("tool_fault") or {}
    return goal_base(offs["peg_board"], (tf.get("dx", 0.0), tf.get("dy", 0.0)), R_tcp_base)
