"""The knowledge base's tables (``kb_*``, on their own DeclarativeBase: they can share the
server's database or have one of their own) and the SQLite connection settings.

SQLite runs in WAL mode with synchronous=FULL, so a committed chunk survives a crash and readers
never block the recorder; the write engine begins every transaction with BEGIN IMMEDIATE.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import JSON, Boolean, DateTime, Float, ForeignKey, Integer, LargeBinary, String, UniqueConstraint
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from core.sqlstore import sqlite_pragmas, utcnow


class KBBase(DeclarativeBase):
    pass


class ContextRow(KBBase):
    __tablename__ = "kb_contexts"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    exception_id: Mapped[int | None] = mapped_column(Integer, nullable=True, index=True)
    skill: Mapped[str | None] = mapped_column(String(64), nullable=True)
    label: Mapped[str] = mapped_column(String(128))
    level2: Mapped[str] = mapped_column(String(64), index=True)
    magnitude_m: Mapped[float] = mapped_column(Float)
    ft_features: Mapped[list] = mapped_column(JSON)
    confidences: Mapped[list] = mapped_column(JSON)
    novel: Mapped[bool] = mapped_column(Boolean)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    #: a correction's context: where its exception stopped the tool relative to the target of the
    #: run's first attempt (base, m, [x, y, z]) — the frame its context's magnitude was measured
    #: in; stored with it so that a cell sharing the knowledge base needs no exception record
    #: of the cell that recorded it. None: not known (older rows; the cell's record is looked up)
    stop_offset_base: Mapped[list | None] = mapped_column(JSON, nullable=True)
    #: the classifier's goal across the class's axis, base, signed, m (ExceptionContext.across_m); NULL: none
    across_m: Mapped[float | None] = mapped_column(Float, nullable=True)


class CorrectionRow(KBBase):
    __tablename__ = "kb_corrections"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    context_id: Mapped[int] = mapped_column(ForeignKey("kb_contexts.id"), index=True)
    cell: Mapped[str] = mapped_column(String(64), index=True)
    operator: Mapped[str] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(String(16), index=True)
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    n_samples: Mapped[int] = mapped_column(Integer, default=0)
    t_last: Mapped[float | None] = mapped_column(Float, nullable=True)  # s, the last stored sample
    duration_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    rate_hz: Mapped[float | None] = mapped_column(Float, nullable=True)
    resume_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    displacement_base: Mapped[list | None] = mapped_column(JSON, nullable=True)
    note: Mapped[str] = mapped_column(String(256), default="")


class ChunkRow(KBBase):
    """≤ 1 s of a correction's samples, (n, 22) little-endian float64 (correction.COLUMNS)."""

    __tablename__ = "kb_correction_chunks"
    __table_args__ = (UniqueConstraint("correction_id", "seq"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    correction_id: Mapped[int] = mapped_column(ForeignKey("kb_corrections.id", ondelete="CASCADE"), index=True)
    seq: Mapped[int] = mapped_column(Integer)
    n: Mapped[int] = mapped_column(Integer)
    t_first: Mapped[float] = mapped_column(Float)
    t_last: Mapped[float] = mapped_column(Float)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class UseRow(KBBase):
    """One autonomous use of a strategy: which corrections it combined, and how it ended."""

    __tablename__ = "kb_strategy_uses"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    context_id: Mapped[int] = mapped_column(ForeignKey("kb_contexts.id"), index=True)
    level2: Mapped[str] = mapped_column(String(64), index=True)
    cell: Mapped[str] = mapped_column(String(64))
    correction_ids: Mapped[list] = mapped_column(JSON)
    weights: Mapped[list] = mapped_column(JSON)
    outcome: Mapped[str] = mapped_column(String(16), index=True, default="pending")
    note: Mapped[str] = mapped_column(String(256), default="")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


def sqlite_pragmas_manual_begin(dbapi_conn, record) -> None:
    sqlite_pragmas(dbapi_conn, record)
    dbapi_conn.isolation_level = None  # the driver's own BEGIN off: the "begin" event emits ours
