"""The database of record, shared by the server and the CLI: it persists and decides nothing.

Sample rows and the flow's operations from the live side go through one writer thread
(`writer.SampleWriter`), committed every ``settings.commit_interval`` s (default 0.25 s),
so ``kill -9`` loses less than a second. Everything else here is a short transaction.
None of it may run on the server's event loop: the live side names its loop thread
(`guard_thread`) and a store call from it is counted and logged, or refused under
``strict_loop`` (docs/ARCHITECTURE.md).

`Store` composes its parts over one `Database` (the connections and that guard):
`ParticipantStore`, `StudyStore` and `LeaseStore`, each owning its tables' reads and
writes. The server and the CLI call `Store`'s methods; each hands over to the part that
owns the data, and what needs the writer (operations, withdrawals, exports) stays here.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import Future
from pathlib import Path
from typing import Any

from sqlalchemy import text
from sqlalchemy.exc import DBAPIError

from app.schemas import (
    DEFAULT_STUDY,
    ParticipantCreate,
    ParticipantRecord,
    ParticipantSnapshot,
    PhaseRecord,
    StudyConfig,
    StudyRecord,
)
from app.settings import Settings
from app.store import studies as st
from app.store.apply import SetExternalId, SetLang, StoreOp, apply as apply_op
from app.store.database import Database
from app.store.engine import insert_ignore, integrity_check, is_unique_violation, scrub_wal
from app.store.errors import StoreError, StoreOnLoopError
from app.store.lease_store import LeaseStore
from app.store.leases import LeaseState
from app.store.participant_store import ParticipantStore
from app.store.studies import Arrival
from app.store.study_store import StudyStore
from app.store.tables import SCHEMA_VERSION, metadata, studies
from app.store.writer import SampleWriter

__all__ = ["Store", "StoreError", "StoreOnLoopError"]

log = logging.getLogger(__name__)
_SECRET_STUDY_FIELDS = {"consent_text", "completion_code", "no_consent_code", "screened_out_code"}


class Store:
    """All reads and writes of the experiment's data."""

    def __init__(self, settings: Settings, *, writer: bool = False):
        self.settings = settings
        if settings.is_sqlite:
            settings.db_path.parent.mkdir(parents=True, exist_ok=True)
        self.db = Database(settings.db_url, busy_timeout_s=settings.sqlite_busy_timeout_s)
        self._create_schema()
        self.writer: SampleWriter | None = (
            SampleWriter(
                self.db.writes,
                settings.commit_interval,
                apply_op,
                max_rows=settings.storage_max_rows,
                pause_after=settings.storage_pause_after,
            )
            if writer
            else None
        )
        self.participants = ParticipantStore(self.db, settings)
        self.studies = StudyStore(self.db, settings, self.participants)
        self.leases = LeaseStore(self.db)

    def _create_schema(self) -> None:
        # Several servers may start at once on one PostgreSQL: CREATE TABLE races end in a
        # unique violation of the catalogue for the loser, whose retry then finds the tables.
        for attempt in range(3):
            try:
                with self.db.writes.begin() as conn:
                    metadata.create_all(conn)
                    if st.upgrade(conn):
                        log.warning("database %s: added the columns of schema %d (online studies)", self.settings.db_label, SCHEMA_VERSION)
                    insert_ignore(conn, "counters", {"name": "rotation", "value": 0})
                    insert_ignore(conn, "schema_info", {"key": "version", "value": str(SCHEMA_VERSION)})
                    conn.execute(text("UPDATE schema_info SET value = :v WHERE key = 'version'"), {"v": str(SCHEMA_VERSION)})
                    if not st.study_records(conn, studies.c.id == DEFAULT_STUDY):
                        st.insert_study(conn, StudyConfig.default_study(), time.time())
                return
            except DBAPIError as e:
                if attempt == 2 or not is_unique_violation(e):
                    raise StoreError(f"cannot open the database {self.settings.db_label}: {e.orig}") from e

    @property
    def dialect(self) -> str:
        return self.db.dialect

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        self.db.dispose()

    # --- the event-loop guard ---------------------------------------------------------------

    def guard_thread(self, ident: int | None, *, strict: bool = False) -> None:
        """Name the event loop's thread: a database call from it is a bug (counted, logged, or raised)."""
        self.db.guard_thread(ident, strict=strict)

    @property
    def calls_on_loop(self) -> int:
        return self.db.calls_on_loop

    # --- participants (`ParticipantStore`) -------------------------------------------------

    def create_participant(self, data: ParticipantCreate, *, pilot: bool = False) -> ParticipantRecord:
        """Insert a participant of the default study with a fresh link token and their plan;
        conditions from the rotation counter if none (a pilot takes the next row without using it up)."""
        return self.participants.create(data, pilot=pilot)

    def list_participants(self) -> list[ParticipantRecord]:
        return self.participants.all()

    def get_participant(self, participant_id: str) -> ParticipantRecord | None:
        return self.participants.get(participant_id)

    def participant_by_token(self, token: str) -> ParticipantRecord | None:
        return self.participants.by_token(token)

    def load_participant(self, participant_id: str) -> ParticipantSnapshot | None:
        """Everything the flow needs of one participant, in one read transaction."""
        return self.participants.load(participant_id)

    def phases(self, participant_id: str) -> list[PhaseRecord]:
        return self.participants.phases(participant_id)

    def sample_count(self, participant_id: str | None = None) -> int:
        return self.participants.sample_count(participant_id)

    def task_counts(self, participant_id: str) -> dict[tuple[str, int], dict[str, int]]:
        """Per (phase, trial): tasks reached, skipped and interrupted (paused and resumed), from the log."""
        return self.participants.task_counts(participant_id)

    def questionnaire_answers(self, participant_id: str | None = None) -> list[dict[str, Any]]:
        """Long format: participant_id, trial, condition, item, answer (+ submitted_at)."""
        return self.participants.questionnaire_answers(participant_id)

    def preflight_result(self, participant_id: str) -> str | None:
        return self.participants.preflight_result(participant_id)

    def rotation_counter(self) -> int:
        return self.participants.rotation_counter()

    def withdraw(self, participant_id: str, by: str = "experimenter") -> bool:
        """Delete every row of a participant (ethics: withdrawal) and record the withdrawal
        itself, without data: the pseudonymous ID, the study, when and by whom. True if they existed."""
        if self.writer is not None:
            self.writer.drop_participant(participant_id)
            self.writer.flush()
        gone = self.participants.delete(participant_id, by)
        if gone and not scrub_wal(self.db.writes):
            log.warning("withdrawal of %s: a reader holds the WAL; its old pages go at the next checkpoint", participant_id)
        return gone

    def set_lang(self, participant_id: str, lang: str) -> Future[bool]:
        """The participant's language, through the writer (`apply.SetLang`): a page load never waits for a lock."""
        return self.submit(SetLang(participant_id, lang))

    # --- studies (`StudyStore`) -----------------------------------------------------------

    def create_study(self, cfg: StudyConfig) -> StudyRecord:
        return self.studies.create(cfg)

    def list_studies(self) -> list[StudyRecord]:
        return self.studies.all()

    def study(self, study_id: str) -> StudyRecord | None:
        return self.studies.get(study_id)

    def study_by_token(self, token: str) -> StudyRecord | None:
        return self.studies.by_token(token)

    def arrive(
        self,
        study: StudyRecord,
        ids: dict[str, str],
        lang: str | None = None,
        *,
        browser_hash: str | None = None,
        preview: bool = False,
    ) -> Arrival:
        """An arrival on the study link (`StudyStore.arrive`)."""
        return self.studies.arrive(study, ids, lang, browser_hash=browser_hash, preview=preview)

    def arrive_known(self, study: StudyRecord, ids: dict[str, str], browser_hash: str | None) -> Arrival | None:
        """The participant a platform ID of this arrival already names, or None."""
        return self.studies.arrive_known(study, ids, browser_hash)

    def claim_row(self, participant_id: str) -> bool:
        """Consent given: the participant takes their rotation row for good (`StudyStore.claim_row`)."""
        return self.studies.claim_row(participant_id)

    def edit_study(self, study_id: str, changes: dict[str, object], by: str) -> tuple[StudyRecord, dict[str, tuple[object, object]]]:
        """Change a study, every changed field logged (`StudyStore.edit`)."""
        return self.studies.edit(study_id, changes, by)

    def study_changes(self, study_id: str | None = None) -> list[dict[str, Any]]:
        return self.studies.changes(study_id)

    def withdrawals(self) -> list[dict[str, Any]]:
        return self.studies.withdrawals()

    # --- leases (`LeaseStore`) --------------------------------------------------------------

    def clock_skew(self) -> float:
        """This process's clock minus the database's, seconds (`LeaseStore.clock_skew`)."""
        return self.leases.clock_skew()

    def lease_take(self, pid: str, owner: str, ttl: float, mode: str) -> LeaseState:
        return self.leases.take(pid, owner, ttl, mode)

    def lease_poll(self, owner: str, ttl: float | None) -> dict[str, str | None]:
        """Renew this process's leases (when `ttl`) and list them with any hand-over requests."""
        return self.leases.poll(owner, ttl)

    def lease_release(self, owner: str, pid: str | None = None) -> int:
        return self.leases.release(owner, pid)

    def lease_refuse(self, owner: str, pid: str) -> None:
        self.leases.refuse(owner, pid)

    def set_external_id(self, participant_id: str, external_id: str) -> Future[bool]:
        """Record the recruitment platform's ID from the link, once (never overwritten).

        Through the writer when there is one: queued at once, committed with the next batch
        (and retried like the rows while the storage is unavailable)."""
        return self.submit(SetExternalId(participant_id, external_id))

    def storage_state(self) -> str:
        """ "ok", "degraded" (writes wait in memory) or "unavailable" (docs/RELIABILITY.md)."""
        return self.writer.state() if self.writer is not None else "ok"

    # --- the flow's operations and the log ------------------------------------------------

    def apply(self, op: StoreOp) -> bool:
        """Apply an operation now, in its own transaction (the CLI, tests); True if it changed the data."""
        with self.db.write("apply") as conn:
            return apply_op(conn, op)

    def submit(self, op: StoreOp, *, urgent: bool = False) -> Future[bool]:
        """Apply an operation through the writer, after the rows appended before it.

        Without a writer (the CLI, tests) it is applied at once and the future is done.
        """
        if self.writer is not None:
            return self.writer.submit(op, urgent=urgent)
        fut: Future[bool] = Future()
        fut.set_result(self.apply(op))
        return fut

    def integrity_check(self) -> str:
        with self.db.read("integrity_check") as conn:
            return integrity_check(conn)

    # --- export ----------------------------------------------------------------------------
    # app/store/export.py (and pandas with it) is imported by the methods that use it: a
    # server builds its exports and recordings in worker processes (app/web/heavy.py) and
    # reads frames itself only for a Replay page, in a thread; it starts sooner without.

    def frames(self, *, pseudonymise: bool = False) -> dict[str, Any]:
        """The export's tables as DataFrames with the core columns (docs/DATA.md), from one consistent snapshot."""
        from app.store import export

        if self.writer is not None:
            self.writer.flush()
        text_items = export.free_text_items(self.settings.questionnaire()) if pseudonymise else frozenset()
        with self.db.read("frames") as conn:
            return export.frames(conn, pseudonymise=pseudonymise, text_items=text_items)

    def trial_frames(self, participant_id: str, trial: int) -> dict[str, Any]:
        """One trial's samples and trials.csv row, as the export would write them (replay)."""
        from app.store import export

        if self.writer is not None:
            self.writer.flush()
        with self.db.read("trial_frames") as conn:
            return export.trial_frames(conn, participant_id, trial)

    def meta(self) -> dict[str, Any]:
        return {
            "config": self.settings.experiment_config(),
            "source": f"hai serve ({'SQLite' if self.dialect == 'sqlite' else 'PostgreSQL'} database of record)",
            "rotation_counter": self.rotation_counter(),
            # (not the codes: a completion code is what a recruitment platform pays for)
            "studies": {
                s.id: s.config.model_dump(mode="json", exclude=_SECRET_STUDY_FIELDS) | {"consent_text_chars": len(s.config.consent_text)}
                for s in self.list_studies()
            },
        }

    def export(
        self,
        out_dir: str | Path,
        *,
        overwrite: bool = False,
        format: str = "csv",
        spreadsheet_safe: bool = False,
        pseudonymise: bool = False,
    ) -> Path:
        from app.store import export

        meta = {**self.meta(), "pseudonymised": pseudonymise}
        return export.write(
            self.frames(pseudonymise=pseudonymise), meta, out_dir, overwrite=overwrite, format=format, spreadsheet_safe=spreadsheet_safe
        )

    def export_zip_bytes(self, *, spreadsheet_safe: bool = False, pseudonymise: bool = False) -> bytes:
        """The export folder as a zip (for the experimenter page's download)."""
        from app.store import export

        meta = {**self.meta(), "pseudonymised": pseudonymise}
        return export.zip_bytes(self.frames(pseudonymise=pseudonymise), meta, spreadsheet_safe=spreadsheet_safe)
