"""Experimenter pages for online studies: the list with each study's link, and the forms.

/admin/studies                studies, their link, settings, codes, participants by lifecycle, changes
/admin/studies/new            create a study (POST /admin/studies), the same fields as `hai study add`
/admin/studies/{id}/edit      change one (POST: `hai study edit`'s fields), every change logged
POST /admin/studies/{id}/status   open | paused | closed (`hai study open|pause|close`)
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from urllib.parse import quote

from fastapi import APIRouter, Depends, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from app.flow import Lifecycle
from app.schemas import DEFAULT_STUDY, STUDY_EDITABLE, StudyConfig, StudyRecord, rotation_text, study_defaults
from app.store import StoreError
from app.web import deps
from app.web.forms import FormBodyError, errors_by_field, read_form
from app.web.pages import error_page, render
from app.web.security import require_admin
from experiments.data.instruments import bundled
from experiments.data.schema import InputError

router = APIRouter(prefix="/admin", tags=["admin"])
admin_only = [Depends(require_admin)]
_CHECKBOXES = ("pilot", "consent", "preflight", "skip_familiarization", "skip_practice")
_NUMBERS = {"quota_per_row": int, "min_width": int, "min_height": int, "min_fps": float, "time_limit_min": float, "preflight_attempts": int}
_TEXTS = ("name", "rotation", "questionnaire", "consent_text", "completion_code", "no_consent_code", "screened_out_code",
          "redirect_url", "lang")  # fmt: skip


@router.api_route("/studies", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def studies_page(request: Request) -> Response:
    store = deps.store(request)

    def load() -> tuple[list, Counter]:
        return store.list_studies(), Counter((p.study, p.lifecycle) for p in store.list_participants())

    studies, counts = await run_in_threadpool(load)
    changes = await run_in_threadpool(store.study_changes)
    by_study: dict[str, list[dict[str, object]]] = {}
    for c in changes:
        by_study.setdefault(str(c["study_id"]), []).append(c)
    warnings = {s.id: request.app.state.arrivals.warning(s.id) for s in studies}
    return render(request, "admin_studies.html", nav="studies", studies=studies, counts=counts, changes=by_study,
                  warnings=warnings, lifecycles=[str(x) for x in Lifecycle], base_url=deps.base_url(request))  # fmt: skip


def form_values(fields: Mapping[str, object]) -> dict[str, str]:
    """A study's fields as the form writes them: a ticked checkbox "on" (an unticked one absent),
    the rotation and the questionnaire as text, numbers without trailing zeros, None empty."""
    out: dict[str, str] = {}
    for k, v in fields.items():
        if k in _CHECKBOXES:
            if v:
                out[k] = "on"
        elif k == "rotation":
            out[k] = rotation_text(v)  # type: ignore[arg-type]
        elif isinstance(v, list):
            out[k] = ",".join(v)
        else:
            out[k] = "" if v is None else f"{v:g}" if isinstance(v, float) else str(v)
    return out


def new_study_values() -> dict[str, str]:
    """The new-study form's initial values: the model's defaults (`study_defaults`), not a copy of them."""
    shown = {*_TEXTS, *_NUMBERS, *_CHECKBOXES}
    return form_values({k: v for k, v in study_defaults().items() if k in shown})


def _form_page(request: Request, status: int = 200, values: dict[str, str] | None = None, errors: dict[str, str] | None = None) -> Response:
    values = values if values is not None else new_study_values()
    instruments = [{"id": i.id, "name": next(iter(i.name.values())), "languages": i.languages} for i in bundled().values()]
    return render(request, "admin_study_new.html", status, nav="studies", values=values, errors=errors or {}, instruments=instruments)


@router.api_route("/studies/new", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def new_study_page(request: Request) -> Response:
    return _form_page(request)


def _typed(form: dict[str, str], fields: tuple[str, ...]) -> tuple[dict[str, object], dict[str, str]]:
    """The form's strings as the model's types, for `fields`, and the fields that are not numbers."""
    data: dict[str, object] = {k: form.get(k, "") for k in _TEXTS if k in fields}
    errors: dict[str, str] = {}
    for k, kind in _NUMBERS.items():
        if k not in fields:
            continue
        raw = form.get(k, "").strip()
        if raw:
            try:
                data[k] = kind(raw)
            except ValueError:
                errors[k] = f"a {'whole ' if kind is int else ''}number, please"
        elif k in ("quota_per_row", "time_limit_min"):
            data[k] = None
    for k in _CHECKBOXES:
        if k in fields:
            data[k] = form.get(k) == "on"
    return data, errors


def study_from_form(form: dict[str, str]) -> StudyConfig:
    """A new study from the form: every problem at once (the numbers, the model's rules, the questionnaire)."""
    data, errors = _typed(form, tuple(StudyConfig.model_fields))
    cfg = None
    try:
        cfg = StudyConfig.model_validate({k: v for k, v in data.items() if k not in errors})
    except ValidationError as e:
        for k, v in errors_by_field(e).items():
            errors.setdefault(_field_of(k, v), v)
    try:
        from experiments.data.instruments import get_instrument

        for name in cfg.questionnaire if cfg is not None else [x.strip() for x in form.get("questionnaire", "").split(",") if x.strip()]:
            get_instrument(name)
    except InputError as e:
        errors["questionnaire"] = str(e)
    if errors or cfg is None:
        raise _FormProblem(errors or {"form": "the study was not valid"})
    return cfg


def study_changes_from_form(form: dict[str, str], old: StudyConfig) -> dict[str, object]:
    """The edit form's fields that differ from the study (the model validates them in `edited`)."""
    data, errors = _typed(form, STUDY_EDITABLE)
    if errors:
        raise _FormProblem(errors)
    data.pop("status", None)  # (its own buttons)
    before = old.model_dump()
    changes = {}
    for k, v in data.items():
        norm = None if isinstance(v, str) and not v.strip() and k != "consent_text" else v
        if isinstance(norm, str):
            norm = norm.replace("\r\n", "\n").strip() if k == "consent_text" else norm.strip()
        if norm != before[k]:
            changes[k] = norm
    return changes


def _edit_page(
    request: Request, rec: StudyRecord, status: int = 200, values: dict[str, str] | None = None, errors: dict[str, str] | None = None
) -> Response:
    c = rec.config
    if values is None:
        values = form_values({k: v for k, v in c.model_dump().items() if k in STUDY_EDITABLE})
    return render(request, "admin_study_edit.html", status, nav="studies", study=rec, values=values, errors=errors or {})


async def _study_or_404(request: Request, study_id: str) -> StudyRecord | Response:
    rec = await run_in_threadpool(deps.store(request).study, study_id)
    if rec is None or rec.id == DEFAULT_STUDY:
        return error_page(request, 404, "No such study", f"There is no online study {study_id!r}.", "/admin/studies")
    return rec


@router.api_route("/studies/{study_id}/edit", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def edit_study_page(request: Request, study_id: str) -> Response:
    rec = await _study_or_404(request, study_id)
    return rec if isinstance(rec, Response) else _edit_page(request, rec)


async def _study_and_form(request: Request, study_id: str, back: str) -> Response | tuple[StudyRecord, dict[str, str]]:
    """The study a form posts to and the form, or the page that says why not."""
    rec = await _study_or_404(request, study_id)
    if isinstance(rec, Response):
        return rec
    try:
        return rec, await read_form(request)
    except FormBodyError as e:
        return error_page(request, e.status, "Form refused", e.message, back)


@router.post("/studies/{study_id}/edit", dependencies=admin_only)
async def edit_study(request: Request, study_id: str) -> Response:
    got = await _study_and_form(request, study_id, f"/admin/studies/{quote(study_id)}/edit")
    if isinstance(got, Response):
        return got
    rec, form = got
    echo = {k: v[:20_000] for k, v in form.items() if len(k) <= 40 and k != "csrf"}
    try:
        changes = study_changes_from_form(form, rec.config)
        _new, diff = await run_in_threadpool(deps.store(request).edit_study, rec.id, changes, "web")
    except _FormProblem as e:
        return _edit_page(request, rec, 422, echo, e.errors)
    except ValidationError as e:
        return _edit_page(request, rec, 422, echo, {_field_of(k, v): v for k, v in errors_by_field(e).items()})
    except (ValueError, StoreError) as e:
        return _edit_page(request, rec, 422, echo, {"form": str(e)})
    done = "study-changed" if diff else "study-unchanged"
    return RedirectResponse(f"/admin/studies?done={done}#study-{quote(rec.id)}", status_code=303)


@router.post("/studies/{study_id}/status", dependencies=admin_only)
async def study_status(request: Request, study_id: str) -> Response:
    got = await _study_and_form(request, study_id, "/admin/studies")
    if isinstance(got, Response):
        return got
    rec, form = got
    status = form.get("status", "")
    if status not in ("open", "paused", "closed"):
        return error_page(request, 422, "Invalid request", "status: open, paused or closed", "/admin/studies")
    _new, diff = await run_in_threadpool(deps.store(request).edit_study, rec.id, {"status": status}, "web")
    return RedirectResponse(f"/admin/studies?done={'study-changed' if diff else 'study-unchanged'}#study-{quote(rec.id)}", status_code=303)


def _field_of(name: str, message: str) -> str:
    """Where the form shows an error: its field, or for a rule across fields the one it names."""
    if name in StudyConfig.model_fields:
        return name
    if "redirect URL" in message:
        return "redirect_url"
    return "completion_code" if "codes must differ" in message else "form"


class _FormProblem(Exception):
    def __init__(self, errors: dict[str, str]) -> None:
        super().__init__("; ".join(errors.values()))
        self.errors = errors


@router.post("/studies", dependencies=admin_only)
async def create_study(request: Request) -> Response:
    try:
        form = await read_form(request)
    except FormBodyError as e:
        return error_page(request, e.status, "Form refused", e.message, "/admin/studies/new")
    echo = {k: v[:20_000] for k, v in form.items() if len(k) <= 40 and k != "csrf"}
    try:
        cfg = study_from_form(form)
    except _FormProblem as e:
        return _form_page(request, 422, echo, e.errors)
    try:
        rec = await run_in_threadpool(deps.store(request).create_study, cfg)
    except StoreError as e:
        return _form_page(request, 409, echo, {"name": f"{e}. Choose another name."})
    return RedirectResponse(f"/admin/studies?done=study-created#study-{quote(rec.id)}", status_code=303)
