"""The participant's pages: /p/{token} (the 3D view), its websockets, the questionnaire, the end.

An unknown token gets a bare 404 that says nothing about any participant. The token in
the link is the participant's only credential; it is never used as a file name.
"""

from __future__ import annotations

import functools
import gzip
import re
from pathlib import Path

from fastapi import APIRouter, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import PlainTextResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates

from app.proxy import proxy_to_viser, refuse
from app.schemas import ParticipantRecord, QuestionnaireSubmission
from app.settings import Settings

router = APIRouter(tags=["participant"])
TEMPLATES = Jinja2Templates(directory=str(Path(__file__).resolve().parent.parent / "templates"))
EXTERNAL_ID_RE = re.compile(r"^[A-Za-z0-9_.:@-]{1,128}$")
ASSET_VERSION = "1"


def _viser_index() -> Path:
    import viser

    return Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"


@functools.lru_cache(maxsize=1)
def participant_page() -> tuple[bytes, bytes]:
    """viser's client page with our script and style first in <head>: (plain, gzipped).

    The page is the same for every participant (the script reads the token from the
    URL), so it is built and compressed once.
    """
    html = _viser_index().read_text(encoding="utf-8")
    inject = (
        f'<link rel="stylesheet" href="/static/participant.css?v={ASSET_VERSION}">'
        f'<script src="/static/participant.js?v={ASSET_VERSION}"></script>'
    )
    m = re.search(r"<head[^>]*>", html)
    if m is None:
        raise RuntimeError(f"{_viser_index()}: no <head> to inject the participant script into")
    html = html[: m.end()] + inject + html[m.end() :]
    html = html.replace("<title>Viser</title>", "<title>Experiment</title>")
    raw = html.encode("utf-8")
    return raw, gzip.compress(raw, compresslevel=9)


def _not_found() -> Response:
    return PlainTextResponse("Not found", status_code=404)


def _participant(request_or_ws: Request | WebSocket, token: str) -> ParticipantRecord | None:
    return request_or_ws.app.state.store.participant_by_token(token)


@router.get("/p/{token}", include_in_schema=False)
async def participant_view(request: Request, token: str, external_id: str | None = None) -> Response:
    rec = _participant(request, token)
    if rec is None:
        return _not_found()
    if external_id and EXTERNAL_ID_RE.match(external_id) and not rec.external_id:
        request.app.state.store.set_external_id(rec.id, external_id)
    step = request.app.state.runtime.current_step(rec.id) or rec.step
    if step.startswith("questionnaire:"):
        return RedirectResponse(f"/p/{token}/questionnaire/{step.split(':', 1)[1]}", status_code=303)
    if step == "end":
        return TEMPLATES.TemplateResponse(request, "participant_end.html", {"title": "Thank you"})
    raw, gz = participant_page()
    headers = {"Cache-Control": "no-store", "Vary": "Accept-Encoding"}
    if "gzip" in request.headers.get("accept-encoding", ""):
        return Response(gz, media_type="text/html; charset=utf-8", headers={**headers, "Content-Encoding": "gzip"})
    return Response(raw, media_type="text/html; charset=utf-8", headers=headers)


@router.websocket("/p/{token}/ws")
async def participant_keys(ws: WebSocket, token: str) -> None:
    rec = _participant(ws, token)
    if rec is None:
        await refuse(ws)
        return
    await ws.app.state.runtime.key_socket(ws, rec)


@router.websocket("/p/{token}/viser")
async def participant_viser(ws: WebSocket, token: str) -> None:
    rec = _participant(ws, token)
    if rec is None:
        await refuse(ws)
        return
    st = ws.app.state
    session = st.runtime.session_for(rec)
    if st.settings.second_tab == "refuse" and session.proxy_close is not None:
        await refuse(ws)  # the first tab keeps its view; viser's client retries later
        return
    await proxy_to_viser(ws, runtime=st.runtime, settings=st.settings, viser_port=st.viser_port, participant_id=rec.id)


@router.websocket("/viser")
async def experimenter_viser(ws: WebSocket, token: str | None = None) -> None:
    """The plain viser view for the experimenter (admin token or session cookie)."""
    from app.security import SESSION_COOKIE, is_admin_token, is_valid_session

    settings: Settings = ws.app.state.settings
    ok = is_admin_token(settings, token) if token else is_valid_session(settings, ws.cookies.get(SESSION_COOKIE))
    if not ok:
        await refuse(ws)
        return
    st = ws.app.state
    await proxy_to_viser(ws, runtime=st.runtime, settings=settings, viser_port=st.viser_port, participant_id=None)


def _questionnaire_context(request: Request, rec: ParticipantRecord, trial: int, errors: list[str], values: dict[str, str]) -> dict:
    cfg = request.app.state.settings.questionnaire()
    return {
        "title": cfg.title,
        "q": cfg,
        "trial": trial,
        "n_trials": len(rec.conditions),
        "errors": errors,
        "values": values,
        "action": f"/p/{rec.token}/questionnaire/{trial}",
    }


@router.get("/p/{token}/questionnaire/{trial}", include_in_schema=False)
async def questionnaire_form(request: Request, token: str, trial: int) -> Response:
    rec = _participant(request, token)
    if rec is None:
        return _not_found()
    if request.app.state.runtime.current_step(rec.id) != f"questionnaire:{trial}":
        return RedirectResponse(f"/p/{token}", status_code=303)
    return TEMPLATES.TemplateResponse(request, "participant_questionnaire.html", _questionnaire_context(request, rec, trial, [], {}))


@router.post("/p/{token}/questionnaire/{trial}", include_in_schema=False)
async def questionnaire_submit(request: Request, token: str, trial: int) -> Response:
    rec = _participant(request, token)
    if rec is None:
        return _not_found()
    form = await request.form()
    values = {k: str(v)[:6000] for k, v in form.items() if isinstance(v, str)}
    st = request.app.state
    if st.store.questionnaire_submitted(rec.id, trial):
        return TEMPLATES.TemplateResponse(
            request, "participant_message.html",
            {"title": "Already submitted", "lines": ["Your answers for this part were already saved; they cannot be changed."],
             "link": f"/p/{token}", "link_text": "Continue"},
            status_code=409,
        )
    if st.runtime.current_step(rec.id) != f"questionnaire:{trial}":
        return RedirectResponse(f"/p/{token}", status_code=303)
    try:
        sub = QuestionnaireSubmission.from_form(values, st.settings.questionnaire())
    except ValueError as e:
        ctx = _questionnaire_context(request, rec, trial, str(e).split("; "), values)
        return TEMPLATES.TemplateResponse(request, "participant_questionnaire.html", ctx, status_code=400)
    # In a thread: it waits for the sample writer, which must not stall the tick loop.
    if not await run_in_threadpool(st.store.submit_questionnaire, rec.id, trial, sub.answers):
        return TEMPLATES.TemplateResponse(
            request, "participant_message.html",
            {"title": "Already submitted", "lines": ["Your answers for this part were already saved; they cannot be changed."],
             "link": f"/p/{token}", "link_text": "Continue"},
            status_code=409,
        )
    st.runtime.refresh(rec.id)
    return RedirectResponse(f"/p/{token}", status_code=303)
