"""The one server process: FastAPI (uvicorn, one worker) with the store and the runtime inside.

Browsers only ever talk to FastAPI: the participant's page draws its own scene
(static/client/), and the replay plays viser's scene recordings in viser's own client,
served as files.
"""

from __future__ import annotations

import asyncio
import logging
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from app.live import Runtime
from app.settings import Settings
from app.store import Store
from app.web import admin, admin_api, admin_replay, admin_studies, metrics, participant, study_pages
from app.web.arrivals import ArrivalLimiter
from app.web.csp import install_headers
from app.web.heavy import Jobs
from app.web.limits import BodyLimit, LoginLimiter
from app.web.pages import STATIC_DIR, install_error_handlers
from app.web.security import require_admin

log = logging.getLogger(__name__)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The FastAPI app; the runtime binds to its loop with the app's lifespan."""
    settings = settings or Settings()
    settings.questionnaire()  # a broken questionnaire file fails at start-up, not after a trial
    store = Store(settings, writer=True)
    if not settings.is_sqlite:  # SQLite's clock is this process's own
        skew = store.clock_skew()
        if abs(skew) > settings.max_clock_skew_s:
            store.close()
            raise ValueError(
                f"this machine's clock is {skew:+.1f} s off the database's ({settings.db_label}); at most "
                f"±{settings.max_clock_skew_s:g} s is allowed, since leases and time-outs compare the two. "
                "Synchronise the clocks (NTP: timedatectl set-ntp true) and start again."
            )
    runtime = Runtime(settings, store)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # The GIL switch interval bounds how long the writer's thread can delay a tick.
        sys.setswitchinterval(0.001)
        runtime.bind(asyncio.get_running_loop())  # with the garbage collector's pacing (app/live/gcpace.py)
        try:
            yield
        finally:
            await runtime.shutdown()
            app.state.jobs.close()
            store.close()

    # No trailing-slash redirects: Starlette builds their Location from the request's Host header.
    app = FastAPI(lifespan=lifespan, docs_url=None, redoc_url=None, openapi_url=None, title="HAI lab", redirect_slashes=False)
    app.state.settings = settings
    app.state.store = store
    app.state.runtime = runtime
    app.state.login_limiter = LoginLimiter(settings.login_per_minute)
    app.state.jobs = Jobs(settings)
    app.state.arrivals = ArrivalLimiter(settings.arrivals_per_minute, settings.study_arrivals_per_minute)
    install_headers(app)
    install_error_handlers(app)
    app.include_router(participant.router)
    app.include_router(study_pages.router)
    app.include_router(admin.router)
    app.include_router(admin_studies.router)
    app.include_router(admin_api.router)
    app.include_router(admin_replay.router)
    app.include_router(metrics.router)
    app.state.metrics_registry = metrics.registry_for(runtime)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.add_middleware(BodyLimit)  # outermost: a body over the cap is refused before anything reads it

    @app.get("/healthz", include_in_schema=False)
    async def healthz() -> JSONResponse:
        # storage: "ok", "degraded" (writes wait in memory) or "unavailable" (trials paused): 503.
        storage = store.storage_state()
        return JSONResponse({"ok": storage != "unavailable", "storage": storage}, status_code=503 if storage == "unavailable" else 200)

    @app.get("/api/runtime/stats", dependencies=[Depends(require_admin)], include_in_schema=False)
    async def runtime_stats() -> JSONResponse:
        from app.web.netguard import GATE
        from app.web.wsguard import WsLimits

        return JSONResponse({**runtime.stats(), "connections": {**GATE.stats(), "ws_floods_closed": WsLimits.closed_floods}})

    @app.post("/api/runtime/stats/reset", dependencies=[Depends(require_admin)], include_in_schema=False)
    async def runtime_stats_reset() -> dict[str, bool]:
        runtime.reset_stats()
        return {"ok": True}

    return app
