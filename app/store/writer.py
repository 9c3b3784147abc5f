"""One thread that commits buffered sample rows and the flow's operations, in order.

``append`` and ``submit`` are called from the asyncio loop and never block it on I/O.
An operation commits in the same transaction as the rows appended before it, and its
future says, once committed, whether it changed the database (its compare-and-set held).

With several servers on one database (PostgreSQL) a commit writes only the rows and
flow operations of participants whose lease this process still holds, checked and locked in
the same transaction (`fence`): a server that was frozen, or cut off from the database,
past its lease cannot write into a trial another server has taken over since. What it
held back is dropped with an error naming the participant (docs/DEPLOYMENT.md).

A commit that fails (full disk, a lock held past the busy timeout, a read-only or
vanished folder) is never given up: its rows and operations go back to the front of the
queue and are retried, with a growing pause, until they commit. Meanwhile the writer
reports its `state()` ("ok", "degraded", "unavailable"), from which the live side
pauses the trials (docs/RELIABILITY.md, Storage faults). The queue is bounded:
`max_rows` rows (over it, rows are refused and counted, loudly; the live side pauses
everything long before that).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, Literal

import numpy as np
from sqlalchemy import Connection, Engine

from app.flow.ops import Op
from app.store.engine import insert_ignore_sql, is_transient
from app.store.leases import held_for_write
from app.store.tables import STORED_SAMPLE_COLUMNS

log = logging.getLogger(__name__)

INSERT_SAMPLE = insert_ignore_sql("samples", STORED_SAMPLE_COLUMNS)
#: A commit still running after this long makes the state "degraded" (e.g. waiting for a lock).
SLOW_COMMIT_S = 2.0
#: Retry pauses grow to this.
MAX_BACKOFF_S = 2.0

Row = tuple[Any, ...]
Apply = Callable[[Connection, Any], bool]
# (rows before it, the operation or None for a flush mark, its future)
_Queued = tuple[int, Any, "Future[bool]"]
StorageState = Literal["ok", "degraded", "unavailable"]


class WriterError(RuntimeError):
    """The writer stopped before it could commit (server shutdown during a storage fault)."""


class SampleWriter:
    def __init__(self, engine: Engine, interval: float, apply: Apply, *, max_rows: int = 200_000, pause_after: float = 45.0):
        self._engine = engine
        # Rendered once for the driver: the commit's hot path is then the driver's executemany.
        self._insert_sample = INSERT_SAMPLE.sql(engine.dialect.name)
        self._interval = interval
        self._apply = apply
        self.max_rows = max_rows
        self.pause_after = pause_after
        self._lock = threading.Lock()
        self._rows: list[Row] = []
        self._ops: list[_Queued] = []
        self._dropped: set[str] = set()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.commits = 0
        self.rows_written = 0
        self.errors = 0
        self.rows_refused = 0  # over max_rows: the only way rows are ever lost here, and logged
        self.max_commit_ms = 0.0
        self.failing_since: float | None = None  # monotonic time of the first failure of this streak
        self.fatal = False  # the last failure was not a passing lock (full disk, read-only, I/O error)
        self.last_error = ""
        self._in_flight = 0  # rows of the commit being attempted
        self._fence_owner: str | None = None
        self.rows_fenced = 0  # rows of participants another server took over: not written, logged
        self._commit_started: float | None = None
        self._thread = threading.Thread(target=self._run, name="hai-sample-writer", daemon=True)
        self._thread.start()

    # --- called from the event loop (never blocks on I/O) ----------------------------------

    def append(self, row: Row) -> None:
        # A row of the wrong shape would fail every commit it is in, and hold back every
        # row behind it: refuse it here, where the caller's bug is.
        if len(row) != len(STORED_SAMPLE_COLUMNS):
            raise ValueError(f"a samples row has {len(STORED_SAMPLE_COLUMNS)} values, not {len(row)}")
        with self._lock:
            if len(self._rows) + self._in_flight >= self.max_rows:
                self.rows_refused += 1
                if self.rows_refused == 1 or self.rows_refused % 1000 == 0:
                    log.critical("storage: %d rows held in memory (the bound); %d rows refused so far", self.max_rows, self.rows_refused)
                return
            self._rows.append(row)

    def submit(self, op: Any, *, urgent: bool = False) -> Future[bool]:
        """Queue an operation after every row appended before it; `urgent` commits it now."""
        fut: Future[bool] = Future()
        with self._lock:
            self._ops.append((len(self._rows), op, fut))
        if urgent:
            self._wake.set()
        return fut

    def fence(self, owner: str) -> None:
        """From now on, write only for participants whose lease `owner` holds (PostgreSQL)."""
        self._fence_owner = owner

    def pending_rows(self) -> int:
        return len(self._rows) + self._in_flight

    def state(self, now: float | None = None) -> StorageState:
        """ok; degraded (rows wait in memory, trials go on); unavailable (trials must pause)."""
        now = time.monotonic() if now is None else now
        pending = self.pending_rows()
        if self.failing_since is not None:
            if self.fatal or now - self.failing_since >= self.pause_after or pending >= self.max_rows // 2:
                return "unavailable"
            return "degraded"
        started = self._commit_started
        if started is not None and now - started >= SLOW_COMMIT_S:
            return "unavailable" if now - started >= self.pause_after else "degraded"
        return "ok"

    def drop_participant(self, participant_id: str) -> None:
        """Withdrawal: buffered and future rows of this participant are discarded."""
        with self._lock:
            self._dropped.add(participant_id)
            self._rows = [r for r in self._rows if r[0] != participant_id]

    def flush(self, timeout: float = 10.0) -> bool:
        """Commit everything queued so far; True when done within the timeout."""
        try:
            self.submit(None, urgent=True).result(timeout)
        except Exception:  # noqa: BLE001 - a timeout or a stopped writer: not flushed
            return False
        return True

    def close(self, timeout: float = 10.0) -> None:
        if not self.flush(timeout):
            log.critical("storage: stopping with %d sample rows not written (%s)", self.pending_rows(), self.last_error or "timeout")
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=timeout)

    # --- the writer thread -----------------------------------------------------------------

    def _take(self) -> tuple[list[Row], list[_Queued]]:
        with self._lock:
            rows, queued = self._rows, self._ops
            self._rows, self._ops = [], []
            self._in_flight = len(rows)
            dropped = self._dropped
        if dropped:
            keep = [i for i, r in enumerate(rows) if r[0] not in dropped]
            if len(keep) != len(rows):
                # Re-index the operations onto the kept rows.
                pos = np.searchsorted(np.asarray(keep, dtype=np.int64), np.asarray([q[0] for q in queued], dtype=np.int64))
                rows = [rows[i] for i in keep]
                queued = [(int(p), op, fut) for p, (_, op, fut) in zip(pos, queued)]
        return rows, queued

    def _put_back(self, rows: list[Row], queued: list[_Queued]) -> None:
        """A failed batch goes back in front of what was queued meanwhile, in order."""
        with self._lock:
            n = len(rows)
            self._ops = queued + [(at + n, op, fut) for at, op, fut in self._ops]
            self._rows = rows + self._rows
            self._in_flight = 0

    def _run(self) -> None:
        backoff = 0.0
        while True:
            self._wake.wait(backoff or self._interval)
            self._wake.clear()
            stopping = self._stop.is_set()
            rows, queued = self._take()
            if rows or queued:
                if self._commit(rows, queued):
                    backoff = 0.0
                else:
                    self._put_back(rows, queued)
                    backoff = min(MAX_BACKOFF_S, max(0.1, backoff * 2))
            else:
                self._in_flight = 0
            if stopping:
                if self.failing_since is not None:
                    with self._lock:
                        left = self._ops
                        self._ops = []
                    for _, _, fut in left:
                        if not fut.done():
                            fut.set_exception(WriterError(f"storage unavailable at shutdown: {self.last_error}"))
                return

    def _holder_check(self, conn: Connection, rows: list[Row], queued: list[_Queued]) -> set[str] | None:
        """The participants this commit may write for (None: all; SQLite has one server)."""
        if self._fence_owner is None:
            return None
        # The flow's operations are the holder's; the others (an external ID from a link
        # opened on any server) are not tied to who runs the trial.
        pids = sorted({r[0] for r in rows} | {op.participant_id for _, op, _ in queued if isinstance(op, Op)})
        return held_for_write(conn, self._fence_owner, pids) if pids else set()

    def _insert(self, conn: Connection, rows: list[Row], keep: set[str] | None) -> int:
        if keep is not None:
            lost: dict[str, int] = {}
            for r in rows:
                if r[0] not in keep:
                    lost[r[0]] = lost.get(r[0], 0) + 1
            for pid, n in lost.items():
                log.error(
                    "participant %s: %d sample rows not written: another server holds their lease "
                    "(this one stalled past it; that server continues from the last committed row)",
                    pid,
                    n,
                )
            rows = [r for r in rows if r[0] in keep] if lost else rows
        if rows:
            conn.exec_driver_sql(self._insert_sample, rows[0] if len(rows) == 1 else rows)
        return len(rows)

    def _commit(self, rows: list[Row], queued: list[_Queued]) -> bool:
        t0 = time.perf_counter()
        self._commit_started = time.monotonic()
        try:
            results = []
            with self._engine.begin() as conn:
                keep = self._holder_check(conn, rows, queued)
                start = written = 0
                for at, op, _ in queued:
                    if at > start:
                        written += self._insert(conn, rows[start:at], keep)
                        start = at
                    if op is None:
                        results.append(True)
                    elif keep is None or not isinstance(op, Op) or op.participant_id in keep:
                        results.append(self._apply(conn, op))
                    else:
                        log.error("participant %s: %s not applied: another server holds their lease", op.participant_id, type(op).__name__)
                        results.append(False)
                if start < len(rows):
                    written += self._insert(conn, rows[start:], keep)
        except Exception as e:  # noqa: BLE001 - every failure is retried; nothing is given up
            self.errors += 1
            first = self.failing_since is None
            if first:
                self.failing_since = self._commit_started
            self.fatal = not is_transient(e)
            self.last_error = str(getattr(e, "orig", None) or e).splitlines()[0][:200]
            if first or self.errors % 20 == 0:
                log.error(
                    "storage: commit of %d sample rows and %d operations failed (%s); kept in memory, retrying",
                    len(rows),
                    len(queued),
                    self.last_error,
                )
            return False
        finally:
            self._commit_started = None
        self.max_commit_ms = max(self.max_commit_ms, (time.perf_counter() - t0) * 1000)
        if self.failing_since is not None:
            log.warning("storage: writing again after %.1f s; %d rows committed", time.monotonic() - self.failing_since, len(rows))
        self.failing_since, self.fatal, self.last_error = None, False, ""
        self.commits += 1
        self.rows_written += written
        if written < len(rows):
            self.rows_fenced += len(rows) - written
        with self._lock:
            self._in_flight = 0
        for (_, _, fut), applied in zip(queued, results):
            fut.set_result(applied)
        return True
