"""Experimenter pages and API under /admin (SPEC §1.2, §4, §5).

Pages (HTML, cookie session from /admin/login):
  /admin                               participants with links and status
  /admin/participants/new              create a participant (POST /admin/participants)
  /admin/participants/{id}             record, phases, answers, skip / abort / withdraw
  /admin/participants/{id}/withdraw    confirmation, then deletion of all their data
  /admin/monitor/{id}                  live top view and robot state (static/monitor.js)
  /admin/questionnaire                 all answers, Likert means by condition
  /admin/export, /admin/export.zip     the SPEC §5 export as a zip
JSON (cookie or ``Authorization: Bearer <token>``):
  GET/POST /admin/api/participants, GET/DELETE /admin/api/participants/{id},
  POST /admin/api/participants/{id}/skip-task | abort-trial, GET /admin/api/live/{id}

Database calls run in the thread pool: the 20 Hz runtime shares this event loop.
Runtime calls (skip, abort, live) stay on the loop: the runtime is not thread-safe.
"""

from __future__ import annotations

import asyncio
import json
import re
from datetime import datetime
from typing import Any
from urllib.parse import quote

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates
from pydantic import ValidationError
from sqlalchemy.exc import OperationalError
from starlette.concurrency import run_in_threadpool

from app.forms import (
    ALLOWED,
    FormBodyError,
    FormError,
    LoginForm,
    WithdrawForm,
    api_errors,
    message_for,
    participant_from_form,
    read_body,
    read_form,
    small_form,
)
from app.schemas import PAPER_CONDITIONS, PARTICIPANT_ID_PATTERN, LiveSnapshot, ParticipantCreate, ParticipantRecord
from app.security import (
    LOGIN_PATH,
    SESSION_COOKIE,
    SESSION_MAX_AGE,
    foreign_origin,
    is_admin_token,
    is_https,
    make_session,
    request_csrf_token,
    request_is_admin,
    require_admin,
    safe_next,
)
from app.settings import PACKAGE_DIR, Settings
from app.storage import ROTATION, Store, StoreError, split_step, steps_for

ROOT = PACKAGE_DIR.parent
STATIC_DIR = ROOT / "static"

router = APIRouter(prefix="/admin", tags=["admin"])
templates = Jinja2Templates(directory=str(PACKAGE_DIR / "templates"))
_PID_RE = re.compile(PARTICIPANT_ID_PATTERN)

# Messages after a redirect are chosen from this list, never echoed from the URL.
NOTICES: dict[str, tuple[str, str]] = {
    "created": ("ok", "Participant created. Send them the link below."),
    "skipped": ("ok", "The current task was skipped."),
    "not-skipped": ("info", "Nothing to skip: the participant is not in a running task."),
    "aborted": ("ok", "The current trial was aborted."),
    "not-aborted": ("info", "Nothing to abort: no phase of this participant is running."),
    "withdrawn": ("ok", "The participant was withdrawn and all their data deleted."),
    "logged-out": ("info", "You are logged out."),
}

# In the order of the form: the summary above a refused form lists the fields this way.
FIELD_LABELS = {
    "id": "Participant ID",
    "external_id": "External ID",
    "age": "Age",
    "gender": "Gender",
    "note": "Note",
    "assignment": "Conditions",
    **{f"cond{r}_{p}": f"Trial {r} {n}" for r in (1, 2, 3) for p, n in (("kind", "robot"), ("psi", "psi"), ("c0", "initial c"), ("a0", "initial a"))},
    "skip_familiarization": "Skip familiarization",
    "skip_practice": "Skip practice",
    "seed": "Seed",
}
_FIELD_ORDER = {name: i for i, name in enumerate(FIELD_LABELS)}


# --- helpers ---------------------------------------------------------------------------


def _static_url(name: str) -> str:
    # The file's mtime busts browser caches after an update (create_app mounts /static).
    try:
        v = int((STATIC_DIR / name).stat().st_mtime)
    except OSError:
        v = 0
    return f"/static/{name}?v={v}"


templates.env.globals["static_url"] = _static_url


def _settings(request: Request) -> Settings:
    return request.app.state.settings


def _store(request: Request) -> Store:
    return request.app.state.store


def _runtime(request: Request) -> Any | None:
    return getattr(request.app.state, "runtime", None)


def _base_url(request: Request) -> str:
    s = _settings(request)
    if s.base_url:
        return s.base_url
    # Behind a proxy the links must carry the public address the experimenter uses.
    return str(request.base_url).rstrip("/")


def _render(request: Request, name: str, status: int = 200, **ctx: Any) -> HTMLResponse:
    done = request.query_params.get("done", "")
    notice = ctx.pop("notice", None)
    if notice is None and done in NOTICES:
        kind, text = NOTICES[done]
        notice = {"kind": kind, "text": text}
    return templates.TemplateResponse(
        request,
        name,
        {"logged_in": ctx.pop("logged_in", True), "notice": notice, "errors": {}, "values": {},
         "csrf": request_csrf_token(request), **ctx},
        status_code=status,
    )


def error_page(request: Request, status: int, title: str, message: str, back: str = "/admin") -> HTMLResponse:
    return _render(request, "admin_error.html", status, title=title, message=message, back=back,
                   logged_in=request_is_admin(request))


def _check_pid(pid: str) -> str:
    if not _PID_RE.fullmatch(pid):
        raise HTTPException(404, f"no participant with ID {pid[:64]!r}: IDs use letters, digits, _ and -")
    return pid


async def _participant(request: Request, pid: str) -> ParticipantRecord:
    rec = await run_in_threadpool(_store(request).get_participant, _check_pid(pid))
    if rec is None:
        raise HTTPException(404, f"no participant with ID {pid!r}")
    return rec


def _next_rotation(counter: int) -> list[str]:
    return [PAPER_CONDITIONS[i].label for i in ROTATION[counter % len(ROTATION)][:3]]


def _rotation_counter(store: Store) -> int:
    return int(store.meta()["rotation_counter"])


def _iso(t: float | None) -> str:
    return datetime.fromtimestamp(t).strftime("%Y-%m-%d %H:%M:%S") if t else ""


def _active(request: Request) -> set[str]:
    rt = _runtime(request)
    try:
        return set(rt.active_ids()) if rt is not None else set()
    except Exception:  # noqa: BLE001 - the list must render even if the runtime is in trouble
        return set()


# --- log in / out ----------------------------------------------------------------------

# Each wrong token costs a moment: guessing a hand-picked token gets slow, and a real one
# (check_bind demands 16+ characters off loopback; generated ones have 43) cannot be guessed.
# No lock-out: it would let anyone on the network lock the experimenter out.
WRONG_TOKEN_DELAY = 0.2


@router.api_route("/login", methods=["GET", "HEAD"], response_class=HTMLResponse, include_in_schema=False)
async def login_page(request: Request, next: str = "/admin") -> Response:
    if request_is_admin(request):
        return RedirectResponse(safe_next(next), status_code=303)
    return _render(request, "admin_login.html", logged_in=False, next=safe_next(next))


@router.post("/login", include_in_schema=False)
async def login(request: Request) -> Response:
    # Login CSRF: a foreign page must not log the browser in either. Browsers send
    # "Origin: null" on our own form posts (Referrer-Policy no-referrer), so only a
    # foreign Origin is refused; a forged log-in would need the token anyway.
    if foreign_origin(request):
        return error_page(request, 403, "Refused", "The log-in form must be sent from this server's own page.", LOGIN_PATH)
    try:
        raw = await read_form(request)
        # Only the token decides; a tampered `next` (our page fills it in) falls back to
        # /admin rather than failing a log-in with the right token.
        form = small_form(LoginForm, {"token": raw.get("token", "")})
    except FormBodyError as e:
        return _render(request, "admin_login.html", e.status, logged_in=False, next="/admin", errors={"token": e.message})
    except FormError as e:
        return _render(request, "admin_login.html", 422, logged_in=False, next="/admin",
                       errors={"token": e.errors.get("token") or message_for("token", "invalid form")})
    if not is_admin_token(_settings(request), form.token):
        await asyncio.sleep(WRONG_TOKEN_DELAY)
        return _render(request, "admin_login.html", 401, logged_in=False, next=safe_next(raw.get("next")),
                       errors={"token": message_for("token", "wrong token")})
    resp = RedirectResponse(safe_next(raw.get("next")), status_code=303)
    resp.set_cookie(
        SESSION_COOKIE,
        make_session(_settings(request)),
        max_age=SESSION_MAX_AGE,
        path="/admin",
        httponly=True,
        samesite="strict",
        secure=is_https(request),
    )
    return resp


@router.post("/logout", include_in_schema=False)
async def logout(request: Request) -> Response:
    if foreign_origin(request):
        return error_page(request, 403, "Refused", "The log-out form must be sent from this server's own page.")
    resp = RedirectResponse(f"{LOGIN_PATH}?done=logged-out", status_code=303)
    resp.delete_cookie(SESSION_COOKIE, path="/admin", httponly=True, samesite="strict", secure=is_https(request))
    return resp


# --- pages -----------------------------------------------------------------------------

admin_only = [Depends(require_admin)]


@router.api_route("", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
@router.api_route("/", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only, include_in_schema=False)
async def index(request: Request) -> Response:
    store = _store(request)
    participants = await run_in_threadpool(store.list_participants)
    counter = await run_in_threadpool(_rotation_counter, store)
    return _render(
        request,
        "admin_index.html",
        nav="participants",
        participants=participants,
        active=_active(request),
        base_url=_base_url(request),
        rotation_counter=counter,
        next_rotation=_next_rotation(counter),
    )


async def _new_form(request: Request, status: int = 200, values: dict[str, str] | None = None,
                    errors: dict[str, str] | None = None) -> HTMLResponse:
    s = _settings(request)
    counter = await run_in_threadpool(_rotation_counter, _store(request))
    return _render(
        request,
        "admin_new.html",
        status,
        nav="new",
        values=values or {},
        errors=dict(sorted((errors or {}).items(), key=lambda kv: _FIELD_ORDER.get(kv[0], len(_FIELD_ORDER)))),
        labels=FIELD_LABELS,
        next_rotation=_next_rotation(counter),
        familiarization_walks=s.familiarization_walks,
        practice_walks=s.practice_walks,
    )


@router.api_route("/participants/new", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def new_participant_page(request: Request) -> Response:
    return await _new_form(request)


@router.post("/participants", dependencies=admin_only)
async def create_participant(request: Request) -> Response:
    try:
        values = await read_form(request)
    except FormBodyError as e:
        return error_page(request, e.status, "Form refused", e.message, "/admin/participants/new")
    try:
        data = participant_from_form(values)
    except FormError as e:
        return await _new_form(request, 422, _echo(values), e.errors)
    try:
        rec = await run_in_threadpool(_store(request).create_participant, data)
    except StoreError as e:
        return await _new_form(request, 409, _echo(values), {"id": f"{e}. Choose another ID."})
    except OperationalError:
        return await _new_form(request, 503, _echo(values), {"form": "the database is busy; nothing was saved, please send the form again"})
    return RedirectResponse(f"/admin/participants/{quote(rec.id)}?done=created", status_code=303)


def _echo(values: dict[str, str]) -> dict[str, str]:
    # Shown back in the form so the experimenter can correct it; capped so an absurd value
    # does not make an absurd page (the field's message says it was too long).
    return {k: v[:2100] for k, v in values.items() if len(k) <= 40}


@router.api_route("/participants/{pid}", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def participant_page(request: Request, pid: str) -> Response:
    rec = await _participant(request, pid)
    store = _store(request)

    def load() -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        rows = []
        for step in steps_for(rec):
            name, n = split_step(step)
            if name in ("familiarization", "practice", "trial"):
                ph = store.phase(rec.id, name, n)
                if ph is not None:
                    rows.append({**ph.model_dump(), "condition": ph.condition, "started": _iso(ph.started_at), "ended": _iso(ph.ended_at)})
        return rows, store.questionnaire_answers(rec.id)

    phases, answers = await run_in_threadpool(load)
    return _render(
        request,
        "admin_participant.html",
        p=rec,
        created=_iso(rec.created_at),
        steps=steps_for(rec),
        phases=phases,
        answers=answers,
        online=rec.id in _active(request),
        base_url=_base_url(request),
    )


async def _control(request: Request, pid: str, action: str) -> tuple[ParticipantRecord, bool]:
    rec = await _participant(request, pid)
    rt = _runtime(request)
    if rt is None:
        return rec, False
    fn = rt.skip_task if action == "skip" else rt.abort_trial
    result = fn(rec.id)
    if asyncio.iscoroutine(result):
        result = await result
    return rec, bool(result)


async def _back(request: Request, rec: ParticipantRecord) -> str:
    # The monitor's buttons come back to the monitor; everything else to the details.
    try:
        form = await read_form(request)
    except FormBodyError:
        form = {}
    page = "monitor" if form.get("back") == "monitor" else "participants"
    return f"/admin/{page}/{quote(rec.id)}"


@router.post("/participants/{pid}/skip-task", dependencies=admin_only)
async def skip_task(request: Request, pid: str) -> Response:
    rec, ok = await _control(request, pid, "skip")
    return RedirectResponse(f"{await _back(request, rec)}?done={'skipped' if ok else 'not-skipped'}", status_code=303)


@router.post("/participants/{pid}/abort-trial", dependencies=admin_only)
async def abort_trial(request: Request, pid: str) -> Response:
    rec, ok = await _control(request, pid, "abort")
    return RedirectResponse(f"{await _back(request, rec)}?done={'aborted' if ok else 'not-aborted'}", status_code=303)


@router.api_route("/participants/{pid}/withdraw", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def withdraw_page(request: Request, pid: str) -> Response:
    rec = await _participant(request, pid)
    n = await run_in_threadpool(_store(request).sample_count, rec.id)
    return _render(request, "admin_withdraw.html", p=rec, n_samples=n)


async def _withdraw(request: Request, rec: ParticipantRecord) -> None:
    rt = _runtime(request)
    # Stop the session first, so that no row of theirs is written after the delete, and
    # once more after it, in case their page reconnected while the rows were deleted.
    await _forget(rt, rec.id)
    await run_in_threadpool(_store(request).withdraw, rec.id)
    await _forget(rt, rec.id)


async def _forget(rt: Any | None, pid: str) -> None:
    if rt is not None:
        result = rt.forget(pid)
        if asyncio.iscoroutine(result):
            await result


@router.post("/participants/{pid}/withdraw", dependencies=admin_only)
async def withdraw(request: Request, pid: str) -> Response:
    rec = await _participant(request, pid)
    try:
        form = small_form(WithdrawForm, await read_form(request))
    except FormBodyError as e:
        return error_page(request, e.status, "Form refused", e.message, f"/admin/participants/{quote(rec.id)}")
    except FormError as e:
        return _render(request, "admin_withdraw.html", 422, p=rec, n_samples=0, errors=e.errors)
    if form.confirm != rec.id:
        n = await run_in_threadpool(_store(request).sample_count, rec.id)
        return _render(
            request, "admin_withdraw.html", 422, p=rec, n_samples=n, values={"confirm": form.confirm},
            errors={"confirm": f"does not match: nothing was deleted. Allowed: {ALLOWED['confirm']} ({rec.id})"},
        )
    await _withdraw(request, rec)
    return RedirectResponse("/admin?done=withdrawn", status_code=303)


@router.api_route("/monitor/{pid}", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def monitor_page(request: Request, pid: str) -> Response:
    rec = await _participant(request, pid)
    f = _settings(request).field
    field_json = json.dumps(
        {
            "width": f.width,
            "height": f.height,
            "poles": {str(k): list(v) for k, v in sorted(f.poles.items())},
            "home": list(f.home),
            "reach_pole": f.reach_pole,
            "reach_object": f.reach_object,
        }
    )
    return _render(request, "admin_monitor.html", p=rec, field_json=field_json, trail_seconds=_settings(request).trail_seconds)


@router.api_route("/questionnaire", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def questionnaire_page(request: Request) -> Response:
    answers = await run_in_threadpool(_store(request).questionnaire_answers)
    try:
        items = _settings(request).questionnaire().items
    except ValueError:
        items = []
    conditions = sorted({a["condition"] for a in answers}, key=_condition_order)
    sums: dict[tuple[str, str], list[float]] = {}
    likert = {i.id for i in items if i.kind == "likert"}
    for a in answers:
        if a["item"] in likert and str(a["answer"]).isdigit():
            sums.setdefault((a["item"], a["condition"]), []).append(float(a["answer"]))
    summary = {k: (sum(v) / len(v), len(v)) for k, v in sums.items()}
    return _render(request, "admin_questionnaire.html", nav="questionnaire", answers=answers, items=items,
                   conditions=conditions, summary=summary)


def _condition_order(label: str) -> tuple[int, float]:
    if label == "RW":
        return (1, 0.0)
    try:
        return (0, float(label.removeprefix("psi=")))
    except ValueError:
        return (2, 0.0)


@router.api_route("/export", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def export_page(request: Request) -> Response:
    store = _store(request)

    def counts() -> tuple[int, int, str]:
        return len(store.list_participants()), store.sample_count(), store.integrity_check()

    n_p, n_s, integrity = await run_in_threadpool(counts)
    return _render(request, "admin_export.html", nav="export", n_participants=n_p, n_samples=n_s, integrity=integrity)


@router.get("/export.zip", dependencies=admin_only)
async def export_zip(request: Request) -> Response:
    data = await run_in_threadpool(_store(request).export_zip_bytes)
    name = datetime.now().strftime("hai-export-%Y%m%d-%H%M%S.zip")
    return Response(data, media_type="application/zip", headers={"Content-Disposition": f'attachment; filename="{name}"'})


# --- JSON API --------------------------------------------------------------------------


def _record_json(rec: ParticipantRecord, base_url: str, active: set[str]) -> dict[str, Any]:
    return {
        **rec.model_dump(mode="json", exclude={"token"}),
        "conditions": [c.label for c in rec.conditions],
        "condition_specs": [c.spec() for c in rec.conditions],
        "link": rec.link(base_url),
        "online": rec.id in active,
    }


@router.get("/api/participants", dependencies=admin_only)
async def api_list(request: Request) -> list[dict[str, Any]]:
    recs = await run_in_threadpool(_store(request).list_participants)
    active, base = _active(request), _base_url(request)
    return [_record_json(r, base, active) for r in recs]


@router.post("/api/participants", dependencies=admin_only, status_code=201)
async def api_create(request: Request) -> Response:
    if request.headers.get("content-type", "").split(";")[0].strip().lower() != "application/json":
        return JSONResponse({"detail": "send the participant as application/json"}, status_code=415)
    try:
        body = await read_body(request)
    except FormBodyError as e:
        return JSONResponse({"detail": e.message}, status_code=e.status)
    try:
        data = ParticipantCreate.model_validate_json(body)
    except ValidationError as e:
        return JSONResponse({"detail": api_errors(e)}, status_code=422)
    except (ValueError, UnicodeDecodeError):
        return JSONResponse({"detail": "the body is not valid JSON"}, status_code=400)
    try:
        rec = await run_in_threadpool(_store(request).create_participant, data)
    except StoreError as e:
        return JSONResponse({"detail": [{"field": "id", "message": str(e)}]}, status_code=409)
    except OperationalError:
        return JSONResponse({"detail": "the database is busy; nothing was saved, try again"}, status_code=503)
    return JSONResponse(_record_json(rec, _base_url(request), _active(request)), status_code=201)


@router.get("/api/participants/{pid}", dependencies=admin_only)
async def api_get(request: Request, pid: str) -> dict[str, Any]:
    rec = await _participant(request, pid)
    return _record_json(rec, _base_url(request), _active(request))


@router.post("/api/participants/{pid}/skip-task", dependencies=admin_only)
async def api_skip(request: Request, pid: str) -> dict[str, Any]:
    rec, ok = await _control(request, pid, "skip")
    return {"participant_id": rec.id, "skipped": ok}


@router.post("/api/participants/{pid}/abort-trial", dependencies=admin_only)
async def api_abort(request: Request, pid: str) -> dict[str, Any]:
    rec, ok = await _control(request, pid, "abort")
    return {"participant_id": rec.id, "aborted": ok}


@router.delete("/api/participants/{pid}", dependencies=admin_only)
async def api_withdraw(request: Request, pid: str, confirm: str = "") -> dict[str, Any]:
    rec = await _participant(request, pid)
    if confirm != rec.id:
        raise HTTPException(422, f"withdrawal deletes all data: repeat the ID as ?confirm={rec.id}")
    await _withdraw(request, rec)
    return {"participant_id": rec.id, "withdrawn": True}


@router.get("/api/live/{pid}", dependencies=admin_only)
async def api_live(request: Request, pid: str) -> Response:
    rec = await _participant(request, pid)
    rt = _runtime(request)
    snap: LiveSnapshot | None = rt.live(rec.id) if rt is not None else None
    if snap is None:
        snap = _offline_snapshot(rec)
    return Response(snap.model_dump_json(), media_type="application/json", headers={"Cache-Control": "no-store"})


def _offline_snapshot(rec: ParticipantRecord) -> LiveSnapshot:
    return LiveSnapshot(
        participant_id=rec.id, phase=None, trial=0, task=0, n_tasks=0, target=None, target_xy=None,
        participant=None, face_yaw=None, robot=None, participant_trail=[], robot_trail=[], state_history=[],
        tick=0, connected=False, status="offline",
    )
