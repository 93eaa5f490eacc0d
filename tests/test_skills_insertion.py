"""Insertion skill (A.1): tree shape, eq. 3, parameter validation, and runs in the simulator."""

import numpy as np
import pytest
from py_trees.common import Status

from core.cell.camera import CameraConfig
from core.cell.sim import SimOptions, Simulator
from core.skills.insertion import InsertionSkill, wiggle_wrench_ee
from core.skills.insertion_params import InsertionParams
from core.skills.registry import SKILLS, SkillInputError, get_skill, parse_params
from models.workcell import SceneConfig

#: Table I's a_rz = 3.2 Nm twists the rigidly held 35x25 mm box against the walls of its 0.1 mm
#: hole hard enough (corner forces ≈ 70 N, μ = 0.5) that it only creeps (33 mm in 30 s, measured);
#: the simulator runs use a 0.5 Nm twist, everything else as Table I.
SIM_FEASIBLE = {"a_rz": 0.5}


def _depth(node, d=1):
    return max([d] + [_depth(c, d + 1) for c in node.children])


def test_bt_has_the_shape_of_fig2():
    p = InsertionSkill(InsertionParams())
    assert _depth(p.root) == 5
    assert [c.name for c in p.root.children] == ["Approach", "Contact", "Repeat"]
    loop = p.root.children[2].children[0]
    assert [c.name for c in loop.children] == ["Fallback", "Push"]
    assert [c.name for c in loop.children[0].children] == ["Aligned?", "Wiggle"]
    fsm = InsertionSkill(InsertionParams(method="fsm"))
    assert [c.name for c in fsm.root.children] == ["Approach", "Contact", "Wiggle"]


def test_wiggle_is_eq3_with_constant_push():
    p = InsertionParams()
    t = 0.37
    w = wiggle_wrench_ee(p, t)
    assert w[0] == pytest.approx(p.a_x * np.sin(2 * np.pi * p.f_x * t + p.phi_x))
    assert w[4] == pytest.approx(p.a_ry * np.sin(2 * np.pi * p.f_ry * t + p.phi_ry))
    assert w[2] == p.a_z == wiggle_wrench_ee(p, 5.0)[2]


def test_defaults_are_table_i():
    p = InsertionParams()
    assert (p.K_xyz, p.K_r, p.a_x, p.a_y, p.a_z) == (523.907, 24.984, 1.792, 2.360, 4.931)
    assert (p.a_rx, p.a_ry, p.a_rz, p.f_rz, p.phi_ry) == (0.766, 0.906, 3.228, 0.143, 0.610)


def test_bad_parameters_name_the_parameter_and_range():
    with pytest.raises(SkillInputError, match=r"K_xyz.*\[10\.0, 5000\.0\]"):
        parse_params("insertion", {"K_xyz": 1e5})
    with pytest.raises(SkillInputError, match=r"object.*A, B, C, D"):
        parse_params("insertion", {"object": "E"})
    with pytest.raises(SkillInputError, match="bogus"):
        parse_params("insertion", {"bogus": 1})
    with pytest.raises(SkillInputError, match="known skills: .*insertion"):
        get_skill("juggling")


def test_registry_entries():
    for name in ("insertion", "insertion_fsm"):
        spec = SKILLS[name]
        assert spec.params_model.model_config["extra"] == "forbid"
        for f in spec.params_model.model_fields.values():
            assert f.description
    p = parse_params("insertion_fsm", {"object": "C"})
    assert p.method == "fsm" and SKILLS["insertion_fsm"].scene_for(p) == "insertion_C"
    assert SKILLS["insertion"].make_program({"object": "B"}).name == "insertion"


def _run(params: dict, offset=None, max_s=20.0):
    scene = SceneConfig.for_task(f"insertion_{params.get('object', 'A')}")
    if offset is not None:
        scene = scene.with_offset("peg_board", *offset)
    sim = Simulator(scene, SimOptions(camera=CameraConfig(rate_hz=0)))
    prog = InsertionSkill(InsertionParams(**params))
    sim.set_program(prog)
    nodes = set()
    for _ in range(int(max_s * 1000)):
        sim.tick()
        nodes.add(sim.last_info["bt_node"].split("/")[-1])
        if prog.status() != "running" or sim.fault is not None:
            break
    assert sim.fault is None
    return prog, nodes


def test_nominal_insertion_of_A_succeeds_in_sim():
    prog, nodes = _run(SIM_FEASIBLE)
    r = prog.result()
    assert r["outcome"] == "succeeded", r
    assert r["depth"] >= 0.040 and r["d_final"] < 1e-3
    assert {"Approach", "Contact", "Wiggle"} <= nodes
    assert any(s == "Unstuck" for _, s in r["events"])
    assert 3.0 < r["t_exe"] < 20.0 and r["energy"] > 0
    assert prog.root.status == Status.SUCCESS


def test_bt_stops_wiggling_when_aligned_and_beats_the_fsm():
    """A.1 Fig. 3: same parameters, the BT pushes once aligned (T2) and finishes before the FSM
    (deterministic simulation: 7.28 s vs 7.90 s measured)."""
    bt, nodes = _run(SIM_FEASIBLE)
    fsm, _ = _run({**SIM_FEASIBLE, "method": "fsm"})
    rb, rf = bt.result(), fsm.result()
    assert rb["outcome"] == rf["outcome"] == "succeeded"
    assert "Push" in nodes and any(s == "Aligned" for _, s in rb["events"])
    assert rb["t_exe"] < rf["t_exe"]


def test_key_D_goes_in_with_the_fsm_too():
    prog, _ = _run({**SIM_FEASIBLE, "object": "D", "method": "fsm"})
    r = prog.result()
    assert r["outcome"] == "succeeded", r
    assert r["depth"] >= 0.022


def test_five_mm_fixture_offset_makes_it_fail():
    prog, _ = _run(SIM_FEASIBLE, offset=(0.005, 0.0))
    r = prog.result()
    assert r["outcome"] == "failed"
    assert r["failure_reason"] in ("search_force_limit", "force_limit", "timeout")
    assert r["depth"] < 0.002  # it never got into the hole
