"""Levering and unscrewing (A.3) on the constraint-based UFIC, in the simulator."""

import pytest

from core.skills.registry import SkillInputError, parse_params
from core.skills.runner import simulate
from models.workcell import SceneConfig


def test_defaults_are_a3():
    lv = parse_params("levering", {})
    assert (lv.B, lv.omega, lv.f_d, lv.S_t, lv.S_min, lv.delta_c) == (0.04, 0.15, 12.0, 0.5, 1e-4, 0.7)
    us = parse_params("unscrewing", {})
    assert (us.f_d, us.S_t, us.S_min, us.delta_c, us.K_max_trans, us.K_max_rot) == (20.0, 3.5, 1e-4, 1.8, 1500.0, 200.0)
    with pytest.raises(SkillInputError, match=r"f_d.*\[0\.0, 40\.0\]"):
        parse_params("unscrewing", {"f_d": 50})


def test_levering_opens_the_lid():
    prog, r = simulate("levering", {}, record=True)
    assert r["outcome"] == "succeeded", r
    assert r["lid_angle"] > 0.35
    assert r["max_force_filtered"] < 20.0  # 12 N asked, latch gives at ≈ 7 N
    assert r["ee_angular_speed_mean"] < 0.05  # contact kept: the tool hardly turns (A.3 §IV)


def test_unscrewing_gets_the_screw_out_25_mm():
    prog, r = simulate("unscrewing", {}, record=True)
    assert r["outcome"] == "succeeded", r
    assert r["screw_rise"] >= 0.0249 and r["fixture_state"]["screw_rise"] >= 0.0249
    assert r["max_force_filtered"] < 30.0


def test_too_weak_a_push_never_starts_the_driver():
    """8 N stays below the driver's 10 N trigger: the screw must not move (an honest failure)."""
    prog, r = simulate("unscrewing", {"f_d": 8.0, "t_max": 12.0})
    assert r["outcome"] == "failed" and r["failure_reason"] == "timeout"
    assert r["screw_rise"] < 1e-3
