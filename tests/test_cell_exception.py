"""The live cell files an exception record in the tick a skill fails (issue 9): state, F/T and
one camera frame, carried with the run's end event, so nothing has to be fetched later."""

import functools
import time

import numpy as np

from core.cell import Cell, CellConfig
from core.cell import commands as C
from core.exceptions.record import start_cell_record
from core.skills.registry import get_skill
from models.workcell import SceneConfig


def _run_to_end(cell: Cell, timeout: float = 120.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for ev in cell.poll_events():
            if ev.get("run_id") == 7:
                return ev
        time.sleep(0.02)
    raise AssertionError("the run did not end")


def _insert(scene: SceneConfig) -> dict:
    """One insertion of A in a fast cell: the run's end event."""
    cell = Cell(CellConfig(scene=scene, mode="fast", exception_recorder=start_cell_record))
    cell.start()
    try:
        spec = get_skill("insertion")
        cell.submit(C.StartProgram(program=functools.partial(spec.make_program, {"a_rz": 0.5}), run_id=7))
        return _run_to_end(cell)
    finally:
        cell.stop()


def test_a_failed_insertion_carries_its_exception_record():
    # the board moved 6 mm in x: the peg lands on the board and the 10 N search stop fires
    ev = _insert(SceneConfig.for_task("insertion_A").with_offset("peg_board", 0.006, 0.0))
    assert ev["status"] == "failed", ev["result"]
    rec = ev["exception"]
    assert rec is not None and rec["skill"] == "insertion"
    assert rec["reason"] == ev["result"]["failure_reason"]
    assert abs(rec["t"] - ev["t"]) < 0.05  # made at the stop, not later
    assert np.linalg.norm(rec["wrench_base"][:3]) > 5.0  # pressing on the board when it stopped
    hist = np.asarray(rec["ft_history_base"])
    assert hist.shape[1] == 7 and hist[-1, 0] - hist[0, 0] > 0.5  # about the last second of F/T
    fr = rec["frame"]
    assert fr is not None and np.isfinite(fr["depth"]).any()
    # the fixed cell camera's ROI, cast a chunk a tick after the stop, of the stop's instant
    assert fr["camera"] == "cell_d435i" and np.asarray(fr["parts"]).shape == (240, 320)
    assert (np.asarray(fr["parts"]) == 4).sum() > 3000  # the peg (core.exceptions.frame.PART_ID)
    # the skill aims at the nominal hole: the TCP stopped on its axis (the board, not the aim,
    # moved), on the board's surface instead of down in the hole
    dp = np.asarray(rec["dp_tcp_task"])
    assert np.hypot(dp[0], dp[1]) < 0.003
    assert abs(dp[2]) < 0.005


def test_a_succeeding_skill_files_no_record():
    ev = _insert(SceneConfig.for_task("insertion_A"))
    assert ev["status"] == "succeeded" and ev["exception"] is None


def _true_speed(sim) -> tuple[float, np.ndarray]:
    """The TCP's speed (m/s) and position (m, base) from the simulator's exact joint state (the
    sensed velocity carries ~0.5–1 mm/s of encoder noise, which is no measure of stopping)."""
    d = sim.robot.compute(sim.data.qpos[:7].copy(), sim.data.qvel[:7].copy())
    return float(np.linalg.norm(d.v_tcp[:3])), d.p_tcp.copy()


def test_a_failed_skill_is_held_still_within_50_ms():
    """Issue 10: exception → robot holding safely < 50 ms (sim). The cell installs the stop hold in
    the failing tick; pressing on the moved board, the arm springs back as the skill's force
    vanishes, and the hold must have it still (true TCP speed < 1 mm/s, and staying so) 50 ms
    later, within a fraction of a millimetre, at torques far inside the Panda's limits."""
    from core.control.joint_hold import STOP_HOLD
    from core.skills.runner import run_at_offset
    for dx, dy in ((0.006, 0.0), (-0.003, 0.004)):
        sim, prog = run_at_offset("insertion", {"a_rz": 0.5}, "insertion_A", "peg_board", dx, dy, 20000)
        assert prog.status() == "failed" and prog.failure_reason == "search_force_limit"
        sim.hold(STOP_HOLD)  # what Cell._finish does in the failing tick
        _, p0 = _true_speed(sim)
        v, travel, tau = [], [], []
        for _ in range(300):
            sim.tick()
            s, p = _true_speed(sim)
            v.append(s)
            travel.append(float(np.linalg.norm(p - p0)))
            tau.append(np.abs(sim.tau_cmd - sim.last_obs.dyn.g))
        v = np.asarray(v)
        assert v[49:].max() < 1e-3, (dx, dy, v[45:60])  # still from 50 ms on, for the next 250 ms
        assert max(travel) < 2e-4  # < 0.2 mm from where it stopped
        assert np.max(tau) < 10.0  # Nm above gravity (the Panda's wrist joints take 12 Nm)


def test_the_cell_stops_a_failed_skill_in_the_stop_hold():
    from core.control.joint_hold import STOP_HOLD, JointHold
    cell = Cell(CellConfig(scene=SceneConfig.for_task("insertion_A").with_offset("peg_board", 0.006, 0.0), mode="fast",
                           exception_recorder=start_cell_record))
    cell.start()
    try:
        spec = get_skill("insertion")
        cell.submit(C.StartProgram(program=functools.partial(spec.make_program, {"a_rz": 0.5}), run_id=7))
        assert _run_to_end(cell)["status"] == "failed"
        prog = cell._sim.program
        assert isinstance(prog, JointHold) and prog.params == STOP_HOLD
    finally:
        cell.stop()


def _insert_after_idle(idle_s: float) -> dict:
    """One insertion of A at −2 mm in x started after ``idle_s`` of sim time holding still."""
    scene = SceneConfig.for_task("insertion_A").with_offset("peg_board", -0.002, 0.0)
    cell = Cell(CellConfig(scene=scene, mode="fast", exception_recorder=start_cell_record))
    cell.start()
    try:
        deadline = time.monotonic() + 60
        while cell.snapshot().t < idle_s and time.monotonic() < deadline:
            time.sleep(0.01)
        spec = get_skill("insertion")
        cell.submit(C.StartProgram(program=functools.partial(spec.make_program, {"a_rz": 0.5}), run_id=7))
        return _run_to_end(cell)["exception"]
    finally:
        cell.stop()


def test_a_runs_noise_does_not_depend_on_the_idle_time_before_it():
    """The sensor noise restarts with each program (SensorModel.restart), so the same run after
    0 s and after ≈ 4 s of idling ends alike. Measured 2026-12-24 (−2 mm, idle 0 vs 6 s): the
    stop's TCP 4 µm and its wrench 0.2 N apart; before the restart, 0.66 mm and 0.93 N (the F/T
    bias walk and the stream's position both followed the idle ticks)."""
    a, b = _insert_after_idle(0.0), _insert_after_idle(4.0)
    assert a["reason"] == b["reason"]
    assert np.linalg.norm(np.subtract(a["p_tcp_base"], b["p_tcp_base"])) < 5e-5
    assert np.abs(np.subtract(a["wrench_base"], b["wrench_base"])[:3]).max() < 0.5
