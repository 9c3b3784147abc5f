"""The experimenter's web forms: raw form text -> validated models, or per-field messages.

A browser sends every field as text. Each field is first checked as text here (length,
control characters, number syntax: ASCII digits only, so "4_2", "١٢" or "0x10" are not
numbers), then the whole record goes through the server's own pydantic model
(`app.schemas.ParticipantCreate`), whose errors are mapped back to the form field that
caused them. Every message says what was wrong and what is allowed.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import parse_qsl

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from app.schemas import MAX_TRIALS, SERVED_KINDS, ParticipantCreate
from model.robots import ROBOT_KINDS, RobotKind

MAX_FORM_BYTES = 64 * 1024  # the longest legal form (note 2000 chars, all escaped) is far below
MAX_FORM_FIELDS = 64
MAX_FIELD_CHARS = 4000

_INT_RE = re.compile(r"[+-]?[0-9]{1,30}")
_NUM_RE = re.compile(r"[+-]?(?:[0-9]{1,30}(?:\.[0-9]{0,30})?|\.[0-9]{1,30})(?:[eE][+-]?[0-9]{1,4})?")
# Control characters corrupt CSV cells and terminals; tab and newlines are fine in notes.
_CONTROL = {chr(c) for c in range(32) if c not in (9, 10, 13)} | {"\x7f"}

#: The form's robot choices, as the page posts them: a kind that takes psi by its registry
#: key ("model"), any other by the word a condition names it by ("RW").
ROBOT_CHOICES: dict[str, RobotKind] = {(k.key if k.takes_psi else k.word): k for k in map(ROBOT_KINDS.__getitem__, SERVED_KINDS)}
CONDITION_KINDS = ("", *ROBOT_CHOICES)


def _either(options: Sequence[str]) -> str:
    return options[0] if len(options) == 1 else f"{', '.join(options[:-1])} or {options[-1]}"


#: What each field allows, shown next to it when its value is refused.
ALLOWED: dict[str, str] = {
    "id": "1 to 64 characters: letters A-Z a-z, digits 0-9, _ and -",
    "age": "a whole number from 0 to 120, or empty",
    "gender": "free text up to 64 characters, or empty",
    "note": "free text up to 2000 characters",
    "external_id": "up to 128 characters: letters, digits and _ . : @ -, or empty",
    "seed": "a whole number from 0 to 9223372036854775807, or empty to draw one at random",
    "assignment": "'rotation' (the balanced rotation) or 'manual' (the conditions below)",
    "kind": "empty (no trial), " + _either([f"'{v}' ({k.name})" for v, k in ROBOT_CHOICES.items()]),
    "psi": "a number strictly between -1 and 1, e.g. the paper's 0.001, 0.005 or 0.01",
    "c0": "a number from -1 to 1, or empty for 0.5",
    "a0": "a number from -1 to 1, or empty for 0.5",
    "skip": "a checkbox: ticked or not",
    "confirm": "the participant's ID, typed exactly",
    "confirm_warnings": "tick the box to create the participant anyway",
    "token": "the experimenter token (HAI_ADMIN_TOKEN or the admin_token file in the data folder)",
}

_TYPE_MESSAGES = {
    "int_parsing": "not a whole number",
    "int_from_float": "not a whole number",
    "float_parsing": "not a number",
    "finite_number": "not a finite number",
    "greater_than": "too small",
    "greater_than_equal": "too small",
    "less_than": "too large",
    "less_than_equal": "too large",
    "string_pattern_mismatch": "contains characters that are not allowed",
    "string_too_long": "too long",
    "string_too_short": "required",
    "missing": "required",
    "too_short": "required",
    "too_long": "too many entries",
}


class FormError(Exception):
    """One or more fields are wrong: `errors` maps field name -> message."""

    def __init__(self, errors: Mapping[str, str]) -> None:
        super().__init__("; ".join(f"{k}: {v}" for k, v in errors.items()))
        self.errors = dict(errors)


class FormBodyError(Exception):
    """The request body is not a form we can read at all (too big, not UTF-8, ...)."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


async def read_body(request: Any, limit: int = MAX_FORM_BYTES) -> bytes:
    """The request body, refused as soon as it exceeds `limit` (never buffered unbounded).

    Kept on ``request.state`` so that the CSRF check and the route read it once.
    """
    cached = getattr(request.state, "raw_body", None)
    if cached is not None:
        return cached
    declared = request.headers.get("content-length")
    if declared is not None:
        if not declared.isdigit():
            raise FormBodyError(400, "invalid Content-Length")
        if int(declared) > limit:
            raise FormBodyError(413, f"request too large: at most {limit} bytes")
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise FormBodyError(413, f"request too large: at most {limit} bytes")
        chunks.append(chunk)
    body = b"".join(chunks)
    request.state.raw_body = body
    return body


async def read_form(request: Any) -> dict[str, str]:
    cached = getattr(request.state, "form", None)
    if cached is None:
        cached = parse_form_body(await read_body(request), request.headers.get("content-type", ""))
        request.state.form = cached
    return cached


def _rule_key(name: str) -> str:
    if name.startswith("cond") and "_" in name:
        return name.split("_", 1)[1]
    if name.startswith("skip_"):
        return "skip"
    return name


def message_for(name: str, problem: str) -> str:
    """`problem` plus what the field allows."""
    allowed = ALLOWED.get(_rule_key(name))
    return f"{problem}. Allowed: {allowed}" if allowed else problem


def parse_form_body(body: bytes, content_type: str) -> dict[str, str]:
    """A urlencoded body -> {name: value}; refuses what a browser's form would never send.

    The size is capped where the body is read (`read_body`).
    """
    ctype = content_type.split(";")[0].strip().lower()
    if ctype != "application/x-www-form-urlencoded":
        raise FormBodyError(415, "send the form as application/x-www-form-urlencoded (an HTML form's default)")
    try:
        # Strict: invalid UTF-8, also inside %-escapes, is refused, so no lone surrogate gets in.
        text = body.decode("utf-8")
        pairs = parse_qsl(text, keep_blank_values=True, max_num_fields=MAX_FORM_FIELDS, errors="strict")
    except UnicodeDecodeError:
        raise FormBodyError(400, "the form is not valid UTF-8 text") from None
    except ValueError:
        raise FormBodyError(413, f"too many form fields: at most {MAX_FORM_FIELDS}") from None
    out: dict[str, str] = {}
    for k, v in pairs:
        if k in out:
            raise FormBodyError(400, f"field {k[:40]!r} given more than once")
        out[k] = v
    return out


@dataclass
class _Collector:
    errors: dict[str, str] = field(default_factory=dict)

    def add(self, name: str, problem: str) -> None:
        self.errors.setdefault(name, message_for(name, problem))


def _text(form: Mapping[str, str], name: str, errs: _Collector, *, max_chars: int = MAX_FIELD_CHARS) -> str:
    """The field stripped of surrounding white space, or "" with a message when unusable."""
    v = form.get(name, "").strip().replace("\r\n", "\n")  # a textarea's line breaks arrive as CRLF
    if len(v) > max_chars:
        errs.add(name, f"too long ({len(v)} characters)")
        return ""
    if any(ch in _CONTROL for ch in v):
        errs.add(name, "contains control characters")
        return ""
    return v


def _number(form: Mapping[str, str], name: str, errs: _Collector, *, integer: bool) -> str | None:
    """The field's text if it is a plain ASCII number (pydantic then checks the range)."""
    v = _text(form, name, errs, max_chars=64)
    if not v or name in errs.errors:
        return None
    lowered = v.lower()
    if lowered.lstrip("+-") in ("nan", "inf", "infinity"):
        errs.add(name, "not a finite number")
        return None
    if not (_INT_RE if integer else _NUM_RE).fullmatch(v):
        errs.add(name, "not a whole number" if integer else "not a number")
        return None
    return v


def _checkbox(form: Mapping[str, str], name: str, errs: _Collector) -> bool:
    v = form.get(name)
    if v is None:
        return False
    if v.strip().lower() in ("on", "1", "true", "yes"):
        return True
    if v.strip().lower() in ("", "0", "off", "false", "no"):
        return False
    errs.add(name, "not a checkbox value")
    return False


def participant_from_form(form: Mapping[str, str]) -> ParticipantCreate:
    """The new-participant form -> ParticipantCreate, or FormError with every bad field."""
    errs = _Collector()
    data: dict[str, Any] = {
        "id": _text(form, "id", errs, max_chars=64),
        "gender": _text(form, "gender", errs, max_chars=64),
        "note": _text(form, "note", errs, max_chars=2000),
        "external_id": _text(form, "external_id", errs, max_chars=128),
        "skip_familiarization": _checkbox(form, "skip_familiarization", errs),
        "skip_practice": _checkbox(form, "skip_practice", errs),
        "confirm_warnings": _checkbox(form, "confirm_warnings", errs),
    }
    if not data["id"] and "id" not in errs.errors:
        errs.add("id", "required")
    data["age"] = _number(form, "age", errs, integer=True)
    data["seed"] = _number(form, "seed", errs, integer=True)

    assignment = form.get("assignment", "rotation").strip()
    rows: list[int] = []  # form row number of each entry of data["conditions"]
    filled = [row for row in range(1, MAX_TRIALS + 1) if form.get(f"cond{row}_kind", "").strip()]
    if assignment == "rotation" and filled:
        errs.add(
            "assignment",
            f"the balanced rotation is chosen but trial {filled[0]} is set by hand: "
            "choose 'Set by hand' to use those rows, or set them to '— none —'",
        )
    if assignment == "manual" and filled and filled != list(range(1, len(filled) + 1)):
        gap = next(r for r in range(1, MAX_TRIALS + 1) if r not in filled)
        errs.add(f"cond{gap}_kind", f"trial {gap} is empty but trial {max(filled)} is set: fill the trials in order from trial 1")
    if assignment == "manual":
        conditions: list[dict[str, Any]] = []
        for row in range(1, MAX_TRIALS + 1):
            kind = form.get(f"cond{row}_kind", "").strip()
            if kind not in CONDITION_KINDS:
                errs.add(f"cond{row}_kind", "unknown robot")
                continue
            if not kind:
                continue
            robot = ROBOT_CHOICES[kind]
            entry: dict[str, Any] = {"kind": robot.key}
            if robot.takes_psi:
                entry["psi"] = _number(form, f"cond{row}_psi", errs, integer=False)
                if entry["psi"] is None:
                    if f"cond{row}_psi" not in errs.errors:
                        errs.add(f"cond{row}_psi", f"required for {robot.name}")
                    entry["psi"] = 0.0  # stands in for the refused value: no second "needs psi" error
            if robot.has_state:
                for s in ("c0", "a0"):
                    v = _number(form, f"cond{row}_{s}", errs, integer=False)
                    if v is not None:
                        entry[s] = v
            conditions.append(entry)
            rows.append(row)
        if not rows and not any(k.startswith("cond") for k in errs.errors):
            errs.add("cond1_kind", "choose at least one robot, or use the balanced rotation")
        data["conditions"] = conditions
    elif assignment == "rotation":
        data["conditions"] = None
    else:
        errs.add("assignment", "unknown choice")

    # Validate the record even when some fields failed as text, so that the user sees
    # every problem at once; a field's text-level message wins over pydantic's.
    try:
        record = ParticipantCreate.model_validate(data)
    except ValidationError as e:
        for name, message in errors_by_field(e, rows).items():
            errs.errors.setdefault(name, message)
        raise FormError(errs.errors) from None
    if errs.errors:
        raise FormError(errs.errors)
    return record


def errors_by_field(error: ValidationError, rows: Sequence[int] = ()) -> dict[str, str]:
    """pydantic's errors for ParticipantCreate -> {form field: message}."""
    out: dict[str, str] = {}
    for err in error.errors(include_url=False):
        name = _field_name(err["loc"], rows)
        out.setdefault(name, message_for(name, problem_of(err)))
    return out


def _field_name(loc: Sequence[int | str], rows: Sequence[int]) -> str:
    if not loc:
        return "form"
    if loc[0] != "conditions":
        return str(loc[0])
    if len(loc) == 1:
        return "cond1_kind"
    i = loc[1]
    row = rows[i] if isinstance(i, int) and 0 <= i < len(rows) else (i + 1 if isinstance(i, int) else 1)
    if len(loc) >= 3 and loc[2] in ("psi", "c0", "a0"):
        return f"cond{row}_{loc[2]}"
    return f"cond{row}_kind"


def problem_of(err: Mapping[str, Any]) -> str:
    kind = err.get("type", "")
    if kind == "value_error":
        return str(err.get("msg", "invalid")).removeprefix("Value error, ")
    return _TYPE_MESSAGES.get(kind, str(err.get("msg", "invalid")))


# --- JSON API --------------------------------------------------------------------------


def api_errors(error: ValidationError) -> list[dict[str, str]]:
    """pydantic errors as [{"field", "message"}] for the JSON API (no echo of the input)."""
    out = []
    for err in error.errors(include_url=False, include_input=False):
        loc = ".".join(str(x) for x in err["loc"]) or "body"
        key = _rule_key(str(err["loc"][-1])) if err["loc"] else ""
        out.append({"field": loc, "message": message_for(key, problem_of(err))})
    return out


# --- small forms -----------------------------------------------------------------------


class LoginForm(BaseModel):
    model_config = ConfigDict(extra="ignore", str_strip_whitespace=True)

    token: str = Field(min_length=1, max_length=512)
    next: str = Field("/admin", max_length=512)


class WithdrawForm(BaseModel):
    model_config = ConfigDict(extra="ignore", str_strip_whitespace=True)

    confirm: str = Field(max_length=128)


def small_form(model: type[BaseModel], form: Mapping[str, str]) -> Any:
    """Validate one of the small forms; FormError with per-field messages."""
    errs = _Collector()
    clean = {k: _text(form, k, errs, max_chars=512) for k in model.model_fields if k in form}
    if errs.errors:
        raise FormError(errs.errors)
    try:
        return model.model_validate(clean)
    except ValidationError as e:
        raise FormError({str(x["loc"][0]): message_for(str(x["loc"][0]), problem_of(x)) for x in e.errors()}) from None
