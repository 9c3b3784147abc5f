"""The two back ends side by side: the same data export the same; the rotation and the leases hold across processes."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from app.flow import EndPhase, PhaseStatus, StartPhase, Step, StepKind, SubmitQuestionnaire
from app.schemas import ParticipantCreate
from app.settings import Settings
from app.store import Store
from app.store.leases import process_owner
from experiments.data.schema import SERVER_SAMPLE_COLUMNS

TRIAL_1, Q_1, TRIAL_2 = Step(StepKind.TRIAL, 1), Step(StepKind.QUESTIONNAIRE, 1), Step(StepKind.TRIAL, 2)


def _row(pid: str, tick: int, trial: int) -> tuple:
    values = {c: None for c in SERVER_SAMPLE_COLUMNS}
    values.update(
        participant_id=pid,
        trial=trial,
        condition="psi=0.01",
        phase="trial",
        task=1 + tick // 30,
        target="pole:4",
        target_x=7.0,
        target_y=0.0,
        tick=tick,
        t=tick * 0.05,
        wall_time=1.8e9 + tick * 0.05 + 1e-6 * tick,
        px=-6.4 + 0.01 * tick,
        py=0.1 / (tick + 1),
        p_yaw=0.3,
        p_face_yaw=-0.2,
        rx=1.0,
        ry=2.0,
        r_yaw=0.1,
        r_c=0.25,
        r_a=-0.125,
        est_c=0.2,
        est_a=0.1,
        keys="W" if tick % 3 else "",
        event="task_start" if tick % 30 == 0 else "",
    )
    return tuple(values[c] for c in SERVER_SAMPLE_COLUMNS)


def _script(settings: Settings, out: Path) -> dict[str, pd.DataFrame]:
    """One fixed history through the writer (rows, a finished trial, a questionnaire), then the export."""
    st = Store(settings, writer=True)
    try:
        for pid in ("X1", "X2"):
            st.create_participant(
                ParticipantCreate(id=pid, conditions="psi=0.01,RW", skip_familiarization=True, skip_practice=True, seed=11)
            )
            st.submit(StartPhase(pid, TRIAL_1, 1.8e9))
            for k in range(95):
                st.writer.append(_row(pid, k, 1))  # type: ignore[union-attr]
        st.submit(EndPhase("X1", TRIAL_1, PhaseStatus.DONE, 1.8e9 + 5.0, Q_1))
        answers = (("q1", "5"), ("q2", 'a text, with "quotes"'))
        assert st.submit(SubmitQuestionnaire("X1", Q_1, "psi=0.01", answers, 1.8e9 + 9.0, TRIAL_2), urgent=True).result(10)
        path = st.export(out)
        assert st.integrity_check() == "ok"
    finally:
        st.close()
    return {name: pd.read_csv(path / f"{name}.csv", keep_default_na=False) for name in ("samples", "tasks", "trials", "questionnaire")}


@pytest.mark.postgres
def test_the_same_history_exports_the_same_files_on_sqlite_and_postgresql(tmp_path: Path, pg_url: str) -> None:
    lite = _script(Settings(data=tmp_path / "lite"), tmp_path / "out-lite")
    pg = _script(Settings(data=tmp_path / "pg", database_url=pg_url), tmp_path / "out-pg")
    assert len(lite["samples"]) == 190
    for name in lite:
        pd.testing.assert_frame_equal(lite[name], pg[name], check_exact=True, obj=name)


@pytest.mark.postgres
def test_the_rotation_counter_is_atomic_across_processes(pg_url: str, tmp_path: Path) -> None:
    settings = Settings(data=tmp_path / "d", database_url=pg_url)
    stores = [Store(settings) for _ in range(4)]  # four processes' connections
    got: list[int] = []
    errors: list[BaseException] = []
    go = threading.Barrier(len(stores))

    def create(i: int, st: Store) -> None:
        go.wait()
        try:
            for k in range(10):
                rec = st.create_participant(ParticipantCreate(id=f"S{i}-{k}"))
                got.append(rec.rotation_index)  # type: ignore[arg-type]
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=create, args=(i, st)) for i, st in enumerate(stores)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    try:
        assert not errors, errors
        assert sorted(got) == list(range(40))  # no index twice, none skipped
        assert stores[0].rotation_counter() == 40
    finally:
        for st in stores:
            st.close()


def test_a_lease_has_one_holder_and_passes_on_release_expiry_or_death(database: str | None, tmp_path: Path) -> None:
    st = Store(Settings(data=tmp_path / "d", database_url=database))
    try:
        st.create_participant(ParticipantCreate(id="L1", conditions="RW"))
        a, b = process_owner("aaaa"), "elsewhere:1:bbbb"
        assert st.lease_take("L1", a, 30, "takeover").taken
        assert st.lease_take("L1", a, 30, "takeover").taken  # ours again
        got = st.lease_take("L1", b, 30, "takeover")
        assert not got.taken and got.holder == a
        assert st.lease_poll(a, 30) == {"L1": "takeover"}  # the holder hears the request
        st.lease_refuse(a, "L1")  # under `refuse`, with the page open there
        assert st.lease_take("L1", b, 30, "refuse").refused  # the holder's answer reaches the asker, once
        assert st.lease_poll(a, 30) == {"L1": None}
        again = st.lease_take("L1", b, 30, "takeover")
        assert not again.taken and not again.refused and st.lease_poll(a, 30) == {"L1": "takeover"}
        assert st.lease_release(a, "L1") == 1
        assert st.lease_take("L1", b, 0.3, "takeover").taken  # released: taken at once
        assert not st.lease_take("L1", a, 30, "peek").taken
        time.sleep(0.5)
        assert st.lease_take("L1", a, 30, "peek").taken  # b never renewed: expired
        assert st.lease_poll(b, 30) == {}  # b learns it lost the lease
        dead = f"{process_owner('x').split(':')[0]}:999999999:dead"  # on this machine, no such process
        st.lease_release(a)
        assert st.lease_take("L1", dead, 30, "takeover").taken
        assert st.lease_take("L1", a, 30, "takeover").taken  # a dead local holder need not be waited for
    finally:
        st.close()


@pytest.mark.postgres
def test_the_writer_writes_only_for_participants_whose_lease_this_server_holds(pg_url: str, tmp_path: Path) -> None:
    # A server that stalled past its lease may still hold rows and moves in memory; the
    # server that took the participant over continues from the last committed row, so the
    # stale ones must not land (they would repeat its ticks or undo its moves).
    from hai_server import query

    st = Store(Settings(data=tmp_path / "d", database_url=pg_url), writer=True)
    try:
        for pid in ("F1", "F2"):
            st.create_participant(ParticipantCreate(id=pid, conditions="psi=0.01", skip_familiarization=True, skip_practice=True))
        me, other = process_owner("mine"), "elsewhere:1:them"
        assert st.lease_take("F1", me, 30, "takeover").taken and st.lease_take("F2", other, 30, "takeover").taken
        assert st.writer is not None
        st.writer.fence(me)
        assert st.submit(StartPhase("F1", TRIAL_1, 1.8e9), urgent=True).result(10)
        assert not st.submit(StartPhase("F2", TRIAL_1, 1.8e9), urgent=True).result(10)  # the other server's participant
        for k in range(12):
            st.writer.append(_row("F1", k, 1))  # type: ignore[union-attr]
            st.writer.append(_row("F2", k, 1))  # type: ignore[union-attr]
        assert st.writer.flush()
        count = dict(query(tmp_path / "d", pg_url, "SELECT participant_id, count(*) FROM samples GROUP BY participant_id"))
        assert count == {"F1": 12}
        assert st.writer.rows_fenced == 12 and st.writer.rows_written == 12
        started = dict(query(tmp_path / "d", pg_url, "SELECT participant_id, status FROM phases WHERE phase = 'trial' AND trial = 1"))
        assert started["F1"] == "running" and started["F2"] == "pending"
        # Taken back (the other server gave it up): written again.
        assert st.lease_release(other, "F2") == 1 and st.lease_take("F2", me, 30, "takeover").taken
        st.writer.append(_row("F2", 12, 1))  # type: ignore[union-attr]
        assert st.writer.flush()
        assert dict(query(tmp_path / "d", pg_url, "SELECT participant_id, count(*) FROM samples GROUP BY participant_id")) == {
            "F1": 12,
            "F2": 1,
        }
    finally:
        st.close()
