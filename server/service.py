"""The server's only door to the cell: runs, faults, snapshots, operator input.

Request handlers call into :class:`CellService`; it turns requests into cell commands, keeps the
database in step with what the cell reports, and copies each run's telemetry out of the ring
buffer. The server never touches MuJoCo data: everything goes through ``cell.submit``,
``cell.snapshot``, ``cell.telemetry`` and ``cell.poll_events``.

One background thread, the run monitor, polls the cell's events (~20 Hz), promotes queued runs
to running, harvests telemetry (4 Hz) and writes finished runs in one transaction each.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from pydantic import BaseModel, ValidationError
from sqlalchemy import func, select

from server.capture import RunCapture, downsample
from server.db import Database, FaultRow, RunRow, TelemetryRow, pack_arrays, unpack_arrays, utcnow
from server.errors import ApiError, conflict, not_found, validation_error
from server.settings import Settings

log = logging.getLogger("reconcell.server")

MONITOR_PERIOD = 0.05
HARVEST_PERIOD = 0.25
SNAPSHOT_MAX_AGE = 0.004  # s: many readers within one tick share one snapshot


@dataclass
class _Active:
    run_id: int
    skill: str
    capture: RunCapture
    submitted_wall: float
    promoted: bool = False


def _cell_api():
    from core.cell import Cell, CellConfig, commands
    return Cell, CellConfig, commands


def _process_cell():
    from core.cell.process import ProcessCell
    return ProcessCell


_NO_REGISTRY: dict = {}


def skill_registry() -> dict:
    """The skills the server offers: core.skills.registry.SKILLS, looked up on every request so
    skills registered later (tests, plug-ins) show up. Empty if the registry does not exist."""
    try:
        from core.skills.registry import SKILLS
    except ModuleNotFoundError as e:
        if e.name not in ("core.skills.registry", "core.skills"):
            raise
        return _NO_REGISTRY
    return SKILLS


class CellService:
    def __init__(self, settings: Settings, db: Database,
                 cell_factory: Callable[[Any], Any] | None = None):
        from models.workcell import SceneConfig
        self.settings = settings
        self.db = db
        self._SceneConfig = SceneConfig
        self.task = settings.initial_task
        self.scene = SceneConfig.for_task(self.task)
        Cell, CellConfig, self.commands = _cell_api()
        cell_cls = _process_cell() if settings.cell_isolation == "process" else Cell
        factory = cell_factory or (lambda scene: cell_cls(CellConfig(scene=scene, mode=settings.cell_mode)))
        self.cell = factory(self.scene)
        self._lock = threading.RLock()  # guards _active, task/scene and the submit order
        self._active: _Active | None = None
        self._finished = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._monitor: threading.Thread | None = None
        self._snap_lock = threading.Lock()
        self._snap: tuple[float, dict] | None = None
        self._tel_cache: dict[int, tuple[dict, float]] = {}
        self.guidance_target: tuple | None = None  # (position, wxyz) of the operator's last pose input
        self.viewer_port: int | None = None  # set by the app once the 3D view listens
        self.scene_listeners: list[Callable[[Any], None]] = []  # the 3D view rebuilds on a new scene

    # ---- life ---------------------------------------------------------------------------------
    def start(self) -> None:
        self._recover_interrupted()
        self.cell.start()
        self._monitor = threading.Thread(target=self._monitor_loop, name="reconcell-run-monitor", daemon=True)
        self._monitor.start()

    def stop(self) -> None:
        """Abort what runs, store it, stop the cell; nothing an operator recorded is lost."""
        with self._lock:
            active = self._active
        if active is not None:
            try:
                self.cell.submit(self.commands.AbortProgram(reason="server shut down during the run"))
            except Exception:  # the cell may already be stopping; the run is closed below anyway
                log.exception("abort on shutdown")
            deadline = time.monotonic() + 2.0
            with self._finished:
                while self._active is not None and time.monotonic() < deadline:
                    self._finished.wait(0.05)
        self._stop.set()
        if self._monitor is not None:
            self._monitor.join(timeout=5)
        with self._lock:
            if self._active is not None:  # the cell never reported back: close the record ourselves
                self._finish(self._active, "aborted", {}, "server shut down during the run")
        self.cell.stop()

    def _recover_interrupted(self) -> None:
        """Runs left queued/running by a crash are closed as aborted, in one transaction."""
        with self.db.begin() as s:
            rows = s.scalars(select(RunRow).where(RunRow.status.in_(("queued", "running")))).all()
            for r in rows:
                r.status, r.finished_at = "aborted", utcnow()
                r.reason = "the server stopped during the run (recovered at restart)"

    # ---- snapshot -----------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The latest snapshot as a dict. The cell publishes a new Snapshot object at 100 Hz;
        converting it (dataclasses.asdict) costs ~0.1 ms, so each object is converted once and
        shared by every reader (WebSockets, REST, the 3D view)."""
        snap = self.cell.snapshot()
        with self._snap_lock:
            if self._snap is not None and self._snap[0] is snap:
                return self._snap[1]
        d = _snapshot_dict(snap)
        d["mode"] = self.cell.mode
        with self._snap_lock:
            self._snap = (snap, d)
        return d

    def invalidate_snapshot(self) -> None:
        with self._snap_lock:
            self._snap = None

    @property
    def cell_alive(self) -> bool:
        return self.cell.alive

    @property
    def active_run(self) -> int | None:
        a = self._active
        return a.run_id if a else None

    # ---- skills & runs ------------------------------------------------------------------------
    def skills(self) -> dict:
        """The registry's skills, plus guidance mode unless the registry has its own."""
        from server.guidance import GuidanceSkill
        reg = skill_registry()
        return reg if "guidance" in reg else {**reg, "guidance": GuidanceSkill()}

    def validate_params(self, spec, params: dict) -> BaseModel:
        model: type[BaseModel] = spec.params_model
        params = {**dict(getattr(spec, "preset", ())), **params}  # e.g. insertion_fsm: method=fsm
        unknown = sorted(set(params) - set(model.model_fields))
        if unknown:  # forbid unknown fields even when a skill's model would ignore them
            known = ", ".join(model.model_fields) or "none"
            raise ApiError(422, f"params.{unknown[0]}: unknown parameter of {spec.name} (known: {known})",
                           [{"field": f"params.{u}", "msg": "unknown parameter", "type": "extra_forbidden"}
                            for u in unknown])
        try:
            return model.model_validate(params)
        except ValidationError as e:
            raise validation_error(e, model, prefix="params.") from None

    def start_run(self, skill_name: str, params: dict) -> RunRow:
        skills = self.skills()
        spec = skills.get(skill_name)
        if spec is None:
            raise ApiError(404, f"skill {skill_name!r} not found; known skills: {', '.join(sorted(skills)) or 'none'}")
        parsed = self.validate_params(spec, params)
        # the scene may depend on the parameters (insertion: the object's peg and board)
        task = spec.scene_for(parsed) if hasattr(spec, "scene_for") else getattr(spec, "scene_task", None)
        with self._lock:
            if self._active is not None:
                raise conflict(f"run {self._active.run_id} ({self._active.skill}) is active; abort it or wait",
                               active_run=self._active.run_id)
            # a factory, built where the loop runs (a behavior tree holds generators and cannot be
            # pickled into the cell's process); its parameters were validated above
            program = functools.partial(spec.make_program, parsed)
            reset = task is not None and task != self.task
            new_scene = self._SceneConfig.for_task(task) if reset else self.scene
            # the row and the command succeed together or not at all: the row is committed only
            # once the cell accepted the program
            if reset:  # the skill needs another scene: switch first, and wait until the loop has
                # (the reset restarts sim time at 0 and clears the telemetry ring)
                self._reset_to(task, new_scene)
            with self.db.begin() as s:
                row = RunRow(skill=spec.name, params=parsed.model_dump(mode="json"), scene_task=task or self.task,
                             status="queued")
                s.add(row)
                s.flush()
                # a reset restarted sim time at 0 (the published snapshot may still be older)
                t0 = 0.0 if reset else float(self.cell.snapshot().t)
                try:
                    self.cell.submit(self.commands.StartProgram(program=program, run_id=row.id))
                except self.commands.CommandError as e:
                    raise conflict(f"the cell refused to start {spec.name}: {e}", **self._cell_state()) from None
                except Exception as e:  # the program could not be built: no run is recorded
                    log.exception("building %s failed", spec.name)
                    raise ApiError(500, f"{spec.name} could not be built: {type(e).__name__}: {e}") from None
            dt = float(getattr(self.cell.telemetry, "dt", 0.001))
            self._active = _Active(row.id, spec.name, RunCapture(t0, dt), time.monotonic())
            return row

    def _cell_state(self) -> dict:
        snap = self.snapshot()
        return {"program": snap.get("program"), "fault": snap.get("fault")}

    def abort_run(self, run_id: int, wait: float = 2.0) -> RunRow:
        row = self.get_run(run_id)
        with self._lock:
            if self._active is None or self._active.run_id != run_id:
                raise conflict(f"run {run_id} is {row.status}, not active", status=row.status)
            self.cell.submit(self.commands.AbortProgram())
        deadline = time.monotonic() + wait
        with self._finished:  # the monitor closes the record as soon as the cell reports it
            while self.active_run == run_id and time.monotonic() < deadline:
                self._finished.wait(0.02)
        return self.get_run(run_id)

    def get_run(self, run_id: int) -> RunRow:
        with self.db.read() as s:
            row = s.get(RunRow, run_id)
            if row is None:
                raise not_found(f"run {run_id}")
            return row

    def list_runs(self, offset: int, limit: int, skill: str | None = None, status: str | None = None):
        with self.db.read() as s:
            q = select(RunRow)
            cq = select(func.count()).select_from(RunRow)
            if skill:
                q, cq = q.where(RunRow.skill == skill), cq.where(RunRow.skill == skill)
            if status:
                q, cq = q.where(RunRow.status == status), cq.where(RunRow.status == status)
            rows = s.scalars(q.order_by(RunRow.id.desc()).offset(offset).limit(limit)).all()
            return rows, int(s.scalar(cq))

    def telemetry(self, run_id: int, fields: list[str] | None, rate: float) -> dict:
        row = self.get_run(run_id)
        with self._lock:
            a = self._active if self._active and self._active.run_id == run_id else None
            if a is not None:  # a live run: what has been captured so far
                a.capture.harvest(self.cell.telemetry, float(self.snapshot().get("t", 0.0)))
                arrays, src = a.capture.arrays(), a.capture.rate_hz
        if a is None:
            arrays, src = self._stored_telemetry(run_id)
        known = [k for k in (arrays if len(arrays) > 1 else self.cell.telemetry.fields) if k != "t"]
        if fields:
            bad = [f for f in fields if f not in known]
            if bad:
                raise ApiError(422, f"fields: unknown telemetry field {bad[0]!r}; known: {', '.join(known)}",
                               [{"field": "fields", "msg": f"unknown field {b!r}", "type": "value_error"} for b in bad])
        else:
            fields = known
        sel = {k: arrays[k] for k in ["t", *fields] if k in arrays}
        out, got_rate = downsample(sel, src, rate)
        import numpy as np
        series = {k: np.where(np.isfinite(v), v, np.nan).astype(float).round(6).tolist() for k, v in out.items() if k != "t"}
        # JSON has no NaN: "no value recorded" (an info field the program does not report) is null
        series = {k: _nan_to_none(v) for k, v in series.items()}
        return {"run_id": run_id, "status": row.status, "fields": fields, "rate_hz": got_rate,
                "source_rate_hz": src, "t": out["t"].round(6).tolist(), "series": series}

    def _stored_telemetry(self, run_id: int) -> tuple[dict, float]:
        """A finished run's telemetry; the last few are kept unpacked (a plot asks for several
        field sets or rates of the same run in a row, and a 2-minute run is ~30 MB unpacked)."""
        import numpy as np
        hit = self._tel_cache.get(run_id)
        if hit is not None:
            return hit
        with self.db.read() as s:
            tel = s.get(TelemetryRow, run_id)
            out = (unpack_arrays(tel.data), tel.rate_hz) if tel else ({"t": np.zeros(0)}, 1000.0)
        if tel is not None:  # finished runs never change; cache only what exists
            with self._snap_lock:  # request threads share the cache
                self._tel_cache[run_id] = out
                while len(self._tel_cache) > 3:
                    self._tel_cache.pop(next(iter(self._tel_cache)))
        return out

    # ---- faults & scene -----------------------------------------------------------------------
    def _reset_to(self, task: str, scene, timeout: float = 10.0) -> None:
        gen = self.cell.snapshot().scene.get("generation", 0)
        try:
            self.cell.submit(self.commands.Reset(scene=scene))
        except self.commands.CommandError as e:
            raise conflict(f"the cell refused the reset: {e}", **self._cell_state()) from None
        deadline = time.monotonic() + timeout
        # the loop swaps the prepared simulator in at its next tick and publishes it
        while self.cell.snapshot().scene.get("generation", 0) <= gen:
            if time.monotonic() > deadline:
                raise ApiError(503, f"the cell did not take the new scene within {timeout:g} s")
            time.sleep(0.002)
        self._set_scene(task, scene)
        self.invalidate_snapshot()

    def _set_scene(self, task: str, scene) -> None:
        self.task, self.scene = task, scene
        for cb in list(self.scene_listeners):
            try:
                cb(scene)
            except Exception:  # a listener (the 3D view) must never break a request
                log.exception("scene listener")

    def scene_info(self) -> dict:
        from models.workcell import TASK_SCENES
        s = self.scene
        return {"task": self.task, "tool": s.tool, "fixtures": list(s.fixtures),
                "fixture_offsets": {k: tuple(v) for k, v in s.fixture_offsets.items()},
                "tasks": sorted(TASK_SCENES)}

    def inject(self, fault) -> FaultRow:
        from models.workcell import TASK_SCENES
        with self._lock:
            if self._active is not None:
                raise conflict(f"run {self._active.run_id} is active; faults are injected between runs",
                               active_run=self._active.run_id)
            if fault.kind == "perturb_fixture":
                if fault.fixture not in self.scene.fixtures:
                    have = ", ".join(self.scene.fixtures) or "none (reset to a task scene first)"
                    raise ApiError(422, f"fixture: {fault.fixture!r} is not in the current scene "
                                        f"({self.task}); fixtures here: {have}",
                                   [{"field": "fixture", "msg": "not in the current scene", "type": "value_error"}])
                new_scene = self.scene.with_offset(fault.fixture, fault.dx, fault.dy)
                cmd = self.commands.PerturbFixture(fixture=fault.fixture, dx=fault.dx, dy=fault.dy)
                task = self.task
            else:
                task = fault.task or self.task
                if task not in TASK_SCENES:
                    raise ApiError(422, f"task: unknown task scene {task!r}; allowed values: {', '.join(sorted(TASK_SCENES))}",
                                   [{"field": "task", "msg": "unknown task", "type": "value_error"}])
                new_scene = self._SceneConfig.for_task(task)
                cmd = self.commands.Reset(scene=new_scene)
            # the cell compiles the new scene while validating the command; if it refuses, no
            # record is written and nothing changes
            if fault.kind == "perturb_fixture":
                try:
                    self.cell.submit(cmd)
                except self.commands.CommandError as e:
                    raise ApiError(409, f"the cell refused the fault: {e}", self._cell_state()) from None
                deadline = time.monotonic() + 10
                while self.cell.scene.fixture_offsets != new_scene.fixture_offsets and time.monotonic() < deadline:
                    time.sleep(0.002)
                self._set_scene(task, self.cell.scene)
                self.invalidate_snapshot()
            else:
                self._reset_to(task, new_scene)
            with self.db.begin() as s:
                row = FaultRow(kind=fault.kind, fixture=getattr(fault, "fixture", None), dx=getattr(fault, "dx", None),
                               dy=getattr(fault, "dy", None), task=task)
                s.add(row)
            return row

    def list_faults(self, limit: int = 50) -> list[FaultRow]:
        with self.db.read() as s:
            return list(s.scalars(select(FaultRow).order_by(FaultRow.id.desc()).limit(limit)).all())

    # ---- cell mode & operator input -----------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        self.cell.set_mode(mode)

    def guidance_state(self) -> dict:
        """Is the running program one that takes operator guidance (its name or info says so)?"""
        prog = self.snapshot().get("program") or {}
        name = str(prog.get("name") or "")
        info = prog.get("info") or {}
        active = prog.get("status") == "running" and ("guidance" in name or bool(info.get("guidance")))
        why = "guidance program running" if active else (
            f"the running program is {name!r}" if name and prog.get("status") == "running" else "no program running")
        return {"active": active, "why": why, "program": name}

    def send_guidance(self, inp) -> None:
        """A validated GuidanceInput, translated for the guidance controller and forwarded."""
        from server.guidance import to_program_input
        self.send_input(to_program_input(inp))
        if inp.pose is not None:  # shown as the target frame in the 3D view
            self.guidance_target = (tuple(inp.pose.position), tuple(inp.pose.wxyz))
        elif inp.release:
            self.guidance_target = None

    def send_input(self, payload: dict) -> None:
        """Forward operator input (guidance target pose or wrench) to the running program."""
        self.cell.submit(self.commands.ProgramInput(payload=payload))

    # ---- the run monitor ----------------------------------------------------------------------
    def _monitor_loop(self) -> None:
        last_harvest = 0.0
        while not self._stop.wait(MONITOR_PERIOD):
            try:
                now = time.monotonic()
                self._handle_events(self.cell.poll_events())
                a = self._active
                err = getattr(self.cell, "error", None)
                if a is not None and err is not None:  # the loop died: the run cannot go on
                    with self._lock:
                        if self._active is a:
                            self._finish(a, "failed", {}, f"the cell loop crashed: {err!r}")
                    continue
                if a is not None:
                    self._promote(a)
                    if now - last_harvest >= HARVEST_PERIOD:
                        last_harvest = now
                        with self._lock:
                            if self._active is a:
                                a.capture.harvest(self.cell.telemetry, float(self.snapshot().get("t", 0.0)))
            except Exception:  # keep monitoring; a bug here must not orphan the active run
                log.exception("run monitor")

    def _promote(self, a: _Active) -> None:
        if a.promoted:
            return
        prog = self.snapshot().get("program") or {}
        if prog.get("run_id") == a.run_id and prog.get("status") == "running":
            a.promoted = True
            with self.db.begin() as s:
                row = s.get(RunRow, a.run_id)
                if row is not None and row.status == "queued":
                    row.status, row.started_at, row.t_start = "running", utcnow(), a.capture.t_start

    def _handle_events(self, events: list) -> None:
        for ev in events:
            ev = ev if isinstance(ev, dict) else getattr(ev, "__dict__", {})
            run_id = ev.get("run_id")
            with self._lock:
                a = self._active
                if a is None or a.run_id != run_id:
                    log.warning("event for run %s, which is not active: %s", run_id, ev)
                    continue
                status = ev.get("status", "failed")
                if status not in ("succeeded", "failed", "aborted"):
                    status = "failed"
                result = ev.get("result") or {}
                res = result if isinstance(result, dict) else {}
                reason = ev.get("reason") or res.get("reason") or res.get("failure_reason")
                self._finish(a, status, result, reason, t_end=ev.get("t"), t_start=ev.get("t_start"))

    def _finish(self, a: _Active, status: str, result: dict, reason: str | None, t_end: float | None = None,
                t_start: float | None = None) -> None:
        """Close the active run: status, result and telemetry in one transaction."""
        t_now = float(self.snapshot().get("t", 0.0))
        try:
            a.capture.harvest(self.cell.telemetry, t_now, t_end=t_end)
            a.capture.clip(t_start, t_end)
        except Exception:  # a failed harvest must not keep the run open forever
            log.exception("final telemetry harvest of run %s", a.run_id)
        arrays = a.capture.arrays()
        with self.db.begin() as s:
            row = s.get(RunRow, a.run_id)
            row.status = status
            row.result = _jsonable(result)
            row.reason = reason
            row.finished_at = utcnow()
            if row.started_at is None:
                row.started_at = row.finished_at
            row.t_start = a.capture.t_start
            row.t_end = float(arrays["t"][-1]) if len(arrays["t"]) else t_now
            s.merge(TelemetryRow(run_id=a.run_id, fields=[k for k in arrays], n_samples=len(arrays["t"]),
                                 rate_hz=a.capture.rate_hz, data=pack_arrays(arrays)))
        self._active = None
        self._finished.notify_all()


def _snapshot_dict(snap) -> dict:
    """Snapshot.to_dict() without dataclasses.asdict's deep copy (~120 µs → ~15 µs): the fields
    are immutable tuples or dicts the loop never mutates after publishing, so sharing is safe."""
    import dataclasses
    d = {f.name: getattr(snap, f.name) for f in dataclasses.fields(snap)}
    for k, v in d.items():
        if dataclasses.is_dataclass(v):
            d[k] = dataclasses.asdict(v)
    return d


def _nan_to_none(v):
    if isinstance(v, list):
        return [_nan_to_none(x) for x in v]
    return None if isinstance(v, float) and v != v else v


def _jsonable(v):
    """Result records may hold numpy values; the JSON column needs plain ones."""
    import numpy as np
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if f == f and abs(f) != float("inf") else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    return str(v)
