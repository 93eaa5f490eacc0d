"""learning-insertion's run end to end on a fake roll-out (the real ones take hours): Table I
start, perturbed scenes, the checkpoint a stopped run continues from, the curves for the whole
task and the insertion phase, and the paired tests in the report."""

from __future__ import annotations

import json

import pytest

from core.experiments import learning_insertion as li
from core.learning import executors


def _fake(spec):
    """Succeeds when a_rz is below 2 N·m; the BT's insertion phase is 1 s shorter than the FSM's
    and shrinks with a_rz (something to learn and a difference to find)."""
    p = spec.params
    ok = p["a_rz"] < 2.0
    t_ins = 2.0 + p["a_rz"] + (0.0 if p["method"] == "bt" else 1.0) + 1e-3 * (spec.seed % 97)
    return {"outcome": "succeeded" if ok else "failed", "failure_reason": None if ok else "timeout",
            "t_exe": 3.0 + t_ins if ok else 15.0, "t_contact": 3.0, "d_mean": 0.01, "sim_time": 5.0,
            "offset": [spec.offset_half_range, 0.0], "seed": spec.seed, "update": spec.update, "k": spec.k}


@pytest.fixture
def fake(monkeypatch):
    seen = []

    def run(spec):
        seen.append(spec)
        return _fake(spec)

    monkeypatch.setattr(executors, "run_rollout", run)
    monkeypatch.setattr(executors, "warm", lambda: 0)
    monkeypatch.setenv("RECONCELL_LEARN_UPDATES", "3")
    monkeypatch.setenv("RECONCELL_LEARN_ROLLOUTS", "4")
    monkeypatch.setenv("RECONCELL_LEARN_EVAL", "3")
    monkeypatch.setattr(li, "SD0", 0.3)  # so the fake's a_rz moves within 3 updates
    return seen


def test_run_from_table1_perturbed_checkpointed_and_paired(tmp_path, fake):
    d = li.run(trials=2, workers=1, out_dir=tmp_path)
    assert d["sizes"]["repeats_done"] == 2
    assert all(s.params["a_rz"] != 0.5 for s in fake)  # Table I's 3.228 N·m is the start, not 0.5
    assert {s.offset_half_range for s in fake} == {li.OFFSET}
    starts = [s for s in fake if s.params["a_rz"] == pytest.approx(3.228)]
    assert len(starts) >= 4 * 3  # Table I evaluated on the 3 scenes per object × method
    s = d["summary"]
    assert len(s["A_bt"]["cost_mean"]) == 3 and len(s["A_bt"]["insertion_cost_mean"]) == 3
    assert s["A_bt"]["start_success"] == 0.0
    cmp = s["A_bt_vs_fsm"]["t_insert"]
    if cmp["n"] == 2:  # both repeats' learned means succeeded somewhere: BT 1 s shorter, paired
        assert cmp["mean_diff"] == pytest.approx(-1.0, abs=0.5)
    md = (tmp_path / "learning-insertion.md").read_text()
    assert "52.9 %" in md and "Table I exactly" in md and f"±{1e3 * li.OFFSET:g} mm (x, y)" in md
    assert (tmp_path / "learning-insertion.png").stat().st_size > 5000

    # a rerun with more repeats runs only the new repeat's jobs (the rest from the checkpoint)
    n_before = len(fake)
    d2 = li.run(trials=3, workers=1, out_dir=tmp_path)
    new = fake[n_before:]
    assert d2["sizes"]["repeats_done"] == 3
    assert len(new) == 4 * (3 * 4 + 3)  # 4 jobs of 3 updates × K = 4, each evaluated on 3 scenes
    assert d2["runs"]["A_bt"][0] == d["runs"]["A_bt"][0]


def test_a_cut_checkpoint_line_and_other_sizes_are_ignored(tmp_path):
    path = tmp_path / "ck.jsonl"
    ck = li.Checkpoint(path, {"updates": 3})
    ck.add("start/A_bt", {"eval": []})
    with path.open("a") as f:
        f.write('{"fp": "' + ck.fp + '", "id": "job/A_bt/0", "da')  # killed mid-write
    assert set(li.Checkpoint(path, {"updates": 3}).done) == {"start/A_bt"}
    assert li.Checkpoint(path, {"updates": 10}).done == {}


def test_insertion_phase_cost_is_eq11_of_the_phase():
    r = {"outcome": "succeeded", "t_exe": 9.0, "t_contact": 3.0, "d_mean": 0.0}
    assert li.insertion_cost(r) == pytest.approx(6.0 / 15.0)
    f = {"outcome": "failed", "t_exe": 15.0, "t_contact": None, "d_mean": 0.0}
    assert li.insertion_cost(f) == pytest.approx(2.0)
    json.dumps(li.summarise({}))
