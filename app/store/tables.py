"""The database's tables (SQLAlchemy Core): what is stored, not what it means.

Samples are stored with exactly the the core columns (docs/DATA.md), so an export is a query plus
``experiments.data.export.write_export``.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import BigInteger, Boolean, Column, Float, Index, Integer, MetaData, String, Table, Text

from experiments.data.schema import SERVER_SAMPLE_COLUMNS

#: The samples table's columns, from the one home of the samples row (experiments/data/schema.py).
STORED_SAMPLE_COLUMNS = SERVER_SAMPLE_COLUMNS
SCHEMA_VERSION = 2

metadata = MetaData()

participants = Table(
    "participants",
    metadata,
    Column("id", String(64), primary_key=True),
    Column("token", String(64), nullable=False, unique=True),
    Column("external_id", String(128)),
    Column("age", Integer),
    Column("gender", String(64)),
    Column("note", Text, nullable=False, default=""),
    Column("created_at", Float, nullable=False),
    Column("seed", BigInteger, nullable=False),  # 63-bit seeds
    Column("conditions", Text, nullable=False),  # JSON list of Condition
    Column("rotation_index", Integer),
    Column("skip_familiarization", Boolean, nullable=False),
    Column("skip_practice", Boolean, nullable=False),
    # Added with online studies (schema 2); `store.migrate` adds them to an older file.
    Column("study_id", String(40), nullable=False, default="default", server_default="default"),
    Column("lifecycle", String(16), nullable=False, default="invited", server_default="invited"),
    Column("lifecycle_at", Float),
    Column("pilot", Boolean, nullable=False, default=False, server_default="0"),
    Column("lang", String(8), nullable=False, default="en", server_default="en"),
    Column("consent", Boolean, nullable=False, default=False, server_default="0"),
    Column("preflight", Boolean, nullable=False, default=False, server_default="0"),
    Column("preflight_result", Text),  # JSON PreflightResult: the last attempt's
    # A study link's participant: the hash of the secret in their browser's cookie (docs/PROTOCOL.md).
    Column("browser_hash", String(64)),
    # When they took their rotation row for good (passed consent, or arrived in a study
    # without one); NULL: they hold none yet, and do not count against the quota.
    Column("row_claimed_at", Float),
)

# A study: its link token and its configuration (JSON StudyConfig). "default" holds the
# participants made one by one.
studies = Table(
    "studies",
    metadata,
    Column("id", String(40), primary_key=True),
    Column("token", String(64), nullable=False, unique=True),
    Column("created_at", Float, nullable=False),
    Column("config", Text, nullable=False),
)

# Recruitment platforms' IDs (PROLIFIC_PID, STUDY_ID, SESSION_ID, external_id), apart from
# the pseudonymous participant ID: every one of each participant, with when it came (a
# returning participant's new SESSION_ID is a second row). An identifying key's value
# (PROLIFIC_PID, external_id) names one participant per study: the arrival's locked
# transaction looks it up before inserting (app/store/studies.py).
platform_ids = Table(
    "participant_platform_ids",
    metadata,
    Column("participant_id", String(64), primary_key=True),
    Column("key", String(32), primary_key=True),
    Column("value", String(128), primary_key=True),
    Column("study_id", String(40), nullable=False),
    Column("seen_at", Float, nullable=False),
    Index("ix_platform_ids_lookup", "study_id", "key", "value"),
)

# Every preflight check a participant's page reported, passed or not.
preflight_attempts = Table(
    "preflight_attempts",
    metadata,
    Column("participant_id", String(64), primary_key=True),
    Column("attempt", Integer, primary_key=True),
    Column("at", Float, nullable=False),
    Column("passed", Boolean, nullable=False),
    Column("result", Text, nullable=False),  # JSON PreflightResult
)

# Every change to a study after its creation: which field, from what to what, when, by whom.
study_changes = Table(
    "study_changes",
    metadata,
    Column("study_id", String(40), primary_key=True),
    Column("at", Float, primary_key=True),
    Column("field", String(40), primary_key=True),
    Column("old", Text),  # JSON
    Column("new", Text),  # JSON
    Column("by", String(16), nullable=False),  # cli | web | api
)

# A withdrawal is recorded without any of the participant's data.
withdrawals = Table(
    "withdrawals",
    metadata,
    Column("participant_id", String(64), primary_key=True),
    Column("study_id", String(40), nullable=False),
    Column("withdrawn_at", Float, nullable=False),
    Column("withdrawn_by", String(16), nullable=False),  # participant | experimenter
)

# What the participant's page measured during each phase (trials.csv's telemetry columns).
telemetry = Table(
    "telemetry",
    metadata,
    Column("participant_id", String(64), primary_key=True),
    Column("phase", String(16), primary_key=True),
    Column("trial", Integer, primary_key=True),
    Column("measures", Text, nullable=False),  # JSON object: the page's report, its trials.csv columns in export._telemetry
)

# Where each participant is in the protocol: the key of the current step.
progress = Table(
    "progress",
    metadata,
    Column("participant_id", String(64), primary_key=True),
    Column("step", String(32), nullable=False),
    Column("updated_at", Float, nullable=False),
)

# Familiarization, practice (trial 0) and trials 1..3; trials.csv is the trial rows.
phases = Table(
    "phases",
    metadata,
    Column("participant_id", String(64), primary_key=True),
    Column("phase", String(16), primary_key=True),
    Column("trial", Integer, primary_key=True),
    Column("condition", Text),  # JSON Condition, NULL outside trials
    Column("seed", BigInteger, nullable=False),  # 63-bit seeds
    Column("targets", Text, nullable=False),  # JSON list of labels
    Column("status", String(16), nullable=False),  # pending, running, done, aborted
    Column("started_at", Float),
    Column("ended_at", Float),
    Column("resumes", Integer, nullable=False, default=0),
)

_SAMPLE_TYPES: dict[str, Any] = {
    "participant_id": String(64),
    "trial": Integer,
    "condition": String(32),
    "phase": String(16),
    "task": Integer,
    "target": String(16),
    "tick": Integer,
    "keys": String(4),
    "event": String(128),
}
samples = Table(
    "samples",
    metadata,
    *[
        Column(
            c,
            _SAMPLE_TYPES.get(c, Float),
            primary_key=c in ("participant_id", "phase", "trial", "tick"),
            nullable=c not in _SAMPLE_TYPES or c in ("condition",),
        )
        for c in STORED_SAMPLE_COLUMNS
    ],
)

questionnaire_submissions = Table(
    "questionnaire_submissions",
    metadata,
    Column("participant_id", String(64), primary_key=True),
    Column("trial", Integer, primary_key=True),
    Column("submitted_at", Float, nullable=False),
)

questionnaire_answers = Table(
    "questionnaire_answers",
    metadata,
    Column("participant_id", String(64), primary_key=True),
    Column("trial", Integer, primary_key=True),
    Column("item", String(40), primary_key=True),
    Column("condition", String(32), nullable=False),
    Column("answer", Text, nullable=False),
)

counters = Table(
    "counters",
    metadata,
    Column("name", String(32), primary_key=True),
    Column("value", Integer, nullable=False),
)

schema_info = Table(
    "schema_info",
    metadata,
    Column("key", String(32), primary_key=True),
    Column("value", String(64), nullable=False),
)

#: Every table that holds rows of one participant (withdrawal deletes them all).
PARTICIPANT_TABLES = (
    participants,
    progress,
    phases,
    samples,
    questionnaire_submissions,
    questionnaire_answers,
    platform_ids,
    telemetry,
    preflight_attempts,
)

# Which server process serves a participant (one at a time). The holder renews
# `expires_at` (the database's clock); another process may take an expired lease, or
# ask the holder to hand it over (`wanted_by`, `want_mode`; the holder answers by
# deleting the row or, refusing a second tab, with `answer`). See docs/DEPLOYMENT.md.
leases = Table(
    "leases",
    metadata,
    Column("participant_id", String(64), primary_key=True),
    Column("owner", String(128), nullable=False),
    Column("expires_at", Float, nullable=False),
    Column("wanted_by", String(128)),
    Column("want_mode", String(16)),
    Column("answer", String(16)),
)
