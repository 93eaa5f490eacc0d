"""The cell: owns the Simulator and steps it at 1 kHz in a background thread.

Data flows one way: ``submit`` → command queue → loop (program → controller → simulator) →
snapshots (``snapshot()``), telemetry (``telemetry``) and finished-program events
(``poll_events()``). Only the loop thread touches the Simulator.

Modes: ``realtime`` paces simulated time to the wall clock (ticks that fall behind are run
back-to-back to catch up, so the schedule never drifts); ``fast`` runs as fast as it can;
``paused`` waits; ``step(n)`` advances exactly n ticks while paused (deterministic: the same
commands give the same trajectory).
"""

from __future__ import annotations

import collections
import logging
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Literal

import mujoco
import numpy as np

from core.cell import commands as C
from core.cell.programs import OpenLoopTorque
from core.cell.sim import SimOptions, Simulator
from core.cell.snapshot import LoopStats, Snapshot, body_poses_of, contacts_of
from core.cell.telemetry import TelemetryBuffer
from core.control.joint_hold import STOP_HOLD, JointHold
from models.workcell import SceneConfig

log = logging.getLogger(__name__)
Mode = Literal["realtime", "fast", "paused"]
MODES = ("realtime", "fast", "paused")


def check_mode(mode: str) -> str:
    """``mode`` if it is one of MODES; else a CommandError (a ValueError) that lists them."""
    if mode not in MODES:
        raise C.CommandError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    return mode

#: The busiest Python thread keeps the GIL for the switch interval (5 ms by default); the loop
#: releases it in every mj_step, so with the default it would wait up to 5 ms per tick beside a
#: busy thread. 0.2 ms bounds that wait well below a tick (measured: `reconcell bench loop`).
SWITCH_INTERVAL = 1e-4


#: In real-time mode a tick may run up to this much before its wall-clock time, so the loop
#: wakes once per ~4 ticks and runs them back-to-back: each wake-up costs ≈ 0.1-0.2 ms of
#: latency here, and each GIL hand-over beside busy threads more. Measured side by side
#: (`reconcell bench loop`): a 4 ms lead about halves the late ticks of a 1 ms lead.
REALTIME_LEAD = 4e-3


#: what a failed skill leaves for the exception loop: ``recorder(sim, program, reason)`` →
#: ``(record_dict, pending_frame | None)`` (core.exceptions.record.start_cell_record): the record
#: without its frame, and the frame still to cast, whose ``step()`` casts one chunk (True when
#: done), ``finish()`` the rest and ``frame_dict()`` gives the record's ``frame`` entry. A
#: module-level function, so a ProcessCell's child can unpickle it
ExceptionRecorder = Callable[[Simulator, Any, "str | None"], Any]


@dataclass
class CellConfig:
    """``exception_recorder``: see :data:`ExceptionRecorder`; None files no records (the cell's
    events then carry ``exception: None``). ``preload``: modules a ProcessCell's child imports
    before its loop starts (an import holds the GIL for long stretches, which would starve the
    running loop if the first skill's unpickling did it), e.g. ``("core.skills.registry",)``."""
    scene: SceneConfig = field(default_factory=lambda: SceneConfig.for_task("free"))
    mode: Mode = "realtime"
    options: SimOptions = field(default_factory=SimOptions)
    snapshot_hz: float = 100.0  # wall-clock rate at which snapshots are published
    exception_recorder: ExceptionRecorder | None = None
    preload: tuple[str, ...] = ()


class Cell:
    def __init__(self, config: CellConfig | None = None, telemetry: TelemetryBuffer | None = None):
        self.config = config or CellConfig()
        check_mode(self.config.mode)
        self.telemetry = telemetry or TelemetryBuffer(self.config.options.telemetry_seconds,
                                                      self.config.scene.timestep)
        self._sim = Simulator(self.config.scene, self.config.options, self.telemetry)
        self._queue: collections.deque = collections.deque()
        self._wake = threading.Event()
        self._mode: Mode = self.config.mode
        self._steps_pending = 0
        self._steps_done = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._events: collections.deque = collections.deque(maxlen=1000)
        #: a failed run's end event whose exception frame is still being cast, one chunk a tick
        #: ((event, FrameCast)); its event is filed when the frame is complete
        self._pending: tuple[dict, object] | None = None
        #: set when an event is appended, so a reader can wait for events instead of polling
        self.events_ready = threading.Event()
        self._run_id: str | None = None
        self._run_t0 = 0.0
        self._generation = 0  # scenes swapped in so far (each Reset is one)
        self._starts = 0  # programs started in this scene: each restarts the sensor noise (SensorModel.restart)
        self._late_ticks = 0
        self._ticks = 0
        self._snapshot: Snapshot = self._make_snapshot(0.0)
        self._next_pub = 0.0
        self._pub_wall = time.perf_counter()
        self._pub_sim = 0.0
        self._rtf = 0.0
        self.error: BaseException | None = None

    # ---- public API (any thread) ----------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            return
        sys.setswitchinterval(SWITCH_INTERVAL)
        self._thread = threading.Thread(target=self._loop, name="reconcell-1kHz", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    @property
    def alive(self) -> bool:
        """True while the loop thread runs (started, not stopped, not crashed)."""
        return self._thread is not None and self._thread.is_alive() and self.error is None

    @property
    def mode(self) -> Mode:
        return self._mode

    def set_mode(self, mode: str) -> None:
        self._mode = check_mode(mode)  # read by the loop at its next iteration
        self._wake.set()

    def step(self, n: int, timeout: float = 60.0) -> Snapshot:
        """Advance exactly ``n`` ticks (paused mode only) and return the snapshot after them."""
        if self._mode != "paused":
            raise C.CommandError(f"step(n) needs paused mode; the cell is {self._mode}")
        if not isinstance(n, int) or n < 1 or n > 10_000_000:
            raise C.CommandError(f"n must be an integer within 1..10000000, got {n!r}")
        if self._thread is None:
            raise C.CommandError("the cell is not started")
        with self._steps_done:
            self._steps_pending += n
            self._wake.set()
            if not self._steps_done.wait_for(lambda: self._steps_pending == 0, timeout):
                raise TimeoutError(f"{n} steps did not finish within {timeout} s")
        return self._snapshot

    def submit(self, cmd: C.Command) -> None:
        """Validate and enqueue a command; raises CommandError with the reason if invalid."""
        if not hasattr(cmd, "validate"):
            raise C.CommandError(f"not a cell command: {type(cmd).__name__}")
        if isinstance(cmd, C.StartProgram) and cmd.is_factory():
            cmd.program = cmd.program()  # built here, off the loop thread
        cmd.validate()
        snap = self._snapshot
        if isinstance(cmd, (C.StartProgram, C.JointTorque)):
            if snap.fault is not None:
                raise C.CommandError(f"the robot is stopped ({snap.fault['reason']}); reset the cell first")
        if isinstance(cmd, C.PerturbFixture):
            scene = self._sim.scene
            if cmd.fixture not in scene.fixtures:
                raise C.CommandError(f"fixture {cmd.fixture!r} is not in the current scene; "
                                     f"present: {', '.join(scene.fixtures) or 'none'}")
            cmd = C.Reset(scene=scene.with_offset(cmd.fixture, cmd.dx, cmd.dy))
        if isinstance(cmd, C.Reset):  # compile here, off the loop thread
            scene = cmd.scene or self._sim.scene
            cmd.prepared = Simulator(scene, self.config.options, self.telemetry)
            if cmd.q is not None:
                cmd.prepared.set_qpos(np.asarray(cmd.q, float))
        self._queue.append(cmd)
        self._wake.set()

    def snapshot(self) -> Snapshot:
        return self._snapshot

    @property
    def scene(self) -> SceneConfig:
        return self._sim.scene

    def poll_events(self) -> list[dict]:
        out = []
        while self._events:
            out.append(self._events.popleft())
        return out

    # ---- the loop thread ------------------------------------------------------------------------
    def _loop(self) -> None:
        dt = self._sim.dt
        sched_wall = time.perf_counter()
        sched_sim = self._sim.t
        last_mode, anchored = None, None
        try:
            while not self._stop.is_set():
                mode = self._mode
                # re-anchor the schedule on every mode change and every reset (a new simulator
                # restarts sim time at 0: against the old anchor it would sprint to catch up)
                if mode != last_mode or self._sim is not anchored:
                    sched_wall, sched_sim = time.perf_counter(), self._sim.t
                    last_mode, anchored = mode, self._sim
                if mode == "paused":
                    if self._steps_pending == 0:
                        self.flush_record()  # paused: no tick budget to keep
                        self._drain()
                        self._publish(force=True)
                        self._wake.wait(0.05)
                        self._wake.clear()
                        continue
                    self._tick()
                    with self._steps_done:
                        self._steps_pending -= 1
                        if self._steps_pending == 0:
                            self._publish(force=True)
                            self._steps_done.notify_all()
                    continue
                if mode == "fast":
                    self._tick()
                    continue
                # realtime: run every tick due within REALTIME_LEAD, then sleep until the next one
                now = time.perf_counter()
                due = sched_wall + (self._sim.t - sched_sim) + dt
                if now < due - REALTIME_LEAD:
                    time.sleep(due - REALTIME_LEAD - now)
                    continue
                if now - due > 1e-3:
                    self._late_ticks += 1
                self._tick()
        except BaseException as e:  # the loop must never die silently
            log.exception("cell loop crashed")
            self.error = e
            self._publish(force=True)

    def _tick(self) -> None:
        self._drain()
        sim = self._sim
        sim.tick()
        self._ticks += 1
        if self._pending is not None:
            self._advance_record()
        if sim.crash is not None:
            reason, sim.crash = sim.crash, None
            self._finish("failed", {"outcome": "failed", "failure_reason": reason}, hold=False)
        elif self._run_id is not None or getattr(sim.program, "name", "") != "hold":
            status = sim.program.status()
            if status != "running":
                wall = time.time()  # before the record
                record = self._exception_record(sim) if status == "failed" else None
                self._finish(status, sim.program.result(), exception=record, wall=wall)
        self._publish()

    def _exception_record(self, sim: Simulator, reason: str | None = None) -> tuple[dict, object] | None:
        """The exception record of a skill that just failed, made here in the loop's tick so that
        nothing is fetched later (A.4 §3.2: state, F/T and one image at the stop): the record
        without its frame, and the frame's cast (core.exceptions.frame.FrameCast) snapshotted now,
        whose rays the next ticks cast a chunk at a time (the cell camera's ROI is tens of ms of
        rays; a chunk ≈ 0.2–0.5 ms). Programs that are not skills (no ``failure_reason``) file
        none. A failure to record must never stop the loop."""
        prog = sim.program
        recorder = self.config.exception_recorder
        if recorder is None or not hasattr(prog, "failure_reason"):
            return None
        try:
            return recorder(sim, prog, reason)
        except Exception:
            log.exception("exception record of %s", getattr(prog, "name", "?"))
            return None

    def _advance_record(self, at_once: bool = False) -> None:
        """One chunk of the pending exception frame (all of it: ``at_once``); its event is filed
        when the frame is complete."""
        ev, cast = self._pending
        try:
            if at_once:
                cast.finish()
            elif not cast.step():
                return
            ev["exception"]["frame"] = cast.frame_dict()
        except Exception:  # the record goes without its frame rather than not at all
            log.exception("exception frame")
        self._pending = None
        self._events.append(ev)
        self.events_ready.set()

    def flush_record(self) -> None:
        """Finish a pending exception frame now (a command that changes the scene is next)."""
        if self._pending is not None:
            self._advance_record(at_once=True)

    def _finish(self, status: str, result: dict, hold: bool = True, exception=None,
                wall: float | None = None) -> None:
        """``t_start``/``t``: sim time, s, at which the program was installed / ended.
        ``exception``: the exception record (``ExceptionRecord.to_dict()``, its frame still to
        cast: ``(dict, FrameCast)``) of a failed skill; the event is filed when the frame is.
        ``wall``: time.time() when it ended (default now; a failure's tick, before its record is
        made), so the server can time an exception's way to the dashboard (issue 10 "Speed")."""
        cast = None
        if isinstance(exception, tuple):
            exception, cast = exception
        ev = {"run_id": self._run_id, "status": status, "result": result,
              "t_start": self._run_t0, "t": self._sim.t,
              "wall": time.time() if wall is None else wall,
              "program": getattr(self._sim.program, "name", "?"),
              "exception": exception}
        self.flush_record()  # events stay in order
        if cast is not None:
            self._pending = (ev, cast)
        else:
            self._events.append(ev)
            self.events_ready.set()
        self._run_id = None
        if hold:  # a failed or aborted skill may be moving or pressing: stop it with more damping
            self._sim.hold(STOP_HOLD if status in ("failed", "aborted") else None)

    def _drain(self) -> None:
        q = self._queue
        if q:
            self.flush_record()  # a command may replace the scene the frame is cast from
        while q:
            cmd = q.popleft()
            sim = self._sim
            if isinstance(cmd, C.StartProgram):
                if self._run_id is not None:
                    self._finish("aborted", {"outcome": "aborted", "reason": "replaced by a new program"})
                if sim.sensors is not None:  # the run's noise independent of the idle ticks before it
                    sim.sensors.restart(self._starts)
                self._starts += 1
                sim.set_program(cmd.program)
                self._run_id = cmd.run_id
                self._run_t0 = sim.t
            elif isinstance(cmd, C.JointTorque):
                sim.set_program(OpenLoopTorque(cmd.tau, cmd.duration))
                self._run_t0 = sim.t
            elif isinstance(cmd, C.AbortProgram):
                if self._run_id is not None or not isinstance(sim.program, JointHold):
                    res = {"outcome": "aborted", "reason": cmd.reason}
                    try:
                        res["partial"] = sim.program.result()
                    except Exception:  # a program's partial result must not kill the loop
                        pass
                    self._finish("aborted", res)
                if cmd.brake:  # the stop button: the guard's brakes, whatever ran
                    self._sim.stop(cmd.reason)
            elif isinstance(cmd, C.RaiseException):
                prog = sim.program
                if self._run_id is not None and hasattr(prog, "failure_reason"):
                    reason = "operator" + (f": {cmd.note}" if cmd.note else "")
                    res = {"outcome": "failed", "failure_reason": reason}
                    try:
                        res["partial"] = prog.result()
                    except Exception:  # a program's partial result must not kill the loop
                        pass
                    wall = time.time()
                    self._finish("failed", res, exception=self._exception_record(sim, reason), wall=wall)
            elif isinstance(cmd, C.Reset):
                if self._run_id is not None:
                    self._finish("aborted", {"outcome": "aborted", "reason": "cell reset"})
                self._sim = cmd.prepared
                self._sim.telemetry.clear()
                self._generation += 1
                self._starts = 0
                self._next_pub = 0.0  # publish the new scene at once
            elif isinstance(cmd, C.Push):
                sim.push(cmd.body, cmd.wrench, cmd.duration)
            elif isinstance(cmd, C.ProgramInput):
                sim.program.on_input(cmd.payload)

    def _publish(self, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now < self._next_pub:
            return
        self._next_pub = now + 1.0 / self.config.snapshot_hz
        wall = now - self._pub_wall
        if wall > 0.5:  # over half a second: a catch-up after a stall is not a speed-up
            self._rtf = (self._sim.t - self._pub_sim) / wall
            self._pub_wall, self._pub_sim = now, self._sim.t
        self._snapshot = self._make_snapshot(self._rtf)

    def _make_snapshot(self, rtf: float) -> Snapshot:
        sim = self._sim
        m, d = sim.model, sim.data
        obs = sim.last_obs or sim.observe()
        R = obs.dyn.R_tcp
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R.reshape(-1))
        info = {k: (float(v) if isinstance(v, (int, float, np.floating)) else str(v))
                for k, v in sim.last_info.items()}
        f = sim.fault
        return Snapshot(
            t=float(d.time), q=tuple(obs.q.tolist()), dq=tuple(obs.dq.tolist()),
            tau=tuple(sim.tau_cmd.tolist()), tau_measured=tuple(obs.tau_measured.tolist()),
            p_tcp=tuple(obs.dyn.p_tcp.tolist()), quat_tcp=tuple(quat.tolist()),
            v_tcp=tuple(obs.dyn.v_tcp.tolist()), wrench_ext=tuple(obs.wrench_ext.tolist()),
            contacts=contacts_of(m, d), body_poses=body_poses_of(m, d),
            fixture_state=dict(obs.fixture_state),
            program={"name": getattr(sim.program, "name", "?"), "run_id": self._run_id,
                     "status": sim.program.status(), "info": info},
            fault=None if f is None else {"reason": f.reason, "t": f.t, "frozen": f.frozen},
            scene={"tool": sim.scene.tool, "fixtures": list(sim.scene.fixtures),
                   "fixture_offsets": {k: list(v) for k, v in sim.scene.fixture_offsets.items()},
                   "generation": self._generation},
            loop=LoopStats(mode=self._mode, ticks=self._ticks, rtf=rtf, late_ticks=self._late_ticks,
                           tick_us=sim.timing.per_tick_us()),
        )
