"""The database of record on a real SQLite file and a real PostgreSQL (`database`): rotation, state machine, writer."""

from __future__ import annotations

import json
import os
import stat
import time
from collections import Counter
from pathlib import Path

import pytest

from app.flow import ROTATION, EndPhase, PhaseStatus, StartPhase, Step, StepKind, SubmitQuestionnaire, plan_steps
from app.schemas import PAPER_CONDITIONS, Condition, ParticipantCreate
from app.settings import Settings, resolve_admin_token
from app.store import Store, StoreError
from experiments.data.schema import SERVER_SAMPLE_COLUMNS

TRIAL_1, Q_1 = Step(StepKind.TRIAL, 1), Step(StepKind.QUESTIONNAIRE, 1)
END = Step(StepKind.END)


@pytest.fixture
def settings(tmp_path: Path, database: str | None) -> Settings:
    return Settings(data=tmp_path / "data", database_url=database)


def test_rotation_is_balanced_and_shared_between_processes(settings: Settings) -> None:
    a, b = Store(settings), Store(settings)  # e.g. `hai serve` and `hai participant add`
    try:
        recs = [(a if i % 2 else b).create_participant(ParticipantCreate(id=f"R{i}")) for i in range(8)]
    finally:
        a.close()
        b.close()
    assert [r.rotation_index for r in recs] == list(range(8))
    labels = [c.label for c in PAPER_CONDITIONS]
    for r in recs:
        row = ROTATION[r.rotation_index % 4]
        assert [c.label for c in r.conditions] == [labels[i] for i in row[:3]]
    # Over each block of 4: every condition once in each position, and left out once.
    for block in (recs[:4], recs[4:]):
        for pos in range(3):
            assert sorted(r.conditions[pos].label for r in block) == sorted(labels)
        left_out = [next(lab for lab in labels if lab not in {c.label for c in r.conditions}) for r in block]
        assert sorted(left_out) == sorted(labels)
    # Full rows: each ordered pair of neighbours exactly once (Williams design).
    pairs = Counter((row[i], row[i + 1]) for row in ROTATION for i in range(3))
    assert len(pairs) == 12 and set(pairs.values()) == {1}


def test_hand_set_conditions_do_not_advance_the_rotation_and_duplicates_change_nothing(settings: Settings) -> None:
    st = Store(settings)
    try:
        st.create_participant(ParticipantCreate(id="A"))
        st.create_participant(ParticipantCreate(id="H", conditions="psi=0.02:c0=-0.5:a0=0.25,RW"))
        with pytest.raises(StoreError, match="already exists"):
            st.create_participant(ParticipantCreate(id="A"))
        b = st.create_participant(ParticipantCreate(id="B"))
        assert b.rotation_index == 1
        h = st.get_participant("H")
        assert h is not None and h.rotation_index is None
        assert [c.spec() for c in h.conditions] == ["psi=0.02:c0=-0.5:a0=0.25", "RW"]
        steps = plan_steps(len(h.conditions), skip_familiarization=h.skip_familiarization, skip_practice=h.skip_practice)
        assert [s.key for s in steps] == ["familiarization", "practice", "trial:1", "questionnaire:1", "trial:2", "questionnaire:2", "end"]
        assert h.step == "familiarization" and h.status == "familiarization not started"
        assert len({st.get_participant(x).token for x in "ABH"}) == 3  # type: ignore[union-attr]
        assert all(len(st.get_participant(x).token) >= 22 for x in "ABH")  # type: ignore[union-attr]  # >= 128 bits
        assert st.participant_by_token("../../etc/passwd") is None
        assert st.participant_by_token("") is None
    finally:
        st.close()


def test_participant_input_is_validated() -> None:
    for bad in (
        {"id": "has space"},
        {"id": "x" * 65},
        {"id": "ok", "age": 121},
        {"id": "ok", "note": "n" * 2001},
        {"id": "ok", "conditions": "psi=0.001,psi=0.005,psi=0.01,RW"},
        {"id": "ok", "conditions": "psi=2"},
        {"id": "ok", "conditions": "psi=0.01:c0=1.5"},
        {"id": "ok", "conditions": "psi=nan"},
        {"id": "ok", "external_id": "a/b"},
    ):
        with pytest.raises(ValueError):
            ParticipantCreate(**bad)
    assert Condition.parse(" rw ").kind == "rw"
    assert Condition.parse("psi=1e-3").label == "psi=0.001"
    assert Condition.parse("psi=0.005:c0=0.1:a0=-0.2").spec() == "psi=0.005:c0=0.1:a0=-0.2"


def test_the_flows_operations_only_move_forward(settings: Settings) -> None:
    st = Store(settings)
    try:
        st.create_participant(ParticipantCreate(id="S", conditions="RW", skip_familiarization=True, skip_practice=True))
        assert st.get_participant("S").step == "trial:1"  # type: ignore[union-attr]
        answer = SubmitQuestionnaire("S", Q_1, "RW", (("safety", "3"),), 1.5, END)
        assert not st.apply(answer)  # not due yet
        assert st.apply(StartPhase("S", TRIAL_1, 1.0))
        assert not st.apply(StartPhase("S", TRIAL_1, 1.1))  # started once
        assert st.apply(EndPhase("S", TRIAL_1, PhaseStatus.DONE, 2.0, Q_1))
        # A late abort of the finished trial changes neither its status nor the step.
        assert not st.apply(EndPhase("S", TRIAL_1, PhaseStatus.ABORTED, 3.0, Q_1))
        ph = next(p for p in st.phases("S") if p.phase == "trial")
        assert ph.status == "done" and (ph.started_at, ph.ended_at) == (1.0, 2.0)
        rec = st.get_participant("S")
        assert rec is not None and (rec.step, rec.status) == ("questionnaire:1", "questionnaire 1")
        assert st.apply(answer)
        assert not st.apply(SubmitQuestionnaire("S", Q_1, "RW", (("safety", "7"),), 4.0, END))  # repeated: refused
        assert [a["answer"] for a in st.questionnaire_answers("S")] == ["3"]
        assert st.get_participant("S").step == "end"  # type: ignore[union-attr]
    finally:
        st.close()


def test_operations_through_the_writer_commit_in_order_and_say_whether_they_applied(settings: Settings) -> None:
    st = Store(settings, writer=True)
    try:
        st.create_participant(ParticipantCreate(id="O", conditions="RW", skip_familiarization=True, skip_practice=True))
        first = st.submit(StartPhase("O", TRIAL_1, 1.0))
        st.writer.append(_row("O", 0, phase="trial", trial=1))  # type: ignore[union-attr]
        again = st.submit(StartPhase("O", TRIAL_1, 2.0), urgent=True)
        assert first.result(5) is True and again.result(5) is False
        snap = st.load_participant("O")
        assert snap is not None and snap.record.step == "trial:1"
        running = [p for p in snap.phases if p.status == "running"]
        assert len(running) == 1 and running[0].last_sample is not None and running[0].last_sample.tick == 0
        assert running[0].last_sample.events == ("task_start",)
    finally:
        st.close()


def _row(pid: str, tick: int, phase: str = "familiarization", trial: int = 0) -> tuple:
    values = {c: None for c in SERVER_SAMPLE_COLUMNS}
    values.update(
        participant_id=pid,
        trial=trial,
        condition="",
        phase=phase,
        task=1,
        target="pole:4",
        target_x=7.0,
        target_y=0.0,
        tick=tick,
        t=tick * 0.05,
        wall_time=time.time(),
        px=-6.4,
        py=0.0,
        p_yaw=0.0,
        p_face_yaw=0.0,
        keys="",
        event="task_start" if tick == 0 else "",
    )
    return tuple(values[c] for c in SERVER_SAMPLE_COLUMNS)


def test_writer_commits_within_the_interval_and_withdraw_deletes_everything(settings: Settings) -> None:
    st = Store(settings, writer=True)
    other = Store(settings)  # a second process reading
    try:
        for pid in ("W1", "W2"):
            st.create_participant(ParticipantCreate(id=pid, conditions="RW"))
        for k in range(10):
            st.writer.append(_row("W1", k))  # type: ignore[union-attr]
            st.writer.append(_row("W2", k))  # type: ignore[union-attr]
        deadline = time.monotonic() + settings.commit_interval + 0.3
        while other.sample_count() < 20 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert other.sample_count() == 20  # visible to another connection within the interval
        st.writer.append(_row("W1", 10))  # type: ignore[union-attr]
        assert st.withdraw("W1")
        st.writer.append(_row("W1", 11))  # a straggler from the tick loop: dropped
        st.writer.flush()  # type: ignore[union-attr]
        assert other.sample_count("W1") == 0 and other.sample_count("W2") == 10
        assert other.get_participant("W1") is None and other.phases("W1") == []
        assert not st.withdraw("W1")
        assert st.integrity_check() == "ok"
    finally:
        other.close()
        st.close()


def test_sqlite_runs_in_wal_mode(tmp_path: Path) -> None:
    settings = Settings(data=tmp_path / "data")
    st = Store(settings)
    st.close()
    import sqlite3

    conn = sqlite3.connect(settings.db_path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()


def test_settings_from_env_config_file_and_arguments(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = tmp_path / "hai.toml"
    cfg.write_text("port = 9001\ndrawn_wait = 0.3\n[field]\nwalk_speed = 1.0\nreach_pole = 0.7\n")
    monkeypatch.setenv("HAI_CONFIG", str(cfg))
    monkeypatch.setenv("HAI_FIELD__BACK_SPEED", "0.5")
    monkeypatch.setenv("HAI_DRAWN_WAIT", "0.2")
    s = Settings(port=9002)
    assert s.port == 9002  # arguments win
    assert s.drawn_wait == 0.2  # env wins over the file
    assert (s.field.walk_speed, s.field.reach_pole, s.field.back_speed) == (1.0, 0.7, 0.5)
    cfg_json = tmp_path / "hai.json"
    cfg_json.write_text(json.dumps({"familiarization_walks": 2, "field": {"poles": {"0": [-5, 0], "1": [5, 0]}}}))
    monkeypatch.setenv("HAI_CONFIG", str(cfg_json))
    monkeypatch.delenv("HAI_FIELD__BACK_SPEED")
    s = Settings()
    assert s.familiarization_walks == 2 and s.field.poles == {0: (-5.0, 0.0), 1: (5.0, 0.0)}
    assert s.experiment_config()["field"]["poles"] == {"0": [-5.0, 0.0], "1": [5.0, 0.0]}
    monkeypatch.setenv("HAI_CONFIG", str(tmp_path / "missing.toml"))
    with pytest.raises(ValueError, match="no such file"):
        Settings()
    monkeypatch.delenv("HAI_CONFIG")
    with pytest.raises(ValueError):
        Settings(field={"walk_speed": -1})
    with pytest.raises(ValueError):
        Settings(base_url="ftp://x")


def test_admin_token_is_generated_once_and_private(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HAI_ADMIN_TOKEN", raising=False)
    s = Settings(data=tmp_path / "d")
    t1 = resolve_admin_token(s)
    t2 = resolve_admin_token(s)
    assert t1.source == "generated" and t2.source == "file" and t1.value == t2.value and len(t1.value) >= 32
    assert stat.S_IMODE(os.stat(tmp_path / "d" / "admin_token").st_mode) == 0o600
    assert resolve_admin_token(Settings(data=tmp_path / "d", admin_token="from-env-0123456789")).source == "env"


def test_default_questionnaire_has_the_spec_items(settings: Settings) -> None:
    q = settings.questionnaire()
    texts = [i.text for i in q.items]
    assert "The robot got in my way." in texts and "The robot seemed to understand what I wanted." in texts
    assert {i.kind for i in q.items} == {"likert", "text"}
    assert all(i.scale == 7 for i in q.items if i.kind == "likert")


def test_rows_around_queued_operations_are_all_committed_in_order(settings: Settings) -> None:
    # Operations queued between rows, in one batch and across batches: every row is written
    # once, and an operation's future resolves only when the rows before it are visible.
    st = Store(settings, writer=True)
    other = Store(settings)
    try:
        st.create_participant(ParticipantCreate(id="Q", conditions="RW", skip_familiarization=True, skip_practice=True))
        futures = []
        for k in range(40):
            st.writer.append(_row("Q", k, phase="trial", trial=1))  # type: ignore[union-attr]
            if k % 7 == 3:  # ops right after rows 3, 10, 17, ...; the first one applies, the rest are refused
                futures.append((k, st.submit(StartPhase("Q", TRIAL_1, 1.0 + k), urgent=k == 24)))
        for k, fut in futures:
            applied = fut.result(10)
            assert applied is (k == 3)
            # Committed with (at least) the rows appended before it.
            assert other.sample_count("Q") >= k + 1, (k, other.sample_count("Q"))
        assert st.writer.flush()  # type: ignore[union-attr]
        assert other.sample_count("Q") == 40  # every row once (the samples' key is participant, phase, trial, tick)
        # An operation queued before any row, and one right after the last: no row is lost either.
        st.submit(EndPhase("Q", TRIAL_1, PhaseStatus.DONE, 99.0, Q_1))
        st.writer.append(_row("Q", 40, phase="trial", trial=1))  # type: ignore[union-attr]
        last = st.submit(SubmitQuestionnaire("Q", Q_1, "RW", (("safety", "3"),), 100.0, END), urgent=True)
        assert last.result(10) is True
        assert other.sample_count("Q") == 41
    finally:
        other.close()
        st.close()


@pytest.mark.postgres
def test_a_fenced_writer_writes_only_for_participants_whose_lease_it_holds(tmp_path: Path, pg_url: str) -> None:
    """After `fence(owner)`, each commit writes the rows (and applies the operations) only of
    participants whose lease that owner holds in the database: a frozen server that lost a
    lease must not write over the server that took the participant over."""
    from app.store.leases import take

    st = Store(Settings(data=tmp_path / "data", database_url=pg_url), writer=True)
    other = Store(Settings(data=tmp_path / "data2", database_url=pg_url))
    try:
        for pid in ("MINE", "THEIRS"):
            st.create_participant(ParticipantCreate(id=pid, conditions="RW", skip_familiarization=True, skip_practice=True))
        with st.db.writes.begin() as conn:  # the two leases, as two servers would have taken them
            assert take(conn, "MINE", "server-a", 60.0, "peek").taken
            assert take(conn, "THEIRS", "server-b", 60.0, "peek").taken
        st.writer.fence("server-a")  # type: ignore[union-attr]
        for k in range(5):
            st.writer.append(_row("MINE", k, phase="trial", trial=1))  # type: ignore[union-attr]
            st.writer.append(_row("THEIRS", k, phase="trial", trial=1))  # type: ignore[union-attr]
        theirs = st.submit(StartPhase("THEIRS", TRIAL_1, 1.0), urgent=True)
        mine = st.submit(StartPhase("MINE", TRIAL_1, 1.0), urgent=True)
        assert mine.result(10) is True and theirs.result(10) is False
        assert st.writer.flush()  # type: ignore[union-attr]
        assert other.sample_count("MINE") == 5 and other.sample_count("THEIRS") == 0
        assert st.writer.rows_fenced == 5  # type: ignore[union-attr]
    finally:
        other.close()
        st.close()
