"""The export format of docs/DATA.md, defined once for the server, the simulation and the analysis.

Column lists are in the core column order; files may carry more columns after them. Column types
are declared here too so that the reader and the writer agree on them:

* string columns are read as strings, an empty cell being ``""``;
* float columns are read as ``float64``, an empty cell being ``NaN``;
* integer columns are read as ``int64`` and must not be empty.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from model.condition import Condition
from model.params import DT, FieldConfig
from model.tasks import POLE, TASK_KINDS, kind_of

#: Seconds per logging tick: the model's tick (model/params.py), one row per tick.
TICK_SECONDS = DT

#: Frames in which the participant moves less than this (metres) are skipped by a_void.
MIN_FRAME_MOVE = 1e-3

#: The server stops a participant this close to the robot (centre to centre, the default
#: FieldConfig.stop_robot); the navigation metrics call reaching it a collision.
COLLISION_DISTANCE: float = FieldConfig.model_fields["stop_robot"].default

#: The events a row's `event` cell may hold (`;`-joined; docs/DATA.md says what each means),
#: in the order a cell lists them: the order they happen within a tick.
EVENTS: tuple[str, ...] = ("task_start", "resumed", "focus_lost", "focus_gained", "late_input", "bumped", "reached", "skipped", "paused")

#: Hall (1966) proxemic zones, upper bounds in metres (as in HuNavSim's evaluator).
ZONES: dict[str, float] = {"intimate": 0.45, "personal": 1.2, "social": 3.6}


# --- the columns of every exported file ------------------------------------------------


@dataclass(frozen=True)
class Column:
    """One column of one exported file: the codebook's row and the reader's type.

    ``type`` is ``string`` (read as str, empty = ""), ``integer`` (int64, never empty) or
    ``number`` (float64, empty = NaN). ``spec`` marks the core columns of docs/DATA.md, which every file
    has in this order; the others follow them. ``required`` cells must not be empty.
    """

    name: str
    type: Literal["string", "integer", "number"]
    description: str
    unit: str = ""
    allowed: str = ""
    minimum: float | None = None
    maximum: float | None = None
    required: bool = False
    spec: bool = True
    #: The only values a non-empty cell may hold (``allowed`` lists them), and a regular
    #: expression every non-empty cell matches: constraints of datapackage.json.
    enum: tuple[str, ...] = ()
    pattern: str = ""


def _c(name: str, type_: str, description: str, unit: str = "", allowed: str = "", *, lo: float | None = None,
       hi: float | None = None, req: bool = False, spec: bool = True, enum: tuple[str, ...] = (), pattern: str = "") -> Column:  # fmt: skip
    allowed = allowed or ", ".join(enum)
    return Column(name, type_, description, unit, allowed, lo, hi, req, spec, enum, pattern)  # type: ignore[arg-type]


PHASES: tuple[str, ...] = ("familiarization", "practice", "trial")
TRIAL_STATUSES: tuple[str, ...] = ("done", "aborted", "running")

_ID = _c("participant_id", "string", "Pseudonymous participant ID", allowed="letters, digits, _ and -", req=True, pattern="[A-Za-z0-9_-]+")
_TRIAL = _c("trial", "integer", "Trial number within the participant; 0 on familiarization and practice rows", lo=0)
_COND = _c("condition", "string", "Robot condition of the trial; empty outside phase trial", allowed="RW or psi=<number>")
_PSI = _c("psi", "number", "Consideration psi of the model robot; empty for RW and outside phase trial")
_PHASE = _c("phase", "string", "Protocol phase", req=True, enum=PHASES)
_TASK = _c("task", "integer", "Task number within its trial (1..10) or phase (1..N)", lo=1)
_TARGET = _c(
    "target",
    "string",
    "The task's target",
    allowed="pole:K (K a pole index) or object",
    req=True,
    pattern="|".join(k.pattern for k in TASK_KINDS.values()),
)
_UNIT = (0.0, 1.0)


def _nav(prefix: str, who: str) -> tuple[Column, ...]:
    """The per-agent navigation metrics of tasks.csv (experiments/data/navigation.py)."""
    return (
        _c(f"{prefix}path_efficiency", "number", f"{who}: straight-line distance / path length over the task's pause-free stretches; empty without a path", lo=0, hi=1, spec=False),
        _c(f"{prefix}speed_mean", "number", f"{who}: mean speed over the task's one-tick frames", "m/s", lo=0, spec=False),
        _c(f"{prefix}speed_max", "number", f"{who}: largest speed over one-tick frames", "m/s", lo=0, spec=False),
        _c(f"{prefix}accel_max", "number", f"{who}: largest magnitude of the acceleration vector (second difference of position over three consecutive ticks)", "m/s^2", lo=0, spec=False),
        _c(f"{prefix}jerk_mean", "number", f"{who}: mean magnitude of the jerk vector (third difference over four consecutive ticks)", "m/s^3", lo=0, spec=False),
        _c(f"{prefix}stalled_s", "number", f"{who}: time in one-tick frames slower than {MIN_FRAME_MOVE / TICK_SECONDS:g} m/s (1 mm per tick)", "s", lo=0, spec=False),
        _c(f"{prefix}heading_change", "number", f"{who}: summed absolute change of body yaw between consecutive rows, not across a pause", "rad", lo=0, spec=False),
    )  # fmt: skip


# A table: one column a line reads as the codebook does.
# fmt: off
#: File name -> its columns in the order they are written.
FILES: dict[str, tuple[Column, ...]] = {
    "samples.csv": (
        _ID, _TRIAL, _COND, _PSI, _PHASE, _TASK, _TARGET,
        _c("target_x", "number", "Target position x at this tick (world frame)", "m", req=True),
        _c("target_y", "number", "Target position y at this tick (world frame)", "m", req=True),
        _c("tick", "integer", "50 ms periods of active time since the phase or trial started; a gap is a missed period", lo=0),
        _c("t", "number", "Active time, tick * 0.05", "s", lo=0, req=True),
        _c("wall_time", "number", "Unix time when the tick was logged (a pause shows as a jump)", "s"),
        _c("px", "number", "Participant position x (world frame)", "m", req=True),
        _c("py", "number", "Participant position y (world frame)", "m", req=True),
        _c("p_yaw", "number", "Participant body yaw, counter-clockwise from +x", "rad"),
        _c("p_face_yaw", "number", "Participant face (view) yaw, counter-clockwise from +x", "rad"),
        _c("rx", "number", "Robot position x; empty when there is no robot (familiarization)", "m"),
        _c("ry", "number", "Robot position y; empty when there is no robot", "m"),
        _c("r_yaw", "number", "Robot body yaw, counter-clockwise from +x; empty when there is no robot", "rad"),
        _c("r_c", "number", "Model robot's internal state c (control); empty for RW and outside trials", lo=-1, hi=1),
        _c("r_a", "number", "Model robot's internal state a (acceptance); empty for RW and outside trials", lo=-1, hi=1),
        _c("est_c", "number", "Model robot's estimate of the participant's c; empty for RW and outside trials"),
        _c("est_a", "number", "Model robot's estimate of the participant's a; empty for RW and outside trials"),
        _c("keys", "string", "Held movement keys (arrows count as their letters)", allowed="letters of WASD in that order, empty when none", pattern="W?A?S?D?"),
        _c("event", "string", "Events of this tick", allowed="empty or ;-separated from " + ", ".join(EVENTS)),
        # What the participant's page did and showed (the server's rows; empty in simulations).
        _c("stick_fwd", "number", "Analog stick (gamepad, treadmill, headset controller) forward at the tick's end, as a fraction of the walking speed (back: of the backward speed); 0 without a stick", lo=-1, hi=1, spec=False),
        _c("stick_turn", "number", "Analog stick turning at the tick's end, as a fraction of the turning speed, positive to the left", lo=-1, hi=1, spec=False),
        _c("drawn_x", "number", "Participant position x the page drew at this tick's time (its own prediction from local input); empty without a report", "m", spec=False),
        _c("drawn_y", "number", "Participant position y the page drew at this tick's time", "m", spec=False),
        _c("drawn_yaw", "number", "Participant body yaw the page drew at this tick's time", "rad", spec=False),
        _c("drawn_face_yaw", "number", "Face (view) yaw the page drew at this tick's time (world frame; in VR the head's yaw)", "rad", spec=False),
        _c("drawn_rx", "number", "Robot position x the page drew at this tick's time (interpolated from the server's stream); empty without a robot or a report", "m", spec=False),
        _c("drawn_ry", "number", "Robot position y the page drew at this tick's time", "m", spec=False),
        _c("drawn_r_yaw", "number", "Robot yaw the page drew at this tick's time", "rad", spec=False),
        _c("drawn_age", "number", "How long before this tick's time the frame on screen then was drawn: under 0.1 s the drawn_* values are interpolated between the frames around the tick, above it the page's frames stalled and they are the frozen frame's", "s", lo=0, spec=False),
        _c("head_x", "number", "Head (headset) position x in the field at this tick's time; empty outside VR", "m", spec=False),
        _c("head_y", "number", "Head position y in the field; empty outside VR", "m", spec=False),
        _c("head_z", "number", "Head height above the floor; empty outside VR", "m", spec=False),
        _c("head_qw", "number", "Head orientation quaternion w (field frame: x, y on the floor, z up; identity looks along +x); empty outside VR", lo=-1, hi=1, spec=False),
        _c("head_qx", "number", "Head orientation quaternion x; empty outside VR", lo=-1, hi=1, spec=False),
        _c("head_qy", "number", "Head orientation quaternion y; empty outside VR", lo=-1, hi=1, spec=False),
        _c("head_qz", "number", "Head orientation quaternion z; empty outside VR", lo=-1, hi=1, spec=False),
    ),
    "tasks.csv": (
        _ID, _TRIAL, _COND, _PSI, _PHASE, _TASK, _TARGET,
        _c("start_tick", "integer", "First tick of the task", lo=0),
        _c("end_tick", "integer", "Last tick of the task", lo=0),
        _c("duration", "number", "Active time the task spans, (end_tick - start_tick + 1) * 0.05", "s", lo=0, req=True),
        _c("path_length", "number", "Participant's summed step lengths, without the step across a pause", "m", lo=0, req=True),
        _c("a_void", "number", "Mean |sin| of the angle between movement and the direction to the pole; empty for the object", lo=0, hi=1),
        _c("interrupted", "integer", "1 if the task was paused and resumed", allowed="0, 1", lo=0, hi=1),
        _c("reached", "integer", "1 if the target was reached (not skipped or aborted)", allowed="0, 1", lo=0, hi=1, spec=False),
        _c("min_distance", "number", "Smallest participant-robot distance (centre to centre) over the task's rows; empty without a robot", "m", lo=0, spec=False),
        _c("share_intimate", "number", f"Fraction of the task's rows with the distance below {ZONES['intimate']} m (Hall's intimate zone); empty without a robot", lo=0, hi=1, spec=False),
        _c("share_personal", "number", f"Fraction of the task's rows with the distance below {ZONES['personal']} m (intimate and personal zones); empty without a robot", lo=0, hi=1, spec=False),
        _c("share_social", "number", f"Fraction of the task's rows with the distance below {ZONES['social']} m (intimate, personal and social zones); empty without a robot", lo=0, hi=1, spec=False),
        _c("min_ttc", "number", f"Smallest time until the distance would reach {COLLISION_DISTANCE} m at the agents' current velocities; empty when never on a collision course", "s", lo=0, spec=False),
        *_nav("p_", "Participant"),
        *_nav("r_", "Robot (empty without a robot)"),
    ),
    "trials.csv": (
        _ID, _c("trial", "integer", "Trial number within the participant", lo=1), _c("condition", "string", "Robot condition", allowed="RW or psi=<number>", req=True), _PSI,
        _c("robot_c0", "number", "Model robot's initial c; empty for RW", lo=-1, hi=1),
        _c("robot_a0", "number", "Model robot's initial a; empty for RW", lo=-1, hi=1),
        _c("seed", "integer", "Seed of the trial's target sequence"),
        _c("status", "string", "Trial status at export time", req=True, enum=TRIAL_STATUSES),
        _c("started_at", "string", "Start time, ISO 8601 UTC; empty if unknown"),
        _c("ended_at", "string", "End time, ISO 8601 UTC; empty while running"),
        _c("n_tasks_done", "integer", "Tasks that ended, reached or skipped (n_reached + n_skipped); not the tasks a participant completed", lo=0),
        _c("n_pauses", "integer", "Interruptions (rows with resumed; one less than 1 s of running after the previous joins it)", lo=0),
        _c("n_focus_lost", "integer", "Times the participant's page lost focus", lo=0),
        _c("missed_ticks", "integer", "50 ms periods the loop missed (gaps in tick)", lo=0),
        _c("n_reached", "integer", "Tasks whose target the participant reached (rows with reached)", lo=0, spec=False),
        _c("n_skipped", "integer", "Tasks the experimenter skipped (rows with skipped)", lo=0, spec=False),
        _c("n_interrupted", "integer", "Tasks that were paused and resumed (tasks.csv interrupted = 1)", lo=0, spec=False),
        # Telemetry of the participant's page during the trial (online studies; empty when not reported).
        _c("fps_p5", "number", "5th percentile of the page's frame rate during the trial (1 / animation-frame interval)", "1/s", lo=0, spec=False),
        _c("fps_p50", "number", "Median frame rate of the page during the trial", "1/s", lo=0, spec=False),
        _c("webgl_renderer", "string", "WebGL renderer the browser reported (WEBGL_debug_renderer_info)", spec=False),
        _c("user_agent", "string", "The browser's user agent string", spec=False),
        _c("device_pixel_ratio", "number", "Device pixels per CSS pixel", lo=0, spec=False),
        _c("window_width", "integer", "Window inner width at the last report; 0 when not reported", "CSS px", lo=0, spec=False),
        _c("window_height", "integer", "Window inner height at the last report; 0 when not reported", "CSS px", lo=0, spec=False),
        _c("pointer_lock_share", "number", "Share of the trial's running time with the mouse captured (pointer lock)", lo=0, hi=1, spec=False),
        _c("focus_share", "number", "Share of the trial's running time with the page focused", lo=0, hi=1, spec=False),
    ),
    "questionnaire.csv": (
        _ID, _c("trial", "integer", "Trial the questionnaire followed", lo=1), _COND,
        _c("item", "string", "Item id (row_type item) or subscale id (row_type subscale)", req=True),
        _c("answer", "string", "The answer as given (Likert point, slider value or text); empty on subscale rows"),
        _c("instrument", "string", "Instrument the item or subscale belongs to (experiments/data/instruments/*.json); empty for an item no instrument knows", spec=False),
        _c("row_type", "string", "What the row holds", spec=False, enum=("item", "subscale")),
        _c("score", "number", "Item: the scored value (reverse-keyed items reversed); subscale: its score (mean of its items, empty if one is missing)", spec=False),
    ),
    "participants.csv": (
        _ID,
        _c("external_id", "string", "Optional external ID (e.g. from a recruitment platform)"),
        _c("age", "number", "Age; empty if not given", "years", lo=0),
        _c("gender", "string", "Gender as entered; empty if not given"),
        _c("note", "string", "Experimenter's free-text note"),
        _c("created_at", "string", "When the participant was created, ISO 8601 UTC"),
        _c("study", "string", "Study the participant belongs to (default: made one by one by the experimenter)", spec=False),
        _c("lifecycle", "string", "Where the participant stands in the study at export time (docs/PROTOCOL.md)",
           spec=False, enum=("invited", "consented", "screened_out", "started", "completed", "withdrawn", "timed_out", "returned")),
        _c("pilot", "integer", "1 for a pilot participant (left out of hai analyze unless --include-pilot)", allowed="0, 1", lo=0, hi=1, spec=False),
        _c("language", "string", "Language of the participant's pages", spec=False, enum=("en", "ja")),
        _c("rotation_row", "number", "Row of the study's rotation (0-based), a whole number; empty when the conditions were set by hand", lo=0, spec=False),
        _c("external_ids", "string", "Recruitment platform IDs from the study link (JSON object: PROLIFIC_PID, STUDY_ID, SESSION_ID, external_id; a key that came with several values, e.g. a returning participant's new SESSION_ID, has the list of them in arrival order); empty in a pseudonymised export", spec=False),
        _c("preflight_fps", "number", "Frame rate the preflight check measured in the field scene; empty without a check", "1/s", lo=0, spec=False),
    ),
}
# fmt: on
CODEBOOK_FILE = "codebook.csv"
CODEBOOK_COLUMNS: tuple[Column, ...] = (
    _c("file", "string", "Exported file the variable is a column of", req=True),
    _c("variable", "string", "Column name", req=True),
    _c("description", "string", "What the column holds", req=True),
    _c("type", "string", "Cell type", req=True, enum=("string", "integer", "number")),
    _c("unit", "string", "Unit (SI); empty for dimensionless values and text"),
    _c("allowed", "string", "Allowed values or range; empty when unrestricted"),
    _c("required", "integer", "1 if the cell is never empty", allowed="0, 1", lo=0, hi=1),
)
DATASET_DESCRIPTION_FILE = "dataset_description.json"


def _names(name: str, *, spec: bool | None = None, type_: str | None = None, required: bool | None = None) -> tuple[str, ...]:
    return tuple(
        c.name
        for c in FILES[name]
        if (spec is None or c.spec == spec) and (type_ is None or c.type == type_) and (required is None or c.required == required)
    )


SAMPLE_COLUMNS = _names("samples.csv", spec=True)
#: Written after SAMPLE_COLUMNS by the server (what the page did and drew); optional when reading.
SAMPLE_LIVE_COLUMNS = _names("samples.csv", spec=False)
#: A samples row as the server stores it: the core columns, then what the page did and drew.
SERVER_SAMPLE_COLUMNS = SAMPLE_COLUMNS + SAMPLE_LIVE_COLUMNS
TASK_COLUMNS = _names("tasks.csv", spec=True)
#: Written after TASK_COLUMNS by build_tasks; optional when reading.
TASK_EXTRA_COLUMNS = _names("tasks.csv", spec=False)
TRIAL_COLUMNS = _names("trials.csv", spec=True)
#: Written after TRIAL_COLUMNS by the server's export; optional when reading.
TRIAL_EXTRA_COLUMNS = _names("trials.csv", spec=False)
QUESTIONNAIRE_COLUMNS = _names("questionnaire.csv", spec=True)
#: Written after QUESTIONNAIRE_COLUMNS by the writer (scores); optional when reading.
QUESTIONNAIRE_EXTRA_COLUMNS = _names("questionnaire.csv", spec=False)
PARTICIPANT_COLUMNS = _names("participants.csv", spec=True)

#: File name -> its core columns.
FILE_COLUMNS: dict[str, tuple[str, ...]] = {name: _names(name, spec=True) for name in FILES}
META_FILE = "meta.json"

#: Integer columns per file (never empty).
INT_COLUMNS: dict[str, tuple[str, ...]] = {name: _names(name, type_="integer") for name in FILES}
#: Float columns per file (empty cells allowed unless listed in REQUIRED_FLOAT_COLUMNS).
FLOAT_COLUMNS: dict[str, tuple[str, ...]] = {name: _names(name, type_="number") for name in FILES}
REQUIRED_FLOAT_COLUMNS: dict[str, tuple[str, ...]] = {name: _names(name, type_="number", required=True) for name in FILES}
#: String columns that must not be empty.
REQUIRED_STRING_COLUMNS: dict[str, tuple[str, ...]] = {name: _names(name, type_="string", required=True) for name in FILES}

EVENT_SEPARATOR = ";"
KEY_ORDER = "WASD"
#: The random walker's label: the control condition, the reference level of the statistics.
RW = Condition(kind="rw").label


class InputError(ValueError):
    """Bad input from a user (a file, an option): the CLI prints it and exits with code 2."""


class ExportError(InputError):
    """An export folder that cannot be read or analysed; the message says what and where."""


# --- times ------------------------------------------------------------------------------


def iso_time(unix: float, timespec: str = "milliseconds") -> str:
    """A Unix time as ISO 8601 in UTC (``2026-01-01T00:00:00.000+00:00``), as every file writes it."""
    return datetime.fromtimestamp(round(float(unix), 3), tz=UTC).isoformat(timespec=timespec)


# --- conditions and targets (their grammars are model/condition.py's and model/tasks/') -----


def condition_sort_key(s: str) -> tuple[int, float]:
    """The still robot, model robots by ascending psi, then the random walker (the paper's order)."""
    return Condition.parse(s, label=True).sort_key()


def sort_conditions(conditions: Iterable[str]) -> list[str]:
    return sorted(set(conditions), key=condition_sort_key)


def is_pole_target(s: str) -> bool:
    """The target is a pole (a task with a fixed target, whose approach a_void measures)."""
    return kind_of(s) is POLE


def split_events(s: str) -> tuple[str, ...]:
    return tuple(e for e in s.split(EVENT_SEPARATOR) if e) if s else ()


def event_pattern(*names: str) -> str:
    """A regex matching an ``event`` cell that contains any of ``names`` as a whole token."""
    alternatives = "|".join(re.escape(n) for n in names)
    return rf"(?:^|;)(?:{alternatives})(?:;|$)"


# --- meta.json ----------------------------------------------------------------------------


def _json_default(o: Any) -> Any:
    # numpy scalars/arrays and tuples appear in configs built from dataclasses.
    if hasattr(o, "tolist"):
        return o.tolist()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    raise TypeError(f"not JSON-serialisable in a config: {type(o).__name__}")


def canonical_json(obj: Any) -> str:
    """Sorted keys, no whitespace, no NaN: equal configs give equal strings."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False, default=_json_default)


def config_hash(config: Mapping[str, Any]) -> str:
    """sha256 hex digest of the canonical JSON of ``config``."""
    return hashlib.sha256(canonical_json(config).encode("utf-8")).hexdigest()


class Meta(BaseModel):
    """meta.json. Unknown keys are kept (``extra="allow"``)."""

    model_config = ConfigDict(extra="allow")

    software_version: str
    export_time: str = Field(description="ISO 8601, UTC")
    config: dict[str, Any]
    config_hash: str

    def hash_matches(self) -> bool:
        return self.config_hash == config_hash(self.config)
