"""The store's part for online studies: studies, arrivals on a study link, withdrawals.

A part `Store` composes (app/store/store.py): a study link's participants are created and
read through its `ParticipantStore`; the SQL itself is in `app/store/studies.py`.
"""

from __future__ import annotations

import time
from typing import Any

from sqlalchemy import Connection, select

from app.flow import rotation_conditions
from app.schemas import DEFAULT_STUDY, ParticipantCreate, StudyConfig, StudyRecord
from app.settings import Settings
from app.store import studies as st
from app.store.database import Database
from app.store.engine import db_now
from app.store.errors import StoreError
from app.store.participant_store import ParticipantStore
from app.store.studies import Arrival
from app.store.tables import participants, studies, withdrawals


class StudyStore:
    def __init__(self, db: Database, settings: Settings, participants: ParticipantStore) -> None:
        self.db = db
        self.settings = settings
        self.participants = participants

    def create(self, cfg: StudyConfig) -> StudyRecord:
        with self.db.write("create_study") as conn:
            try:
                return st.insert_study(conn, cfg, time.time())
            except ValueError as e:
                raise StoreError(str(e)) from None

    def all(self) -> list[StudyRecord]:
        with self.db.read("list_studies") as conn:
            return st.study_records(conn)

    def get(self, study_id: str) -> StudyRecord | None:
        with self.db.read("study") as conn:
            found = st.study_records(conn, studies.c.id == study_id)
        return found[0] if found else None

    def by_token(self, token: str) -> StudyRecord | None:
        if not token or len(token) > 64 or not all(c.isalnum() or c in "-_" for c in token):
            return None
        with self.db.read("study_by_token") as conn:
            found = st.study_records(conn, studies.c.token == token)
        return found[0] if found else None

    def arrive(
        self,
        study: StudyRecord,
        ids: dict[str, str],
        lang: str | None = None,
        *,
        browser_hash: str | None = None,
        preview: bool = False,
    ) -> Arrival:
        """An arrival on the study link: the participant a platform ID already names (with any
        new ID they bring, e.g. a new SESSION_ID, kept), or a new one with the next row of the
        rotation (`studies.StudyFull` when every row has its quota, `studies.StudyNotOpen` when
        the study is paused or closed). `preview`: a pilot participant outside the quota
        without a platform ID (the experimenter trying the link), at most
        ``settings.preview_cap`` at once per study."""
        now = time.time()
        with self.db.write("arrive") as conn:
            st.lock_study(conn, study.id)
            study = st.study_records(conn, studies.c.id == study.id)[0]  # as it is now (an edit, a pause)
            back = self._returning(conn, study, ids, browser_hash, now)
            if back is not None:  # (arrived meanwhile, from another request)
                return back
            cfg = study.config
            if cfg.status != "open":
                raise st.StudyNotOpen(cfg.status)
            timed_out = st.time_out_inactive(conn, study, db_now(conn))  # the database's clock, not a skewed peer's
            pilot = cfg.pilot or preview
            if preview and st.active_previews(conn, study.id) >= self.settings.preview_cap:
                raise st.TooManyPreviews(study.id)
            pid = st.new_participant_id(conn)
            data = ParticipantCreate(
                id=pid,
                skip_familiarization=cfg.skip_familiarization,
                skip_practice=cfg.skip_practice,
                external_id=ids.get("PROLIFIC_PID") or ids.get("external_id"),
                note="preview of the study link" if preview else "",
            )
            if study.id == DEFAULT_STUDY:  # the lab's participants: the same rotation counter as `hai participant add`
                row = st.next_counter_row(conn, pilot)
                conditions = rotation_conditions(row)
            else:
                row = st.choose_row(conn, study, pilot)
                conditions = list(cfg.rotation[row])
            self.participants.insert(
                conn, data, conditions, row, cfg, pilot=pilot, lang=lang or cfg.lang, external_ids=ids, browser_hash=browser_hash
            )
            return Arrival(self.participants.records(conn, participants.c.id == pid)[0], True, timed_out)

    def arrive_known(self, study: StudyRecord, ids: dict[str, str], browser_hash: str | None) -> Arrival | None:
        """The participant a platform ID of this arrival already names, or None."""
        if not any(ids.get(k) for k in st.IDENTIFYING_KEYS):
            return None
        with self.db.write("arrive_known") as conn:
            return self._returning(conn, study, ids, browser_hash, time.time())

    def _returning(self, conn: Connection, study: StudyRecord, ids: dict[str, str], browser_hash: str | None, now: float) -> Arrival | None:
        known = st.find_returning(conn, study.id, ids)
        if known is None:
            return None
        held = conn.execute(select(participants.c.browser_hash).where(participants.c.id == known)).scalar()
        other = held is not None and held != browser_hash
        if not other:  # (what another browser brings is not theirs to add)
            st.insert_platform_ids(conn, study.id, known, ids, now)
            if held is None and browser_hash is not None:
                conn.execute(participants.update().where(participants.c.id == known).values(browser_hash=browser_hash))
        return Arrival(self.participants.records(conn, participants.c.id == known)[0], False, [], other_browser=other)

    def claim_row(self, participant_id: str) -> bool:
        """Consent given: the participant takes their rotation row for good, or another open
        one if theirs filled meanwhile (their trials, not yet begun, follow the new row).
        False: every row is full."""
        with self.db.write("claim_row") as conn:
            return st.claim_row(conn, participant_id, time.time())

    def edit(self, study_id: str, changes: dict[str, object], by: str) -> tuple[StudyRecord, dict[str, tuple[object, object]]]:
        """Change a study (`StudyConfig.edited`: the fields of `STUDY_EDITABLE`, validated as a
        whole); every changed field is logged in `study_changes` with the time. Raises
        StoreError for an unknown study, ValueError / ValidationError for a refused change."""
        with self.db.write("edit_study") as conn:
            st.lock_study(conn, study_id)
            found = st.study_records(conn, studies.c.id == study_id)
            if not found:
                raise StoreError(f"no study {study_id!r}")
            rec = found[0]
            new = rec.config.edited(changes)
            diff = rec.config.changes_to(new)
            if diff:
                st.save_study(conn, rec.id, new, diff, time.time(), by)
            return rec.model_copy(update={"config": new}), diff

    def changes(self, study_id: str | None = None) -> list[dict[str, Any]]:
        with self.db.read("study_changes") as conn:
            return st.changes_of(conn, study_id)

    def withdrawals(self) -> list[dict[str, Any]]:
        with self.db.read("withdrawals") as conn:
            return [dict(r) for r in conn.execute(withdrawals.select().order_by(withdrawals.c.withdrawn_at)).mappings()]
