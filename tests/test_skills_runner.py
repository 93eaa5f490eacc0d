"""Headless runner, live info, and the experiment harness (tiny sizes)."""

import json

import pytest

from core.cell.camera import CameraConfig
from core.cell.sim import SimOptions, Simulator
from core.experiments.bt_vs_fsm import run as bt_vs_fsm
from core.experiments.sampling import bounds, sample_table_i
from core.skills.registry import SKILLS, SkillInputError
from core.skills.runner import run_skill
from models.workcell import SceneConfig


def test_run_skill_prints_json_and_saves_a_plot(tmp_path, capsys):
    png = tmp_path / "ins.png"
    r = run_skill("insertion", {"t_max": 3.5}, json_out=True, plot=str(png))
    printed = json.loads(capsys.readouterr().out)
    assert printed["outcome"] == r["outcome"] == "failed" and r["failure_reason"] == "timeout"
    for k in ("t_exe", "max_force", "d_final", "energy", "tanks", "real_time_factor", "params"):
        assert k in printed
    assert png.stat().st_size > 10_000


def test_run_skill_rejects_bad_input():
    with pytest.raises(SkillInputError, match="known skills"):
        run_skill("welding", {})
    with pytest.raises(SkillInputError, match=r"B.*\[0\.0, 0\.045\]"):
        run_skill("levering", {"B": 1.0})


@pytest.mark.parametrize("skill, keys", [("insertion", ("bt_node", "contact_state", "zscore")),
                                         ("levering", ("bt_node", "rho_imp", "rho_c", "rho_frc")),
                                         ("wiping", ("bt_node", "rho_align", "rho_frc", "tank_imp", "tank_frc"))])
def test_live_info_each_tick(skill, keys):
    spec = SKILLS[skill]
    params = spec.params_model()
    sim = Simulator(SceneConfig.for_task(spec.scene_for(params)), SimOptions(camera=CameraConfig(rate_hz=0)))
    prog = spec.make_program(params)
    sim.set_program(prog)
    sim.run(50)
    info = sim.last_info
    for k in keys:
        assert k in info, (k, info)
    assert info["bt_node"].endswith("Approach")


def test_sampling_is_reproducible_and_inside_bounds():
    a, b = sample_table_i(20, seed=3), sample_table_i(20, seed=3)
    assert a == b and a != sample_table_i(20, seed=4)
    for s in a:
        for k, v in s.items():
            lo, hi = bounds(k)
            assert lo <= v <= hi


def test_bt_vs_fsm_harness_writes_reports(tmp_path):
    rep = bt_vs_fsm(n_trials=1, processes=1, t_max=3.0, out_dir=tmp_path)
    assert {r["method"] for r in rep["trials"]} == {"bt", "fsm"}
    assert rep["summary"]["bt"]["trials"] == 1
    for ext in ("md", "json", "png"):
        assert (tmp_path / f"bt-vs-fsm.{ext}").exists()
    assert "success rate" in (tmp_path / "bt-vs-fsm.md").read_text()
