"""The store's part for participants: creating them with their plan, reading them back, deleting them.

A part `Store` composes (app/store/store.py); `StudyStore` creates a study link's
participants through `insert` and reads them through `records`.
"""

from __future__ import annotations

import json
import secrets
import time
from typing import Any

from sqlalchemy import Connection, func, select, text
from sqlalchemy.exc import IntegrityError

from app.flow import make_plan, rotation_conditions, status_text
from app.flow.steps import Lifecycle, PhaseStatus, Step
from app.schemas import (
    DEFAULT_STUDY,
    LastSample,
    ParticipantCreate,
    ParticipantRecord,
    ParticipantSnapshot,
    PhaseRecord,
    StudyConfig,
)
from app.settings import Settings
from app.store import studies as st
from app.store.database import Database
from app.store.engine import insert_ignore, is_unique_violation
from app.store.errors import StoreError
from app.store.tables import (
    PARTICIPANT_TABLES,
    counters,
    leases,
    participants,
    phases,
    preflight_attempts,
    progress,
    questionnaire_answers,
    questionnaire_submissions,
    samples,
    studies,
)
from experiments.data.schema import split_events
from model.condition import Condition


class ParticipantStore:
    def __init__(self, db: Database, settings: Settings) -> None:
        self.db = db
        self.settings = settings

    def create(self, data: ParticipantCreate, *, pilot: bool = False) -> ParticipantRecord:
        """Insert a participant of the default study with a fresh link token and their plan;
        conditions from the rotation counter if none (a pilot takes the next row without using it up)."""
        try:
            return self._create(data, pilot)
        except IntegrityError as e:  # another process inserted the same ID meanwhile (PostgreSQL)
            if is_unique_violation(e):
                raise StoreError(f"participant {data.id!r} already exists") from None
            raise

    def _create(self, data: ParticipantCreate, pilot: bool) -> ParticipantRecord:
        with self.db.write("create_participant") as conn:
            # IDs differ in more than case: P94 and p94 are one person in a lab's notes.
            same = conn.execute(select(participants.c.id).where(func.lower(participants.c.id) == data.id.lower())).first()
            if same is not None:
                taken = same[0]
                raise StoreError(
                    f"participant {data.id!r} already exists"
                    if taken == data.id
                    else f"participant {taken!r} already exists; IDs that differ only in case are not allowed"
                )
            rotation_index: int | None = None
            conditions = data.conditions
            if conditions is None:
                if pilot:
                    rotation_index = int(conn.execute(select(counters.c.value).where(counters.c.name == "rotation")).scalar_one())
                else:
                    rotation_index = int(
                        conn.execute(text("UPDATE counters SET value = value + 1 WHERE name = 'rotation' RETURNING value - 1")).scalar_one()
                    )
                conditions = rotation_conditions(rotation_index)
            self.insert(conn, data, conditions, rotation_index, StudyConfig.default_study(), pilot=pilot)
            return self.records(conn, participants.c.id == data.id)[0]

    def insert(
        self, conn: Connection, data: ParticipantCreate, conditions: list[Condition], rotation_index: int | None,
        study: StudyConfig, *, pilot: bool, lang: str = "en", external_ids: dict[str, str] | None = None,
        browser_hash: str | None = None,
    ) -> None:  # fmt: skip
        """A participant's rows (the participant, their phases as planned, their first step) in the caller's transaction."""
        now = time.time()
        seed = data.seed if data.seed is not None else secrets.randbits(63)
        plan = make_plan(
            seed,
            conditions,
            skip_familiarization=data.skip_familiarization,
            skip_practice=data.skip_practice,
            settings=self.settings,
            consent=study.consent,
            preflight=study.preflight,
        )
        conn.execute(
            participants.insert().values(
                id=data.id,
                token=secrets.token_urlsafe(24),  # 192 bits
                external_id=data.external_id,
                age=data.age,
                gender=data.gender,
                note=data.note,
                created_at=now,
                seed=seed,
                conditions=json.dumps([c.model_dump() for c in conditions]),
                rotation_index=rotation_index,
                skip_familiarization=data.skip_familiarization,
                skip_practice=data.skip_practice,
                study_id=study.name,
                lifecycle=str(Lifecycle.INVITED),
                lifecycle_at=now,
                pilot=pilot,
                lang=lang,
                consent=study.consent,
                preflight=study.preflight,
                browser_hash=browser_hash,
                # Behind a consent page the row is claimed only once consent is given (docs/PROTOCOL.md).
                row_claimed_at=None if study.consent else now,
            )
        )
        conn.execute(
            phases.insert(),
            [
                {
                    "participant_id": data.id,
                    "phase": str(ph.step.kind),
                    "trial": ph.step.trial,
                    "condition": ph.condition.model_dump_json() if ph.condition is not None else None,
                    "seed": ph.seed,
                    "targets": json.dumps(list(ph.targets)),
                    "status": str(PhaseStatus.PENDING),
                    "resumes": 0,
                }
                for ph in plan.phases.values()
            ],
        )
        conn.execute(progress.insert().values(participant_id=data.id, step=plan.steps[0].key, updated_at=now))
        if external_ids:
            st.insert_platform_ids(conn, study.name, data.id, external_ids, now)

    def records(self, conn: Connection, where: Any = None) -> list[ParticipantRecord]:
        """The participants `where` selects (all without it), oldest first, in the caller's transaction."""
        q = select(participants, progress.c.step).join(progress, progress.c.participant_id == participants.c.id)
        if where is not None:
            q = q.where(where)
        rows = conn.execute(q.order_by(participants.c.created_at, participants.c.id)).mappings().all()
        if not rows:
            return []
        q_phases = select(phases.c.participant_id, phases.c.phase, phases.c.trial, phases.c.status)
        if where is not None:  # (all participants: all phases, without a list of IDs as long as the table)
            q_phases = q_phases.where(phases.c.participant_id.in_([r["id"] for r in rows]))
        statuses = {(r.participant_id, r.phase, r.trial): r.status for r in conn.execute(q_phases)}
        ids = [r["id"] for r in rows] if where is not None else None
        ext = st.external_ids_of(conn, ids)
        q_tries = select(preflight_attempts.c.participant_id, func.count()).group_by(preflight_attempts.c.participant_id)
        if ids is not None:
            q_tries = q_tries.where(preflight_attempts.c.participant_id.in_(ids))
        tries = {p: int(n) for p, n in conn.execute(q_tries)}
        out = []
        for r in rows:
            step = Step.parse(r["step"])
            status = statuses.get((r["id"], str(step.kind), step.trial)) if step.is_phase else None
            out.append(_record(r, status_text(step, PhaseStatus(status) if status else None), ext.get(r["id"], {}), tries.get(r["id"], 0)))
        return out

    def all(self) -> list[ParticipantRecord]:
        with self.db.read("list_participants") as conn:
            return self.records(conn)

    def get(self, participant_id: str) -> ParticipantRecord | None:
        with self.db.read("get_participant") as conn:
            found = self.records(conn, participants.c.id == participant_id)
        return found[0] if found else None

    def by_token(self, token: str) -> ParticipantRecord | None:
        # Tokens are url-safe base64; anything else cannot match and never reaches SQL.
        if not token or len(token) > 64 or not all(c.isalnum() or c in "-_" for c in token):
            return None
        with self.db.read("participant_by_token") as conn:
            found = self.records(conn, participants.c.token == token)
        return found[0] if found else None

    def load(self, participant_id: str) -> ParticipantSnapshot | None:
        """Everything the flow needs of one participant, in one read transaction."""
        with self.db.read("load_participant") as conn:
            found = self.records(conn, participants.c.id == participant_id)
            if not found:
                return None
            stored = self._phases(conn, participant_id, last_samples=True)
            study = st.study_records(conn, studies.c.id == found[0].study)
        return ParticipantSnapshot(record=found[0], phases=stored, study=study[0].config if study else StudyConfig.default_study())

    def phases(self, participant_id: str) -> list[PhaseRecord]:
        with self.db.read("phases") as conn:
            return self._phases(conn, participant_id)

    def _phases(self, conn: Connection, participant_id: str, *, last_samples: bool = False) -> list[PhaseRecord]:
        out = []
        for r in conn.execute(phases.select().where(phases.c.participant_id == participant_id)).mappings():
            last = _last_sample(conn, participant_id, r["phase"], r["trial"]) if last_samples and r["status"] == "running" else None
            out.append(
                PhaseRecord(
                    participant_id=r["participant_id"],
                    phase=r["phase"],
                    trial=r["trial"],
                    condition=Condition.model_validate_json(r["condition"]) if r["condition"] else None,
                    seed=r["seed"],
                    targets=json.loads(r["targets"]),
                    status=r["status"],
                    started_at=r["started_at"],
                    ended_at=r["ended_at"],
                    resumes=r["resumes"] or 0,
                    last_sample=last,
                )
            )
        return out

    def delete(self, participant_id: str, by: str) -> bool:
        """Delete every row of a participant and record the withdrawal itself, without data:
        the pseudonymous ID, the study, when and by whom. True if they existed."""
        with self.db.write("withdraw") as conn:
            study = conn.execute(select(participants.c.study_id).where(participants.c.id == participant_id)).scalar()
            n = conn.execute(participants.delete().where(participants.c.id == participant_id)).rowcount
            for t in PARTICIPANT_TABLES[1:]:
                conn.execute(t.delete().where(t.c.participant_id == participant_id))
            conn.execute(leases.delete().where(leases.c.participant_id == participant_id))
            if n:
                insert_ignore(
                    conn,
                    "withdrawals",
                    {"participant_id": participant_id, "study_id": study or DEFAULT_STUDY, "withdrawn_at": time.time(), "withdrawn_by": by},
                )
        return n > 0

    def sample_count(self, participant_id: str | None = None) -> int:
        with self.db.read("sample_count") as conn:
            q = select(text("count(*)")).select_from(samples)
            if participant_id is not None:
                q = q.where(samples.c.participant_id == participant_id)
            return int(conn.execute(q).scalar_one())

    def task_counts(self, participant_id: str) -> dict[tuple[str, int], dict[str, int]]:
        """Per (phase, trial): tasks reached, skipped and interrupted (paused and resumed), from the log."""
        out: dict[tuple[str, int], dict[str, int]] = {}
        interrupted: dict[tuple[str, int], set[int]] = {}
        q = select(samples.c.phase, samples.c.trial, samples.c.task, samples.c.event).where(
            samples.c.participant_id == participant_id, samples.c.event.is_not(None), samples.c.event != ""
        )
        with self.db.read("task_counts") as conn:
            for r in conn.execute(q):
                key = (r.phase, int(r.trial))
                n = out.setdefault(key, {"reached": 0, "skipped": 0, "interrupted": 0})
                ev = split_events(r.event)
                n["reached"] += "reached" in ev
                n["skipped"] += "skipped" in ev
                if "resumed" in ev:
                    interrupted.setdefault(key, set()).add(int(r.task))
        for key, tasks in interrupted.items():
            out[key]["interrupted"] = len(tasks)
        return out

    def questionnaire_answers(self, participant_id: str | None = None) -> list[dict[str, Any]]:
        """Long format: participant_id, trial, condition, item, answer (+ submitted_at)."""
        a, s = questionnaire_answers, questionnaire_submissions
        q = select(a.c.participant_id, a.c.trial, a.c.condition, a.c.item, a.c.answer, s.c.submitted_at).join(
            s, (s.c.participant_id == a.c.participant_id) & (s.c.trial == a.c.trial)
        )
        if participant_id is not None:
            q = q.where(a.c.participant_id == participant_id)
        with self.db.read("questionnaire_answers") as conn:
            return [dict(r) for r in conn.execute(q.order_by(a.c.participant_id, a.c.trial, a.c.item)).mappings()]

    def preflight_result(self, participant_id: str) -> str | None:
        with self.db.read("preflight_result") as conn:
            found: str | None = conn.execute(select(participants.c.preflight_result).where(participants.c.id == participant_id)).scalar()
            return found

    def rotation_counter(self) -> int:
        with self.db.read("rotation_counter") as conn:
            return int(conn.execute(select(counters.c.value).where(counters.c.name == "rotation")).scalar_one())


def _last_sample(conn: Connection, participant_id: str, phase: str, trial: int) -> LastSample | None:
    r = conn.execute(
        select(samples.c.task, samples.c.tick, samples.c.px, samples.c.py, samples.c.p_yaw, samples.c.event)
        .where(samples.c.participant_id == participant_id, samples.c.phase == phase, samples.c.trial == trial)
        .order_by(samples.c.tick.desc())
        .limit(1)
    ).first()
    if r is None:
        return None
    return LastSample(task=r.task, tick=r.tick, px=r.px, py=r.py, p_yaw=r.p_yaw, events=split_events(r.event or ""))


def _record(r: Any, status: str, external_ids: dict[str, list[str]], preflight_tries: int) -> ParticipantRecord:
    return ParticipantRecord(
        study=r["study_id"], lifecycle=r["lifecycle"], pilot=bool(r["pilot"]), lang=r["lang"],
        external_ids={k: v[0] for k, v in external_ids.items()},
        external_id_history={k: v for k, v in external_ids.items() if len(v) > 1},
        consent=bool(r["consent"]), preflight=bool(r["preflight"]), preflight_attempts=preflight_tries,
        id=r["id"], token=r["token"], external_id=r["external_id"], age=r["age"], gender=r["gender"], note=r["note"] or "",
        created_at=r["created_at"], seed=r["seed"], conditions=[Condition.model_validate(c) for c in json.loads(r["conditions"])],
        rotation_index=r["rotation_index"], skip_familiarization=bool(r["skip_familiarization"]),
        skip_practice=bool(r["skip_practice"]), status=status, step=r["step"],
    )  # fmt: skip
