"""How much yaw between peg and hole the insertion absorbs alone (issue 20's "fixture yaw up to
±3°", which the exception campaign does not inject: server/loop_experiments.py states these
figures next to its numbers). The part turned in the gripper by ``rz`` about its own axis is the
same relative yaw as the board turned under a centred peg. Measured 2026-12-24, seed 123: A (a
35 × 25 mm box, 0.1 mm clearance, no chamfer) fails already at ±0.5° — its corners move 0.15 mm,
more than the clearance, and the wiggle's a_rz does not turn it back —; D (the 8 mm key) goes in
at ±1° and fails at ±2°. A yawed fixture therefore needs a rotational correction in the loop
(the skill's target yaw, the strategy's end yaw, the operator turning the tool)."""

import math

import pytest

from core.exceptions.dataset import Case, simulate_case


@pytest.mark.parametrize("obj, deg, goes_in", [("A", 0.0, True), ("A", 0.5, False), ("A", -0.5, False), ("D", 1.0, True),
                                               ("D", -1.0, True), ("D", 2.0, False), ("D", -2.0, False)])
def test_relative_yaw_the_insertion_absorbs(obj, deg, goes_in):
    rec, _, outcome, _ = simulate_case(Case(0, obj, "grasp", 0.0, 0.0, 0, 123, (0, 0, 0, 0, math.radians(deg))), 123)
    assert (outcome == "succeeded") == goes_in, (obj, deg, outcome, rec.reason)
