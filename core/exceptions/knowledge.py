"""The knowledge base of exception strategies (D3.3 §4): contexts, the corrections recorded for
them, and every autonomous use of a strategy with its outcome. It lives in the database, so it
survives restarts, and several cells can share one (SQLite by default; PostgreSQL by a
``postgresql+psycopg://`` URL). Tables are ``kb_*``, on their own DeclarativeBase, so they can sit
in the server's database or in one of their own.

Data that must not be lost: a correction is written while it is recorded, one committed chunk
(≤ 1 s of samples) at a time, so a crash loses at most the last second; :meth:`finish` validates
and closes it in one transaction (a refused correction stays ``recording``, nothing half-written
becomes ``finished``); :meth:`mark_incomplete_on_start` closes a cell's recordings that a crash
interrupted as ``incomplete``, keeping their samples. Cells are told apart by ``cell`` so one
cell's restart never touches another's live recording.
"""

from __future__ import annotations

import math

import threading
from contextlib import contextmanager
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
from sqlalchemy import create_engine, event, func, select
from sqlalchemy.engine import make_url
from sqlalchemy.exc import (ArgumentError, IntegrityError, InterfaceError, OperationalError,
                            ProgrammingError)
from sqlalchemy.orm import Session, sessionmaker

from core.exceptions.correction import (MAX_CHUNK_S, MIN_DURATION_S, MIN_RATE_HZ, CorrectionSamples,
                                        summarise, validate_for_finish)
from core.exceptions.knowledge_tables import (ChunkRow, ContextRow, CorrectionRow, KBBase, UseRow, sqlite_pragmas,
                                              sqlite_pragmas_manual_begin, utcnow)
from core.exceptions.strategy import Demonstration, ExceptionContext, LWRParams, Strategy, propose
from core.sqlstore import add_missing_columns, as_utc

DEFAULT_URL = "sqlite:///reconcell.db"
OUTCOMES = ("pending", "succeeded", "failed")
#: a class's strategy that failed this many times in a row is flagged for the operator to retire
#: (a poisoned demonstration otherwise fails every repeat of its class)
FLAG_AFTER_FAILURES = 3


class DatabaseUnavailable(ValueError):
    """The URL is not a database URL, or the database cannot be reached: the message says which."""


class NotFound(LookupError):
    """No such context, correction or use."""


class StateError(ValueError):
    """The record is not in a state that allows the request (an HTTP 409): the message says which."""


@dataclass(frozen=True)
class CorrectionInfo:
    id: int
    context_id: int
    exception_id: int | None
    label: str
    level2: str
    cell: str
    operator: str
    status: str
    started_at: datetime
    finished_at: datetime | None
    n_samples: int
    duration_s: float | None
    rate_hz: float | None
    resume_s: float | None
    displacement_base: list | None
    note: str


@dataclass(frozen=True)
class UseInfo:
    id: int
    context_id: int
    level2: str
    cell: str
    correction_ids: tuple[int, ...]
    weights: tuple[float, ...]
    outcome: str
    note: str
    created_at: datetime
    finished_at: datetime | None


@dataclass(frozen=True)
class StrategyStats:
    """One level-2 class's strategy: how many corrections it draws on, how often it was used,
    how it ended (``success_rate`` over the uses with an outcome; None before the first), and
    whether it keeps failing (``flagged``)."""

    level2: str
    n_corrections: int
    uses: int
    succeeded: int
    failed: int
    success_rate: float | None
    #: failed uses in a row (the latest ones) that drew on the class's current corrections
    consecutive_failures: int = 0
    flagged: bool = False  # consecutive_failures ≥ FLAG_AFTER_FAILURES: retire it (or delete a correction)


class KnowledgeBase:
    def __init__(self, url: str = DEFAULT_URL, cell: str = "cell-0", **engine_kw: Any):
        self.url, self.cell = url, cell
        self.lwr = LWRParams()  # how strategy_for combines the corrections (core.exceptions.strategy)
        try:
            make_url(url)
        except ArgumentError:
            raise DatabaseUnavailable(f"not a database URL: {url!r} (e.g. sqlite:///reconcell.db or "
                                      f"postgresql+psycopg://user@host:5432/db)") from None
        sqlite = url.startswith("sqlite")
        if sqlite:
            path = make_url(url).database
            if path and path != ":memory:":
                Path(path).parent.mkdir(parents=True, exist_ok=True)
            engine_kw.setdefault("connect_args", {"check_same_thread": False, "timeout": 10})
        self.engine = create_engine(url, **engine_kw)
        self._write_engine = self.engine
        if sqlite:
            event.listen(self.engine, "connect", sqlite_pragmas)
            # Writes take SQLite's write lock at BEGIN: a read-check-write (is it still recording?)
            # in a deferred transaction could otherwise interleave with another process's.
            self._write_engine = create_engine(url, **engine_kw)
            event.listen(self._write_engine, "connect", sqlite_pragmas_manual_begin)
            event.listen(self._write_engine, "begin", lambda conn: conn.exec_driver_sql("BEGIN IMMEDIATE"))
        try:
            try:
                KBBase.metadata.create_all(self._write_engine)
            except (IntegrityError, ProgrammingError):  # another cell created them at that moment
                KBBase.metadata.create_all(self._write_engine)
            try:  # an older knowledge base lacks the columns added since (the plain engine: the
                # write engine's BEGIN IMMEDIATE would lock against the inspector's own connection)
                add_missing_columns(self.engine, KBBase.metadata.sorted_tables)
            except (IntegrityError, ProgrammingError):  # another cell added one at that moment
                add_missing_columns(self.engine, KBBase.metadata.sorted_tables)
        except (OperationalError, InterfaceError) as e:
            raise DatabaseUnavailable(f"cannot open the knowledge base at {url}: "
                                      f"{str(e.orig).strip().splitlines()[0] if e.orig else e}") from None
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._writes = sessionmaker(self._write_engine, expire_on_commit=False)
        self._lock = threading.Lock()  # one writer per process: queue here, not in busy retries

    @contextmanager
    def _write(self) -> Iterator[Session]:
        with self._lock, self._writes.begin() as s:
            yield s

    def close(self) -> None:
        self.engine.dispose()
        self._write_engine.dispose()

    # ---- contexts -----------------------------------------------------------------------------
    def add_context(self, ctx: ExceptionContext, exception_id: int | None = None,
                    skill: str | None = None, stop_offset_base: np.ndarray | None = None) -> int:
        """``stop_offset_base`` (3,) m: for a correction's context, where the corrected exception
        stopped the tool relative to the target ``ctx`` was measured against (ContextRow)."""
        off = None if stop_offset_base is None else [float(v) for v in np.asarray(stop_offset_base, float).reshape(3)]
        with self._write() as s:
            row = ContextRow(exception_id=exception_id, skill=skill, label=ctx.label, level2=ctx.level2,
                             magnitude_m=float(ctx.magnitude_m), ft_features=ctx.ft_features.tolist(),
                             confidences=list(ctx.confidences), novel=bool(ctx.novel), stop_offset_base=off,
                             across_m=float(ctx.across_m) if math.isfinite(ctx.across_m) else None)
            s.add(row)
            s.flush()
            return row.id

    def context(self, context_id: int) -> ExceptionContext:
        with self._sessions() as s:
            return _context(_get(s, ContextRow, context_id))

    # ---- recording ----------------------------------------------------------------------------
    def start_correction(self, context_id: int, operator: str = "", note: str = "") -> int:
        with self._write() as s:
            _get(s, ContextRow, context_id)
            row = CorrectionRow(context_id=context_id, cell=self.cell, operator=operator[:64],
                                status="recording", note=note[:256])
            s.add(row)
            s.flush()
            return row.id

    def append_chunk(self, correction_id: int, chunk: CorrectionSamples) -> int:
        """Store (and commit) ≤ 1 s of samples of a recording correction; returns the chunk's seq."""
        with self._write() as s:
            row = _get(s, CorrectionRow, correction_id, lock=True)
            _require(row, ("recording",), "append samples to")
            return _append(s, row, chunk)

    def finish(self, correction_id: int, last_chunk: CorrectionSamples | None = None,
               min_duration: float = MIN_DURATION_S, min_rate_hz: float = MIN_RATE_HZ) -> CorrectionInfo:
        """Append the tail, validate and close the correction, all in one transaction. Raises
        :class:`~core.exceptions.correction.CorrectionRefused` (nothing changes) if it is empty,
        too short or too sparse, :class:`StateError` if it is not recording."""
        with self._write() as s:
            row = _get(s, CorrectionRow, correction_id, lock=True)
            _require(row, ("recording",), "finish")
            if last_chunk is not None and len(last_chunk):
                _append(s, row, last_chunk)
            samples = _samples(s, correction_id)
            validate_for_finish(samples, min_duration, min_rate_hz)  # raises: the transaction rolls back
            sm = summarise(samples)
            row.status, row.finished_at = "finished", utcnow()
            row.duration_s, row.rate_hz = sm.duration, samples.rate_hz
            row.resume_s = None if np.isnan(sm.resume_s) else sm.resume_s
            row.displacement_base = sm.displacement_base.tolist()
            s.flush()
            return _info(s, row)

    def discard(self, correction_id: int) -> CorrectionInfo:
        """Drop a recording (or an incomplete one): its samples are deleted, the record stays."""
        with self._write() as s:
            row = _get(s, CorrectionRow, correction_id, lock=True)
            _require(row, ("recording", "incomplete"), "discard")
            for c in s.scalars(select(ChunkRow).where(ChunkRow.correction_id == correction_id)):
                s.delete(c)
            row.status, row.finished_at, row.n_samples = "discarded", utcnow(), 0
            s.flush()
            return _info(s, row)

    def mark_incomplete_on_start(self) -> list[int]:
        """At a cell's start: its recordings that a crash left open become ``incomplete``."""
        with self._write() as s:
            rows = list(s.scalars(select(CorrectionRow).where(CorrectionRow.status == "recording",
                                                              CorrectionRow.cell == self.cell)
                                  .with_for_update()))
            for r in rows:
                r.status, r.finished_at = "incomplete", utcnow()
            return [r.id for r in rows]

    def delete_correction(self, correction_id: int) -> None:
        """Remove a bad demonstration from the knowledge base: its samples are deleted, the record
        stays as ``deleted`` (its uses keep its id as history, and the id is never handed out
        again — SQLite reuses the highest rowid once that row is gone)."""
        with self._write() as s:
            row = _get(s, CorrectionRow, correction_id, lock=True)
            if row.status == "recording":
                raise StateError(f"correction {correction_id} is recording: discard it first")
            if row.status == "deleted":
                raise StateError(f"correction {correction_id} is already deleted")
            for c in s.scalars(select(ChunkRow).where(ChunkRow.correction_id == correction_id)):
                s.delete(c)
            row.status, row.n_samples = "deleted", 0

    def retire(self, level2: str, note: str = "") -> list[int]:
        """Retire a class's strategy: its finished corrections become ``retired`` (kept, samples
        and all, but no strategy draws on them), so the next exception of the class goes to the
        operator and a fresh demonstration replaces them. Returns their ids; raises
        :class:`NotFound` if the class has no finished correction."""
        with self._write() as s:
            rows = list(s.scalars(select(CorrectionRow).join(ContextRow, ContextRow.id == CorrectionRow.context_id)
                                  .where(CorrectionRow.status == "finished", ContextRow.level2 == level2)
                                  .with_for_update()))
            if not rows:
                raise NotFound(f"no finished corrections in class {level2!r} to retire")
            for r in rows:
                r.status = "retired"
                if note:
                    r.note = note[:256]
            return [r.id for r in rows]

    # ---- reading ------------------------------------------------------------------------------
    def correction(self, correction_id: int) -> CorrectionInfo:
        with self._sessions() as s:
            return _info(s, _get(s, CorrectionRow, correction_id))

    def samples(self, correction_id: int) -> CorrectionSamples:
        with self._sessions() as s:
            _get(s, CorrectionRow, correction_id)
            return _samples(s, correction_id)

    def corrections(self, status: str | None = None, level2: str | None = None) -> list[CorrectionInfo]:
        with self._sessions() as s:
            q = select(CorrectionRow).join(ContextRow, ContextRow.id == CorrectionRow.context_id)
            if status is not None:
                q = q.where(CorrectionRow.status == status)
            if level2 is not None:
                q = q.where(ContextRow.level2 == level2)
            return [_info(s, r) for r in s.scalars(q.order_by(CorrectionRow.id))]

    def demonstrations(self, level2: str) -> list[Demonstration]:
        """The finished corrections of a level-2 class, with their contexts and samples."""
        with self._sessions() as s:
            q = (select(CorrectionRow, ContextRow).join(ContextRow, ContextRow.id == CorrectionRow.context_id)
                 .where(CorrectionRow.status == "finished", ContextRow.level2 == level2)
                 .order_by(CorrectionRow.id))
            rows = s.execute(q).all()
            blobs: dict[int, list[CorrectionSamples]] = {c.id: [] for c, _ in rows}
            for cid, b in s.execute(select(ChunkRow.correction_id, ChunkRow.data)  # one query, not one each
                                    .where(ChunkRow.correction_id.in_(list(blobs)))
                                    .order_by(ChunkRow.correction_id, ChunkRow.seq)):
                blobs[cid].append(CorrectionSamples.from_bytes(b))
            return [Demonstration(c.id, _context(x), CorrectionSamples.concat(blobs[c.id]),
                                  stop_offset_base=None if x.stop_offset_base is None else np.array(x.stop_offset_base, float),
                                  exception_id=x.exception_id) for c, x in rows]

    def strategy_for(self, ctx: ExceptionContext, params: LWRParams | None = None,
                     stop_offset: Callable[[int | None], np.ndarray | None] | None = None) -> Strategy | None:
        """The LWR strategy from the related corrections, or None (ask the operator).
        ``stop_offset(exception_id)``: where that exception stopped the tool relative to its
        attempt's target (base, m; the cell's exception record holds it), so that the strategy's
        end is interpolated in the fault's frame — for the corrections stored without their own
        (ContextRow.stop_offset_base)."""
        demos = self.demonstrations(ctx.level2)
        if stop_offset is not None:
            demos = [d if d.stop_offset_base is not None else replace(d, stop_offset_base=stop_offset(d.exception_id))
                     for d in demos]
        return propose(ctx, demos, params or self.lwr)

    # ---- uses and outcomes --------------------------------------------------------------------
    def record_use(self, context_id: int, strategy: Strategy) -> int:
        with self._write() as s:
            _get(s, ContextRow, context_id)
            row = UseRow(context_id=context_id, level2=strategy.level2, cell=self.cell,
                         correction_ids=list(strategy.correction_ids), weights=list(strategy.weights))
            s.add(row)
            s.flush()
            return row.id

    def record_outcome(self, use_id: int, succeeded: bool, note: str = "") -> None:
        with self._write() as s:
            row = _get(s, UseRow, use_id, lock=True)
            if row.outcome != "pending":
                raise StateError(f"strategy use {use_id} already ended: {row.outcome}")
            row.outcome = "succeeded" if succeeded else "failed"
            row.note, row.finished_at = note[:256], utcnow()

    def uses(self, level2: str | None = None) -> list[UseInfo]:
        with self._sessions() as s:
            q = select(UseRow).order_by(UseRow.id)
            if level2 is not None:
                q = q.where(UseRow.level2 == level2)
            return [UseInfo(r.id, r.context_id, r.level2, r.cell, tuple(r.correction_ids), tuple(r.weights),
                            r.outcome, r.note, as_utc(r.created_at), as_utc(r.finished_at)) for r in s.scalars(q)]

    def strategy_stats(self) -> list[StrategyStats]:
        with self._sessions() as s:
            n_corr = dict(s.execute(select(ContextRow.level2, func.count(CorrectionRow.id))
                                    .join(CorrectionRow, CorrectionRow.context_id == ContextRow.id)
                                    .where(CorrectionRow.status == "finished").group_by(ContextRow.level2)).all())
            live = {cid: l2 for cid, l2 in s.execute(select(CorrectionRow.id, ContextRow.level2)
                                                     .join(ContextRow, ContextRow.id == CorrectionRow.context_id)
                                                     .where(CorrectionRow.status == "finished"))}
            counts: dict[str, dict[str, int]] = {}
            streak: dict[str, int] = {}  # trailing failed uses drawing on the class's live corrections
            for level2, outcome, ids in s.execute(select(UseRow.level2, UseRow.outcome, UseRow.correction_ids)
                                                  .order_by(UseRow.id)):
                counts.setdefault(level2, {})
                counts[level2][outcome] = counts[level2].get(outcome, 0) + 1
                if outcome == "pending" or not any(live.get(i) == level2 for i in ids or ()):
                    continue  # open, or drew only on corrections since retired or deleted
                streak[level2] = streak.get(level2, 0) + 1 if outcome == "failed" else 0
        out = []
        for level2 in sorted(set(n_corr) | set(counts)):
            c = counts.get(level2, {})
            ok, bad = c.get("succeeded", 0), c.get("failed", 0)
            k = streak.get(level2, 0) if n_corr.get(level2) else 0
            out.append(StrategyStats(level2, n_corr.get(level2, 0), sum(c.values()), ok, bad,
                                     ok / (ok + bad) if ok + bad else None, k, k >= FLAG_AFTER_FAILURES))
        return out


# ---- helpers (inside a session) -----------------------------------------------------------------
def _get(s: Session, cls, id_: int, lock: bool = False):
    q = select(cls).where(cls.id == id_)
    row = s.scalars(q.with_for_update() if lock else q).first()
    if row is None:
        raise NotFound(f"no {cls.__tablename__.removeprefix('kb_').rstrip('s').replace('_', ' ')} with id {id_}")
    return row


def _require(row: CorrectionRow, allowed: tuple[str, ...], what: str) -> None:
    if row.status not in allowed:
        raise StateError(f"cannot {what} correction {row.id}: it is {row.status}, not "
                         + " or ".join(allowed))


def _append(s: Session, row: CorrectionRow, chunk: CorrectionSamples) -> int:
    if len(chunk) == 0:
        raise ValueError("a chunk must hold at least one sample")
    if chunk.duration > MAX_CHUNK_S + 1e-9:
        raise ValueError(f"a chunk may span at most {MAX_CHUNK_S} s, this one spans {chunk.duration:.3f} s")
    if row.t_last is not None and chunk.t[0] <= row.t_last:
        raise ValueError(f"chunk starts at t = {chunk.t[0]:.4f} s, not after the last stored sample "
                         f"(t = {row.t_last:.4f} s)")
    seq = (s.scalar(select(func.max(ChunkRow.seq)).where(ChunkRow.correction_id == row.id)) or 0) + 1
    s.add(ChunkRow(correction_id=row.id, seq=seq, n=len(chunk), t_first=float(chunk.t[0]),
                   t_last=float(chunk.t[-1]), data=chunk.to_bytes()))
    row.n_samples += len(chunk)
    row.t_last = float(chunk.t[-1])
    return seq


def _samples(s: Session, correction_id: int) -> CorrectionSamples:
    blobs = s.scalars(select(ChunkRow.data).where(ChunkRow.correction_id == correction_id).order_by(ChunkRow.seq))
    return CorrectionSamples.concat([CorrectionSamples.from_bytes(b) for b in blobs])


def _context(r: ContextRow) -> ExceptionContext:
    return ExceptionContext.from_label(r.label, r.magnitude_m, ft_features=np.array(r.ft_features, float),
                                       confidences=tuple(r.confidences), novel=r.novel,
                                       across_m=math.nan if r.across_m is None else r.across_m)


def _info(s: Session, r: CorrectionRow) -> CorrectionInfo:
    ctx = s.get(ContextRow, r.context_id)
    return CorrectionInfo(r.id, r.context_id, ctx.exception_id, ctx.label, ctx.level2, r.cell, r.operator,
                          r.status, as_utc(r.started_at), as_utc(r.finished_at), r.n_samples, r.duration_s,
                          r.rate_hz, r.resume_s, r.displacement_base, r.note)
