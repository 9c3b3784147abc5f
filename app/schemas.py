"""Pydantic models of the server's records: conditions, participants, phases, questionnaires.

Nothing a user types reaches the database, a file path or the model without passing
one of these models first (the page's websocket messages are in `app.live.wire`).
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from app.questionnaire_schema import QuestionnaireConfig, QuestionnaireItem  # noqa: F401 (re-exported)
from app.text import refused_character  # the free-text rule; re-exported for the forms, the API and the CLI
from model import protocol
from model.condition import Condition
from model.robots import ROBOT_KINDS

PARTICIPANT_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"
STUDY_NAME_PATTERN = r"^[A-Za-z0-9_-]{1,40}$"
CODE_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"
DEFAULT_STUDY = "default"
LANGUAGES = ("en", "ja")
Language = Literal["en", "ja"]
StudyStatus = Literal["open", "paused", "closed"]

MAX_TRIALS = 3


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True)


#: The robot kinds a served trial may run (model/robots/: the model robot and the random walker).
SERVED_KINDS: tuple[str, ...] = tuple(k for k, kind in ROBOT_KINDS.items() if kind.served)


def _served(c: Condition) -> Condition:
    if not c.robot.served:
        served = ", ".join(repr(ROBOT_KINDS[k].form) for k in SERVED_KINDS)
        raise ValueError(f"{c.robot.name} does not run in a served trial (a trial's robot is one of {served})")
    return c


#: A condition a served trial runs: what the form, the API and the CLI accept.
TrialCondition = Annotated[Condition, AfterValidator(_served)]


def parse_condition(text: str) -> Condition:
    """A condition as typed (model/condition.py's grammar), of a kind a served trial runs."""
    return _served(Condition.parse(text, kinds=SERVED_KINDS))


#: The paper's four conditions, in its order (docs/PROTOCOL.md): psi 0.001, 0.005, 0.01 and RW.
PAPER_CONDITIONS: tuple[Condition, ...] = protocol.PAPER_CONDITIONS


def parse_conditions(text: str) -> list[Condition]:
    """A comma-separated list, e.g. "psi=0.001,RW" (1 to 3 entries, none empty)."""
    parts = [s.strip() for s in text.split(",")]
    if not text.strip():
        raise ValueError("no conditions given: list 1 to 3 (e.g. 'psi=0.001,RW'), or leave them out for the balanced rotation")
    if any(not p for p in parts):
        raise ValueError(f"an empty condition in {text!r}: separate conditions by single commas")
    if len(parts) > MAX_TRIALS:
        raise ValueError(f"give 1 to {MAX_TRIALS} conditions separated by commas, got {len(parts)}")
    return [parse_condition(p) for p in parts]


def condition_warnings(conditions: list[Condition] | None) -> list[str]:
    """Choices that are allowed but rarely meant; creating such a participant needs a confirmation.

    The same rule for the web form, the JSON API and the CLI (`ParticipantCreate.confirm_warnings`).
    """
    if not conditions:
        return []
    out = []
    for i, c in enumerate(conditions, 1):
        if c.robot.takes_psi and c.psi == 0:
            out.append(
                f"trial {i}: psi = 0 is a robot that never adapts its state to the participant (no consideration); the paper used 0.001, 0.005 and 0.01"
            )
        elif c.robot.takes_psi and c.psi is not None and c.psi < 0:
            out.append(f"trial {i}: psi = {c.psi:g} < 0 moves the robot's state away from the participant's")
    labels = [c.spec() for c in conditions]
    twice = sorted({x for x in labels if labels.count(x) > 1})
    if twice:
        out.append(f"the same condition in more than one trial: {', '.join(twice)}")
    return out


class ParticipantCreate(_Strict):
    """What the experimenter enters for a new participant (web form or CLI)."""

    id: str = Field(pattern=PARTICIPANT_ID_PATTERN, description="pseudonymous ID, unique regardless of case")
    age: int | None = Field(None, ge=0, le=120)
    gender: str | None = Field(None, max_length=64)
    note: str = Field("", max_length=2000)
    external_id: str | None = Field(None, max_length=128, pattern=r"^[A-Za-z0-9_.:@-]{1,128}$")
    conditions: list[TrialCondition] | None = Field(
        None, min_length=1, max_length=MAX_TRIALS, description="None: taken from the balanced rotation"
    )
    skip_familiarization: bool = False
    skip_practice: bool = False
    seed: int | None = Field(None, ge=0, lt=2**63, description="None: drawn at random and recorded")
    confirm_warnings: bool = Field(
        False, validate_default=True, description="create it even though `condition_warnings` has something to say"
    )

    @field_validator("conditions", mode="before")
    @classmethod
    def _parse_strings(cls, v: object) -> object:
        # The CLI and the form hand over strings ("psi=0.001,RW" or ["psi=0.001", "RW"]);
        # an empty string is an error, not the rotation (None, or the option left out, is).
        if isinstance(v, str):
            return parse_conditions(v)
        if isinstance(v, list):
            return [parse_condition(x) if isinstance(x, str) else x for x in v]
        return v

    @field_validator("confirm_warnings")
    @classmethod
    def _confirmed(cls, v: bool, info: ValidationInfo) -> bool:
        warnings = condition_warnings(info.data.get("conditions"))
        if warnings and not v:
            raise ValueError("please confirm: " + "; ".join(warnings))
        return v

    @field_validator("gender", "external_id", mode="before")
    @classmethod
    def _empty_is_none(cls, v: object) -> object:
        return None if isinstance(v, str) and not v.strip() else v

    @field_validator("gender", "note")
    @classmethod
    def _plain_text(cls, v: str | None) -> str | None:
        bad = refused_character(v) if v else None
        if bad:
            raise ValueError(bad)
        return v


class ParticipantRecord(BaseModel):
    """A participant as stored, with where they are in the protocol."""

    model_config = ConfigDict(frozen=True)

    id: str
    token: str
    external_id: str | None
    age: int | None
    gender: str | None
    note: str
    created_at: float
    seed: int
    conditions: list[Condition]
    rotation_index: int | None = Field(None, description="row of the rotation used, None when set by hand")
    skip_familiarization: bool
    skip_practice: bool
    status: str = Field(description="e.g. 'not started', 'trial 2 running', 'questionnaire 1', 'done'")
    step: str = Field(description="the current step's key: consent, preflight, familiarization, practice, trial:N, questionnaire:N, end")
    study: str = DEFAULT_STUDY
    lifecycle: str = Field("invited", description="app.flow.Lifecycle")
    external_ids: dict[str, str] = Field(default_factory=dict, description="recruitment platform IDs at arrival, e.g. PROLIFIC_PID")
    external_id_history: dict[str, list[str]] = Field(
        default_factory=dict, description="keys a returning participant brought new values for (SESSION_ID): every value, in arrival order"
    )
    pilot: bool = False
    lang: str = "en"
    consent: bool = Field(False, description="the protocol opens with the consent step")
    preflight: bool = Field(False, description="the protocol has the preflight check before familiarization")
    preflight_attempts: int = Field(0, description="preflight checks the page has reported so far")

    @property
    def path(self) -> str:
        return f"/p/{self.token}"

    def link(self, base_url: str) -> str:
        return base_url.rstrip("/") + self.path


class LastSample(BaseModel):
    """A running phase's last committed row: where the phase continues after a restart."""

    model_config = ConfigDict(frozen=True)

    task: int
    tick: int
    px: float
    py: float
    p_yaw: float
    events: tuple[str, ...] = ()


class PhaseRecord(BaseModel):
    """One phase of a participant (familiarization, practice or a trial) as stored."""

    model_config = ConfigDict(frozen=True)

    participant_id: str
    phase: Literal["familiarization", "practice", "trial"]
    trial: int
    condition: Condition | None
    seed: int
    targets: list[str]
    status: Literal["pending", "running", "done", "aborted"]
    started_at: float | None
    ended_at: float | None
    resumes: int = 0
    last_sample: LastSample | None = Field(None, description="a running phase's last committed row")


class ParticipantSnapshot(BaseModel):
    """A participant as stored, read once when the server loads them."""

    model_config = ConfigDict(frozen=True)

    record: ParticipantRecord
    phases: list[PhaseRecord]
    study: StudyConfig = Field(default_factory=lambda: StudyConfig.default_study())


# --- studies ------------------------------------------------------------------------------


def parse_rotation(text: str) -> list[list[TrialCondition]]:
    """Rows of a study's rotation: rows separated by ';', each a comma-separated list of
    conditions ("psi=0.001,RW;RW,psi=0.001"). Every row must have the same number of trials."""
    rows = [parse_conditions(r) for r in text.split(";") if r.strip()]
    if not rows:
        raise ValueError("give at least one row of conditions")
    if len({len(r) for r in rows}) != 1:
        raise ValueError("every row of the rotation needs the same number of trials")
    return rows


def paper_rotation() -> list[list[Condition]]:
    """The Williams square of docs/PROTOCOL.md, three trials per row."""
    from model.protocol import ROTATION

    return [[PAPER_CONDITIONS[i] for i in row[:MAX_TRIALS]] for row in ROTATION]


class StudyConfig(_Strict):
    """What an experimenter sets for a study (web form or `hai study add`); stored as JSON."""

    name: str = Field(pattern=STUDY_NAME_PATTERN)
    rotation: list[list[TrialCondition]] = Field(default_factory=paper_rotation, min_length=1, max_length=64)
    quota_per_row: int | None = Field(None, ge=1, le=100_000, description="completed participants per row; None: no cap")
    skip_familiarization: bool = False
    skip_practice: bool = False
    questionnaire: list[str] = Field(
        default_factory=lambda: ["paper"], max_length=6, description="instrument ids, shown in order; [] = the server's questionnaire file"
    )
    consent: bool = True
    consent_text: str = Field("", max_length=20_000, description="Markdown; empty: the platform's generic text")
    preflight: bool = True
    min_fps: float = Field(30.0, ge=0, le=1000)
    min_width: int = Field(800, ge=0, le=10_000)
    min_height: int = Field(450, ge=0, le=10_000)
    preflight_attempts: int = Field(3, ge=1, le=10, description="checks a participant may run before a failure screens them out")
    time_limit_min: float | None = Field(60.0, gt=0, le=7 * 24 * 60, description="inactive this long: timed_out, row released")
    completion_code: str | None = Field(None, pattern=CODE_PATTERN)
    no_consent_code: str | None = Field(None, pattern=CODE_PATTERN)
    screened_out_code: str | None = Field(None, pattern=CODE_PATTERN)
    redirect_url: str | None = Field(None, max_length=2000, description="e.g. https://app.prolific.com/submissions/complete?cc={code}")
    lang: Language = "en"
    pilot: bool = False
    status: StudyStatus = Field("open", description="open: the link takes new participants; paused or closed: it does not")

    @field_validator("rotation", mode="before")
    @classmethod
    def _parse_rotation(cls, v: object) -> object:
        if isinstance(v, str):
            return parse_rotation(v) if v.strip() else paper_rotation()
        if isinstance(v, list):
            return [parse_conditions(r) if isinstance(r, str) else r for r in v]
        return v

    @field_validator("questionnaire", mode="before")
    @classmethod
    def _split(cls, v: object) -> object:
        return [x.strip() for x in v.split(",") if x.strip()] if isinstance(v, str) else v

    @field_validator("completion_code", "no_consent_code", "screened_out_code", "redirect_url", mode="before")
    @classmethod
    def _blank_none(cls, v: object) -> object:
        return None if isinstance(v, str) and not v.strip() else v

    @field_validator("redirect_url")
    @classmethod
    def _template(cls, v: str | None) -> str | None:
        if v is None:
            return v
        if not re.match(r"^https?://[^\s/?#]+[^\s]*$", v):
            raise ValueError("the redirect URL must be an http:// or https:// address, e.g. https://example.org/done?cc={code}")
        rest = v.replace("{code}", "")
        if "{" in rest or "}" in rest:
            raise ValueError("the only placeholder in the redirect URL is {code}")
        return v

    @model_validator(mode="after")
    def _codes_apart(self, info: ValidationInfo) -> StudyConfig:
        codes = {"completion": self.completion_code, "no-consent": self.no_consent_code, "screened-out": self.screened_out_code}
        given = [c for c in codes.values() if c]
        if len(given) != len(set(given)):
            raise ValueError(
                "the completion, no-consent and screened-out codes must differ: a shared code pays people who did not complete"
            )
        url = self.redirect_url
        stored = isinstance(info.context, dict) and info.context.get("stored")
        if url and not stored:  # a study made before this rule loads as it is (the end page guards it)
            for kind, code in codes.items():
                if code and code in url.replace("{code}", ""):
                    raise ValueError(f"the redirect URL contains the {kind} code {code} itself: write {{code}} where the code goes")
            if "{code}" not in url:
                raise ValueError(
                    "the redirect URL needs {code} where the code goes (e.g. https://app.prolific.com/submissions/"
                    "complete?cc={code}): a URL with the code written in would send those who decline or are "
                    "screened out to the completion code"
                )
        return self

    @model_validator(mode="after")
    def _same_length_rows(self) -> StudyConfig:
        if len({len(r) for r in self.rotation}) != 1 or not 1 <= len(self.rotation[0]) <= MAX_TRIALS:
            raise ValueError(f"every row of the rotation needs the same number (1 to {MAX_TRIALS}) of trials")
        return self

    @property
    def n_trials(self) -> int:
        return len(self.rotation[0])

    @classmethod
    def default_study(cls) -> StudyConfig:
        """The study of participants made one by one (`hai participant add`, the form):
        no consent, no preflight, no time limit, the server's questionnaire file."""
        return cls(name=DEFAULT_STUDY, questionnaire=[], consent=False, preflight=False, time_limit_min=None)

    def rotation_text(self) -> str:
        return rotation_text(self.rotation)

    def edited(self, changes: dict[str, object]) -> StudyConfig:
        """This study with `changes` (fields of `STUDY_EDITABLE` only), validated as a whole
        like a new one: the form, the API and `hai study edit` all come through here."""
        bad = sorted(set(changes) - set(STUDY_EDITABLE))
        if bad:
            raise ValueError(f"cannot change {', '.join(bad)} of a running study (editable: {', '.join(STUDY_EDITABLE)})")
        return StudyConfig.model_validate({**self.model_dump(), **changes})

    def changes_to(self, new: StudyConfig) -> dict[str, tuple[object, object]]:
        """field -> (old, new) for every field that differs."""
        old_d, new_d = self.model_dump(mode="json"), new.model_dump(mode="json")
        return {k: (old_d[k], new_d[k]) for k in new_d if old_d[k] != new_d[k]}


def rotation_text(rotation: list[list[Condition]]) -> str:
    """A rotation as `parse_rotation` reads it."""
    return "; ".join(",".join(c.spec() for c in row) for row in rotation)


def study_defaults() -> dict[str, Any]:
    """Every field of `StudyConfig` but the name, at its default: what a new study gets unless told
    otherwise, read by the new-study form and `hai study add` (their one home is the model)."""
    return {
        k: f.get_default(call_default_factory=True, validated_data={}) for k, f in StudyConfig.model_fields.items() if not f.is_required()
    }


#: What may change once a study runs: what a participant reads or is judged by, its codes,
#: its quota and whether it recruits. The rotation, the steps and the questionnaire stay,
#: so that every participant of a study went through the same protocol.
STUDY_EDITABLE = (
    "quota_per_row", "consent_text", "min_fps", "min_width", "min_height", "preflight_attempts", "time_limit_min",
    "completion_code", "no_consent_code", "screened_out_code", "redirect_url", "lang", "status",
)  # fmt: skip


class StudyRecord(BaseModel):
    model_config = ConfigDict(frozen=True)

    id: str
    token: str
    created_at: float
    config: StudyConfig

    @property
    def path(self) -> str:
        return f"/s/{self.token}"

    def link(self, base_url: str) -> str:
        return base_url.rstrip("/") + self.path


class PreflightResult(BaseModel):
    """What the page measured in the preflight check (wire message `preflight`)."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False, frozen=True)

    webgl: bool
    width: int = Field(ge=0, le=100_000)
    height: int = Field(ge=0, le=100_000)
    keyboard: bool
    fps: float = Field(ge=0, le=10_000)
    renderer: str = Field("", max_length=200)


ParticipantSnapshot.model_rebuild()
