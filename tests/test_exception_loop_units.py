"""Small pieces of the server's exception loop, without a server: the context the knowledge base
is queried with, the executed-path tracker, the operator's goal from the ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from core.cell.telemetry import TelemetryBuffer
from server.db import ExceptionRow
from server.loop_experiments import paired
from server.operator import SimulatedOperator, min_jerk
from server.services.episode import PathTracker
from server.services.strategies import context_of


def test_context_of_a_classified_and_an_unclassified_exception():
    row = ExceptionRow(context={"levels": ["x", "x-", "x-6"], "confidence": [0.99, 0.9, None],
                                "magnitude_m": -0.0058, "novel": False},
                       features={"ft_rx": 0.01, "ft_ry": None, "ft_rz0": 0.002, "pose_dx": 0.5})
    ctx = context_of(row)
    assert ctx.label_path == ("x", "x-", "x-6") and ctx.level2 == "x-"
    assert ctx.magnitude_m == pytest.approx(0.0058) and not ctx.novel
    np.testing.assert_allclose(ctx.ft_features, [0.01, 0.0, 0.002])  # F/T only; missing → 0
    assert ctx.confidences == (0.99, 0.9, 0.0)
    bare = context_of(ExceptionRow(context=None, features=None))
    assert bare.label_path == ("unclassified",) and bare.novel


def test_path_tracker_keeps_more_than_the_ring_and_restarts_per_run():
    tel = TelemetryBuffer(seconds=1.0, dt=0.001)
    tr = PathTracker()
    z14, z7, z6, eye = np.zeros(14), np.zeros(7), np.zeros(6), np.eye(3)
    for k in range(3000):  # 3 s through a 1 s ring, harvested every 0.1 s
        tel.write_tick(k * 1e-3, z14, z7, np.array([k * 1e-5, 0.0, 0.5]), z6, z6, eye, {})  # p_tcp moves
        if k % 100 == 99:
            tr.update(7, tel)
    p = tr.path(7, 0.0, 3.0)
    assert len(p) == pytest.approx(600, abs=2)  # every 5 ms over all 3 s
    assert p[0, 0] == pytest.approx(0.0) and p[-1, 0] == pytest.approx(0.02995, abs=1e-4)
    assert len(tr.path(7, 2.0, 2.5)) == pytest.approx(100, abs=2)
    tr.update(8, tel)  # another run: the path starts afresh
    assert tr.run_id == 8 and len(tr.path(7, 0, 3)) == 0


def test_operator_goal_from_the_ground_truth_less_the_shift_already_used():
    d = {"faults": {"fixture_offsets": {"peg_board": [-0.006, 0.0], "other": [0.0, 0.0]}},
         "params": {"target_dx": -0.004, "target_dy": 0.0}}
    np.testing.assert_allclose(SimulatedOperator.goal_shift(d), [-0.002, 0.0])
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0 and min_jerk(0.5) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="profile must be one of expert, novice"):
        SimulatedOperator("http://127.0.0.1:1", profile="robot")


def test_the_campaigns_paired_test_pools_the_seeds_on_the_baselines_faults():
    """server.loop_experiments.paired: per seed the baseline's faults against the full loop's same
    faults; discordant counts pooled; exact McNemar p (two-sided binomial)."""
    def arm(alone: dict, seed: int = 0):
        return {"seed": seed, "faults": [{"fault": k, "exceptions": 1, "resolved_alone": v} for k, v in alone.items()]}

    full0 = arm({0: False, 1: True, 2: True, 3: True, 4: False})
    full1 = arm({3: True, 4: True}, 1)
    arms = {"full/expert": full0, "context/expert": arm({2: False, 3: True, 4: True}),
            "full/expert/seed1": full1, "context/expert/seed1": arm({3: False, 4: False}, 1)}
    t = paired(arms, "context")
    assert (t["n"], t["only_full"], t["only_baseline"], t["seeds"]) == (5, 3, 1, [0, 1])
    assert t["mcnemar_p"] == pytest.approx(0.625)  # 2 · P(X ≤ 1), X ~ Bin(4, ½)
    assert paired(arms, "retry") is None
