"""The copper sliding ring (A.4 §3.3, issue 19): its model builds and steps stably, the
ring-insertion skill seats it nominally and fails with a recorded exception under a target error
and under a bad part, the data set's CLI refuses bad input, and the shipped ring model loads for
the ring and is refused for another task (and the peg's for the ring)."""

import mujoco
import numpy as np
import pytest

from core.cell.camera import CameraConfig
from core.cell.sim import SimOptions, Simulator
from core.exceptions.cli import DEFAULT_MODEL, RING_MODEL
from core.exceptions.context import ModelFileError, PCTEnsemble
from core.exceptions.frame import CELL_D435I
from core.exceptions.labels import PEG, RING, Labels, signed_mm
from core.exceptions.record import make_record
from core.skills.registry import get_skill, parse_params
from models.fixtures import PALLET_BASE, PALLET_LUG, PALLET_TOP, ring_seat_pose
from models.parts import RING as RING_PART
from models.tools import ToolFault
from models.workcell import SceneConfig, build_workcell


def seated_truth(sim) -> dict[str, float]:
    """Ground truth of a run's end, to judge it (the skill reads none, tests/test_skills_constrained.py): the ring base's bottom and each lug's tip
    height above the table, m, from the simulator's geoms."""
    m, d = sim.model, sim.data
    out = {}
    g = m.geom("ring_base").id
    out["base_bottom_z"] = float(d.geom_xpos[g][2] - m.geom_size[g][1])
    for k in (0, 1):
        g = m.geom(f"ring_ear_lug{k}").id
        R = d.geom_xmat[g].reshape(3, 3)
        out[f"lug{k}_tip_z"] = float(d.geom_xpos[g][2] - abs(R[2, 2]) * m.geom_size[g][2]
                                     - abs(R[2, 0]) * m.geom_size[g][0])
    return out


def _run(params=None, fault=None):
    scene = SceneConfig.for_task("ring")
    if fault is not None:
        scene = scene.with_tool_fault(fault)
    sim = Simulator(scene, SimOptions(camera=CameraConfig(rate_hz=0), record_telemetry=False))
    prog = get_skill("ring_insertion").make_program(parse_params("ring_insertion", params or {}))
    sim.set_program(prog)
    for _ in range(int((prog.t_max + 1.0) / sim.dt)):
        sim.tick()
        if prog.status() != "running" or sim.fault is not None:
            break
    return sim, prog


@pytest.mark.parametrize("fault", [None, ToolFault(part="deformed", bend=0.25)])
def test_the_ring_scene_builds_and_steps_stably(fault):
    scene = SceneConfig.for_task("ring")
    if fault is not None:
        scene = scene.with_tool_fault(fault)
    m = build_workcell(scene)
    assert m.nq == 9  # the arm's 7 and the two lugs' hinges
    for name in ("ring_base", "ring_wing0", "ring_ear_lug1", "ring_gripper_palm", "ring_screw3", "ring_mold_base"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name) >= 0, name
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, CELL_D435I.site) >= 0  # the fixed camera sees it
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    for _ in range(1500):  # gravity-compensated arm at rest: the sprung lugs must settle, not ring up
        d.qfrc_applied[:7] = d.qfrc_bias[:7]
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos)) and np.abs(d.qvel).max() < 1e-2
    assert np.abs(d.qpos[7:9]).max() < 5e-3  # the lugs sag by their own weight only (rad)


def test_the_ring_gripper_refuses_a_tilted_or_wrong_part():
    with pytest.raises(ValueError, match="ring gripper"):
        SceneConfig.for_task("ring").with_tool_fault(ToolFault(rx=0.05))


def test_nominal_ring_insertion_seats_the_base_and_both_lugs():
    sim, prog = _run()
    assert prog.status() == "succeeded", prog.failure_reason
    truth = seated_truth(sim)
    floor = PALLET_BASE + PALLET_LUG  # the seat's floor above the table
    assert abs(truth["base_bottom_z"] - floor) < 3e-4
    for k in (0, 1):  # each lug deep in its hole, below the seat floor
        assert truth[f"lug{k}_tip_z"] < floor - RING_PART.ear_below + 5e-4
    assert prog.result()["f_axial"] >= prog.params.f_seat


def test_a_target_error_fails_with_a_recorded_exception():
    sim, prog = _run({"target_dx": 0.003})
    assert prog.status() == "failed" and prog.failure_reason == "search_force_limit"
    assert seated_truth(sim)["base_bottom_z"] > PALLET_TOP - 2e-4  # the base rests on the seat's rim
    rec = make_record(sim, prog)
    assert rec.reason == "search_force_limit" and rec.skill == "ring_insertion"
    p_seat, _ = ring_seat_pose()
    assert np.allclose(rec.p_task_base - p_seat, [0.003, 0.0, 0.0])  # the skill's own (wrong) target
    fr = rec.frame
    assert fr.camera == CELL_D435I.name
    assert fr.mask_true("ears").sum() > 50 and fr.mask_true("mold").sum() > 1000  # lugs in view: not seated


def test_a_bad_part_fails_with_a_recorded_exception():
    sim, prog = _run(fault=ToolFault(part="deformed", bend=0.2))
    assert prog.status() == "failed" and prog.failure_reason == "search_force_limit"
    truth = seated_truth(sim)
    assert truth["lug0_tip_z"] > PALLET_TOP - 1e-3  # the bent lug stands on the pallet, outside its hole
    assert truth["base_bottom_z"] > PALLET_BASE + PALLET_LUG + 0.003  # the base ≥ 3 mm short of its floor
    rec = make_record(sim, prog)
    assert rec.faults["tool_fault"]["part"] == "deformed" and rec.frame.mask_true("ears").any()


def test_the_ring_hierarchy_has_bad_part_at_level_1():
    assert RING.LEVEL1 == ("no_error", "bad_part", "x", "y") and RING.PARENT["bad_part"] is None
    v = Labels("bad_part").vector(RING)
    assert v.sum() == 1 and v[RING.INDEX["bad_part"]] == 1
    with pytest.raises(ValueError, match="peg-in-hole"):
        Labels("bad_part").vector(PEG)


def test_the_ring_data_set_cli_refuses_bad_input(tmp_path, capsys):
    from server.cli import main

    assert main(["dataset", "exceptions", "--task", "ring", "--object", "D", "--out", str(tmp_path)]) == 2
    assert "--object is for the peg-in-hole task" in capsys.readouterr().err
    assert main(["dataset", "exceptions", "--task", "ring", "--novel", "3", "--out", str(tmp_path)]) == 2
    assert "no novel kinds" in capsys.readouterr().err
    assert main(["dataset", "exceptions", "--task", "ring", "--limit", "0", "--out", str(tmp_path)]) == 2
    assert "--limit must be ≥ 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["dataset", "exceptions", "--task", "bolt", "--out", str(tmp_path)])
    assert "invalid choice: 'bolt'" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing written


def test_the_shipped_ring_model_loads_for_the_ring_and_is_refused_for_another_task():
    m = PCTEnsemble.load(RING_MODEL, camera=CELL_D435I.name, task="ring")
    assert m.meta["task"] == "ring" and m.h is RING and "bad_part" in m.meta["classes"]
    assert m.fallback is not None and m.fallback.h is RING
    assert m.meta["n_train"] >= 150 and m.meta["dataset_sha256"]
    with pytest.raises(ModelFileError, match=r"context_ring\.joblib was trained for task 'ring', not "
                                             r"'insertion_A'.*--object A"):
        PCTEnsemble.load(RING_MODEL, task="insertion_A")
    with pytest.raises(ModelFileError, match=r"context_A\.joblib was trained for task 'insertion_A', not "
                                             r"'ring'.*--task ring"):
        PCTEnsemble.load(DEFAULT_MODEL, task="ring")


def test_the_shipped_ring_model_names_fresh_ring_exceptions():
    """Fresh failures made as the data set makes them (start and grasp jitter, the sensor model)
    from seeds none of its entries used: a bad part is a bad part, a −4 mm y error is y / y− /
    within ±1 mm of 4."""
    from core.exceptions.dataset import Case, plan_ring, simulate_case

    used = {c.seed for c in plan_ring(0)}
    m = PCTEnsemble.load(RING_MODEL, camera=CELL_D435I.name, task="ring")
    for case, want in ((Case(0, "ring", "bad_part", 0.0, 0.0, 0, 9_100_001, bend=-0.2), ("bad_part", "", None)),
                       (Case(0, "ring", "offset", 0.0, -0.004, 0, 9_100_002), ("y", "y-", -4))):
        assert case.seed not in used
        rec, lab, outcome, _ = simulate_case(case, case.seed)
        assert outcome == "failed" and lab.l1 == want[0]
        c = m.classify(rec)
        assert c.levels[0] == want[0] and c.levels[1] == want[1], c.path
        if want[2] is not None:
            assert abs(signed_mm(c.levels[2])[1] - want[2]) <= 1, c.path


def test_the_ring_experiments_split_and_all_entries_accuracy():
    from core.exceptions.context import Context
    from core.experiments.exception_context_ring import accuracy_all, split_80_20

    labels = [Labels("no_error")] * 10 + [Labels("bad_part")] * 10 + [Labels("x", "x+", "x+3")] * 5
    train, test = split_80_20(labels)
    assert len(test) == 2 + 2 + 1 and not set(train) & set(test) and len(train) + len(test) == len(labels)

    def ctx(l1, l2="", l3=""):
        return Context(" / ".join(v for v in (l1, l2, l3) if v), (l1, l2, l3), (1.0, 1.0, 1.0), None, False)
    preds = [ctx("no_error")] * 10 + [ctx("x", "x+", "x+3")] * 10 + [ctx("x", "x+", "x+4")] * 5
    a = accuracy_all(preds, labels)
    assert a["level2_all"] == 15 / 25 and a["level3_all"] == 10 / 25  # bad parts wrong at level 1 stay wrong


def test_the_ring_data_set_goes_through_the_record_pipeline_and_the_cli(tmp_path, capsys):
    """Two entries of ``reconcell dataset exceptions --task ring`` (the plan's first: x −10 mm)
    round-trip through Parquet with the ring's task, camera and part masks; ``exceptions classify``
    names them with the ring model and refuses the peg's default model for them."""
    import json

    from core.exceptions.dataset import load_dataset
    from server.cli import main

    assert main(["dataset", "exceptions", "--task", "ring", "--limit", "2", "--workers", "1",
                 "--out", str(tmp_path)]) == 0
    ds = load_dataset(tmp_path / "exceptions_ring.parquet")
    assert len(ds) == 2 and ds.task == "ring" and ds.kind == ["offset", "offset"]
    assert [lab.path() for lab in ds.labels] == ["x / x- / x-10"] * 2 and ds.outcome == ["failed"] * 2
    assert np.allclose(ds.offsets_m, [[-0.01, 0.0]] * 2)
    fr = ds.records[0].frame
    assert fr.camera == CELL_D435I.name and fr.mask("ears").any() and fr.mask("ring_base").any()
    assert ds.records[0].skill == "ring_insertion" and ds.records[0].faults["target_error"] == [-0.01, 0.0]
    capsys.readouterr()
    assert main(["exceptions", "classify", "--data", str(tmp_path), "--model", str(RING_MODEL)]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["levels"][0] for r in rows] == ["x", "x"] and [r["truth"] for r in rows] == ["x / x- / x-10"] * 2
    assert main(["exceptions", "classify", "--data", str(tmp_path)]) == 2  # the default: the peg board's model
    assert "trained for task 'insertion_A', not 'ring'" in capsys.readouterr().err


def test_the_servers_peg_model_does_not_name_a_ring_exception():
    """The server's exception service loads the peg board's model; a ring's exception keeps its
    record and gets no peg-in-hole context, with the reason in words (another hierarchy and
    features), while a peg record is still classified."""
    from server.services import exceptions as X

    sim, prog = _run({"target_dy": 0.002})
    ring_rec = make_record(sim, prog).to_dict()
    svc = X.ExceptionService(door=None, db=None, model_path=DEFAULT_MODEL)
    svc.start()
    try:
        assert svc.model_ready.wait(120)
        ctx, feats, err, _ = svc.classify(ring_rec)
        assert ctx is None and feats is None and "peg task, not skill 'ring_insertion'" in err
        peg = dict(ring_rec, skill="insertion")  # the same record filed as a peg's: classified
        ctx, feats, err, _ = svc.classify(peg)
        assert err is None and ctx is not None and feats
    finally:
        svc.stop()
