"""The runtime: modes, determinism, the command queue, reset/perturbation, the guard."""

import threading
import time

import numpy as np
import pytest

from core.cell import Cell, CellConfig, CommandError
from core.cell.cell import REALTIME_LEAD
from core.cell import commands as C
from core.cell.sim import Simulator
from models.workcell import SceneConfig


@pytest.fixture
def cell():
    c = Cell(CellConfig(mode="paused"))
    c.start()
    yield c
    c.stop()


def test_step_n_advances_exactly_n_ticks(cell):
    t0 = cell.snapshot().t
    snap = cell.step(250)
    assert snap.t == pytest.approx(t0 + 0.25, abs=1e-9)
    assert snap.loop.mode == "paused"


def test_step_n_is_deterministic():
    def trajectory():
        c = Cell(CellConfig(mode="paused"))
        c.start()
        try:
            c.step(10)
            c.submit(C.JointTorque(tau=[0, 5, 0, -3, 0, 1, 0], duration=0.2))
            c.step(150)
            c.submit(C.Push(body="panda_link7", wrench=[0, 10, 0, 0, 0, 0], duration=0.05))
            c.step(200)
            return np.array(c.telemetry.last(360, ["q", "tau"])["q"])
        finally:
            c.stop()

    a, b = trajectory(), trajectory()
    assert a.shape == (360, 7)
    assert np.ptp(a, axis=0).max() > 1e-3  # the commands did move the arm
    assert np.array_equal(a, b)


def _measured_rtf(mode: str, seconds: float = 1.0) -> float:
    """Sim time over wall time of a running cell, after a short warm-up."""
    c = Cell(CellConfig(mode=mode))
    c.start()
    try:
        time.sleep(0.3)
        s0, w0 = c.snapshot().t, time.perf_counter()
        time.sleep(seconds)
        s1, w1 = c.snapshot().t, time.perf_counter()
    finally:
        c.stop()
    return (s1 - s0) / (w1 - w0)


def _track_realtime(cell: Cell, seconds: float) -> tuple[float, float]:
    """Switch a paused cell to realtime and sample it for ``seconds``.

    Returns the largest lead of sim time over wall time, s, and the final sim/wall ratio. The
    anchor (wall, sim) is taken just before the switch and the loop anchors its schedule after
    it, so ``sim - sim_0 <= wall - wall_0 + REALTIME_LEAD + dt`` must hold at every sample
    whatever the machine's stalls: a catch-up after a stall only closes a lag, and a stale
    snapshot only lowers the left side.
    """
    cell.step(1)
    s0 = cell.snapshot().t
    w0 = time.perf_counter()
    cell.set_mode("realtime")
    lead = -np.inf
    while time.perf_counter() - w0 < seconds:
        lead = max(lead, (cell.snapshot().t - s0) - (time.perf_counter() - w0))
        time.sleep(0.005)
    return lead, (cell.snapshot().t - s0) / (time.perf_counter() - w0)


def test_realtime_mode_never_runs_ahead_and_keeps_up(cell):
    lead, ratio = _track_realtime(cell, seconds=2.0)
    assert lead <= REALTIME_LEAD + 2e-3, f"sim time ran {lead * 1e3:.1f} ms ahead of the wall clock"
    # on average it keeps up: this VM stalls threads for up to ~50 ms, which the ratio absorbs
    assert ratio == pytest.approx(1.0, abs=0.1)


def test_fast_mode_runs_faster_than_real_time():
    assert _measured_rtf("fast") > 2.0


def test_paused_mode_does_not_advance(cell):
    t0 = cell.snapshot().t
    time.sleep(0.2)
    assert cell.snapshot().t == t0


def test_queue_with_concurrent_producers(cell):
    """Four threads each submit 50 open-loop torque commands; none is lost or corrupted."""
    seen = []
    errors = []

    def producer(k):
        for i in range(50):
            try:
                cell.submit(C.ProgramInput(payload={"producer": k, "i": i}))
            except Exception as e:  # pragma: no cover - would fail the test below
                errors.append(e)

    class Recorder:
        name = "recorder"

        def start(self, obs): pass
        def tick(self, obs): return obs.dyn.g
        def status(self): return "running"
        def info(self): return {}
        def result(self): return {}
        def on_input(self, payload): seen.append((payload["producer"], payload["i"]))

    cell.submit(C.StartProgram(Recorder(), run_id="r1"))
    cell.step(1)
    threads = [threading.Thread(target=producer, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    cell.step(5)
    assert not errors
    assert len(seen) == 200
    for k in range(4):  # each producer's commands arrive in its own order
        assert [i for p, i in seen if p == k] == list(range(50))


def test_invalid_commands_are_refused_at_submission(cell):
    with pytest.raises(CommandError, match="finite"):
        cell.submit(C.JointTorque(tau=[0, 0, float("nan"), 0, 0, 0, 0]))
    with pytest.raises(CommandError, match="7 elements"):
        cell.submit(C.JointTorque(tau=[0, 0, 0]))
    with pytest.raises(CommandError, match="within"):
        cell.submit(C.JointTorque(tau=[0, 0, 0, 500, 0, 0, 0]))
    with pytest.raises(CommandError, match="unknown fixture"):
        cell.submit(C.PerturbFixture("nowhere", 0.01, 0.0))
    with pytest.raises(CommandError, match="mode must be one of"):
        cell.set_mode("warp")
    with pytest.raises(CommandError, match="n must be"):
        cell.step(0)
    with pytest.raises(CommandError, match="finite"):
        cell.submit(C.Push(body="tool", wrench=[0, 0, float("inf"), 0, 0, 0]))


def test_reset_and_perturbation_move_the_fixture():
    c = Cell(CellConfig(scene=SceneConfig(tool="peg_A", fixtures=("plate",)), mode="paused"))
    c.start()
    try:
        c.step(5)
        before = np.array(c.snapshot().body_poses["plate"][:3])
        c.submit(C.PerturbFixture("plate", 0.02, -0.01))
        snap = c.step(5)
        after = np.array(snap.body_poses["plate"][:3])
        assert np.allclose(after - before, [0.02, -0.01, 0.0], atol=1e-12)
        assert snap.scene["fixture_offsets"] == {"plate": [0.02, -0.01]}
        with pytest.raises(CommandError, match="not in the current scene"):
            c.submit(C.PerturbFixture("peg_board", 0.01, 0.0))
        c.submit(C.Reset(SceneConfig(tool="peg_A", fixtures=("plate",))))
        snap = c.step(5)
        assert np.allclose(snap.body_poses["plate"][:3], before)
        assert snap.t == pytest.approx(0.005, abs=1e-9)  # a reset starts a fresh simulation
    finally:
        c.stop()


def test_unstable_scene_stops_robot_and_reset_recovers(cell):
    # a 2 kN shove on the wrist: the arm is flung faster than the guard allows
    cell.submit(C.Push(body="panda_link7", wrench=[0, 2e3, 0, 0, 0, 0], duration=0.05))
    snap = cell.step(100)
    assert snap.fault is not None
    assert "speed" in snap.fault["reason"] or "velocity" in snap.fault["reason"]
    with pytest.raises(CommandError, match="reset"):
        cell.submit(C.JointTorque(tau=[0] * 7))
    # while stopped, the robot comes to rest (or is frozen) instead of flailing
    snap = cell.step(1500)
    assert snap.fault["frozen"] or np.abs(snap.dq).max() < 0.05
    cell.submit(C.Reset())
    snap = cell.step(200)
    assert snap.fault is None
    assert np.isfinite(snap.q).all()
    cell.submit(C.JointTorque(tau=[0, 0, 0, 0, 0, 0, 1.0], duration=0.05))  # accepted again
    cell.step(10)


def test_nonfinite_program_output_holds_position():
    sim = Simulator(SceneConfig.for_task("free"))
    sim.run(20)

    class Broken:
        name = "broken"

        def start(self, obs): pass
        def tick(self, obs): return np.full(7, np.nan)
        def status(self): return "running"
        def info(self): return {}
        def result(self): return {}
        def on_input(self, payload): pass

    q0 = sim.data.qpos[:7].copy()
    sim.set_program(Broken())
    sim.run(500)
    assert sim.fault is not None and "non-finite" in sim.fault.reason
    assert np.isfinite(sim.data.qpos).all()
    assert np.abs(sim.data.qpos[:7] - q0).max() < 0.01


def test_telemetry_ring_keeps_the_last_10_seconds():
    sim = Simulator(SceneConfig.for_task("free"))
    sim.run(12_000)
    w = sim.telemetry.window(10.0)
    assert len(w["t"]) == 10_000
    assert np.allclose(np.diff(w["t"]), 0.001)
    assert w["t"][-1] == pytest.approx(11.999, abs=1e-9)
    assert w["q"].shape == (10_000, 7)
    with pytest.raises(KeyError, match="unknown telemetry field"):
        sim.telemetry.last(10, ["bogus"])


def test_snapshot_is_immutable_and_serialisable(cell):
    snap = cell.step(3)
    with pytest.raises(Exception):
        snap.t = 5.0
    d = snap.to_dict()
    assert len(d["q"]) == 7 and "panda_link7" in d["body_poses"]


def test_nonfinite_state_is_caught_even_though_mujoco_resets_it():
    """MuJoCo replaces a NaN state by its reference pose with only a warning; the guard must
    still stop the robot and say why, and stop stepping the untrustworthy state."""
    sim = Simulator(SceneConfig.for_task("free"))
    sim.run(10)
    sim.data.qvel[3] = float("nan")  # what a broken contact solve would leave behind
    sim.run(5)
    assert sim.fault is not None and sim.fault.frozen
    assert "non-finite" in sim.fault.reason
    t = sim.t
    q = sim.data.qpos.copy()
    sim.run(10)
    assert sim.t == pytest.approx(t + 0.01)  # time goes on (the loop keeps its pace) ...
    assert np.array_equal(sim.data.qpos, q)  # ... the state does not


def test_a_crashing_program_fails_its_run_and_the_loop_goes_on(cell):
    class Crashing:
        name = "crashing"

        def start(self, obs): pass
        def tick(self, obs):
            if obs.t > 0.02:
                raise RuntimeError("bug in a skill")
            return obs.dyn.g
        def status(self): return "running"
        def info(self): return {}
        def result(self): return {}
        def on_input(self, payload): pass

    cell.submit(C.StartProgram(Crashing(), run_id="r-crash"))
    snap = cell.step(60)
    events = cell.poll_events()
    assert [e["run_id"] for e in events] == ["r-crash"]
    assert events[0]["status"] == "failed"
    assert "bug in a skill" in events[0]["result"]["failure_reason"]
    assert snap.program["name"] == "hold" and snap.fault is None
    assert cell.error is None
    t = snap.t
    assert cell.step(10).t == pytest.approx(t + 0.01)  # the loop still runs
    assert np.abs(cell.snapshot().dq).max() < 0.05  # and the robot holds


def test_a_reset_in_realtime_mode_keeps_the_pace():
    """The new simulator starts at t = 0; the loop must not sprint to catch up with the wall
    time that passed since the cell started."""
    c = Cell(CellConfig(mode="realtime"))
    c.start()
    try:
        time.sleep(1.0)
        c.submit(C.Reset())
        time.sleep(0.3)
        assert c.snapshot().t < 0.6  # no sprint: 0.3 s after the reset, about 0.3 s of sim time
        c.set_mode("paused")
        lead, ratio = _track_realtime(c, seconds=1.5)
    finally:
        c.stop()
    assert lead <= REALTIME_LEAD + 2e-3, f"sim time ran {lead * 1e3:.1f} ms ahead of the wall clock"
    assert ratio == pytest.approx(1.0, abs=0.1)
