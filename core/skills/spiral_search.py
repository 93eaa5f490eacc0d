"""Spiral search for the hole entry with the peg pressed lightly on the board (issue 10).

The insertion of A.1 finds the hole with its wiggle (eq. 3) only from where Contact leaves the
peg: in this simulator the pressed peg does not slide under the wiggle's 1.8–2.4 N against
≈ 0.5 × 5 N of board friction, so a fresh insertion of A absorbs board offsets of ±0.1 mm only
(its 0.1 mm clearance; measured, core/skills/insertion_params.py). A resumed attempt — after an
exception strategy, whose estimate of the hole is good to a few tenths of a mm, or an operator's
correction — needs more than that. This is the search industrial peg-in-hole cells use for it:
an Archimedean spiral of the lateral target around the estimate, pitch about the clearance,
at constant path speed, with a light push along the hole axis, until the peg drops past the
board's surface (the hole), or the spiral passes its radius (the hole is not there).

Frames: base; the spiral lies in the plane normal to ``ctx.axis_in`` through ``ctx.p_hole``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from py_trees.common import Status

from core.skills.nodes import FAILURE, RUNNING, SUCCESS, Leaf


@dataclass(frozen=True)
class SpiralSearchParams:
    """radius m (the search gives up past it), pitch m (radial gain per turn), speed m/s (of the
    lateral target along the spiral), push N (along the hole axis), drop m (past where the peg
    touched that counts as found), stiffness N/m (lateral, stiff enough that board friction
    μ·push lags the peg behind the target by less than the pitch: 0.5 × 1.5 N / 3000 N/m =
    0.25 mm)."""

    radius: float
    pitch: float
    speed: float = 0.004
    push: float = 1.5
    drop: float = 0.0001
    stiffness: float = 5000.0

    def __post_init__(self):
        if not (self.radius > 0 and self.pitch > 0 and self.speed > 0 and self.push >= 0 and self.drop > 0):
            raise ValueError(f"spiral search needs radius, pitch, speed, drop > 0 and push ≥ 0, got {self}")


def _normal_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane normal to ``axis`` (base x projected first)."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - axis * float(ref @ axis)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


class SpiralSearch(Leaf):
    """After Contact: spiral the lateral target around ``ctx.p_hole``, pushing ``push`` N along
    ``ctx.axis_in``. SUCCESS once the TCP is ``drop`` m deeper than where the spiral started;
    then ``ctx.on_hole_found()`` (the skill re-centres its hole target on where the peg went
    in). FAILURE (``ctx.tree_failure = "search_exhausted"``) once the spiral's radius passes
    ``radius``. Reads ``ctx.spiral`` (SpiralSearchParams), ``ctx.depth()`` (m), ``ctx.t`` (s)."""

    def __init__(self, ctx, name: str = "SpiralSearch"):
        super().__init__(name)
        self.ctx = ctx

    def initialise(self) -> None:
        c, sp = self.ctx, self.ctx.spiral
        K = c.K_approach.copy()
        K[:3] = sp.stiffness
        c.impedance.set_stiffness(K)
        self.e1, self.e2 = _normal_basis(c.axis_in)
        self.depth0 = c.depth()
        self.theta = 0.0
        self.t_last = c.t

    def update(self) -> Status:
        c, sp = self.ctx, self.ctx.spiral
        d = c.depth()
        if d - self.depth0 > sp.drop:
            c.on_hole_found()
            return SUCCESS
        # constant path speed: dθ = v·dt / r, the centre taken at half a pitch's radius
        dt, self.t_last = c.t - self.t_last, c.t
        r = sp.pitch * self.theta / (2.0 * math.pi)
        self.theta += sp.speed * dt / max(r, 0.5 * sp.pitch)
        r = sp.pitch * self.theta / (2.0 * math.pi)
        if r > sp.radius:
            c.tree_failure = "search_exhausted"
            return FAILURE
        lateral = r * (math.cos(self.theta) * self.e1 + math.sin(self.theta) * self.e2)
        # the depth reference follows the peg: the push is the feed-forward alone, not a spring
        c.p_d = c.p_hole + lateral + d * c.axis_in
        c.R_d = c.approach_pose[1]
        c.twist_d = None
        c.F_ff_ee = [0.0, 0.0, sp.push, 0.0, 0.0, 0.0]  # EE z is axis_in (tool z down the hole)
        return RUNNING
