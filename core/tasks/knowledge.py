"""Task-step corrections in the knowledge base (D3.3 §4): for a step of a task and the context of
its failure, what an operator changed (the step skill's parameters) and how often reusing it
worked. Tables ``kb_task_*`` on the knowledge base's DeclarativeBase (core.exceptions.
knowledge_tables.KBBase), so they live in the same database as the insertion corrections.

A stored strategy for (step, context) is the element-wise median of the stored corrections'
numeric parameters (a robust summary of what operators did; a context whose corrections differ
in kind, e.g. an aim offset per device, gets a probe pattern from them: ``probe_aims``). A
correction remembers the device variant it was made on: a strategy is built from the corrections
of the same variant when there are any (a latch of variant B needs another push than A's), else
from all of the step's and context's.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from sqlalchemy import JSON, Boolean, DateTime, Float, ForeignKey, Integer, String, create_engine, select
from sqlalchemy.orm import Mapped, mapped_column, sessionmaker

from core.exceptions.knowledge_tables import KBBase, utcnow
from core.sqlstore import add_missing_columns


class TaskCorrectionRow(KBBase):
    __tablename__ = "kb_task_corrections"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    task: Mapped[str] = mapped_column(String(32))
    step: Mapped[str] = mapped_column(String(32), index=True)
    context: Mapped[str] = mapped_column(String(32), index=True)
    #: the device variant the correction was made on (None: made before variants were stored)
    variant: Mapped[str | None] = mapped_column(String(16), nullable=True)
    params: Mapped[dict] = mapped_column(JSON)
    operator: Mapped[str] = mapped_column(String(64), default="")
    operator_time_s: Mapped[float] = mapped_column(Float, default=0.0)
    created_at = mapped_column(DateTime(timezone=True), default=utcnow)


class TaskUseRow(KBBase):
    __tablename__ = "kb_task_uses"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    step: Mapped[str] = mapped_column(String(32))
    context: Mapped[str] = mapped_column(String(32))
    params: Mapped[dict] = mapped_column(JSON)
    succeeded: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    correction_id: Mapped[int | None] = mapped_column(ForeignKey("kb_task_corrections.id"), nullable=True)
    created_at = mapped_column(DateTime(timezone=True), default=utcnow)


@dataclass(frozen=True)
class TaskStrategy:
    step: str
    context: str
    params: dict
    n_corrections: int
    variant: str | None = None  # the variant whose corrections it was built from (None: all)


class TaskKnowledge:
    """The task-step part of the knowledge base at ``url`` (SQLAlchemy URL)."""

    def __init__(self, url: str = "sqlite:///:memory:"):
        kw = {"connect_args": {"check_same_thread": False}} if url.startswith("sqlite") else {}
        if url in ("sqlite://", "sqlite:///:memory:"):
            from sqlalchemy.pool import StaticPool  # one shared in-memory database for every thread
            kw["poolclass"] = StaticPool
        self.engine = create_engine(url, **kw)
        tables = (TaskCorrectionRow.__table__, TaskUseRow.__table__)
        for t in tables:
            t.create(self.engine, checkfirst=True)
        add_missing_columns(self.engine, tables)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._lock = threading.Lock()

    def close(self) -> None:
        self.engine.dispose()

    def add_correction(self, task: str, step: str, context: str, params: dict, operator: str = "",
                       operator_time_s: float = 0.0, variant: str | None = None) -> int:
        with self._lock, self._sessions.begin() as s:
            row = TaskCorrectionRow(task=task, step=step, context=context, variant=variant, params=dict(params),
                                    operator=operator[:64], operator_time_s=float(operator_time_s))
            s.add(row)
            s.flush()
            return row.id

    def corrections(self, step: str | None = None, context: str | None = None) -> list[TaskCorrectionRow]:
        with self._sessions() as s:
            q = select(TaskCorrectionRow)
            if step:
                q = q.where(TaskCorrectionRow.step == step)
            if context:
                q = q.where(TaskCorrectionRow.context == context)
            return list(s.scalars(q.order_by(TaskCorrectionRow.id)).all())

    def strategy_for(self, step: str, context: str, variant: str | None = None) -> TaskStrategy | None:
        """The stored strategy for (step, context): from ``variant``'s corrections if it has any,
        else from all of them."""
        rows = self.corrections(step, context)
        same = [r for r in rows if variant is not None and r.variant == variant]
        rows = same or rows
        if not rows:
            return None
        keys = sorted({k for r in rows for k, v in r.params.items() if isinstance(v, (int, float))})
        med = {k: float(np.median([r.params[k] for r in rows if k in r.params])) for k in keys}
        return TaskStrategy(step, context, med, len(rows), variant if same else None)

    def probe_aims(self, step: str, context: str, n_dirs: int = 8) -> list[tuple[float, float]]:
        """Aim offsets (m, base) to probe for a context whose corrections were aim offsets: a ring at
        the median corrected distance, ``n_dirs`` directions, nearest-first from the corrections'
        mean direction."""
        rows = [r for r in self.corrections(step, context) if "aim_dx" in r.params]
        if not rows:
            return []
        d = np.array([[r.params["aim_dx"], r.params.get("aim_dy", 0.0)] for r in rows])
        radius = float(np.median(np.hypot(d[:, 0], d[:, 1])))
        phi0 = math.atan2(d[:, 1].mean(), d[:, 0].mean())
        order = sorted(range(n_dirs), key=lambda k: min(k, n_dirs - k))
        return [(radius * math.cos(phi0 + 2 * math.pi * k / n_dirs), radius * math.sin(phi0 + 2 * math.pi * k / n_dirs))
                for k in order]

    def record_use(self, step: str, context: str, params: dict, succeeded: bool) -> int:
        with self._lock, self._sessions.begin() as s:
            row = TaskUseRow(step=step, context=context, params=dict(params), succeeded=bool(succeeded))
            s.add(row)
            s.flush()
            return row.id

    def uses(self) -> list[TaskUseRow]:
        with self._sessions() as s:
            return list(s.scalars(select(TaskUseRow).order_by(TaskUseRow.id)).all())
