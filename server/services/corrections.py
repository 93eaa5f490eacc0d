"""Operator corrections (issue 10, A.4 §4.3 incremental kinesthetic guidance): recorded from the
cell's telemetry ring into the knowledge base while the operator guides the robot.

Start: the run must be awaiting an operator; the cell runs a Retrace program (core.control.retrace)
over the TCP path the skill executed. The operator's input (the gizmo via /ws/guidance, or REST)
retraces, then leaves the path (past 12 N of lateral pull, or the phase switch) for free guidance.
Every monitor period (50 ms) the new rows of the ring are decimated to RATE_HZ and buffered; each
≤ CHUNK_S of samples is committed (core.exceptions.knowledge: append_chunk), so a crash loses at
most that. Finish stores the tail and closes the correction in one transaction, then resumes the
skill with its target shifted by the correction's net lateral displacement; discard drops it and
the robot holds again. Targets farther than REACH from the exception pose are clamped and the
reply says so.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field

import numpy as np

from core.control.retrace import Retrace, rail
from core.exceptions.correction import (COLUMNS, FREE, RETRACE, ChunkBuffer, CorrectionRefused, sample_rows)
from core.exceptions.knowledge import NotFound, StateError
from server.db import ExceptionRow
from server.errors import ApiError, conflict, not_found
from server.guidance import to_program_input
from server.services import catalog
from server.services.episode import Episode, Episodes, PathTracker, hold, resume, set_states
from server.services.strategies import context_of, exception_pose

log = logging.getLogger("reconcell.server")

RATE_HZ = 200.0  # recorded sample rate (≥ 100 Hz, the floor)
CHUNK_S = 0.5  # s of samples per committed chunk (≤ 1 s)
REACH = 0.05  # m: a correction's targets stay within this distance of the exception pose
#: a person guides in real time: while a correction records, the cell runs realtime (a fast-mode
#: loop would outrun the operator's hand and overrun the 10 s telemetry ring between two
#: harvests on a loaded machine); the mode before is restored at finish / discard / the run's end
TEL_FIELDS = ["p_tcp", "quat_tcp", "q", "wrench_ext", "phase_code", "resume_s"]


@dataclass
class Recorder:
    correction_id: int
    run_id: int
    t0: float  # sim time the retrace program was submitted, s
    p_exc: np.ndarray
    R_exc: np.ndarray
    buf: object = None
    t_last: float = -1.0
    chunks: int = 0
    n_samples: int = 0  # committed so far
    notices: list = field(default_factory=list)
    #: who guides it now (the starter, or who took it over from another screen; issue 20)
    owner: str = ""


def _resume_aim(ep: Episode) -> tuple[float, float]:
    try:
        spec = catalog.get_skill(ep.skill)
        return spec.resume_search(ep.params).aim if hasattr(spec, "resume_search") else (0.0, 0.0)
    except Exception:  # a skill without one resumes where the tool is
        log.exception("resume aim of %s", ep.skill)
        return (0.0, 0.0)


def _quats_to_R(q: np.ndarray) -> np.ndarray:
    """(N, 4) w, x, y, z quaternions → (N, 3, 3) rotation matrices."""
    from scipy.spatial.transform import Rotation
    q = np.asarray(q, float).reshape(-1, 4)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()


class CorrectionService:
    def __init__(self, door, db, kb, episodes: Episodes):
        self.door, self.db, self.kb, self.eps = door, db, kb, episodes
        self._rec: dict[int, Recorder] = {}  # correction id → its recorder
        self.paths = PathTracker()  # the active run's TCP path (the ring holds only ~10 s)
        self._mode_before: str | None = None

    # ---- requests -----------------------------------------------------------------------------
    def start(self, exc_id: int, operator: str = "", note: str = "") -> dict:
        with self.db.read() as s:
            row = s.get(ExceptionRow, exc_id) if 0 < exc_id < 2**63 else None
        if row is None:
            raise not_found(f"exception {exc_id}")
        with self.eps.lock:
            ep = self.eps.by_exception(exc_id)
            if ep is None or ep.state != "awaiting_operator":
                raise conflict(f"exception {exc_id} is {row.status}, not awaiting an operator", status=row.status)
            path = self.paths.path(ep.run_id, ep.t_skill_start, row.t)  # what executed_path shows
            if len(path) < 2 or float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) < 1e-3:
                raise conflict(f"the skill of run {ep.run_id} moved the tool less than 1 mm before the exception: "
                               f"there is no path to retrace; abort the run", status=row.status)
            p_exc, R_exc, p_target = exception_pose(row)
            # the context the correction answers is the run's first exception's: a later one
            # (a strategy's resumed attempt that failed) was classified from a resumed, searching
            # approach the classifier never saw in training — measured in the 12-fault campaign
            # (issue 20): 5 of 6 such corrections were filed under a wrong axis or sign (y+7.2 mm
            # as x-3), and the strategies they fed ended 1.9 mm RMS off along the axis. Its stop is stored
            # relative to that first attempt's target, the frame the context's magnitude is in.
            ctx_row, target = row, p_target
            if ep.first_exception_id not in (None, exc_id):
                with self.db.read() as s:
                    ctx_row = s.get(ExceptionRow, ep.first_exception_id) or row
                if ctx_row is not row and ep.p_first_target_base is not None:
                    target = ep.p_first_target_base
            ctx_id = self.kb.add_context(context_of(ctx_row), exception_id=exc_id, skill=row.skill,
                                         stop_offset_base=p_exc - target)
            cid = self.kb.start_correction(ctx_id, operator=operator, note=note)
            t0 = self.door.sim_time()
            try:
                self.door.submit(self.door.commands.StartProgram(program=functools.partial(Retrace, path),
                                                                 run_id=ep.run_id), "the retrace")
            except ValueError as e:  # the path cannot be retraced: nothing recorded stays open
                self.kb.discard(cid)
                raise conflict(f"the retrace could not start: {e}", status=row.status) from None
            self._rec[cid] = Recorder(cid, ep.run_id, t0, p_exc, R_exc, ChunkBuffer(RATE_HZ, CHUNK_S), t_last=t0,
                                      owner=operator or "an operator")
            ep.state, ep.correction_id, ep.context_id = "correcting", cid, ctx_id
            self._mode_before = self.door.mode
            if self._mode_before == "fast":
                self.door.set_mode("realtime")
            set_states(self.door, self.db, ep, "correcting", "correcting", {"by": "operator", "correction_id": cid})
        self._publish(cid, "recording", owner=operator or "an operator")
        return self.get(cid)

    def takeover(self, corr_id: int, operator: str) -> dict:
        """Another screen takes a recording correction over (issue 20 "second screen"): from now
        on only ``operator``'s requests guide, switch, finish or discard it (a request naming
        someone else is a 409 saying who has it). The recording goes on uninterrupted."""
        with self.eps.lock:
            rec, _ = self._recording(corr_id, "take over")
            before, rec.owner = rec.owner, operator
        log.info("correction %s taken over by %r from %r", corr_id, operator, before)
        self._publish(corr_id, "recording", owner=operator, taken_over_from=before)
        return self.get(corr_id)

    @staticmethod
    def _check_owner(rec: Recorder, operator: str | None, doing: str) -> None:
        """A request that names its operator must be the owner's (no name: a script, unchecked)."""
        if operator is not None and operator != rec.owner:
            raise conflict(f"cannot {doing} correction {rec.correction_id}: {rec.owner} is correcting it; "
                           f"take it over first (POST /api/corrections/{rec.correction_id}/takeover)",
                           owner=rec.owner)

    def executed_path(self, exc_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool] | None:
        """What the operator retraces for exception ``exc_id``: the skill's executed TCP path as
        the Retrace controller follows it (core.control.retrace.rail points, (k, 3), m,
        base; (0, 3) if it moved too little), the stop pose (p (3,) m, R (3, 3)), base, and whether
        the path is tracked up to the stop yet (the monitor harvests it every period). None if no
        run of this server holds at that exception. For the 3D view (server/viewer.py)."""
        with self.eps.lock:
            ep = self.eps.by_exception(exc_id)
            if ep is None:
                return None
            run_id, t_from = ep.run_id, ep.t_skill_start
        with self.db.read() as s:
            row = s.get(ExceptionRow, exc_id)
        if row is None:
            return None
        p_exc, R_exc, _ = exception_pose(row)
        try:
            pts = rail(self.paths.path(run_id, t_from, row.t)).points
        except ValueError:  # fewer than two points a step apart: nothing to retrace
            pts = np.zeros((0, 3))
        return pts, p_exc, R_exc, self.paths.covers(run_id, row.t)

    def clamp_target(self, p) -> tuple[list[float], str | None]:
        """A guidance target during a correction, within REACH of the exception pose."""
        # no lock: called from the event loop (/ws/guidance), which must not wait on the monitor
        rec = next(iter(list(self._rec.values())), None)
        p = np.asarray(p, float)
        if rec is None:
            return p.tolist(), None
        d = p - rec.p_exc
        n = float(np.linalg.norm(d))
        if n <= REACH:
            return p.tolist(), None
        q = rec.p_exc + d * (REACH / n)
        notice = (f"target clamped: {n * 1e3:.1f} mm from the exception pose, more than the "
                  f"{REACH * 1e3:.0f} mm a correction may reach")
        rec.notices.append(notice)
        return q.tolist(), notice

    def phase(self, corr_id: int, phase: str, operator: str | None = None) -> dict:
        with self.eps.lock:
            rec, _ = self._recording(corr_id, "switch the phase of")
            self._check_owner(rec, operator, "switch the phase of")
            self.door.submit(self.door.commands.ProgramInput(payload={"phase": phase}), "the phase switch")
        return self.get(corr_id)

    def guide(self, corr_id: int, inp, operator: str | None = None) -> dict:
        """REST guidance input (server.schemas.GuidanceInput) for a recording correction."""
        with self.eps.lock:
            rec, _ = self._recording(corr_id, "guide")
            self._check_owner(rec, operator, "guide")
            payload = to_program_input(inp)
            notice = None
            if payload.get("target") is not None:
                payload["target"]["p"], notice = self.clamp_target(payload["target"]["p"])
            self.door.submit(self.door.commands.ProgramInput(payload=payload), "the guidance input")
        return {"ok": True, "notice": notice}

    def finish(self, corr_id: int, operator: str | None = None) -> dict:
        with self.eps.lock:
            rec, ep = self._recording(corr_id, "finish")
            self._check_owner(rec, operator, "finish")
            self._harvest(rec)
            tail = rec.buf.take()
            try:
                info = self.kb.finish(corr_id, tail)
            except CorrectionRefused as e:
                if len(tail):  # keep what was recorded; the recording goes on
                    self.kb.append_chunk(corr_id, tail)
                    rec.n_samples += len(tail)
                raise ApiError(422, f"correction {corr_id} refused: {e}", {"status": "recording"}) from None
            except StateError as e:
                raise conflict(str(e)) from None
            self._rec.pop(corr_id, None)
            self._restore_mode()
            # where the operator left the tool (on the goal), plus the skill's resume aim
            # (SkillSpec.resume_search; the resumed attempt searches around it)
            aim = _resume_aim(ep)
            p_now = np.asarray(self.door.snapshot()["p_tcp"], float)
            resume(self.door, ep, p_aim=p_now + [aim[0], aim[1], 0.0])
            ep.correction_id = None
            set_states(self.door, self.db, ep, "running", "resolving",
                       {"correction_id": corr_id, "resumed_shift_base": ep.shift.tolist(),
                        "operator_time_s": info.duration_s})
        self._publish(corr_id, "finished")
        return self.get(corr_id)

    def discard(self, corr_id: int, operator: str | None = None) -> dict:
        with self.eps.lock:
            rec, ep = self._recording(corr_id, "discard")
            self._check_owner(rec, operator, "discard")
            self._rec.pop(corr_id, None)
            self._restore_mode()
            self.kb.discard(corr_id)
            ep.state, ep.correction_id = "awaiting_operator", None
            hold(self.door, ep)
            set_states(self.door, self.db, ep, "awaiting_operator", "awaiting_operator",
                       {"waiting_because": f"correction {corr_id} discarded", "by": None, "correction_id": None})
        self._publish(corr_id, "discarded")
        return self.get(corr_id)

    def get(self, corr_id: int, samples: bool = False) -> dict:
        info = self._info(corr_id)
        d = {k: getattr(info, k) for k in ("id", "context_id", "exception_id", "label", "level2", "cell", "operator",
                                           "status", "started_at", "finished_at", "n_samples", "duration_s",
                                           "rate_hz", "resume_s", "displacement_base", "note")}
        rec = self._rec.get(corr_id)
        d["owner"] = rec.owner if rec is not None else info.operator
        if rec is not None:
            d["notices"] = rec.notices[-5:]
        if samples:
            sm = self.kb.samples(corr_id)
            d["columns"] = list(COLUMNS)
            d["samples"] = np.round(sm.data, 6).tolist()
        return d

    def delete(self, corr_id: int) -> None:
        self._info(corr_id)
        try:
            self.kb.delete_correction(corr_id)
        except StateError as e:
            raise conflict(str(e)) from None
        self.door.bus.publish({"type": "correction", "correction": {"id": corr_id, "status": "deleted"}})

    def _info(self, corr_id: int):
        if not 0 < corr_id < 2**63:
            raise not_found(f"correction {corr_id}")
        try:
            return self.kb.correction(corr_id)
        except NotFound:
            raise not_found(f"correction {corr_id}") from None

    def _recording(self, corr_id: int, doing: str) -> tuple[Recorder, Episode]:
        info = self._info(corr_id)
        rec = self._rec.get(corr_id)
        ep = self.eps.get(rec.run_id) if rec is not None else None
        if info.status != "recording" or rec is None or ep is None or ep.correction_id != corr_id:
            state = info.status if info.status != "recording" else "recording on another server or before a restart"
            raise conflict(f"cannot {doing} correction {corr_id}: it is {state}", status=info.status)
        return rec, ep

    def _restore_mode(self) -> None:
        if self._mode_before is not None and self.door.mode != self._mode_before and self.door.mode == "realtime":
            self.door.set_mode(self._mode_before)
        self._mode_before = None

    def _publish(self, corr_id: int, status: str, **extra) -> None:
        """``extra``: e.g. ``owner`` (who guides it; every screen shows it) and ``taken_over_from``."""
        self.door.bus.publish({"type": "correction", "correction": {"id": corr_id, "status": status, **extra}})

    # ---- recording: the monitor's hooks -------------------------------------------------------
    def _harvest(self, rec: Recorder) -> None:
        tel = self.door.telemetry.since(rec.t_last + 5e-4, TEL_FIELDS)
        t = tel["t"]
        if not len(t):
            return
        if t[0] > rec.t_last + 0.01 and rec.t_last > rec.t0:  # the ring overran between two harvests
            log.warning("correction %s: %.3f s of samples lost (the ring overran)", rec.correction_id, t[0] - rec.t_last)
        rec.t_last = float(t[-1])
        # rows of the retrace program (not the hold before it) that the decimation keeps: only
        # those are built, in one batch (1 kHz rows one by one took 25–250 ms per harvest, under
        # the lock a finish request waits on)
        t_rel = t - rec.t0
        retrace = np.flatnonzero(np.isfinite(tel["phase_code"]))
        keep = retrace[rec.buf.kept(t_rel[retrace])]
        if not len(keep):
            return
        rows = sample_rows(t_rel[keep], tel["p_tcp"][keep], _quats_to_R(tel["quat_tcp"][keep]), tel["q"][keep],
                           tel["wrench_ext"][keep], np.where(tel["phase_code"][keep] >= 0.5, FREE, RETRACE),
                           tel["resume_s"][keep], rec.p_exc, rec.R_exc)
        for row in rows:
            t_first = rec.buf.t_first
            if t_first is not None and row[0] - t_first > CHUNK_S:  # a gap: never > CHUNK_S
                self._commit(rec)
            rec.buf.add(row)
            if rec.buf.ready():
                self._commit(rec)
                rec.chunks += 1

    def _commit(self, rec: Recorder) -> None:
        """Commit the buffered chunk and tell the dashboard how far the recording is (it shows
        the count live from this event; no polling)."""
        chunk = rec.buf.take()
        self.kb.append_chunk(rec.correction_id, chunk)
        rec.n_samples += len(chunk)
        t = np.asarray(chunk.data)[:, 0] if len(chunk) else np.zeros(0)
        self.door.bus.publish({"type": "correction", "correction": {
            "id": rec.correction_id, "status": "recording", "n_samples": rec.n_samples,
            "t_last_s": round(float(t[-1]), 4) if len(t) else None}})

    def on_event(self, ev: dict) -> bool:
        return False

    def on_tick(self, now: float) -> None:
        try:
            self.paths.update(self.door.active_run, self.door.telemetry)
        except Exception:
            log.exception("tracking the executed path")
        with self.eps.lock:
            for cid, rec in list(self._rec.items()):
                ep = self.eps.get(rec.run_id)
                if ep is None or ep.correction_id != cid:  # the run ended (abort): the loop discarded it
                    self._rec.pop(cid, None)
                    self._restore_mode()
                    continue
                try:
                    self._harvest(rec)
                except Exception:
                    log.exception("recording correction %s", cid)

    def on_cell_error(self, err) -> None:
        pass
