"""Persistence: runs, their telemetry and the faults injected, in one SQLAlchemy database.

Every write is one transaction (``with db.begin() as s``), so a crash leaves either the whole
record or none of it. SQLite runs in WAL mode with synchronous=FULL: a committed run survives a
power cut, and the dashboard's reads never block the run monitor's writes.
"""

from __future__ import annotations

import io
import threading
from contextlib import contextmanager
from datetime import datetime
from typing import Any, Iterator

import numpy as np
from sqlalchemy import JSON, Boolean, DateTime, Float, ForeignKey, Integer, LargeBinary, String, Text, create_engine, event
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker

from core.sqlstore import add_missing_columns, sqlite_pragmas as _sqlite_pragmas, utcnow
from server.settings import sqlite_path


class Base(DeclarativeBase):
    pass


class RunRow(Base):
    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    skill: Mapped[str] = mapped_column(String(64), index=True)
    params: Mapped[dict] = mapped_column(JSON)
    scene_task: Mapped[str | None] = mapped_column(String(64), nullable=True)
    status: Mapped[str] = mapped_column(String(24), index=True)  # "awaiting_operator" is 17
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    #: the program's result record (what it reports when it finishes)
    result: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    #: why it failed or was aborted, in words
    reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    #: the exception record of a failure, once the exception pipeline files one
    exception_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    #: every exception the run met, in order (issue 10: a run may meet several and still succeed)
    exception_ids: Mapped[list | None] = mapped_column(JSON, nullable=True)
    #: simulated time span of the run, s
    t_start: Mapped[float | None] = mapped_column(Float, nullable=True)
    t_end: Mapped[float | None] = mapped_column(Float, nullable=True)
    #: the named parameter set the request started from (core/skills/presets.py), if any
    preset: Mapped[str | None] = mapped_column(String(64), nullable=True)
    #: the scene the run started from: task, tool, fixture_offsets (m, absolute), reset
    scene: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    #: when the retention policy removed this run's telemetry (the run's record stays)
    telemetry_dropped_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class TelemetryRow(Base):
    """A run's per-tick telemetry, one compressed .npz per run (fields x samples)."""

    __tablename__ = "telemetry"
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    fields: Mapped[list] = mapped_column(JSON)
    n_samples: Mapped[int] = mapped_column(Integer)
    rate_hz: Mapped[float] = mapped_column(Float)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class TelemetryChunk(Base):
    """A slice of a running run's telemetry, written every second or so while it runs: a crash
    loses at most the last slice. A finished run's chunks are replaced by its TelemetryRow."""

    __tablename__ = "telemetry_chunks"
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    seq: Mapped[int] = mapped_column(Integer, primary_key=True)
    t0: Mapped[float] = mapped_column(Float)  # sim time of its first and last sample, s
    t1: Mapped[float] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer)
    rate_hz: Mapped[float] = mapped_column(Float)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class RunTimelineRow(Base):
    """What the run's program said it was doing, sampled by the server from the cell's snapshots
    (server.services.recorder): ``rows`` [[t s, bt_node, contact_state], ...], one per change."""

    __tablename__ = "run_timelines"
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    rows: Mapped[list] = mapped_column(JSON)
    #: sampling period of the snapshots the rows were taken from, s (the spans' resolution)
    period_s: Mapped[float] = mapped_column(Float)


class StorageSettingRow(Base):
    """The retention policy (server.services.retention): one row, id 1. ``keep_days`` / ``keep_gb``
    null: no limit of that kind."""

    __tablename__ = "storage_settings"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    keep_days: Mapped[float | None] = mapped_column(Float, nullable=True)
    keep_gb: Mapped[float | None] = mapped_column(Float, nullable=True)


class FaultRow(Base):
    __tablename__ = "faults"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    kind: Mapped[str] = mapped_column(String(32))
    fixture: Mapped[str | None] = mapped_column(String(64), nullable=True)
    dx: Mapped[float | None] = mapped_column(Float, nullable=True)
    dy: Mapped[float | None] = mapped_column(Float, nullable=True)
    task: Mapped[str | None] = mapped_column(String(64), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    #: when the operator undid it (DELETE /api/faults/{id})
    undone_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    #: a tool fault's values (models.tools.ToolFault.to_dict())
    detail: Mapped[dict | None] = mapped_column(JSON, nullable=True)


class ExceptionRow(Base):
    """An exception a skill met (issue 9): the cell's record, stored whole, and its context.

    ``record`` is the record's arrays (npz); ``record_meta`` its plain values. The context is
    what the classifier said when the exception was filed (``context`` is
    core.exceptions.context.Context.to_dict()); ``context_error`` says why there is none."""

    __tablename__ = "exceptions"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), nullable=True, index=True)
    skill: Mapped[str] = mapped_column(String(64), index=True)
    reason: Mapped[str] = mapped_column(Text)
    status: Mapped[str] = mapped_column(String(24), index=True)
    t: Mapped[float] = mapped_column(Float)  # sim time of the stop, s
    label_path: Mapped[str | None] = mapped_column(String(64), nullable=True)
    novel: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    magnitude_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    context: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    context_error: Mapped[str | None] = mapped_column(Text, nullable=True)
    features: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    classify_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    record_meta: Mapped[dict] = mapped_column(JSON)
    record: Mapped[bytes] = mapped_column(LargeBinary)
    #: how it was handled (issue 10): {"by": "strategy" | "operator", "use_id", "correction_id",
    #: "shift_base", timings in ms / s}; null while nobody has
    resolution: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    #: wall clock (Unix s) of the tick the skill stopped in, from the cell: the dashboard's latency
    #: (issue 10 "Speed") counts from here
    stopped_wall: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


def pack_arrays(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def unpack_arrays(blob: bytes, keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """The arrays of ``pack_arrays``; ``keys``: only those present of these (each is its own
    compressed member: the others are not decompressed)."""
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        return {k: z[k] for k in z.files if keys is None or k in keys}


#: SQLite's INTEGER: a larger primary key names no row, and SQLite cannot even bind the number
MAX_ID = 2**63 - 1


class Database:
    def __init__(self, url: str):
        path = sqlite_path(url)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        kw: dict[str, Any] = {}
        if url.startswith("sqlite"):
            # the run monitor thread and the request threads share the engine
            kw["connect_args"] = {"check_same_thread": False, "timeout": 10}
        self.url = url
        self.engine = create_engine(url, **kw)
        if url.startswith("sqlite"):
            event.listen(self.engine, "connect", _sqlite_pragmas)
        Base.metadata.create_all(self.engine)
        add_missing_columns(self.engine, Base.metadata.sorted_tables)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._lock = threading.Lock()  # SQLite has one writer; serialising here avoids busy retries

    @contextmanager
    def begin(self) -> Iterator[Session]:
        """One write transaction: commit on success, roll back everything on any exception."""
        with self._lock, self._sessions.begin() as s:
            yield s

    @contextmanager
    def read(self) -> Iterator[Session]:
        with self._sessions() as s:
            yield s

    def get(self, model, row_id: int):
        """The row of ``model`` whose primary key is ``row_id``, or None (also for an id no
        INTEGER holds, see MAX_ID)."""
        if not 0 < row_id <= MAX_ID:
            return None
        with self.read() as s:
            return s.get(model, row_id)

    def close(self) -> None:
        self.engine.dispose()
