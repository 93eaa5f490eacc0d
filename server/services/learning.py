"""Learning jobs run by the server (issue 11): one job at a time, in a background thread of the
server's process, its roll-outs in forkserver worker processes (server.services.learning_pool),
never in the live cell, so the dashboard keeps working.

Jobs and their checkpoints live in the server's database (core.learning.store). Every roll-out
and update is published on the event bus as ``{"type": "learning", "job": JobOut}``. At start,
jobs a crash left ``running``/``pending`` become ``interrupted`` (resumable); a shutdown ends the
workers at once and leaves the job ``interrupted`` at its last checkpoint.
"""

from __future__ import annotations

import logging
import math
import os
import threading
from dataclasses import dataclass, field

from core.learning.executors import RayExecutor, check_ray_address
from core.learning.job import JobConfig, LearningJob, Progress
from core.learning.space import TANK_PARAM, LearningInputError, make_space
from core.learning.store import LearningStore
from core.skills.presets import PRESET_SOURCES, UnknownPreset, builtin_names, preset_params
from core.skills.registry import SkillInputError, parse_params
from server.errors import ApiError, conflict, not_found
from server.schemas_learning import JobOut
from server.services import catalog
from server.services.bus import EventBus
from server.services.catalog import skill_registry
from server.services.learned_presets import LearnedPresets
from server.services.learning_pool import JobInterrupted, ServerPool

log = logging.getLogger("reconcell.server")

RESUMABLE = ("cancelled", "interrupted", "failed")
MAX_ROLLOUTS = 1000


def _bad(e: Exception, field_: str | None = None) -> ApiError:
    msg = str(e)
    name = field_ or msg.split(":", 1)[0]
    return ApiError(422, msg, [{"field": name, "msg": msg, "type": "value_error"}])


@dataclass
class _Active:
    job: LearningJob
    executor: object
    stop: threading.Event = field(default_factory=threading.Event)
    progress: Progress | None = None
    thread: threading.Thread | None = None


class LearningService:
    def __init__(self, engine, bus: EventBus, max_workers: int | None = None):
        self.store = LearningStore(engine)
        self.presets = LearnedPresets(engine)
        self.bus = bus
        self.max_workers = max_workers or max(1, os.cpu_count() or 1)
        self._lock = threading.Lock()
        self._active: _Active | None = None

    # ---- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        for row in self.store.jobs():
            if row.status in ("running", "pending"):
                self.store.set_status(row.id, "interrupted", error=(
                    f"the server stopped while the job ran (found at restart); resume continues after "
                    f"update {row.updates_done} of {row.config.get('updates')}"))
        PRESET_SOURCES.append(self.presets.source)

    def stop(self, timeout: float = 30.0) -> None:
        if self.presets.source in PRESET_SOURCES:
            PRESET_SOURCES.remove(self.presets.source)
        a = self._active
        if a is None:
            return
        a.stop.set()
        if isinstance(a.executor, ServerPool):
            a.executor.abort()
        if a.thread is not None:
            a.thread.join(timeout)
            if a.thread.is_alive():
                log.warning("learning job %s did not stop within %.0f s", a.job.id, timeout)

    # ---- jobs --------------------------------------------------------------------------------
    def create(self, body) -> dict:
        if not (isinstance(body.workers, int) and 1 <= body.workers <= self.max_workers):
            raise _bad(LearningInputError(f"workers: must be an integer in [1, {self.max_workers}] "
                                          f"(this machine's cores), got {body.workers!r}"))
        fixed = dict(body.fixed)
        if body.preset is not None:
            try:
                fixed = {**preset_params(body.skill, body.preset, fixed), **fixed}
            except UnknownPreset as e:
                raise ApiError(422, f"preset: {e}", [{"field": "preset", "msg": str(e), "type": "value_error",
                                                     "allowed": e.known}]) from None
        for k, v in body.fixed.items():  # JSON has no inf/NaN, but 1e400 parses as inf
            if isinstance(v, float) and not math.isfinite(v):
                raise _bad(LearningInputError(f"fixed.{k}: must be a finite number, got {v}"), f"fixed.{k}")
        cfg = JobConfig(body.skill, list(body.params), algorithm=body.algorithm, updates=body.updates,
                        rollouts=body.rollouts, seed=body.seed, fixed=fixed, sd0_frac=body.sd0_frac,
                        offset_half_range=body.offset_half_range, executor=body.executor, workers=body.workers,
                        address=body.address, failure_distance=body.failure_distance)
        self._settle()
        with self._lock:
            self._refuse_if_busy()
            try:
                cfg.validate()
                if cfg.rollouts > MAX_ROLLOUTS:  # K samples are held in memory at once
                    raise LearningInputError(f"rollouts: K must be at most {MAX_ROLLOUTS} on this server, "
                                             f"got {cfg.rollouts}")
                if cfg.executor == "pool" and cfg.address:
                    raise LearningInputError("address: only for executor ray")
                executor = self._executor(cfg)
                job = LearningJob.create(cfg, self.store, check_executor=False)
            except LearningInputError as e:
                raise _bad(e) from None
            self._launch(job, executor)
        return self.out(job.id)

    def resume(self, jid: str) -> dict:
        self._settle()
        row = self._row(jid)
        with self._lock:
            self._refuse_if_busy()
            if row.status not in RESUMABLE:
                raise conflict(f"learning job {jid} is {row.status}; only a cancelled, interrupted or failed job "
                               f"resumes", status=row.status)
            try:
                job = LearningJob.resume(self.store, jid)
                executor = self._executor(job.config)
            except LearningInputError as e:
                raise _bad(e) from None
            self.store.set_status(jid, "pending")
            self._launch(job, executor)
        return self.out(jid)

    def cancel(self, jid: str) -> dict:
        row = self._row(jid)
        a = self._active
        if a is None or a.job.id != jid or row.status not in ("pending", "running"):
            raise conflict(f"learning job {jid} is {row.status}, not running", status=row.status)
        a.stop.set()  # the update in flight finishes and is checkpointed, then the job stops
        self._publish(jid)
        return self.out(jid)

    def _settle(self, timeout: float = 10.0) -> None:
        """The active job's status is final but its thread is still returning: wait for it, so a
        resume or a new job right after a job ended is not refused."""
        a = self._active
        if a is not None and a.thread is not None and a.thread is not threading.current_thread():
            row = self.store.job(a.job.id)
            if row is not None and row.status not in ("pending", "running"):
                a.thread.join(timeout)

    def _refuse_if_busy(self) -> None:
        a = self._active
        if a is not None:
            raise conflict(f"learning job {a.job.id} is running; one job at a time on this server "
                           f"(cancel it first)", active_job=a.job.id)

    def _executor(self, cfg: JobConfig):
        """The job's executor, not started: its workers (a forkserver pool, a local Ray or the
        connection to a Ray cluster: seconds to a minute) start in the job's thread, so the POST
        answers at once with the job ``pending``; an unreachable Ray then fails the job with
        the address in its ``error``. A malformed address is a 422 here."""
        if cfg.executor == "pool":
            return ServerPool(cfg.workers)
        check_ray_address(cfg.address)
        return RayExecutor(cfg.workers, cfg.address)

    def _launch(self, job: LearningJob, executor) -> None:
        a = _Active(job, executor)
        a.thread = threading.Thread(target=self._run, args=(a,), name=f"learning-{job.id}", daemon=True)
        self._active = a
        a.thread.start()

    def _run(self, a: _Active) -> None:
        jid = a.job.id
        try:
            a.job.run(lambda p: self._on_progress(a, p), a.stop.is_set, executor=a.executor)
        except JobInterrupted:
            self.store.set_status(jid, "interrupted", error=(
                f"the server stopped during update {a.job.updates_done + 1}; resume continues from the "
                f"checkpoint after update {a.job.updates_done}"))
        except Exception:  # noqa: BLE001 - run() stored the message and marked the job failed
            log.exception("learning job %s failed", jid)
        finally:
            with self._lock:  # before the workers are shut down: a new job may start meanwhile
                if self._active is a:
                    self._active = None
            try:
                a.executor.close()
            finally:
                self._publish(jid)

    def _on_progress(self, a: _Active, p: Progress) -> None:
        a.progress = p
        self._publish(a.job.id)

    def _publish(self, jid: str) -> None:
        self.bus.publish({"type": "learning", "job": JobOut.model_validate(self.out(jid)).model_dump(mode="json")})

    # ---- reading -----------------------------------------------------------------------------
    def _row(self, jid: str):
        row = self.store.job(jid)
        if row is None:
            raise not_found(f"learning job {jid!r}")
        return row

    def out(self, jid: str) -> dict:
        row = self._row(jid)
        cfg = row.config
        a = self._active
        live = a if a is not None and a.job.id == jid else None
        p = live.progress if live is not None else None
        curve = [{"update": u.update, "cost_mean": _mean(u.costs), "cost_min": min(u.costs), "cost_sd": _sd(u.costs),
                  "wall_time": u.wall_time} for u in self.store.updates(jid)]
        return {
            "id": row.id, "skill": row.skill, "algorithm": row.algorithm, "status": row.status,
            "cancel_requested": bool(live and live.stop.is_set()), "params": list(cfg["params"]), "config": cfg,
            "progress": {"update": row.updates_done, "updates": cfg["updates"],
                         "rollouts_done": p.rollouts_done if p and p.update == row.updates_done else 0,
                         "rollouts": cfg["rollouts"], "rollouts_per_min": p.rollouts_per_min if p else None},
            "best_cost": row.best_cost, "best_params": row.best_params, "curve": curve, "error": row.error,
            "created_at": row.created_at, "updated_at": row.updated_at,
        }

    def list(self) -> list[dict]:
        return [self.out(r.id) for r in reversed(self.store.jobs())]

    def learnable(self) -> list[dict]:
        """Per skill of the registry: the parameters a job can learn, with their boxes (eq. 10)."""
        out = []
        for name, spec in sorted(skill_registry().items()):
            fields = getattr(spec, "params_model", None)
            if fields is None:
                continue
            items = []
            for f, info in fields.model_fields.items():
                try:
                    sp = make_space(name, [f])
                except LearningInputError:
                    continue
                items.append({"name": f, "lower": sp.lower[0], "upper": sp.upper[0],
                              "description": info.description or ""})
            if items:
                sp = make_space(name, [TANK_PARAM], allow_tank=True)
                items.append({"name": TANK_PARAM, "lower": sp.lower[0], "upper": sp.upper[0],
                              "description": "initial energy of the task-energy tank (D3.3 §3), J"})
                out.append({"skill": name, "params": items})
        return out

    # ---- presets -----------------------------------------------------------------------------
    def save_preset(self, jid: str, name: str) -> dict:
        row = self._row(jid)
        builtin = builtin_names(row.skill)
        if name in builtin:
            raise conflict(f"name: {name!r} is a built-in preset of {row.skill} (built-in: {', '.join(sorted(builtin))}); "
                           f"choose another name", name=name)
        if self.presets.get(row.skill, name) is not None:
            raise conflict(f"name: {row.skill} already has a learned preset {name!r}; choose another name", name=name)
        if not row.best_params:
            raise conflict(f"learning job {jid} has no finished update yet, so no best parameters", status=row.status)
        # a learned task energy (E_tank0) is part of the preset: a run with it goes inside the
        # task-energy tank as the roll-outs did (server.services.catalog.resolve_run)
        params = {**row.config.get("fixed", {}), **row.best_params}
        try:
            parse_params(row.skill, {k: v for k, v in params.items() if k != TANK_PARAM})
        except SkillInputError as e:
            raise ApiError(422, f"job {jid}'s parameters are not valid for {row.skill}: {e}") from None
        extra = None
        p = self.presets.add(row.skill, name, params, jid, float(row.best_cost), extra)
        return preset_out(p)


    def delete_preset(self, skill: str, name: str) -> dict:
        """Delete a learned preset of ``skill``: 404 for an unknown skill or preset, 409 for a
        built-in one (``default``, ``table1``: they are code, not data)."""
        catalog.get_skill(skill)  # 404 naming the known skills
        builtin = builtin_names(skill)
        if name in builtin:
            raise conflict(f"preset: {name!r} is a built-in preset of {skill} and cannot be deleted "
                           f"(built-in: {', '.join(builtin)}); only learned presets can",
                           preset=name, builtin=builtin)
        row = self.presets.delete(skill, name)
        if row is None:
            learned = [r.name for r in self.presets.list(skill)]
            raise ApiError(404, f"preset: {skill} has no learned preset {name!r}; learned presets: "
                                f"{', '.join(learned) or 'none'}")
        return preset_out(row)


def preset_out(p) -> dict:
    return {"skill": p.skill, "name": p.name, "params": p.params, "job_id": p.job_id, "cost": p.cost,
            "extra": p.extra, "created_at": p.created_at}


def _mean(xs) -> float:
    return float(sum(xs) / len(xs))


def _sd(xs) -> float:
    m = _mean(xs)
    return float(math.sqrt(sum((x - m) ** 2 for x in xs) / len(xs)))
