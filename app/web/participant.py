"""The participant's pages: /p/{token} (the 3D view), its websockets, the questionnaire, the end.

An unknown token gets a plain 404 page that says nothing about any participant. The token in
the link is the participant's only credential; it is never used as a file name. Where
the participant is comes from their flow (`app.live`), loaded once per server process.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import APIRouter, Request, WebSocket
from fastapi.responses import PlainTextResponse, RedirectResponse, Response
from starlette.concurrency import run_in_threadpool

from app.flow import Lifecycle, Step, StepKind
from app.i18n import LANGUAGES, t
from app.live.keysocket import serve_key_socket
from app.live.leases import LeaseBusy
from app.live.wire import CLOSE_POLICY
from app.schemas import ParticipantRecord
from app.web.client_page import participant_client
from app.web.forms import FormBodyError, parse_form_body, read_body
from app.web.limits import QUESTIONNAIRE_MAX_BYTES
from app.web.pages import templates
from app.web.questionnaire import check_answers, instruments_for
from app.web.study_pages import consent_page, end_page, message, page, study_of

router = APIRouter(tags=["participant"])
EXTERNAL_ID_RE = re.compile(r"^[A-Za-z0-9_.:@-]{1,128}$")


NOT_FOUND = {
    "title": "This link does not work",
    "lines": [
        "The address may be incomplete or mistyped (links are long: copy the whole of it), or the link is no longer valid.",
        "Please check the link you were given, or ask the experimenter for a new one.",
    ],
}


def _not_found(request: Request | None = None) -> Response:
    if request is None or "text/html" not in request.headers.get("accept", ""):
        return PlainTextResponse("Not found: " + NOT_FOUND["lines"][1], status_code=404)
    return templates.TemplateResponse(request, "participant_message.html", NOT_FOUND, status_code=404)


@router.get("/", include_in_schema=False)
async def home(request: Request) -> Response:
    """What someone sees at the bare address: where participants and experimenters go."""
    return templates.TemplateResponse(
        request,
        "participant_message.html",
        {
            "title": "Human-robot interaction study",
            "lines": ["If you take part in the study, please open the personal link you were given."],
            "link": "/admin",
            "link_text": "Experimenter page",
        },
    )


@router.get("/favicon.ico", include_in_schema=False)
async def favicon() -> Response:
    return Response(FAVICON, media_type="image/svg+xml", headers={"Cache-Control": "max-age=86400"})


FAVICON = (
    b'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 16 16"><rect width="16" height="16" rx="3" fill="#2456c7"/>'
    b'<circle cx="8" cy="6" r="2.5" fill="#fff"/><rect x="4.5" y="9" width="7" height="5" rx="1" fill="#fff"/></svg>'
)


async def _participant(request_or_ws: Request | WebSocket, token: str) -> ParticipantRecord | None:
    return await run_in_threadpool(request_or_ws.app.state.store.participant_by_token, token)


def _step(request: Request, rec: ParticipantRecord) -> Step:
    """Where the participant is: their live flow if loaded here, else the stored step."""
    return Step.parse(request.app.state.runtime.current_step(rec.id) or rec.step)


def _lifecycle(request: Request, rec: ParticipantRecord) -> Lifecycle:
    """The stored lifecycle, or the live flow's if it is further on (its operations may still be queued)."""
    s = request.app.state.runtime.loaded(rec.id)
    stored = Lifecycle(rec.lifecycle)
    if s is None or stored.final:
        return stored
    return s.flow.lifecycle


@router.get("/p/{token}", include_in_schema=False)
async def participant_view(request: Request, token: str, external_id: str | None = None) -> Response:
    rec = await _participant(request, token)
    if rec is None:
        return _not_found(request)
    store = request.app.state.store
    if external_id and EXTERNAL_ID_RE.match(external_id) and not rec.external_id:
        store.set_external_id(rec.id, external_id)  # queued for the writer: never waits
    lang = request.query_params.get("lang")
    if lang in LANGUAGES and lang != rec.lang:
        await run_in_threadpool(store.set_lang, rec.id, lang)
        request.app.state.runtime.set_language(rec.id, lang)
        rec = rec.model_copy(update={"lang": lang})
    step = _step(request, rec)
    life = _lifecycle(request, rec)
    if life is not Lifecycle(rec.lifecycle):
        rec = rec.model_copy(update={"lifecycle": str(life)})
    if life is Lifecycle.TIMED_OUT or step.kind is StepKind.END:
        return await end_page(request, rec)
    if step.kind is StepKind.CONSENT:
        return await consent_page(request, rec)
    if step.kind is StepKind.QUESTIONNAIRE:
        return RedirectResponse(f"/p/{token}/questionnaire/{step.trial}", status_code=303)
    return participant_client(request, rec.lang)


def _too_many(ws: WebSocket, kind: str, token: str) -> bool:
    """Connection attempts per token are rate-limited (before the token is even looked up)."""
    return not ws.app.state.runtime.connects.allow(f"{kind}:{token[:64]}")


TAB_RE = re.compile(r"^[0-9a-f]{8,32}$")


def _tab(tab: str | None) -> str:
    return tab if tab and TAB_RE.match(tab) else ""


async def refuse(ws: WebSocket) -> None:
    """Close before accepting: the browser sees the handshake fail (HTTP 403)."""
    await ws.close(code=CLOSE_POLICY)


async def _socket_participant(ws: WebSocket, kind: str, token: str) -> ParticipantRecord | None:
    """The participant a websocket's token names; None (the socket refused) when connecting too
    often or for an unknown token."""
    if _too_many(ws, kind, token) or (rec := await _participant(ws, token)) is None:
        await refuse(ws)
        return None
    return rec


@router.websocket("/p/{token}/ws")
async def participant_keys(ws: WebSocket, token: str, tab: str | None = None) -> None:
    rec = await _socket_participant(ws, "ws", token)
    if rec is None:
        return
    await serve_key_socket(ws.app.state.runtime, ws, rec, _tab(tab))


@router.get("/p/{token}/elsewhere", include_in_schema=False)
async def opened_elsewhere(request: Request, token: str) -> Response:
    """Where a taken-over tab goes: it leaves the experiment's page, which would reconnect."""
    rec = await _participant(request, token)
    if rec is None:
        return _not_found(request)
    lang = rec.lang
    return message(request, lang, t("takeover.title", lang), [t("takeover.1", lang), t("takeover.2", lang)], token=rec.token,
                   link=f"/p/{token}", link_text=t("link.continue_here", lang))  # fmt: skip


async def _questionnaire_page(
    request: Request, rec: ParticipantRecord, trial: int, errors: list[str], values: dict[str, str], status: int = 200
) -> Response:
    shown = instruments_for(request.app.state.settings, await study_of(request, rec), rec.lang)
    title = shown[0].rendered.title if len(shown) == 1 else t("questionnaire.title", rec.lang)
    return page(request, "participant_questionnaire.html", rec.lang, status, title=title, shown=shown, trial=trial,
                n_trials=len(rec.conditions), errors=errors, values=values, token=rec.token,
                action=f"/p/{rec.token}/questionnaire/{trial}")  # fmt: skip


@router.get("/p/{token}/questionnaire/{trial}", include_in_schema=False)
async def questionnaire_form(request: Request, token: str, trial: int) -> Response:
    rec = await _participant(request, token)
    if rec is None:
        return _not_found(request)
    session = await _session_here(request, rec.id)
    if session is None or session.flow.questionnaire_state(trial) != "due":
        return RedirectResponse(f"/p/{token}", status_code=303)
    return await _questionnaire_page(request, rec, trial, [], {})


@router.post("/p/{token}/questionnaire/{trial}", include_in_schema=False)
async def questionnaire_submit(request: Request, token: str, trial: int) -> Response:
    rec = await _participant(request, token)
    if rec is None:
        return _not_found(request)
    st = request.app.state
    # The step first, then the body (only a small urlencoded form): nothing is read for a
    # participant who is not at this questionnaire.
    session = await _session_here(request, rec.id)
    state = session.flow.questionnaire_state(trial) if session is not None else "not due"
    if state == "done":
        return _already_submitted(request, rec)
    if state != "due":
        return RedirectResponse(f"/p/{token}", status_code=303)
    try:
        values = parse_form_body(await read_body(request, QUESTIONNAIRE_MAX_BYTES), request.headers.get("content-type", ""))
    except FormBodyError as e:
        return await _questionnaire_page(request, rec, trial, [e.message], {}, e.status)
    shown = instruments_for(st.settings, await study_of(request, rec), rec.lang)
    answers, errors = check_answers(values, shown, rec.lang)
    if errors:
        return await _questionnaire_page(request, rec, trial, errors, values, 400)
    stored = await st.runtime.submit_questionnaire(rec.id, trial, answers)
    if stored is None:
        lang = rec.lang
        return message(request, lang, t("saving.title", lang), [t("saving.1", lang), t("saving.2", lang)], 503, token=rec.token,
                       link=f"/p/{token}", link_text=t("link.continue", lang))  # fmt: skip
    if not stored:
        return _already_submitted(request, rec)
    return RedirectResponse(f"/p/{token}", status_code=303)


async def _session_here(request: Request, pid: str) -> Any:
    """The participant's session on this server; None if another server keeps them (the page
    then goes back to the link, whose key socket shows why)."""
    try:
        return await request.app.state.runtime.session(pid)
    except LeaseBusy:
        return None


def _already_submitted(request: Request, rec: ParticipantRecord) -> Response:
    lang = rec.lang
    return message(request, lang, t("already.title", lang), [t("already.1", lang)], 409, token=rec.token,
                   link=f"/p/{rec.token}", link_text=t("link.continue", lang))  # fmt: skip
