"""What every store of the project (runs, knowledge base, learning jobs) does the same way.

Timestamps are timezone-aware UTC. SQLite runs in WAL mode with synchronous=FULL, so a committed
transaction survives a crash and readers never block the writer; foreign keys are enforced
(SQLite leaves them off unless asked).
"""

from __future__ import annotations

from datetime import datetime, timezone

from sqlalchemy import inspect, text


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


def as_utc(t: datetime | None) -> datetime | None:
    """A stored time with its zone: SQLite drops it on the way in."""
    if t is None or t.tzinfo is not None:
        return t
    return t.replace(tzinfo=timezone.utc)


def sqlite_pragmas(dbapi_conn, _record) -> None:
    """SQLAlchemy ``connect`` listener for SQLite engines."""
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=FULL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.close()


def add_missing_columns(engine, tables) -> None:
    """A database made by an older version lacks the nullable columns added to ``tables`` since:
    add them (``create_all`` makes missing tables, never missing columns)."""
    insp = inspect(engine)
    with engine.begin() as conn:
        for table in tables:
            if not insp.has_table(table.name):
                continue
            have = {c["name"] for c in insp.get_columns(table.name)}
            for col in table.columns:
                if col.name not in have and col.nullable:
                    kind = col.type.compile(engine.dialect)
                    conn.execute(text(f'ALTER TABLE "{table.name}" ADD COLUMN "{col.name}" {kind}'))
