"""Everything that differs between SQLite and PostgreSQL, in one place: engines, locking, driver SQL.

The rest of the store speaks SQLAlchemy Core and dialect-neutral SQL (named parameters,
RETURNING, ``INSERT ... ON CONFLICT``), so each database needs only its branch here.

SQLite (the default, one file under the data folder):

* WAL journal with ``synchronous=NORMAL``: a commit survives a killed process (it is in
  the WAL file); only a power cut may lose the last commits.
* Writers open ``BEGIN IMMEDIATE`` and every connection waits up to 10 s for a lock
  (``busy_timeout``, `settings.sqlite_busy_timeout_s`), so ``hai participant add`` can run while ``hai serve`` writes.

PostgreSQL (``postgresql+psycopg://``, shared by several ``hai serve`` processes):

* ``READ COMMITTED`` with row locks: every compare-and-set ``UPDATE ... WHERE <expected>``
  re-checks its condition after waiting for a concurrent writer, so it holds across
  processes; a commit is durable when it returns (``synchronous_commit`` on, the default).
* Sample rows go in with ``executemany`` of ``INSERT ... ON CONFLICT DO NOTHING``, which
  psycopg 3 pipelines (one round trip per batch, not per row).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event


def dialect_of(url: str) -> str:
    return "sqlite" if url.startswith("sqlite") else "postgresql"


def make_engine(url: str, *, immediate: bool, busy_timeout_s: float = 10.0) -> Engine:
    """An engine on the database; on SQLite, `immediate` ones take the write lock when they begin
    and every statement waits up to `busy_timeout_s` for another process's lock (settings.sqlite_busy_timeout_s)."""
    if dialect_of(url) == "postgresql":
        # pre_ping: a server restart of PostgreSQL costs one failed checkout, not a failed commit.
        return create_engine(
            url,
            pool_pre_ping=True,
            pool_size=4,
            max_overflow=8,
            connect_args={"connect_timeout": 10, "application_name": "hai"},
        )
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": busy_timeout_s})

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        # Let SQLAlchemy's "begin" event emit BEGIN itself (pysqlite's implicit BEGIN is deferred).
        dbapi_conn.isolation_level = None
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA busy_timeout = {round(busy_timeout_s * 1000)}")
        cur.execute("PRAGMA journal_mode = WAL")
        cur.execute("PRAGMA synchronous = NORMAL")
        # A withdrawn participant's deleted rows are overwritten, not left in free pages (rows
        # are only ever deleted on withdrawal, so this costs nothing else).
        cur.execute("PRAGMA secure_delete = ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        # IMMEDIATE takes the write lock up front: a deferred transaction that later writes
        # can fail with SQLITE_BUSY without waiting (lock upgrade), which busy_timeout cannot fix.
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


@dataclass(frozen=True)
class InsertIgnore:
    """An INSERT that leaves an existing row (same key) alone, rendered for each driver."""

    table: str
    columns: tuple[str, ...]

    def sql(self, dialect: str) -> str:
        cols = ", ".join(self.columns)
        if dialect == "sqlite":
            return f"INSERT OR IGNORE INTO {self.table} ({cols}) VALUES ({', '.join('?' * len(self.columns))})"
        return f"INSERT INTO {self.table} ({cols}) VALUES ({', '.join(['%s'] * len(self.columns))}) ON CONFLICT DO NOTHING"


def insert_ignore_sql(table: str, columns: Sequence[str]) -> InsertIgnore:
    return InsertIgnore(table, tuple(columns))


def insert_ignore(conn: Connection, table: str, values: dict[str, Any]) -> bool:
    """Insert one row unless its key exists; True if it was inserted (a compare-and-set)."""
    sql = insert_ignore_sql(table, list(values)).sql(conn.dialect.name)
    return conn.exec_driver_sql(sql, tuple(values.values())).rowcount == 1


def now_sql(conn: Connection) -> str:
    """The database server's clock in Unix seconds: one clock for every process's leases."""
    if conn.dialect.name == "sqlite":
        return "((julianday('now') - 2440587.5) * 86400.0)"
    return "extract(epoch from clock_timestamp())::float8"


def scrub_wal(engine: Engine) -> bool:
    """SQLite: copy the WAL into the file and empty it, so deleted rows' old page images are
    gone from it too (a withdrawal). False when a reader still holds an old snapshot (the
    next checkpoint then does it)."""
    if engine.dialect.name != "sqlite":
        return True
    raw = engine.raw_connection()
    try:
        busy = raw.cursor().execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()[0]
    finally:
        raw.close()
    return not busy


def db_now(conn: Connection) -> float:
    """The database's clock now, Unix seconds (SQLite: this process's own clock)."""
    return float(conn.exec_driver_sql(f"SELECT {now_sql(conn)}").scalar_one())


#: SQLite's "another connection holds the lock" codes: SQLITE_BUSY, SQLITE_LOCKED (and their extended forms).
_TRANSIENT_CODES = {5, 6}
#: PostgreSQL's: serialization failure, deadlock, lock not available, statement timeout, admin shutdown/cannot connect now.
_PG_TRANSIENT_STATES = {"40001", "40P01", "55P03", "57014", "57P01", "57P03"}


def is_transient(exc: BaseException) -> bool:
    """A failed write that passes by itself (another process holds the lock), as opposed to
    a full disk, a read-only or vanished file, or an I/O error, which need someone to act."""
    orig = getattr(exc, "orig", exc)
    code = getattr(orig, "sqlite_errorcode", None)
    if code is not None:
        return (code & 0xFF) in _TRANSIENT_CODES
    sqlstate = getattr(orig, "sqlstate", None)  # psycopg 3
    if sqlstate is not None:
        return sqlstate in _PG_TRANSIENT_STATES
    return "locked" in str(orig).lower()


def integrity_check(conn: Connection) -> str:
    """'ok' or what is wrong: SQLite's full check; on PostgreSQL the data-page checksum failures."""
    if conn.dialect.name == "sqlite":
        return str(conn.exec_driver_sql("PRAGMA integrity_check").scalar())
    failures = conn.exec_driver_sql(
        "SELECT coalesce(checksum_failures, 0) FROM pg_stat_database WHERE datname = current_database()"
    ).scalar()
    return "ok" if not failures else f"{failures} data-page checksum failures"


def is_unique_violation(exc: BaseException) -> bool:
    """A primary-key or unique constraint refused an insert (both drivers)."""
    orig = getattr(exc, "orig", exc)
    return (
        type(orig).__name__ in ("UniqueViolation", "IntegrityError")
        and "unique" in str(orig).lower()
        or (getattr(orig, "sqlstate", None) == "23505")
    )
