"""The writer thread on a real SQLite file: what it commits, when, and what it reports.

A writer with an interval of an hour commits only when asked (an urgent operation or a
flush), so what is buffered and what is committed is decided by the test, not by timing.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.flow import StartPhase, Step, StepKind
from app.schemas import ParticipantCreate
from app.settings import Settings
from app.store import Store
from app.store.apply import apply as apply_op
from app.store.engine import make_engine
from app.store.writer import SampleWriter
from experiments.data.schema import SERVER_SAMPLE_COLUMNS

HOUR = 3600.0
TRIAL_1 = Step(StepKind.TRIAL, 1)


def _row(pid: str, tick: int) -> tuple:
    values = {c: None for c in SERVER_SAMPLE_COLUMNS}
    values.update(participant_id=pid, trial=1, condition="RW", phase="trial", task=1, target="pole:4", target_x=7.0,
                  target_y=0.0, tick=tick, t=tick * 0.05, wall_time=time.time(), px=-6.4, py=0.0, p_yaw=0.0,
                  p_face_yaw=0.0, keys="", event="")  # fmt: skip
    return tuple(values[c] for c in SERVER_SAMPLE_COLUMNS)


@pytest.fixture
def db(tmp_path: Path) -> Iterator[Settings]:
    settings = Settings(data=tmp_path / "data")
    st = Store(settings)
    for pid in ("W1", "W2"):
        st.create_participant(ParticipantCreate(id=pid, conditions="RW", skip_familiarization=True, skip_practice=True))
    st.close()
    yield settings


@pytest.fixture
def writer(db: Settings) -> Iterator[SampleWriter]:
    w = SampleWriter(make_engine(db.db_url, immediate=True), HOUR, apply_op)
    yield w
    w.close()


def _ticks(settings: Settings, pid: str) -> list[int]:
    with sqlite3.connect(settings.db_path) as conn:
        return [t for (t,) in conn.execute("SELECT tick FROM samples WHERE participant_id = ? ORDER BY tick", (pid,))]


def test_counters_start_at_zero_and_count_what_was_committed(db: Settings, writer: SampleWriter) -> None:
    assert (writer.commits, writer.rows_written, writer.errors, writer.max_commit_ms) == (0, 0, 0, 0.0)
    for k in range(5):
        writer.append(_row("W1", k))
    assert writer.flush()
    assert (writer.commits, writer.rows_written, writer.errors) == (1, 5, 0)
    assert writer.max_commit_ms > 0.0
    writer.append(_row("W1", 5))
    assert writer.flush()
    assert (writer.commits, writer.rows_written) == (2, 6)
    assert _ticks(db, "W1") == list(range(6))


def test_the_writer_thread_is_named_and_never_keeps_a_process_alive(writer: SampleWriter) -> None:
    mine = [t for t in threading.enumerate() if t.name == "hai-sample-writer"]
    assert mine and all(t.daemon for t in mine)


def test_a_withdrawn_participants_buffered_rows_are_dropped_and_the_others_kept(db: Settings, writer: SampleWriter) -> None:
    for k in range(4):
        writer.append(_row("W1", k))
        writer.append(_row("W2", k))
    writer.drop_participant("W1")  # nothing was committed yet: the interval is an hour
    writer.append(_row("W1", 4))  # a straggler after the withdrawal
    writer.append(_row("W2", 4))
    assert writer.flush()
    assert _ticks(db, "W1") == [] and _ticks(db, "W2") == list(range(5))


def test_an_operation_waits_for_the_batch_unless_urgent(db: Settings, writer: SampleWriter) -> None:
    later = writer.submit(StartPhase("W1", TRIAL_1, 1.0))
    with pytest.raises(TimeoutError):
        later.result(timeout=0.5)  # not urgent: it waits for the next commit (an hour, or a flush)
    now = writer.submit(StartPhase("W2", TRIAL_1, 1.0), urgent=True)
    assert now.result(timeout=10) is True and later.result(timeout=0) is True  # one commit took both
    assert writer.commits == 1


def test_flush_says_false_while_the_database_is_locked_and_nothing_is_lost(db: Settings, writer: SampleWriter) -> None:
    lock = sqlite3.connect(db.db_path, isolation_level=None)
    lock.execute("BEGIN IMMEDIATE")  # another process holds the write lock
    t_lock = time.monotonic()
    try:
        writer.append(_row("W1", 0))
        t0 = time.monotonic()
        assert writer.flush(timeout=0.5) is False
        assert time.monotonic() - t0 < 5  # it gave up at its timeout, not at the lock's
    finally:
        lock.execute("ROLLBACK")
        lock.close()
    assert writer.flush(timeout=30) is True
    assert _ticks(db, "W1") == [0]
    # The commit waited for the lock from the first flush (0.5 s) to the release: its time is reported.
    assert 400 <= writer.max_commit_ms <= (time.monotonic() - t_lock) * 1000


def test_a_row_of_the_wrong_shape_is_refused_where_it_is_made(writer: SampleWriter) -> None:
    with pytest.raises(ValueError, match=f"{len(SERVER_SAMPLE_COLUMNS)} values, not 2"):
        writer.append(("W1", 0))
    assert writer.pending_rows() == 0  # nothing queued that would hold back the others


def test_a_commit_that_keeps_failing_is_never_silent_and_gives_nothing_up(db: Settings, writer: SampleWriter) -> None:
    # A row the database cannot take (a value the driver cannot bind) fails every attempt.
    # Nothing is given up (a failed commit is retried until it can be made): each failure
    # is counted, the rows stay queued, the operation queued with them gets no result (not
    # a false one), and the writer reports the storage unavailable, with the cause, which
    # pauses every trial (docs/RELIABILITY.md, Storage faults).
    bad = list(_row("W1", 0))
    bad[SERVER_SAMPLE_COLUMNS.index("keys")] = object()
    writer.append(tuple(bad))
    writer.append(_row("W2", 0))
    fut = writer.submit(StartPhase("W2", TRIAL_1, 1.0), urgent=True)
    deadline = time.monotonic() + 30
    while writer.errors < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert writer.errors >= 3 and writer.commits == 0
    assert not fut.done()
    assert writer.state() == "unavailable" and "binding" in writer.last_error
    assert writer.pending_rows() == 2
    assert _ticks(db, "W2") == []  # in the same transaction as the bad row: not written either
    # Once the cause is gone (here: the bad row's participant withdrawn), the next attempt
    # commits the rest and the operation's result arrives.
    writer.drop_participant("W1")
    assert fut.result(timeout=30) is True
    assert _ticks(db, "W2") == [0] and writer.state() == "ok"
