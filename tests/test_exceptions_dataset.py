"""The exception data set: the A.4 §3.2 plan, reproducible generation, Parquet round trip;
tool faults in the scene."""

import numpy as np
import pytest

from core.exceptions.dataset import DATASET_VERSION, generate, load_dataset, plan, run_case
from core.exceptions.labels import labels_for_offset
from models.tools import ToolFault
from models.workcell import SceneConfig, build_workcell


def test_plan_is_the_papers_180_plus_novel():
    cases = plan("A", seed=0, novel=12)
    main = [c for c in cases if c.kind in ("offset", "success")]
    assert len(main) == 180 and sum(c.kind == "success" for c in main) == 60
    def along(c):  # the fault's axis and its whole-mm offset along it
        return c.axis, round((c.dx if c.axis == "x" else c.dy) * 1e3)

    offs = sorted({along(c) for c in main if c.kind == "offset"})
    assert len(offs) == 40 and {a for a, _ in offs} == {"x", "y"}
    assert {abs(mm) for _, mm in offs} == set(range(1, 11))
    assert all(sum(1 for c in main if c.kind == "offset" and along(c) == o) == 3 for o in offs)
    # version 4: offset entries off their axis by ≤ 1 mm (≤ half the offset along) and grasped off
    # centre by ≤ 2 mm per axis; error-free entries neither
    off = [c for c in main if c.kind == "offset"]
    across = np.array([abs(c.dy if c.axis == "x" else c.dx) for c in off])
    main_mm = np.array([abs(c.dx if c.axis == "x" else c.dy) for c in off])
    assert np.all(across <= np.minimum(1e-3, 0.5 * main_mm) + 1e-12) and across.max() > 0.8e-3
    g = np.array([c.grasp[:2] for c in off])
    assert np.all(np.abs(g) <= 2e-3) and np.abs(g).max() > 1.8e-3 and len(np.unique(g[:, 0])) == len(off)
    assert all(c.grasp == (0,) * 5 and c.dx == c.dy == 0.0 for c in main if c.kind == "success")
    assert all(labels_for_offset(c.dx, c.dy, c.axis).l3 == f"{c.axis}{'+' if along(c)[1] > 0 else '-'}{abs(along(c)[1])}"
               for c in off)
    assert {c.kind for c in cases} - {"offset", "success"} == {"grasp", "deformed"}
    assert len({c.seed for c in cases}) == len(cases)
    assert [c.seed for c in plan("A", 0)] == [c.seed for c in cases]
    assert labels_for_offset(-0.006, 0.0).path() == "x / x- / x-6"
    assert labels_for_offset(-0.006, 0.0008, "x").path() == "x / x- / x-6"
    with pytest.raises(ValueError, match="both x and y"):
        labels_for_offset(-0.006, 0.0008)
    with pytest.raises(ValueError, match="along"):
        labels_for_offset(-0.006, 0.0, "z")


def test_generation_is_reproducible_and_round_trips(tmp_path):
    p1 = generate(tmp_path / "a", "A", seed=0, workers=1, limit=2, progress=False)
    d1 = load_dataset(tmp_path / "a")
    assert len(d1) == 2 and d1.labels[0].path() == "x / x- / x-10"
    assert d1.outcome == ["failed", "failed"] and d1.records[0].reason == "search_force_limit"
    again = run_case(plan("A", 0)[0])  # the same case from the same seed: the same entry
    np.testing.assert_array_equal(again["wrench_base"], d1.records[0].wrench_base)
    np.testing.assert_array_equal(np.asarray(again["frame_parts"]).reshape(d1.records[0].frame.parts.shape),
                                  d1.records[0].frame.parts)  # the fixed cell camera's ROI, 240 x 320
    assert p1.name == "exceptions_A.parquet"
    # repeats of one offset differ (start pose, grasp jitter, F/T noise)
    assert not np.allclose(d1.records[0].wrench_base, d1.records[1].wrench_base)
    assert d1.meta["reconcell.version"] == str(DATASET_VERSION) and d1.meta["reconcell.seed"] == "0"
    assert d1.records[0].frame.parts.shape == (240, 320)
    # the sensed part masks (what the features read) and the true ones (to judge) both stored
    fr = d1.records[0].frame
    np.testing.assert_array_equal(np.asarray(again["frame_parts_true"]).reshape(240, 320), fr.parts_true)
    assert np.any(fr.parts != fr.parts_true) and np.mean(fr.parts == fr.parts_true) > 0.9


def test_bad_input_is_refused_with_the_field(tmp_path):
    with pytest.raises(ValueError, match="--object"):
        generate(tmp_path, "Z", limit=1, progress=False)
    with pytest.raises(ValueError, match="--workers"):
        generate(tmp_path, "A", workers=0, limit=1, progress=False)
    with pytest.raises(ValueError, match="reconcell dataset exceptions"):
        load_dataset(tmp_path / "none.parquet")


def test_tool_faults_are_bounded_and_built_into_the_scene():
    for bad, field in [(dict(dx=0.02), "dx"), (dict(rz=0.5), "rz"), (dict(part="bent"), "part"),
                       (dict(part="deformed", bend=0.5), "bend"), (dict(part="wrong", wrong_object="Q"), "wrong_object")]:
        with pytest.raises(ValueError, match=field):
            ToolFault(**bad)
    with pytest.raises(ValueError, match="peg tools only"):
        SceneConfig.for_task("levering", tool_fault=ToolFault(dx=0.001))
    m0 = build_workcell(SceneConfig.for_task("insertion_A"))
    sc = SceneConfig.for_task("insertion_A").with_tool_fault(ToolFault(dx=0.003, dy=-0.002))
    m = build_workcell(sc.with_offset("peg_board", 0.001, 0.0))  # offsets keep the tool fault
    np.testing.assert_allclose(m.geom_pos[m.geom("peg").id][:2], m0.geom_pos[m0.geom("peg").id][:2] + [0.003, -0.002])
    np.testing.assert_allclose(m.site_pos[m.site("tcp").id], m0.site_pos[m0.site("tcp").id])  # TCP believed nominal
    md = build_workcell(SceneConfig.for_task("insertion_A", tool_fault=ToolFault(part="deformed", bend=0.1)))
    assert md.geom("peg_bent").id >= 0
    mw = build_workcell(SceneConfig.for_task("insertion_A", tool_fault=ToolFault(part="wrong", wrong_object="B")))
    assert mw.geom_type[mw.geom("peg").id] == 5  # a cylinder (B) where a box (A) was expected


def test_the_papers_protocol_is_the_cell_plan_on_its_axis_with_the_same_seeds():
    cell, paper = plan("A", 0), plan("A", 0, protocol="paper")
    assert [c.seed for c in cell] == [c.seed for c in paper]
    for c, p in zip(cell, paper):
        assert (c.kind, c.axis, c.repeat) == (p.kind, p.axis, p.repeat)
        if p.kind == "offset":
            assert (p.dx == 0.0) != (p.dy == 0.0) and p.grasp == (0.0,) * 5
            assert (c.dx if c.axis == "x" else c.dy) == (p.dx if p.axis == "x" else p.dy)
        else:
            assert (p.dx, p.dy, p.grasp, p.bend) == (c.dx, c.dy, c.grasp, c.bend)
    with pytest.raises(ValueError, match="--protocol must be one of cell, paper"):
        plan("A", 0, protocol="robot")
