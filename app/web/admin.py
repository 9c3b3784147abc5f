"""Experimenter pages under /admin (docs/PROTOCOL.md, docs/DATA.md); their JSON API is `app.web.admin_api`.

Pages (HTML, cookie session from /admin/login):
  /admin                               participants with links and status
  /admin/participants/new              create a participant (POST /admin/participants)
  /admin/participants/{id}             record, phases, answers, skip / abort / withdraw
  /admin/participants/{id}/withdraw    confirmation, then deletion of all their data
  /admin/monitor/{id}                  live top view and robot state (static/monitor.js)
  /admin/questionnaire                 all answers, Likert means by condition
  /admin/export, /admin/export.zip     the export (docs/DATA.md) as a zip
"""

from __future__ import annotations

import asyncio
import json
from datetime import datetime
from typing import Any
from urllib.parse import quote

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from sqlalchemy.exc import OperationalError
from starlette.concurrency import run_in_threadpool

from app.flow import phase_step, plan_steps
from app.live.leases import LeaseBusy
from app.scene import scene_description
from app.schemas import ParticipantRecord
from app.store import StoreError
from app.web import deps
from app.web.forms import (
    ALLOWED,
    ROBOT_CHOICES,
    FormBodyError,
    FormError,
    LoginForm,
    WithdrawForm,
    message_for,
    participant_from_form,
    read_form,
    small_form,
)
from app.web.heavy import Busy, build_export
from app.web.pages import error_page, render
from app.web.security import (
    LOGIN_PATH,
    SESSION_COOKIE,
    SESSION_MAX_AGE,
    check_token_attempt,
    foreign_origin,
    is_https,
    make_session,
    request_is_admin,
    require_admin,
    revoke_session,
    safe_next,
)
from experiments.data.schema import sort_conditions

router = APIRouter(prefix="/admin", tags=["admin"])

# In the order of the form: the summary above a refused form lists the fields this way.
FIELD_LABELS = {
    "id": "Participant ID",
    "external_id": "External ID",
    "age": "Age",
    "gender": "Gender",
    "note": "Note",
    "assignment": "Conditions",
    **{
        f"cond{r}_{p}": f"Trial {r} {n}"
        for r in (1, 2, 3)
        for p, n in (("kind", "robot"), ("psi", "psi"), ("c0", "initial c"), ("a0", "initial a"))
    },
    "skip_familiarization": "Skip familiarization",
    "skip_practice": "Skip practice",
    "seed": "Seed",
    "confirm_warnings": "Confirmation",
}
# The monitor's warning colours (docs/RUNNING_A_STUDY.md): a tick later than a fifth of
# its 50 ms period, or any missed one, is worth watching; half a period late, or more
# than a second of missed ticks in a trial, distorts the log enough to consider a rerun.
LATE_WARN_MS, LATE_BAD_MS, MISSED_BAD = 10.0, 25.0, 20

_FIELD_ORDER = {name: i for i, name in enumerate(FIELD_LABELS)}


def _local_time(t: float | None) -> str:
    # The experimenter's own clock, for reading; the export has UTC (experiments.data.schema.iso_time).
    return datetime.fromtimestamp(t).strftime("%Y-%m-%d %H:%M:%S") if t else ""


# --- log in / out ----------------------------------------------------------------------

# Each wrong token costs a moment: guessing a hand-picked token gets slow, and a real one
# (check_bind demands 16+ characters off loopback; generated ones have 43) cannot be guessed.
# No lock-out: it would let anyone on the network lock the experimenter out.
WRONG_TOKEN_DELAY = 0.2


@router.api_route("/login", methods=["GET", "HEAD"], response_class=HTMLResponse, include_in_schema=False)
async def login_page(request: Request, next: str = "/admin") -> Response:
    if request_is_admin(request):
        return RedirectResponse(safe_next(next), status_code=303)
    return render(request, "admin_login.html", logged_in=False, next=safe_next(next))


def _login_refused(request: Request, status: int, why: str, next_url: str = "/admin") -> Response:
    return render(request, "admin_login.html", status, logged_in=False, next=next_url, errors={"token": why})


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
        return _login_refused(request, e.status, e.message)
    except FormError as e:
        return _login_refused(request, 422, e.errors.get("token") or message_for("token", "invalid form"))
    try:
        right = check_token_attempt(request, form.token)
    except HTTPException as e:
        return _login_refused(request, 429, e.detail)
    if not right:
        await asyncio.sleep(WRONG_TOKEN_DELAY)
        return _login_refused(request, 401, message_for("token", "wrong token"), safe_next(raw.get("next")))
    resp = RedirectResponse(safe_next(raw.get("next")), status_code=303)
    resp.set_cookie(
        SESSION_COOKIE,
        make_session(deps.settings(request)),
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
    revoke_session(request.cookies.get(SESSION_COOKIE))
    resp = RedirectResponse(f"{LOGIN_PATH}?done=logged-out", status_code=303)
    resp.delete_cookie(SESSION_COOKIE, path="/admin", httponly=True, samesite="strict", secure=is_https(request))
    return resp


# --- pages -----------------------------------------------------------------------------

admin_only = [Depends(require_admin)]


@router.api_route("", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
@router.api_route("/", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only, include_in_schema=False)
async def index(request: Request) -> Response:
    store = deps.store(request)
    participants = await run_in_threadpool(store.list_participants)
    counter = await run_in_threadpool(store.rotation_counter)
    return render(
        request,
        "admin_index.html",
        nav="participants",
        participants=participants,
        active=deps.active(request),
        base_url=deps.base_url(request),
        rotation_counter=counter,
        next_rotation=deps.next_rotation(counter),
    )


async def _new_form(
    request: Request, status: int = 200, values: dict[str, str] | None = None, errors: dict[str, str] | None = None
) -> HTMLResponse:
    s = deps.settings(request)
    counter = await run_in_threadpool(deps.store(request).rotation_counter)
    return render(
        request,
        "admin_new.html",
        status,
        nav="new",
        values=values or {},
        errors=dict(sorted((errors or {}).items(), key=lambda kv: _FIELD_ORDER.get(kv[0], len(_FIELD_ORDER)))),
        labels=FIELD_LABELS,
        robot_choices=[(value, kind.title) for value, kind in ROBOT_CHOICES.items()],
        next_rotation=deps.next_rotation(counter),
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
        rec = await run_in_threadpool(deps.store(request).create_participant, data)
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
    rec = await deps.participant(request, pid)
    store = deps.store(request)
    steps = plan_steps(len(rec.conditions), skip_familiarization=rec.skip_familiarization, skip_practice=rec.skip_practice)

    def load() -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        stored = {phase_step(ph): ph for ph in store.phases(rec.id)}
        counts = store.task_counts(rec.id)
        zero = {"reached": 0, "skipped": 0, "interrupted": 0}
        rows = [
            {
                **ph.model_dump(),
                "condition": ph.condition,
                "started": _local_time(ph.started_at),
                "ended": _local_time(ph.ended_at),
                "counts": counts.get((ph.phase, ph.trial), zero),
            }
            for ph in (stored.get(step) for step in steps)
            if ph is not None
        ]
        return rows, store.questionnaire_answers(rec.id)

    phases, answers = await run_in_threadpool(load)
    answers = in_questionnaire_order(answers, _questionnaire_items(request))
    return render(
        request,
        "admin_participant.html",
        p=rec,
        created=_local_time(rec.created_at),
        steps=[step.key for step in steps],
        phases=phases,
        answers=answers,
        online=rec.id in deps.active(request),
        base_url=deps.base_url(request),
    )


async def control(request: Request, pid: str, action: str) -> tuple[ParticipantRecord, bool | None]:
    rec = await deps.participant(request, pid)
    rt = deps.runtime(request)
    ok = await (rt.skip_task if action == "skip" else rt.abort_trial)(rec.id)
    return rec, ok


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
    rec, ok = await control(request, pid, "skip")
    return RedirectResponse(f"{await _back(request, rec)}?done={'skipped' if ok else 'not-skipped'}", status_code=303)


@router.api_route("/participants/{pid}/abort-trial", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def abort_confirm_page(request: Request, pid: str, back: str = "") -> Response:
    """Abort asks first: it ends a phase for good (the JSON API's abort does not ask)."""
    rec = await deps.participant(request, pid)
    kind, _, n = rec.step.partition(":")
    what = {"trial": f"trial {n}", "familiarization": "familiarization", "practice": "practice"}.get(kind, "")
    return render(request, "admin_abort.html", p=rec, what=what, is_trial=kind == "trial", back="monitor" if back == "monitor" else "")


@router.post("/participants/{pid}/abort-trial", dependencies=admin_only)
async def abort_trial(request: Request, pid: str) -> Response:
    try:
        form = await read_form(request)
    except FormBodyError:
        form = {}
    if form.get("confirm") != "yes":
        rec = await deps.participant(request, pid)
        back = "?back=monitor" if form.get("back") == "monitor" else ""
        return RedirectResponse(f"/admin/participants/{quote(rec.id)}/abort-trial{back}", status_code=303)
    rec, ok = await control(request, pid, "abort")
    return RedirectResponse(
        f"{await _back(request, rec)}?done={'aborted' if ok else 'abort-pending' if ok is None else 'not-aborted'}", status_code=303
    )


@router.api_route("/participants/{pid}/withdraw", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def withdraw_page(request: Request, pid: str) -> Response:
    rec = await deps.participant(request, pid)
    n = await run_in_threadpool(deps.store(request).sample_count, rec.id)
    return render(request, "admin_withdraw.html", p=rec, n_samples=n)


async def withdraw_participant(request: Request, rec: ParticipantRecord) -> None:
    rt = deps.runtime(request)
    # Another server that serves them commits their rows and lets go first (their lease),
    # so that no row of theirs is written after the delete; if it does not answer in
    # time, the participant is not withdrawn (the lease stays theirs: try again).
    try:
        await rt.session(rec.id, "takeover")
    except LeaseBusy:
        raise StoreError("their session on another server did not stop in time; nothing was deleted, try again") from None
    # Stop the session first, so that no row of theirs is written after the delete, and
    # once more after it, in case their page reconnected while the rows were deleted.
    rt.forget(rec.id)
    await run_in_threadpool(deps.store(request).withdraw, rec.id)
    rt.forget(rec.id)


@router.post("/participants/{pid}/withdraw", dependencies=admin_only)
async def withdraw(request: Request, pid: str) -> Response:
    rec = await deps.participant(request, pid)
    try:
        form = small_form(WithdrawForm, await read_form(request))
    except FormBodyError as e:
        return error_page(request, e.status, "Form refused", e.message, f"/admin/participants/{quote(rec.id)}")
    except FormError as e:
        return render(request, "admin_withdraw.html", 422, p=rec, n_samples=0, errors=e.errors)
    if form.confirm != rec.id:
        n = await run_in_threadpool(deps.store(request).sample_count, rec.id)
        why = f"does not match: nothing was deleted. Allowed: {ALLOWED['confirm']} ({rec.id})"
        return render(request, "admin_withdraw.html", 422, p=rec, n_samples=n, values={"confirm": form.confirm}, errors={"confirm": why})
    try:
        await withdraw_participant(request, rec)
    except StoreError as e:
        return error_page(request, 409, "Not withdrawn", str(e), f"/admin/participants/{quote(rec.id)}")
    return RedirectResponse("/admin?done=withdrawn", status_code=303)


@router.api_route("/monitor/{pid}", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def monitor_page(request: Request, pid: str) -> Response:
    rec = await deps.participant(request, pid)
    f = deps.settings(request).field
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
    return render(request, "admin_monitor.html", p=rec, field_json=field_json, trail_seconds=deps.settings(request).trail_seconds,
                  late_warn_ms=LATE_WARN_MS, late_bad_ms=LATE_BAD_MS, missed_bad=MISSED_BAD)  # fmt: skip


@router.api_route("/watch/{pid}", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def watch_page(request: Request, pid: str) -> Response:
    """The participant's field in 3D, live: what they see, and from above (static/client/watch.js)."""
    rec = await deps.participant(request, pid)
    scene = scene_description(deps.settings(request).field).model_dump(mode="json")
    return render(request, "admin_watch.html", p=rec, scene=scene)


@router.api_route("/questionnaire", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def questionnaire_page(request: Request, participant: str = "") -> Response:
    """All answers, or one participant's (?participant=ID), items in the questionnaire's order."""
    store = deps.store(request)
    chosen = participant.strip()
    ids = await run_in_threadpool(lambda: [r.id for r in store.list_participants()])
    if chosen and chosen not in ids:
        chosen = ""
    answers = await run_in_threadpool(store.questionnaire_answers, chosen or None)
    items = _questionnaire_items(request)
    answers = in_questionnaire_order(answers, items)
    conditions = sort_conditions(a["condition"] for a in answers)
    sums: dict[tuple[str, str], list[float]] = {}
    likert = {i.id for i in items if i.kind == "likert"}
    for a in answers:
        if a["item"] in likert and str(a["answer"]).isdigit():
            sums.setdefault((a["item"], a["condition"]), []).append(float(a["answer"]))
    summary = {k: (sum(v) / len(v), len(v)) for k, v in sums.items()}
    return render(request, "admin_questionnaire.html", nav="questionnaire", answers=answers, items=items,
                  conditions=conditions, summary=summary, participant_ids=ids, chosen=chosen)  # fmt: skip


def _questionnaire_items(request: Request) -> list[Any]:
    try:
        return list(deps.settings(request).questionnaire().items)
    except ValueError:
        return []


def in_questionnaire_order(answers: list[dict[str, Any]], items: list[Any]) -> list[dict[str, Any]]:
    """Answers by participant and trial, then in the order the participant saw the items."""
    rank = {it.id: i for i, it in enumerate(items)}
    return sorted(answers, key=lambda a: (a["participant_id"], a["trial"], rank.get(a["item"], len(rank)), a["item"]))


@router.api_route("/export", methods=["GET", "HEAD"], response_class=HTMLResponse, dependencies=admin_only)
async def export_page(request: Request) -> Response:
    store = deps.store(request)

    def counts() -> tuple[int, int, str]:
        return len(store.list_participants()), store.sample_count(), store.integrity_check()

    n_p, n_s, integrity = await run_in_threadpool(counts)
    return render(request, "admin_export.html", nav="export", n_participants=n_p, n_samples=n_s, integrity=integrity,
                  jobs=request.app.state.jobs.state())  # fmt: skip


@router.get("/export.zip", dependencies=admin_only)
async def export_zip(request: Request, pseudonymise: bool = False) -> Response:
    """Built in a worker process (app/web/heavy.py), streamed from a temporary file."""
    safe = request.query_params.get("spreadsheet_safe") == "1"
    name = datetime.now().strftime("hai-export-%Y%m%d-%H%M%S.zip")
    try:
        return await request.app.state.jobs.file("export", build_export, safe, pseudonymise, media_type="application/zip", filename=name)
    except Busy as e:
        page = error_page(request, 503, "Exports are busy", str(e), back="/admin/export")
        page.headers["Retry-After"] = "60"
        return page
