"""The flow's operations as compare-and-set statements: each names the state it expects.

`apply(conn, op)` runs inside the caller's transaction and answers whether the database
changed. A repeated or late operation finds the state already moved and changes nothing,
so nothing ever goes backwards (a finished trial, a submitted questionnaire, the step).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from sqlalchemy import Connection, bindparam, text

from app.flow import ops
from app.flow.steps import Lifecycle, Step
from app.store.engine import insert_ignore
from app.store.tables import questionnaire_answers, telemetry


@dataclass(frozen=True)
class SetExternalId:
    """The recruitment platform's ID from the participant's link, recorded once (never overwritten).

    Not a protocol move, but written through the same writer thread so that a page load
    never waits for (or fails on) a database lock held elsewhere."""

    participant_id: str
    external_id: str


@dataclass(frozen=True)
class SetLang:
    """The language the participant chose with ?lang=: through the writer like `SetExternalId`
    (a page load under a lock held elsewhere waited for it, and 29 of 60 got 503)."""

    participant_id: str
    lang: str


#: What the store applies: the flow's operations and the two writes of a page load.
StoreOp = ops.Op | SetExternalId | SetLang


def apply(conn: Connection, op: StoreOp) -> bool:
    if isinstance(op, SetLang):
        return conn.execute(text("UPDATE participants SET lang = :l WHERE id = :p"), {"l": op.lang, "p": op.participant_id}).rowcount == 1
    if isinstance(op, SetExternalId):
        sql = "UPDATE participants SET external_id = :e WHERE id = :p AND (external_id IS NULL OR external_id = '')"
        return conn.execute(text(sql), {"e": op.external_id, "p": op.participant_id}).rowcount == 1
    if isinstance(op, ops.StartPhase):
        return _phase_update(conn, op.participant_id, op.step, "status = 'running', started_at = :t", "status = 'pending'", t=op.when)
    if isinstance(op, ops.ResumePhase):
        return _phase_update(conn, op.participant_id, op.step, "resumes = resumes + 1", "status = 'running'")
    if isinstance(op, ops.EndPhase):
        ended = _phase_update(
            conn,
            op.participant_id,
            op.step,
            "status = :s, ended_at = :t",
            "status IN ('pending', 'running')",
            s=str(op.status),
            t=op.when,
        )
        moved = _advance(conn, op.participant_id, op.step.key, op.next_step.key, op.when)
        return ended and moved
    if isinstance(op, ops.Advance):
        return _advance(conn, op.participant_id, op.step.key, op.next_step.key, op.when)
    if isinstance(op, ops.SubmitQuestionnaire):
        return _submit(conn, op)
    if isinstance(op, ops.SetLifecycle):
        return set_lifecycle(conn, op.participant_id, op.to, op.when)
    if isinstance(op, ops.RecordPreflight):
        # Once per attempt number: a page that sends its result twice is logged once.
        sql = (
            "INSERT INTO preflight_attempts (participant_id, attempt, at, passed, result) SELECT :p, :n, :t, :ok, :r "
            "WHERE NOT EXISTS (SELECT 1 FROM preflight_attempts WHERE participant_id = :p AND attempt = :n)"
        )
        values = {"p": op.participant_id, "n": op.attempt, "t": op.when, "ok": op.passed, "r": op.result_json}
        if conn.execute(text(sql), values).rowcount != 1:
            return False
        conn.execute(text("UPDATE participants SET preflight_result = :r WHERE id = :p"), values)
        return True
    if isinstance(op, ops.RecordTelemetry):
        key = {"participant_id": op.participant_id, "phase": str(op.step.kind), "trial": op.step.trial}
        conn.execute(telemetry.delete().where(*[telemetry.c[k] == v for k, v in key.items()]))
        conn.execute(telemetry.insert().values(**key, measures=json.dumps(dict(op.values))))
        return True
    raise TypeError(f"not an operation: {op!r}")


def _phase_update(conn: Connection, pid: str, step: Step, set_sql: str, expect_sql: str, **values: object) -> bool:
    sql = f"UPDATE phases SET {set_sql} WHERE participant_id = :p AND phase = :ph AND trial = :tr AND {expect_sql}"
    return conn.execute(text(sql), {"p": pid, "ph": str(step.kind), "tr": step.trial, **values}).rowcount == 1


def _advance(conn: Connection, pid: str, step_from: str, step_to: str, when: float) -> bool:
    return (
        conn.execute(
            text("UPDATE progress SET step = :to, updated_at = :t WHERE participant_id = :p AND step = :frm"),
            {"to": step_to, "t": when, "p": pid, "frm": step_from},
        ).rowcount
        == 1
    )


def _submit(conn: Connection, op: ops.SubmitQuestionnaire) -> bool:
    at = conn.execute(text("SELECT step FROM progress WHERE participant_id = :p"), {"p": op.participant_id}).scalar()
    if at != op.step.key:
        return False
    values = {"participant_id": op.participant_id, "trial": op.step.trial, "submitted_at": op.when}
    if not insert_ignore(conn, "questionnaire_submissions", values):
        return False
    if op.answers:
        conn.execute(
            questionnaire_answers.insert(),
            [
                {"participant_id": op.participant_id, "trial": op.step.trial, "item": k, "condition": op.condition, "answer": v}
                for k, v in op.answers
            ],
        )
    return _advance(conn, op.participant_id, op.step.key, op.next_step.key, op.when)


def set_lifecycle(conn: Connection, pid: str, to: Lifecycle, when: float) -> bool:
    """Move a participant's lifecycle forward to `to`, only from a state that may become it."""
    before = [str(life) for life in Lifecycle if life.can_become(to)]
    sql = text("UPDATE participants SET lifecycle = :to, lifecycle_at = :t WHERE id = :p AND lifecycle IN :before")
    sql = sql.bindparams(bindparam("before", expanding=True))
    return conn.execute(sql, {"to": str(to), "t": when, "p": pid, "before": before}).rowcount == 1
