"""The experimenter's Replay page of one trial, from the live database (app/replay).

The page frames viser's own client twice (first person, top-down), each playing the
trial's viser recording (app/replay/recording.py); static/replay3d.js keeps both at the
page's timeline. Everything here is behind the experimenter's login: the page, the player
and the recordings; the player may be framed by our own pages only.
"""

from __future__ import annotations

from typing import Annotated
from urllib.parse import quote

from fastapi import APIRouter, Depends, Path, Request
from fastapi.responses import HTMLResponse, Response
from starlette.concurrency import run_in_threadpool

from app.replay import VIEWS, View
from app.replay.page import render
from app.replay.trace import Trace, TraceError, trial_trace
from app.web import deps
from app.web.csp import REPLAY_PAGE_CSP, viser_page_csp
from app.web.heavy import Busy, build_recording
from app.web.pages import error_page
from app.web.security import require_admin
from app.web.viser_page import viser_index

router = APIRouter(prefix="/admin", tags=["admin"])

PLAYER = "/admin/replay-player"
#: A trial number as the database can hold it: 99999999999999999999 overflowed SQLite's integer (a 500).
TrialNumber = Annotated[int, Path(ge=0, le=1_000_000)]


async def _trace(request: Request, pid: str, trial: int) -> Trace:
    rec = await deps.participant(request, pid)
    store = deps.store(request)

    def load() -> Trace:
        f = store.trial_frames(rec.id, trial)
        return trial_trace(f["samples"], f["trials"], store.meta()["config"], rec.id, trial)

    return await run_in_threadpool(load)


def _player_url(pid: str, trial: int, view: View) -> str:
    recording = f"/admin/participants/{quote(pid, safe='')}/replay/{trial}/{view}.viser"
    return f"{PLAYER}?playbackPath={quote(recording, safe='/')}"


@router.get("/participants/{pid}/replay/{trial}", dependencies=[Depends(require_admin)], response_class=HTMLResponse)
async def replay_page(request: Request, pid: str, trial: TrialNumber) -> HTMLResponse:
    try:
        trace = await _trace(request, pid, trial)
    except TraceError as e:
        return error_page(request, 404, "No such trial", str(e))  # type: ignore[return-value]
    frames = (_player_url(trace.participant_id, trial, "first-person"), _player_url(trace.participant_id, trial, "top-down"))
    page = render(trace, offline=False, viser_frames=frames)
    return HTMLResponse(page, headers={"Content-Security-Policy": REPLAY_PAGE_CSP})


@router.get("/participants/{pid}/replay/{trial}/{view}.viser", dependencies=[Depends(require_admin)])
async def replay_recording(request: Request, pid: str, trial: TrialNumber, view: str) -> Response:
    if view not in VIEWS:
        return error_page(request, 404, "No such view", f"{view!r}: one of {', '.join(VIEWS)}")  # type: ignore[return-value]
    rec = await deps.participant(request, pid)
    try:  # built in a worker process (app/web/heavy.py), streamed from a temporary file
        return await request.app.state.jobs.file("recording", build_recording, rec.id, trial, view, media_type="application/octet-stream")
    except TraceError as e:
        return error_page(request, 404, "No such trial", str(e))  # type: ignore[return-value]
    except Busy as e:
        page = error_page(request, 503, "Replays are busy", str(e))
        page.headers["Retry-After"] = "30"
        return page


@router.get("/replay-player", dependencies=[Depends(require_admin)], response_class=HTMLResponse)
async def replay_player() -> HTMLResponse:
    """viser's client, which plays the recording named by its ?playbackPath= (no websocket)."""
    page = await run_in_threadpool(viser_index().read_bytes)
    headers = {"Content-Security-Policy": viser_page_csp("'self'"), "X-Frame-Options": "SAMEORIGIN"}
    return HTMLResponse(page, headers=headers)
