"""The cell in its own process behaves as the cell in a thread, and fails cleanly."""

import functools
import time

import numpy as np
import pytest

from core.cell import Cell, CellConfig, CommandError
from core.cell import commands as C
from core.cell.process import ProcessCell
from core.control.joint_hold import JointHold
from models.workcell import SceneConfig


def _script(cell):
    cell.start()
    cell.step(10)
    cell.submit(C.JointTorque(tau=[0, 5, 0, -3, 0, 1, 0], duration=0.2))
    cell.step(150)
    cell.submit(C.Push(body="panda_link7", wrench=[0, 10, 0, 0, 0, 0], duration=0.05))
    cell.step(200)
    return cell.telemetry.last(360, ["q"])["q"]


@pytest.fixture(scope="module")
def pcell():
    c = ProcessCell(CellConfig(scene=SceneConfig(tool="peg_A", fixtures=("plate",)), mode="paused"))
    yield c
    c.stop()


def test_same_commands_same_trajectory_as_the_thread_cell(pcell):
    thread = Cell(CellConfig(scene=SceneConfig(tool="peg_A", fixtures=("plate",)), mode="paused"))
    try:
        a = _script(thread)
    finally:
        thread.stop()
    b = _script(pcell)  # read from the shared-memory ring the child writes
    assert b.shape == (360, 7) and np.ptp(b, axis=0).max() > 1e-3
    assert np.array_equal(a, b)


def test_errors_come_back_as_command_errors(pcell):
    with pytest.raises(CommandError, match="finite"):
        pcell.submit(C.JointTorque(tau=[0, 0, float("nan"), 0, 0, 0, 0]))
    with pytest.raises(CommandError, match="not in the current scene"):  # checked in the child
        pcell.submit(C.PerturbFixture("peg_board", 0.01, 0.0))
    with pytest.raises(CommandError, match="picklable factories"):
        pcell.submit(C.StartProgram(JointHold()))
    with pytest.raises(CommandError, match="cannot be sent"):
        pcell.submit(C.StartProgram(lambda: JointHold()))


def test_programs_cross_as_factories_and_report_events(pcell):
    pcell.submit(C.StartProgram(functools.partial(JointHold), run_id=41))
    snap = pcell.step(5)
    assert snap.program["run_id"] == 41
    pcell.submit(C.AbortProgram())
    pcell.step(2)
    events = pcell.poll_events()
    assert [(e["run_id"], e["status"]) for e in events][-1] == (41, "aborted")


def test_reset_is_visible_when_submit_returns(pcell):
    pcell.step(20)
    pcell.submit(C.PerturbFixture("plate", 0.02, 0.0))
    snap = pcell.snapshot()  # no waiting: the acknowledgement brought the new scene
    assert pcell.scene.fixture_offsets == {"plate": (0.02, 0.0)}
    assert snap.t < 0.01
    assert np.allclose(snap.body_poses["plate"][:2], [0.52, 0.0])


def test_a_dead_child_is_reported_and_refuses_commands():
    c = ProcessCell(CellConfig(mode="paused"))
    try:
        c.start()
        assert c.alive
        c._proc.kill()  # the cell's process dies (OOM killer, a segfault in a native library)
        deadline = time.monotonic() + 5
        while c.alive and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not c.alive
        with pytest.raises(CommandError, match="not running"):
            c.submit(C.JointTorque(tau=[0] * 7))
    finally:
        c.stop()
