"""The HCA task's parts without the API (issue 22): the device's bounds and mechanisms, the step
loop's decisions (strategy, operator, retry baseline) on a scripted executor, the task-step
knowledge base, and one device's sequence in the simulator."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from core.tasks import hca
from core.tasks.knowledge import TaskKnowledge
from core.tasks.operator import PersonOperator
from models.devices.hca import (DAMAGE_FORCE, DEVICE_ORIGIN, LOCK_FACTOR, MISPLACE_MAX, RANDOM_XY, RANDOM_YAW, VARIANTS, DeviceConfig,
                                battery_pose, pin_pose, rack_slot, randomise)
from models.workcell import SceneConfig, build_workcell


def test_device_bounds_are_checked_in_their_units():
    with pytest.raises(ValueError, match="±2 mm"):
        DeviceConfig(dx=0.003)
    with pytest.raises(ValueError, match="±3°"):
        DeviceConfig(yaw=math.radians(4))
    with pytest.raises(ValueError, match=r"\[0.7, 1.3\]"):
        DeviceConfig(latch_scale=1.5)
    with pytest.raises(ValueError, match="±12 mm"):
        DeviceConfig(misplaced=(0.02, 0.0))
    with pytest.raises(ValueError, match="known: A, B"):
        DeviceConfig(variant="C")
    with pytest.raises(ValueError, match="rack holds"):
        rack_slot("wiper")
    rng = np.random.default_rng(1)
    for _ in range(50):
        d = randomise("B", rng)
        assert abs(d.dx) <= RANDOM_XY and abs(d.yaw) <= RANDOM_YAW and 0.7 <= d.latch_scale <= 1.3
    assert DeviceConfig(misplaced=(MISPLACE_MAX, 0), latch_stuck=True).label() == "HCA A [misplaced, latch_stuck]"


def test_variants_differ_and_the_scene_carries_the_device():
    a, b = VARIANTS["A"], VARIANTS["B"]
    assert a.top != b.top and a.latch_torque < b.latch_torque and a.lever_arm != b.lever_arm
    d = DeviceConfig("B", dx=0.001, yaw=0.02, pin_released=True, lid_off=True)
    m = build_workcell(SceneConfig(tool="suction", fixtures=("hca",), device=d))
    assert np.allclose(m.body("hca").pos, np.array(DEVICE_ORIGIN) + [0.001, 0.0, 0.0])  # where the config puts it
    assert np.allclose(pin_pose("B")[0], np.array(DEVICE_ORIGIN) + [b.pin_x, 0.0, b.top - 0.006])  # nominal
    assert "hca_lid" not in [m.body(i).name for i in range(m.nbody)]  # levered open and taken off
    assert battery_pose("B")[0][2] > battery_pose("A")[0][2]
    with pytest.raises(ValueError, match="'hca' fixture"):
        SceneConfig(tool="lever", fixtures=("lid",), device=d)


def test_the_latch_holds_until_the_pin_releases_it():
    from core.cell.sim import SimOptions, Simulator
    sim = Simulator(SceneConfig(tool="pusher", fixtures=("hca",), device=DeviceConfig("A", latch_scale=1.0)),
                    SimOptions(record_telemetry=False))
    rt = next(f for f in sim._fixtures if type(f).__name__ == "HCARuntime")
    assert rt.latch_torque() == pytest.approx(VARIANTS["A"].latch_torque * LOCK_FACTOR)
    sim.data.qpos[sim.model.joint("hca_pin").qposadr[0]] = VARIANTS["A"].pin_travel
    sim.run(5)
    assert rt.pin_released and rt.latch_torque() == pytest.approx(VARIANTS["A"].latch_torque)
    assert set(DAMAGE_FORCE) == {"battery", "lid", "pin", "housing"}


class Scripted:
    """An executor whose attempts succeed when their parameters satisfy ``ok(step, params)``."""

    def __init__(self, ok):
        self.ok, self.tool, self.began = ok, None, []

    def mount(self, tool):
        self.tool = tool

    def begin(self, skill, params):
        self.began.append((skill, dict(params)))
        step = skill.removeprefix("hca_")
        if self.ok(step, params):
            return {"outcome": "succeeded", "failure_reason": None, "sim_time": 1.0}
        reason = {"gap": "gap_missed", "pin": "pin_stuck", "lever": "latch_stuck", "battery": "battery_stuck"}[step]
        return {"outcome": "failed", "failure_reason": reason, "phase_reached": "push", "sim_time": 1.0}

    def poll(self, h):
        return h

    def seen_offset(self, step):
        return (0.0, 0.007)


def _run(ex, kb, op, mode="loop"):
    root, loops = hca.build_tree("A", ex, kb, op, mode)
    root.setup_with_descendants()
    for _ in range(50):
        root.tick_once()
        if root.status.name != "RUNNING":
            break
    return root.status.name, loops


def test_the_loop_asks_the_operator_once_then_reuses_the_stored_correction():
    kb, op = TaskKnowledge(), PersonOperator("expert", seed=3)
    stuck = lambda step, p: step != "lever" or p["f_d"] > 16.0  # noqa: E731 - a latch that needs > 16 N
    status, loops = _run(Scripted(stuck), kb, op)
    assert status == "SUCCESS"
    lever = loops[2].record
    assert [a.resolution for a in lever.attempts] == [None, "operator"] and lever.interventions == 1
    assert lever.operator_time_s > 0
    assert [(c.step, c.context) for c in kb.corrections()] == [("lever", "latch_stuck")]
    status, loops = _run(Scripted(stuck), kb, op)  # the next device: the stored strategy, no operator
    lever = loops[2].record
    assert status == "SUCCESS" and [a.resolution for a in lever.attempts] == [None, "strategy"]
    assert lever.interventions == 0 and kb.uses()[-1].succeeded


def test_the_retry_baseline_gives_up_after_two_retries():
    ex = Scripted(lambda step, p: step != "battery")
    status, loops = _run(ex, None, None, mode="retry")
    assert status == "FAILURE"
    bat = loops[3].record
    assert [a.resolution for a in bat.attempts] == [None, "retry", "retry"] and bat.status == "failed"
    assert all(p == ex.began[-1][1] for s, p in ex.began if s == "hca_battery")  # the same parameters


def test_a_missed_gap_is_probed_around_the_stored_corrections():
    kb = TaskKnowledge()
    kb.add_correction("hca", "gap", "gap_missed", {"aim_dx": 0.0, "aim_dy": 0.007})
    probes = kb.probe_aims("gap", "gap_missed")
    assert len(probes) == 8 and all(math.hypot(*p) == pytest.approx(0.007) for p in probes)
    assert probes[0] == pytest.approx((0.0, 0.007), abs=1e-12)  # nearest to the corrections' direction first
    target = (-0.007, 0.0)  # this device is off the other way
    ex = Scripted(lambda step, p: step != "gap" or math.hypot(p.get("aim_dx", 0.0) - target[0], p.get("aim_dy", 0.0) - target[1]) < 0.003)
    status, loops = _run(ex, kb, None)
    gap = loops[0].record
    assert status == "SUCCESS" and all(a.resolution == "strategy" for a in gap.attempts[1:])
    assert gap.interventions == 0 and 2 <= len(gap.attempts) <= 9


def test_contexts_name_the_kind_of_failure():
    assert hca.context_of("gap", {"failure_reason": "pin_missed"}) == "pin_missed"
    assert hca.context_of("pin", {"failure_reason": "force_limit", "phase_reached": "push"}) == "pin_stuck"
    assert hca.context_of("lever", {"failure_reason": "no_contact", "phase_reached": "contact"}) == "slipped_off"
    assert hca.context_of("battery", {"failure_reason": "timeout", "phase_reached": "pull"}) == "battery_stuck"
    deep = {"failure_reason": "force_limit", "phase_reached": "push", "pin_travel_sensed": 0.0101}  # beside the pin
    assert hca.context_of("pin", deep) == "pin_slipped"
    assert hca.context_of("pin", {**deep, "pin_travel_sensed": 0.0013}) == "pin_stuck"
    with pytest.raises(KeyError, match="gap, pin, lever, battery"):
        hca.step_of("cut")


def test_later_steps_aim_where_the_gap_step_found_the_device():
    kb, op = TaskKnowledge(), PersonOperator("expert", seed=4)
    near = lambda p: math.hypot(p.get("aim_dx", 0.0), p.get("aim_dy", 0.0) - 0.007) < 0.004  # noqa: E731
    status, loops = _run(Scripted(lambda step, p: step not in ("gap", "pin") or near(p)), kb, op)
    gap, pin = loops[0].record, loops[1].record
    assert status == "SUCCESS" and gap.attempts[-1].resolution == "operator"
    assert len(pin.attempts) == 1 and pin.attempts[0].params["aim_dy"] == gap.attempts[-1].params["aim_dy"]


def test_an_operator_pushes_harder_than_the_attempt_that_failed():
    op = PersonOperator("expert", seed=0)
    a = op.answer("pin", "pin_stuck", {"f_d": 15.0}, (0.0, 0.0)).params["f_d"]
    b = op.answer("pin", "pin_stuck", {"f_d": a}, (0.0, 0.0)).params["f_d"]
    assert 15.0 * 1.7 <= a <= 15.0 * 2.1 and b > a


def test_every_step_runs_inside_the_task_energy_tank():
    """Headless, one nominal device: each step attempt is wrapped in D3.3 §3's tank
    (hca.STEP_TANK_E0 J): it draws from it and never empties it; a step given almost no energy
    stops with ``tanks_empty`` (the server's runs take E_tank0 the same way)."""
    r = hca.run_device(DeviceConfig("A"), TaskKnowledge(), None, mode="retry")
    assert r["success"] and r["battery_out"], r
    for s in r["steps"]:
        assert s["tank_min"] is not None and 0.05 < s["tank_min"] < hca.STEP_TANK_E0, s
        assert s["tank_drawn"] > 0.0 and s["tanks_emptied"] == 0, s
    ex = hca.HeadlessExecutor(DeviceConfig("A"))
    ex.mount("pusher")
    starved = ex.begin("hca_gap", hca.base_params("gap", "A", {"E_tank0": 0.06}))
    assert starved["outcome"] == "failed" and starved["failure_reason"] == "tanks_empty", starved
    assert starved["tank_e0"] == pytest.approx(0.06)


def test_the_shipped_step_context_model_is_used_only_where_it_beats_the_rule():
    """core/tasks/data holds the generated per-step data set (python -m core.tasks.context 30):
    retrained at load, a step's tree is kept only where its CV accuracy beats the rule's on the
    same attempts, and a kept tree names one of its step's contexts for a failed attempt."""
    from core.tasks import context
    rows = json.loads((context.DATA / "hca_context_dataset.json").read_text())
    trained = context.train(rows)
    model = context.load()
    better = {k for k, v in trained.items() if v["cv_accuracy"] > v["rule_accuracy"]}
    assert model is not None and set(model.trees) == better and better  # battery, as generated
    for step in better:
        failed = [r for r in rows if r["step"] == step and r["label"] != "ok"]
        assert failed
        tree = model.trees[step]
        hits = sum(str(tree.predict(np.array(r["x"])[None, :])[0]) == r["label"] for r in failed)
        assert hits / len(failed) > 0.8, (step, hits, len(failed))


def test_a_strategy_is_built_from_corrections_of_the_same_variant():
    kb = TaskKnowledge()
    kb.add_correction("hca", "lever", "latch_stuck", {"f_d": 20.0}, variant="A")
    kb.add_correction("hca", "lever", "latch_stuck", {"f_d": 21.0}, variant="A")
    assert kb.strategy_for("lever", "latch_stuck", "B").params["f_d"] == pytest.approx(20.5)  # none of B's: all
    assert kb.strategy_for("lever", "latch_stuck", "B").variant is None
    kb.add_correction("hca", "lever", "latch_stuck", {"f_d": 28.0}, variant="B")
    st = kb.strategy_for("lever", "latch_stuck", "B")
    assert st.params["f_d"] == 28.0 and st.variant == "B" and st.n_corrections == 1
    assert kb.strategy_for("lever", "latch_stuck", "A").params["f_d"] == pytest.approx(20.5)
    assert kb.strategy_for("lever", "latch_stuck").n_corrections == 3


def test_the_loop_stores_the_variant_with_the_operators_correction():
    kb, op = TaskKnowledge(), PersonOperator("expert", seed=3)
    status, _ = _run(Scripted(lambda step, p: step != "lever" or p["f_d"] > 16.0), kb, op)
    assert status == "SUCCESS" and [c.variant for c in kb.corrections()] == ["A"]


def test_a_knowledge_base_from_before_variants_opens_and_gains_the_column(tmp_path):
    import sqlite3
    url = f"sqlite:///{tmp_path / 'kb.sqlite'}"
    with sqlite3.connect(tmp_path / "kb.sqlite") as c:  # the table as the version before made it
        c.execute("CREATE TABLE kb_task_corrections (id INTEGER PRIMARY KEY, task VARCHAR(32), step VARCHAR(32), "
                  "context VARCHAR(32), params JSON, operator VARCHAR(64), operator_time_s FLOAT, created_at DATETIME)")
        c.execute("INSERT INTO kb_task_corrections (task, step, context, params, operator, operator_time_s) "
                  "VALUES ('hca', 'lever', 'latch_stuck', '{\"f_d\": 22.0}', 'x', 1.0)")
    kb = TaskKnowledge(url)
    assert [(r.variant, r.params) for r in kb.corrections()] == [(None, {"f_d": 22.0})]
    assert kb.strategy_for("lever", "latch_stuck", "B").params == {"f_d": 22.0}  # kept and still used
    kb.add_correction("hca", "lever", "latch_stuck", {"f_d": 25.0}, variant="B")
    assert kb.strategy_for("lever", "latch_stuck", "B").params == {"f_d": 25.0}
    kb.close()


def test_the_operator_sees_where_each_steps_target_is_with_the_devices_yaw():
    """The gap (the pin) sits pin_x in front of the device's origin: a yaw in the vise moves it
    sideways by about pin_x · yaw, which a person looking at the gap sees; the battery, nearer the
    origin, moves less."""
    d = DeviceConfig("B", dx=0.001, dy=-0.001, yaw=math.radians(3.0))
    gx, gy = hca.target_offset("gap", d)
    assert gx == pytest.approx(0.001 + VARIANTS["B"].pin_x * (math.cos(d.yaw) - 1), abs=1e-9)
    assert gy == pytest.approx(-0.001 + VARIANTS["B"].pin_x * math.sin(d.yaw), abs=1e-9)  # ≈ +2.9 mm
    assert abs(hca.target_offset("battery", d)[1]) < abs(gy)
    assert hca.HeadlessExecutor(d).seen_offset("pin") == (gx, gy)
    with pytest.raises(KeyError, match="steps of hca"):
        hca.target_offset("cut", d)


def test_an_operator_never_pushes_a_lever_past_what_the_lid_takes():
    from core.tasks.operator import PUSH_CAP
    op = PersonOperator("novice", seed=0)
    f = 14.0
    for _ in range(5):  # a lid that never opens: each answer harder than the last, up to the cap
        f = op.answer("lever", "latch_stuck", {"f_d": f}, (0.0, 0.0)).params["f_d"]
    assert f == PUSH_CAP["lever"] < DAMAGE_FORCE["lid"]


#: two devices of the disassembly-hca sequence (seed 22, #30 and #35) where the sensed checks
#: once let a latched pin through: yawed in the vise, the pin sits 4.3 / 3.9 mm off its nominal place
EDGE_DEVICE = DeviceConfig("B", dx=0.0006876566013213491, dy=-0.0017114638260872926, yaw=-0.034484615940720026,
                           latch_scale=1.2542423422834381)
RIM_DEVICE = DeviceConfig("B", dx=-0.0011840957630382483, dy=0.0008952286082890269, yaw=0.03907698818079952,
                          latch_scale=0.7227115509153594)


def _gap_then_pin(dev, aim, seed=1):
    ex = hca.HeadlessExecutor(dev, seed=seed)
    ex.mount("pusher")
    g = ex.begin("hca_gap", hca.base_params("gap", dev.variant, {"aim_dx": aim[0], "aim_dy": aim[1]}))
    p = ex.begin("hca_pin", hca.base_params("pin", dev.variant, {"aim_dx": aim[0], "aim_dy": aim[1]})) \
        if g["outcome"] == "succeeded" else None
    return g, p, ex.truth()


def test_a_pin_push_counts_only_when_a_touch_finds_the_pin_down():
    """Pushing the Ø6 mm pin with the Ø4 mm pusher on its edge (3.9 mm off its centre) took the
    tool 3.3–3.7 mm down while the pin stayed latched at 2.0–2.3 mm: the skill reported success
    and the lever then met a locked lid. With the check by touch, a pin step that succeeds has
    released the pin (truth, for judging), and the centred push still succeeds."""
    centre = hca.target_offset("pin", EDGE_DEVICE)
    g, p, truth = _gap_then_pin(EDGE_DEVICE, centre)
    assert p is not None and p["outcome"] == "succeeded" and truth["pin_released"] == 1.0, (g, p)
    assert p["pin_travel_sensed"] >= 0.0032 - 0.0005 and p["push_descent"] >= 0.0032
    edge = (-0.0032, -0.0032)  # the probe that seated on the pin's edge in disassembly-hca #30
    g, p, truth = _gap_then_pin(EDGE_DEVICE, edge)
    assert g["outcome"] == "succeeded", g
    assert p["outcome"] == "failed" and p["failure_reason"] == "pin_slipped" or truth["pin_released"] == 1.0, (p, truth)


def test_a_tool_that_slides_off_the_rim_and_pushes_the_pin_finds_it_done():
    """At the nominal aim the pusher first touches the gap's rim, then slides into the gap and,
    force-controlled, pushes the pin through. The gap step judges where the tool rests (on a pin
    about its travel down: found pushed), and the pin step that follows takes it as done."""
    g, p, truth = _gap_then_pin(RIM_DEVICE, (0.0, 0.0), seed=3)
    assert g["outcome"] == "succeeded" and g["pin_found_pushed"], g
    assert g["first_contact_residual"] < -0.004 < 0.003 < g["contact_residual"]  # touched the rim, rests low
    assert p["outcome"] == "succeeded" and p["pin_found_pushed"] and truth["pin_released"] == 1.0, p


def test_a_slipped_push_is_probed_around_its_aim():
    kb = TaskKnowledge()
    slipped = {"n": 0}

    centre = (hca.SLIP_PROBE_R * math.cos(math.pi / 3), hca.SLIP_PROBE_R * math.sin(math.pi / 3))

    def ok(step, p):  # the pin's centre is 2.5 mm off where the gap step seated, at 60°
        if step != "pin":
            return True
        return math.hypot(p.get("aim_dx", 0.0) - centre[0], p.get("aim_dy", 0.0) - centre[1]) < 1e-9

    class Slips(Scripted):
        def begin(self, skill, params):
            r = super().begin(skill, params)
            if skill == "hca_pin" and r["outcome"] == "failed":
                slipped["n"] += 1
                r["failure_reason"] = "pin_slipped"
            return r

    status, loops = _run(Slips(ok), kb, None)
    pin = loops[1].record
    assert status == "SUCCESS" and pin.interventions == 0
    assert [a.resolution for a in pin.attempts] == [None, "strategy", "strategy"]  # the ring's 2nd direction
    assert [a.context for a in pin.attempts[:-1]] == ["pin_slipped", "pin_slipped"]
