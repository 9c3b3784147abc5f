"""Studies in the database: the study link's arrivals, the rotation's quota, time-outs.

Every function runs inside the caller's write transaction. An arrival first locks its
study's row (``SELECT ... FOR UPDATE``; SQLite has no row locks and its ``BEGIN
IMMEDIATE`` already serialises writers), so two arrivals at the same moment see each
other's rows: the balance of the rotation is decided by the database, not by a counter
kept in a process.
"""

from __future__ import annotations

import json
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, func, inspect, select, text

from app.flow.steps import Lifecycle
from app.schemas import DEFAULT_STUDY, ParticipantRecord, StudyConfig, StudyRecord
from app.store.apply import set_lifecycle
from app.store.tables import STORED_SAMPLE_COLUMNS, counters, participants, phases, platform_ids, progress, samples, studies, study_changes

#: The URL parameters a study link reads, spelled exactly as the platforms send them
#: (Prolific: PROLIFIC_PID, STUDY_ID, SESSION_ID; any other platform: external_id).
PLATFORM_KEYS = ("PROLIFIC_PID", "external_id", "STUDY_ID", "SESSION_ID")
#: The ones that name a person, in the order they identify a returning participant.
IDENTIFYING_KEYS = ("PROLIFIC_PID", "external_id")
_ACTIVE = tuple(str(x) for x in (Lifecycle.INVITED, Lifecycle.CONSENTED, Lifecycle.STARTED))
_HOLDING = tuple(str(x) for x in Lifecycle if x.holds_row)


class StudyFull(Exception):
    """Every row of the rotation has its quota of participants."""


class StudyNotOpen(Exception):
    """The study is paused or closed: its link takes no new participants."""


class TooManyPreviews(Exception):
    """The study has `settings.preview_cap` preview participants under way already."""


@dataclass(frozen=True)
class Arrival:
    record: ParticipantRecord
    created: bool
    timed_out: list[str]
    other_browser: bool = False  # a returning platform ID from a browser without their cookie


def generated_code() -> str:
    """A completion code the participant can copy (no 0/O or 1/I to confuse)."""
    alphabet = "ABCDEFGHJKLMNPQRSTUVWXYZ23456789"
    return "".join(secrets.choice(alphabet) for _ in range(8))


def insert_study(conn: Connection, cfg: StudyConfig, now: float) -> StudyRecord:
    # Names differ in more than case, as participant IDs do: WEB-1 and web-1 are one study in a lab's notes.
    same = conn.execute(select(studies.c.id).where(func.lower(studies.c.id) == cfg.name.lower())).scalar()
    if same is not None:
        raise ValueError(
            f"study {cfg.name!r} already exists"
            if same == cfg.name
            else f"study {same!r} already exists; names that differ only in case are not allowed"
        )
    if cfg.name != DEFAULT_STUDY:  # the default study's participants have no codes: they are in the lab
        cfg = cfg.model_copy(
            update={
                "completion_code": cfg.completion_code or generated_code(),
                "no_consent_code": cfg.no_consent_code or generated_code(),
                "screened_out_code": cfg.screened_out_code or generated_code(),
            }
        )
    token = secrets.token_urlsafe(18)
    conn.execute(studies.insert().values(id=cfg.name, token=token, created_at=now, config=cfg.model_dump_json()))
    return StudyRecord(id=cfg.name, token=token, created_at=now, config=cfg)


def study_records(conn: Connection, where: Any = None) -> list[StudyRecord]:
    q = select(studies).order_by(studies.c.created_at, studies.c.id)
    if where is not None:
        q = q.where(where)
    return [
        StudyRecord(
            id=r.id, token=r.token, created_at=r.created_at, config=StudyConfig.model_validate_json(r.config, context={"stored": True})
        )
        for r in conn.execute(q)
    ]


def find_returning(conn: Connection, study_id: str, ids: Mapping[str, str]) -> str | None:
    """The participant of this study that a platform ID already names."""
    for key in IDENTIFYING_KEYS:
        if ids.get(key):
            pid = conn.execute(
                select(platform_ids.c.participant_id).where(
                    platform_ids.c.study_id == study_id, platform_ids.c.key == key, platform_ids.c.value == ids[key]
                )
            ).scalar()
            if pid is not None:
                return str(pid)
    return None


def lock_study(conn: Connection, study_id: str) -> None:
    conn.execute(select(studies.c.id).where(studies.c.id == study_id).with_for_update())


def time_out_inactive(conn: Connection, study: StudyRecord, now: float) -> list[str]:
    """Participants of the study inactive for longer than its time limit become timed_out
    (their row is released); returns their IDs. Activity: creation, any step or lifecycle
    change, the last logged sample."""
    limit = study.config.time_limit_min
    if limit is None:
        return []
    last_sample = select(func.max(samples.c.wall_time)).where(samples.c.participant_id == participants.c.id).scalar_subquery()
    rows = conn.execute(
        select(participants.c.id, participants.c.created_at, participants.c.lifecycle_at, progress.c.updated_at, last_sample)
        .join(progress, progress.c.participant_id == participants.c.id)
        .where(participants.c.study_id == study.id, participants.c.lifecycle.in_(_ACTIVE))
    ).all()
    out = []
    for pid, created, life_at, updated, sampled in rows:
        last = max(x for x in (created, life_at, updated, sampled) if x is not None)
        if now - last > limit * 60 and set_lifecycle(conn, pid, Lifecycle.TIMED_OUT, now):
            out.append(pid)
    return out


def _row_counts(conn: Connection, study: StudyRecord, pilot: bool, *, claimed_only: bool) -> dict[int, int]:
    q = (
        select(participants.c.rotation_index, func.count())
        .where(
            participants.c.study_id == study.id,
            participants.c.lifecycle.in_(_HOLDING),
            participants.c.pilot == pilot,
            participants.c.rotation_index.is_not(None),
        )
        .group_by(participants.c.rotation_index)
    )
    if claimed_only:
        q = q.where(participants.c.row_claimed_at.is_not(None))
    return {int(r): int(n) for r, n in conn.execute(q).all()}


def open_rows(conn: Connection, study: StudyRecord, pilot: bool) -> list[int]:
    """Rows under their quota, counting only participants who claimed theirs (passed consent)."""
    claimed = _row_counts(conn, study, pilot, claimed_only=True)
    quota = study.config.quota_per_row
    return [r for r in range(len(study.config.rotation)) if quota is None or pilot or claimed.get(r, 0) < quota]


def choose_row(conn: Connection, study: StudyRecord, pilot: bool) -> int:
    """The open rotation row with the fewest participants on it (claimed, or invited and not
    yet past consent), the lowest such row on a tie. Only claimed rows fill a quota, so a
    visit that never consents holds nothing. Pilot participants are balanced among
    themselves and never count for the others."""
    rows = open_rows(conn, study, pilot)
    if not rows:
        raise StudyFull(study.id)
    counts = _row_counts(conn, study, pilot, claimed_only=False)
    return min(rows, key=lambda r: (counts.get(r, 0), r))


def next_counter_row(conn: Connection, pilot: bool) -> int:
    """The lab's rotation counter (the default study): taken, or only read for a pilot."""
    if pilot:
        return int(conn.execute(select(counters.c.value).where(counters.c.name == "rotation")).scalar_one())
    return int(conn.execute(text("UPDATE counters SET value = value + 1 WHERE name = 'rotation' RETURNING value - 1")).scalar_one())


def claim_row(conn: Connection, pid: str, now: float) -> bool:
    r = conn.execute(
        select(participants.c.study_id, participants.c.rotation_index, participants.c.pilot, participants.c.row_claimed_at).where(
            participants.c.id == pid
        )
    ).first()
    if r is None:
        return False
    if r.row_claimed_at is not None or r.rotation_index is None or r.study_id == DEFAULT_STUDY:
        return True
    lock_study(conn, r.study_id)
    study = study_records(conn, studies.c.id == r.study_id)[0]
    rows = open_rows(conn, study, bool(r.pilot))
    if not rows:
        return False
    row = r.rotation_index
    if row not in rows:  # theirs filled while they read the consent: the least-filled open one
        claimed = _row_counts(conn, study, bool(r.pilot), claimed_only=True)
        row = min(rows, key=lambda x: (claimed.get(x, 0), x))
        conds = study.config.rotation[row]
        conn.execute(
            participants.update()
            .where(participants.c.id == pid)
            .values(rotation_index=row, conditions=json.dumps([c.model_dump() for c in conds]))
        )
        for i, c in enumerate(conds, 1):
            conn.execute(
                phases.update()
                .where(phases.c.participant_id == pid, phases.c.phase == "trial", phases.c.trial == i)
                .values(condition=c.model_dump_json())
            )
    conn.execute(participants.update().where(participants.c.id == pid).values(row_claimed_at=now))
    return True


def _names_a_person() -> Any:
    """EXISTS: the participant came with a PROLIFIC_PID or an external_id (a STUDY_ID alone names nobody)."""
    return (
        select(platform_ids.c.participant_id)
        .where(platform_ids.c.participant_id == participants.c.id, platform_ids.c.key.in_(IDENTIFYING_KEYS))
        .exists()
    )


def active_previews(conn: Connection, study_id: str) -> int:
    """Participants of the study without a platform ID still under way (previews)."""
    has_id = _names_a_person()
    return int(
        conn.execute(
            select(func.count())
            .select_from(participants)
            .where(participants.c.study_id == study_id, participants.c.lifecycle.in_(_ACTIVE), ~has_id)
        ).scalar_one()
    )


def save_study(conn: Connection, study_id: str, cfg: StudyConfig, diff: Mapping[str, tuple[object, object]], now: float, by: str) -> None:
    conn.execute(studies.update().where(studies.c.id == study_id).values(config=cfg.model_dump_json()))
    for field, (old, new) in diff.items():
        conn.execute(study_changes.insert().values(study_id=study_id, at=now, field=field, old=json.dumps(old), new=json.dumps(new), by=by))


def changes_of(conn: Connection, study_id: str | None) -> list[dict[str, Any]]:
    q = select(study_changes).order_by(study_changes.c.at, study_changes.c.field)
    if study_id is not None:
        q = q.where(study_changes.c.study_id == study_id)
    return [{**dict(r), "old": json.loads(r["old"]), "new": json.loads(r["new"])} for r in conn.execute(q).mappings()]


def new_participant_id(conn: Connection) -> str:
    while True:
        pid = "p" + secrets.token_hex(5)
        if conn.execute(select(participants.c.id).where(participants.c.id == pid)).first() is None:
            return pid


def insert_platform_ids(conn: Connection, study_id: str, pid: str, ids: Mapping[str, str], now: float) -> None:
    """Every platform ID of the arrival, kept with this participant (a STUDY_ID shared by the
    whole study is stored for each); one already kept with them is not stored twice."""
    for key, value in ids.items():
        if not value:
            continue
        have = conn.execute(
            select(platform_ids.c.value).where(
                platform_ids.c.participant_id == pid, platform_ids.c.key == key, platform_ids.c.value == value
            )
        ).first()
        if have is None:
            conn.execute(platform_ids.insert().values(participant_id=pid, key=key, value=value, study_id=study_id, seen_at=now))


def external_ids_of(conn: Connection, pids: list[str] | None) -> dict[str, dict[str, list[str]]]:
    """participant -> key -> every value, in the order they came."""
    q = select(platform_ids.c.participant_id, platform_ids.c.key, platform_ids.c.value).order_by(
        platform_ids.c.participant_id, platform_ids.c.seen_at, platform_ids.c.value
    )
    if pids is not None:
        q = q.where(platform_ids.c.participant_id.in_(pids))
    out: dict[str, dict[str, list[str]]] = {}
    for pid, k, v in conn.execute(q):
        out.setdefault(pid, {}).setdefault(k, []).append(v)
    return out


# --- an older database file ---------------------------------------------------------------

_ADDED_COLUMNS = {
    "study_id": "VARCHAR(40) NOT NULL DEFAULT 'default'",
    "lifecycle": "VARCHAR(16) NOT NULL DEFAULT 'invited'",
    "lifecycle_at": "FLOAT",
    "pilot": "BOOLEAN NOT NULL DEFAULT FALSE",
    "lang": "VARCHAR(8) NOT NULL DEFAULT 'en'",
    "consent": "BOOLEAN NOT NULL DEFAULT FALSE",
    "preflight": "BOOLEAN NOT NULL DEFAULT FALSE",
    "preflight_result": "TEXT",
    "browser_hash": "VARCHAR(64)",
    "row_claimed_at": "FLOAT",
}


def upgrade(conn: Connection) -> list[str]:
    """Add the columns of later schemas to tables made before them (standard SQL): schema 2's
    participants columns, and the samples columns of what the page drew."""
    added = []
    have_samples = {c["name"] for c in inspect(conn).get_columns("samples")}
    for name in STORED_SAMPLE_COLUMNS:
        if name not in have_samples:
            kind = "VARCHAR(16)" if samples.c[name].type.python_type is str else "DOUBLE PRECISION"
            conn.execute(text(f"ALTER TABLE samples ADD COLUMN {name} {kind}"))
            added.append(name)
    have = {c["name"] for c in inspect(conn).get_columns("participants")}
    participants_added = []
    for name, ddl in _ADDED_COLUMNS.items():
        if name not in have:
            conn.execute(text(f"ALTER TABLE participants ADD COLUMN {name} {ddl}"))
            participants_added.append(name)
    added += participants_added
    if "lifecycle" in participants_added:  # participants that were already there did go through the protocol as begun
        conn.execute(
            text("UPDATE participants SET lifecycle = 'started' WHERE id IN (SELECT participant_id FROM phases WHERE status <> 'pending')")
        )
        conn.execute(
            text("UPDATE participants SET lifecycle = 'completed' WHERE id IN (SELECT participant_id FROM progress WHERE step = 'end')")
        )
    if "row_claimed_at" in added:  # their rows counted from arrival: they keep them
        conn.execute(text("UPDATE participants SET row_claimed_at = created_at"))
    if "platform_ids" in inspect(conn).get_table_names():  # one row per (study, key, value): now one per participant
        conn.execute(
            text(
                "INSERT INTO participant_platform_ids (participant_id, key, value, study_id, seen_at) "
                "SELECT i.participant_id, i.key, i.value, i.study_id, p.created_at FROM platform_ids i "
                "JOIN participants p ON p.id = i.participant_id"
            )
        )
        conn.execute(text("DROP TABLE platform_ids"))
        added.append("participant_platform_ids")
    return added
