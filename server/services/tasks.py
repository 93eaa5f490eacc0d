"""Task runs (issue 22): a disassembly task as a sequence of ordinary skill runs, one per attempt.

A task run is a parent of skill runs: each attempt of a step is started through the run service
(``RunService.start``: the same record, telemetry and exception filing as any run), so this service
holds the run service as well as the door (the one service that starts another's resource; it
never touches the cell otherwise). The task's tree (core.tasks.hca) ticks in a worker thread of
this service: a step's tool is mounted by resetting the scene to the ``hca`` scene with that tool
and the device as the last scene left it (core/tasks/hca.py: the stated tool-change
simplification), the attempt's run is started and followed until the run service closes it.

When a step fails and the knowledge base has no strategy for its context, the task run waits in
``awaiting_operator`` until an operator posts a correction (``POST /api/task-runs/{id}/correction``:
the step skill's parameters); a correction that works is stored in the knowledge base. Abort
stops the running step's skill (the cell holds the robot where it is) and records the device's
state with the task run. Every change is published on the bus as ``{"type": "task_run", ...}``.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np
from py_trees.common import Status
from sqlalchemy import func, select

from core.control.task_energy import TaskEnergyError, split_task_energy
from core.skills.registry import SkillInputError, get_skill, parse_params
from core.tasks import hca
from core.tasks.hca_steps import StepParams
from core.tasks.knowledge import TaskKnowledge
from core.tasks.operator import Answer
from models.devices.hca import RACK_TOOLS, RANDOM_LATCH, RANDOM_XY, RANDOM_YAW, VARIANTS, DeviceConfig, randomise
from server.db import Database, utcnow
from server.db_tasks import TaskRunRow
from server.errors import ApiError, conflict, not_found
from server.schemas_tasks import TaskRunOut

log = logging.getLogger("reconcell.server")
POLL_S = 0.02  # s between the worker's looks at the step's run
TASKS = {"hca": "take the battery out of a heat-cost allocator (D3.3 §2): gap, pin, lever, battery"}
TERMINAL = ("succeeded", "failed", "aborted")
#: a guided demonstration (CorrectionIn.from_tool): the tool within this of the step target's
#: height, m (on the pin, the tail or the battery, not hovering above), and the aim's bounds (the
#: step skills' aim_dx/aim_dy fields, core.tasks.hca_steps.StepParams), m
GUIDED_HEIGHT_M = 0.010
AIM_MAX_M = next(m.le for m in StepParams.model_fields["aim_dx"].metadata if getattr(m, "le", None) is not None)
GUIDANCE_END_S = 3.0  # s the guidance run gets to end after "done"
#: the scene key a tool's steps run in (their skills' scene, so a step's run does not reset it)
SCENE_OF_TOOL = {"pusher": "hca", "lever": "hca_lever", "suction": "hca_battery"}


class _Aborted(Exception):
    pass


@dataclass
class _Operator:
    """The person at the dashboard: a step's hand-over waits for their correction."""

    svc: "TaskService"
    task_run_id: int
    name: str = "dashboard"

    def answer(self, step: str, reason: str, params: dict, seen_offset):
        return self.svc._await_correction(self.task_run_id, step, reason)


class _Executor:
    """core.tasks.hca's executor over the server: tool change = scene reset, attempt = skill run."""

    def __init__(self, svc: "TaskService", device: DeviceConfig, tools: dict[str, str]):
        self.svc, self.device, self.tools = svc, device, tools
        self.tool: str | None = None
        self.sim_time = 0.0
        self.tool_changes = 0
        self.run_ids: list[int] = []

    def _stage(self) -> DeviceConfig:
        """The device as the cell last saw it (the simulated physics carries over to the next scene)."""
        st = self.svc.door.snapshot().get("fixture_state") or {}
        dev = self.device
        if self.tool is not None and st.get("pin_released"):
            dev = dev.with_(pin_released=True)
        if self.tool is not None and st.get("lid_angle", 0.0) > hca.LID_OPEN_ANGLE:
            dev = dev.with_(lid_off=True)
        self.device = dev
        return dev

    def mount(self, tool: str) -> None:
        self.svc._check_abort()
        if tool == self.tool:
            return
        door = self.svc.door
        with door.lock:
            door.require_free("the task changes its tool between runs")
            scene = door.SceneConfig(tool=tool, fixtures=("hca",), device=self._stage())
            door.reset_scene(SCENE_OF_TOOL.get(tool, "hca"), scene)
        if self.tool is not None:
            self.tool_changes += 1
            self.sim_time += hca.TOOL_CHANGE_S
        self.tool = tool

    def begin(self, skill: str, params: dict):
        self.svc._check_abort()
        key, door = get_skill(skill).scene_task, self.svc.door
        if key != door.task:  # a tool the step does not usually have: its skill's scene key, same device
            with door.lock:
                door.reset_scene(key, door.SceneConfig(tool=self.tool, fixtures=("hca",), device=self._stage()))
        row = self.svc.runs.start(skill, params, reset=False)
        self.run_ids.append(row.id)
        self.svc._active_step_run = row.id
        return row.id

    def poll(self, run_id: int):
        row = self.svc.runs.get(run_id)
        if row.status not in TERMINAL or self.svc.door.active_run == run_id:
            if self.svc._abort_requested():
                self.svc._abort_step(run_id)
            return None
        self.svc._active_step_run = None
        self.svc._check_abort()  # the task's abort ended this run: no context, no strategy
        r = dict(row.result or {})
        r["outcome"] = "succeeded" if row.status == "succeeded" else row.status
        r.setdefault("failure_reason", row.reason)
        r["run_id"] = row.id
        r["sim_time"] = (row.t_end or 0.0) - (row.t_start or 0.0)
        self.sim_time += r["sim_time"]
        return r

    def seen_offset(self, step: str):
        return (0.0, 0.0)  # the dashboard's operator looks for themselves


def _check_step(skill: str, params: dict, field: str) -> None:
    """422 naming ``field`` unless ``params`` are valid for the step ``skill``: its model's fields
    and the task-energy tank's E_tank0 (J)."""
    try:
        parse_params(skill, split_task_energy(params)[0])
    except (SkillInputError, TaskEnergyError) as e:
        raise ApiError(422, f"{field}: {e}", [{"field": field, "msg": str(e), "type": "value_error"}]) from None


class TaskService:
    def __init__(self, door, db: Database, runs, kb: TaskKnowledge, context_model=None):
        self.door, self.db, self.runs, self.kb = door, db, runs, kb
        #: core.tasks.context.ContextModel (per step, from the stored data set) or None: the rule
        self.context_model = context_model
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._active_id: int | None = None
        self._active_step_run: int | None = None
        self._abort = threading.Event()
        self._correction: dict | None = None
        self._correction_ready = threading.Condition()
        self._live: dict | None = None  # the active run's loops and executor, for its record

    # ---- the catalogue --------------------------------------------------------------------------
    def tasks(self) -> list[dict]:
        steps = [{"name": s.name, "skill": s.skill, "tool": s.tool, "description": s.description,
                  "contexts": list(s.contexts), "faults": [f for f, st in hca.FAULT_STEP.items() if st == s.name]}
                 for s in hca.STEPS]
        return [{"name": "hca", "description": TASKS["hca"],
                 "variants": [{"name": v.name, "description": v.description} for v in VARIANTS.values()],
                 "steps": steps, "rack": list(RACK_TOOLS), "tool_change_s": hca.TOOL_CHANGE_S,
                 "randomisation": {"xy_m": RANDOM_XY, "yaw_rad": RANDOM_YAW, "latch_fraction": RANDOM_LATCH}}]

    def _task(self, name: str) -> str:
        if name not in TASKS:
            raise ApiError(404, f"task {name!r} not found; tasks: {', '.join(sorted(TASKS))}")
        return name

    # ---- requests -----------------------------------------------------------------------------
    def start(self, name: str, body) -> TaskRunRow:
        self._task(name)
        overrides = self._check_params(body.params)
        tools = self._check_tools(body.tools)
        with self._lock:
            if self._active_id is not None:
                raise conflict(f"task run {self._active_id} is active; abort it or wait", active_task_run=self._active_id)
            with self.door.lock:
                self.door.require_free("a task run needs the cell free")
                device = self._device(body)
                with self.db.begin() as s:
                    row = TaskRunRow(task=name, variant=body.variant, seed=body.seed, status="queued",
                                     params={"params": overrides, "tools": tools, "randomise": body.randomise},
                                     device=device.to_dict() | {"faults": device.faults()}, steps=[], device_state={},
                                     cycle_time=0.0)
                    s.add(row)
                    s.flush()
            self._active_id = row.id
            self._abort.clear()
            self._correction = None
            self._thread = threading.Thread(target=self._work, args=(row.id, device, overrides, tools),
                                            name=f"task-run-{row.id}", daemon=True)
            self._thread.start()
        self._publish(row)
        return row

    def _check_params(self, params: dict) -> dict:
        out = {}
        for step, values in params.items():
            if step not in hca.STEP_NAMES:
                raise ApiError(422, f"params: {step!r} is not a step of hca; steps: {', '.join(hca.STEP_NAMES)}",
                               [{"field": f"params.{step}", "msg": "unknown step", "type": "value_error"}])
            if not isinstance(values, dict):
                raise ApiError(422, f"params.{step}: must be an object of parameter values")
            s = hca.step_of(step)
            _check_step(s.skill, {**hca.base_params(step, "A"), **values}, f"params.{step}")
            if "variant" in values:
                raise ApiError(422, f"params.{step}.variant: the variant is the run's own (field variant)")
            out[step] = dict(values)
        return out

    def _check_tools(self, tools: dict) -> dict:
        for step, tool in tools.items():
            if step not in hca.STEP_NAMES:
                raise ApiError(422, f"tools: {step!r} is not a step of hca; steps: {', '.join(hca.STEP_NAMES)}",
                               [{"field": f"tools.{step}", "msg": "unknown step", "type": "value_error"}])
            if tool not in RACK_TOOLS:
                raise ApiError(422, f"tools.{step}: tool {tool!r} is not on the rack; the rack holds: {', '.join(RACK_TOOLS)}",
                               [{"field": f"tools.{step}", "msg": "not on the rack", "type": "value_error"}])
        return dict(tools)

    def _device(self, body) -> DeviceConfig:
        """The run's device: the seeded randomisation, with the device faults injected into the scene."""
        dev = randomise(body.variant, np.random.default_rng(body.seed)) if body.randomise else DeviceConfig(body.variant)
        cur = self.door.scene.device if "hca" in self.door.scene.fixtures else None
        if cur is not None:
            dev = dev.with_(misplaced=cur.misplaced, latch_stuck=cur.latch_stuck, pin_jammed=cur.pin_jammed,
                            battery_glued=cur.battery_glued)
        return dev

    def get(self, task_run_id: int) -> TaskRunRow:
        row = self.db.get(TaskRunRow, task_run_id)
        if row is None:
            raise not_found(f"task run {task_run_id}")
        return row

    def list(self, offset: int, limit: int):
        with self.db.read() as s:
            rows = s.scalars(select(TaskRunRow).order_by(TaskRunRow.id.desc()).offset(offset).limit(limit)).all()
            return rows, int(s.scalar(select(func.count()).select_from(TaskRunRow)))

    def abort(self, task_run_id: int, wait: float = 10.0) -> TaskRunRow:
        row = self.get(task_run_id)
        if self._active_id != task_run_id:
            raise conflict(f"task run {task_run_id} is {row.status}, not active", status=row.status)
        self._abort.set()
        with self._correction_ready:
            self._correction_ready.notify_all()
        rid = self._active_step_run
        if rid is not None:
            self._abort_step(rid)
        t = self._thread
        if t is not None:
            t.join(wait)
        return self.get(task_run_id)

    def correct(self, task_run_id: int, body) -> TaskRunRow:
        row = self.get(task_run_id)
        if self._active_id != task_run_id or row.status != "awaiting_operator":
            raise conflict(f"task run {task_run_id} is {row.status}; a correction is taken only while it awaits the "
                           "operator", status=row.status)
        skill = hca.step_of(row.current_step).skill
        if "variant" in body.params:
            raise ApiError(422, "params.variant: the variant is the run's own")
        params = dict(body.params)
        if body.from_tool:  # a guided demonstration: where the operator left the tool is the aim
            params.update(self._tool_aim(row))
        _check_step(skill, {**hca.base_params(row.current_step, row.variant), **params}, "params")
        with self._correction_ready:
            self._correction = {"params": params, "operator": body.operator, "t": time.monotonic()}
            self._correction_ready.notify_all()
        return self.get(task_run_id)

    def _tool_aim(self, row: TaskRunRow) -> dict:
        """``aim_dx``, ``aim_dy`` (m) from a guided demonstration: the TCP's offset, base x and y,
        from the waiting step's nominal target, where the operator guided the tool by hand (a
        ``guidance`` run, ended here if it is still going). 409 while another run holds the cell;
        422 when the tool is not at the target's height or further off it than an aim may be."""
        occ = self.door.occupant
        guided = occ is not None and "guidance" in occ.skill
        if occ is not None and not guided:
            raise conflict(f"run {occ.run_id} ({occ.skill}) is active; a guided correction reads the tool's place "
                           "once the cell holds", active_run=occ.run_id)
        aim = self._aim_at_tool(row)  # checked while the operator still guides: a 422 leaves them guiding
        if guided:  # "use the tool's place" ends the guidance; the robot holds where it was left
            self.door.submit(self.door.commands.ProgramInput(payload={"done": True}), "the end of the guidance")
            if not self.door.wait_vacated(occ.run_id, GUIDANCE_END_S):
                raise conflict(f"guidance run {occ.run_id} did not end within {GUIDANCE_END_S:g} s; abort it and "
                               "try again", active_run=occ.run_id)
            aim = self._aim_at_tool(row)
        return aim

    def _aim_at_tool(self, row: TaskRunRow) -> dict:
        step = row.current_step
        self.door.invalidate_snapshot()
        p_tcp = np.asarray(self.door.snapshot()["p_tcp"], float)
        d = p_tcp - hca.target_point(step, row.variant)
        where = f"the tool is {d[0] * 1e3:+.1f}, {d[1] * 1e3:+.1f}, {d[2] * 1e3:+.1f} mm (base x, y, z) off " \
                f"{hca.TARGET_WORDS[step]}'s nominal place"
        if abs(d[2]) > GUIDED_HEIGHT_M:
            raise ApiError(422, f"from_tool: {where}; guide it onto {hca.TARGET_WORDS[step]} (within "
                           f"±{GUIDED_HEIGHT_M * 1e3:g} mm of its height) and send the correction again")
        if max(abs(d[0]), abs(d[1])) > AIM_MAX_M:
            raise ApiError(422, f"from_tool: {where}; a correction aims at most ±{AIM_MAX_M * 1e3:g} mm off it in "
                           "x and y: is the tool on the right device?")
        return {"aim_dx": float(d[0]), "aim_dy": float(d[1])}

    # ---- the worker ---------------------------------------------------------------------------
    def _abort_requested(self) -> bool:
        return self._abort.is_set()

    def _check_abort(self) -> None:
        if self._abort.is_set():
            raise _Aborted()

    def _abort_step(self, run_id: int) -> None:
        try:
            if self.door.active_run == run_id:
                self.runs.abort(run_id)
        except ApiError:  # it ended meanwhile
            pass

    def _await_correction(self, task_run_id: int, step: str, reason: str):
        self._update(task_run_id, status="awaiting_operator", reason=f"step {step} failed ({reason}): awaiting the operator")
        t0 = time.monotonic()
        with self._correction_ready:
            while self._correction is None and not self._abort.is_set():
                self._correction_ready.wait(0.5)
            c, self._correction = self._correction, None
        self._check_abort()
        self._update(task_run_id, status="running", reason=None)
        return hca_answer(c["params"], time.monotonic() - t0, c.get("operator") or "dashboard")

    def _work(self, task_run_id: int, device: DeviceConfig, overrides: dict, tools: dict) -> None:
        ex = _Executor(self, device, tools)
        op = _Operator(self, task_run_id)
        root, loops = hca.build_tree(device.variant, ex, self.kb, op, "loop", overrides,
                                     on_change=lambda: self._save(task_run_id), context_model=self.context_model)
        for lp in loops:
            if lp.step.name in tools:
                lp.step = hca.Step(lp.step.name, lp.step.skill, tools[lp.step.name], lp.step.description, lp.step.contexts)
        self._live = {"loops": loops, "executor": ex}
        root.setup_with_descendants()
        status, reason = "failed", None
        try:
            self._update(task_run_id, status="running")
            while True:
                root.tick_once()
                if root.status != Status.RUNNING:
                    break
                self._check_abort()
                time.sleep(POLL_S)
            if root.status == Status.SUCCESS:
                status = "succeeded"
            else:
                failed = next((lp.record for lp in loops if lp.record.status == "failed"), None)
                reason = f"step {failed.name} failed after {len(failed.attempts)} attempts" if failed else "failed"
        except _Aborted:
            status, reason = "aborted", "aborted by the operator; the robot holds where it stopped"
            for lp in loops:
                if lp.record.status == "running":
                    lp.record.status = "aborted"
        except ApiError as e:
            status, reason = "failed", f"the cell refused a step: {e.message}"
        except Exception as e:  # a bug must close the record, not leave it running
            log.exception("task run %s", task_run_id)
            status, reason = "failed", f"the task crashed: {type(e).__name__}: {e}"
        finally:
            self._save(task_run_id, status=status, reason=reason, final=True)
            with self._lock:
                self._active_id = None
                self._live = None

    # ---- records ------------------------------------------------------------------------------
    def _steps(self, loops) -> tuple[list[dict], str | None]:
        out, current = [], None
        for lp in loops:
            rec = lp.record
            atts = [{"run_id": a.result.get("run_id"), "params": {k: v for k, v in a.params.items() if k != "variant"},
                     "outcome": a.result.get("outcome", "?"), "failure_reason": a.result.get("failure_reason"),
                     "context": a.context, "resolution": a.resolution, "operator_time_s": a.operator_time_s,
                     "sim_time": a.result.get("sim_time")} for a in rec.attempts]
            last_ok = rec.attempts[-1].resolution if rec.status == "succeeded" and rec.attempts else None
            out.append({"name": rec.name, "skill": lp.step.skill, "tool": lp.step.tool, "status": rec.status,
                        "attempts": atts, "exceptions": [a.context for a in rec.attempts if a.context],
                        "resolution": (last_ok or "first try") if rec.status == "succeeded" else None})
            if rec.status in ("running", "aborted") or (current is None and rec.status in ("pending", "failed") and rec.attempts):
                current = rec.name
        return out, current

    def _save(self, task_run_id: int, status: str | None = None, reason: str | None = None, final: bool = False) -> None:
        live = self._live
        with self.db.begin() as s:
            row = s.get(TaskRunRow, task_run_id)
            if live is not None:
                row.steps, row.current_step = self._steps(live["loops"])
                row.cycle_time = float(live["executor"].sim_time)
            row.device_state = dict(self.door.snapshot().get("fixture_state") or {})
            if status is not None:
                row.status = status
            if final:
                row.reason = reason
                row.finished_at = utcnow()
        self._publish(row)

    def _update(self, task_run_id: int, status: str, reason: str | None = None) -> None:
        with self.db.begin() as s:
            row = s.get(TaskRunRow, task_run_id)
            row.status, row.reason = status, reason
        self._publish(row)

    def _publish(self, row: TaskRunRow) -> None:
        self.door.bus.publish({"type": "task_run",
                               "task_run": TaskRunOut.model_validate(row, from_attributes=True).model_dump(mode="json")})

    # ---- life and the monitor's hooks ---------------------------------------------------------
    def stop(self) -> None:
        if self._active_id is not None:
            try:
                self.abort(self._active_id, wait=5.0)
            except ApiError:
                pass

    def recover_interrupted(self) -> None:
        with self.db.begin() as s:
            for r in s.scalars(select(TaskRunRow).where(TaskRunRow.status.in_(("queued", "running", "awaiting_operator")))):
                r.status, r.finished_at = "aborted", utcnow()
                r.reason = "the server stopped during the task run (recovered at restart)"

    def on_event(self, ev: dict) -> bool:
        return False

    def on_tick(self, now: float) -> None:
        pass

    def on_cell_error(self, err) -> None:
        self._abort.set()


def hca_answer(params: dict, time_s: float, who: str) -> Answer:
    return Answer(dict(params), float(time_s), f"correction by {who}", operator=who)


__all__ = ["TaskService"]
