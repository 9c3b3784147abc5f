"""`hai serve`: the experiment server, FastAPI in one process.

`hai participant`, `hai export` and `hai bench` work on the same data folder while it
runs (SQLite WAL with a busy timeout), or on the same PostgreSQL database, which several
servers may share (docs/DEPLOYMENT.md); the server reads participants from the database
when they first open their link, so new ones work without a restart.
"""

from __future__ import annotations

import faulthandler
import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from app.cli.address import remove_address, write_address
from app.cli.common import DATA_OPT, DB_URL_OPT, fail, load_settings

if TYPE_CHECKING:
    import uvicorn

    from app.settings import Settings

#: `hai serve`'s exit status when another server holds the data folder (scripts rely on it).
EXIT_FOLDER_BUSY = 3
#: Connections accepted per turn of the event loop (and the kernel's queue of the rest).
ACCEPT_BATCH = 64


def serve(
    host: str | None = typer.Option(None, help="address to listen on (default 127.0.0.1)"),
    port: int | None = typer.Option(None, help="HTTP port (default 8000)"),
    data: Path | None = DATA_OPT,
    base_url: str | None = typer.Option(None, "--base-url", help="what participant links start with"),
    database_url: str | None = DB_URL_OPT,
) -> None:
    """Run the experiment server: FastAPI in one process, one worker."""
    from app.settings import UnsafeBindError, check_bind

    settings = load_settings(host=host, port=port, data=data, base_url=base_url, database_url=database_url)
    try:
        check_bind(settings)
    except UnsafeBindError as e:
        fail(str(e))
    # The server's own imports (about a second) only once the address is allowed: a refusal is quick.
    import uvicorn

    from app.settings import resolve_admin_token
    from app.store.folder_lock import DatabaseLock, FolderBusy, FolderLock
    from app.web import create_app
    from app.web.redact import redact_tokens

    lock = FolderLock(settings.data)
    db_lock = DatabaseLock(settings.db_path) if settings.is_sqlite else None
    try:
        lock.acquire({"url": settings.public_base_url})
        if db_lock is not None:
            db_lock.acquire({"url": settings.public_base_url})
    except FolderBusy as e:
        lock.release()
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(EXIT_FOLDER_BUSY) from None
    token = resolve_admin_token(settings)
    from sqlalchemy.exc import OperationalError

    try:
        app = create_app(settings)
    except ValueError as e:
        fail(str(e))
    except OperationalError as e:
        fail(f"cannot reach the database {settings.db_label}: {str(e.orig).strip().splitlines()[0]}")
    base = settings.public_base_url
    write_address(settings.data, base)  # the links `hai study add` & co. print (app/cli/address.py)
    where = settings.data.resolve() if settings.is_sqlite else settings.db_label
    typer.echo(f"HAI lab server on {base}  (data: {where})")
    typer.echo(f"Experimenter page: {base}/admin")
    if token.source == "env":
        typer.echo(
            "Experimenter token: from HAI_ADMIN_TOKEN_FILE" if settings.admin_token_file else "Experimenter token: from HAI_ADMIN_TOKEN"
        )
    else:
        # Not the token itself: this line goes to the service's log (journald), readable by more people.
        where = "generated now and kept in" if token.source == "generated" else "kept in"
        typer.echo(f"Experimenter token: {where} {(settings.data / 'admin_token').resolve()} (readable by this user only)")
    typer.echo("Participant links: `hai participant add ID` or the experimenter page.")
    sys.stdout.flush()
    _log_events()
    config = uvicorn_config(app, settings)
    redact_tokens()  # uvicorn's websocket lines name the path, which carries a participant's token
    # A fatal signal (SIGBUS from SQLite's memory-mapped WAL index when the folder turns
    # immutable, docs/RELIABILITY.md) cannot be survived, but must say what happened.
    faulthandler.enable()
    try:
        uvicorn.Server(config).run()
    finally:
        if db_lock is not None:
            db_lock.release()
        remove_address(settings.data)
        lock.release()


def uvicorn_config(app: Any, settings: Settings) -> uvicorn.Config:
    """uvicorn as `hai serve` runs it: every connection and websocket frame against a budget."""
    import uvicorn

    from app.web.netguard import GuardedHttpProtocol, configure
    from app.web.wsguard import GuardedWebSocketProtocol, configure_ws

    configure(
        settings.max_connections,
        settings.connections_per_address,
        settings.trusted_proxies,
        settings.header_timeout_s,
        settings.body_timeout_s,
    )
    configure_ws(
        settings.ws_frames_per_s, settings.ws_frame_burst, settings.ws_bytes_per_s, settings.ws_byte_burst, settings.ws_frame_close_after_s
    )
    return uvicorn.Config(
        app,
        # Every connection and every websocket frame against a budget (docs/RELIABILITY.md, Connections).
        http=GuardedHttpProtocol,
        ws=GuardedWebSocketProtocol,
        forwarded_allow_ips=settings.trusted_proxies,
        # asyncio accepts up to `backlog` connections in one callback of the loop and sets them all
        # up in its next turn: 2,048 (uvicorn's default) at once cost the ticks 150 ms.
        backlog=ACCEPT_BATCH,
        host=settings.host,
        port=settings.port,
        workers=1,
        reload=False,
        loop=settings.event_loop,
        # uvicorn's own lines at HAI_LOG_LEVEL (default warning); its websocket lines name the
        # path, whose token `redact_tokens` masks.
        log_level=os.environ.get("HAI_LOG_LEVEL", "warning").lower(),
        ws_max_size=1 << 20,  # a hard cap per websocket message; the handlers have tighter ones
        # The page's messages are tiny: deflate only costs CPU.
        ws_per_message_deflate=False,
        ws_ping_interval=10.0,
        ws_ping_timeout=10.0,
        lifespan="on",
        access_log=False,
    )


def _log_events() -> None:
    """The server's own log lines (app.*: participants' events, faults) to stderr, with the time.

    HAI_LOG_LEVEL sets their level (default info) and uvicorn's (default warning); uvicorn's
    access log stays off because participant links carry their token in the path.
    """
    level = os.environ.get("HAI_LOG_LEVEL", "info").upper()
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%Y-%m-%d %H:%M:%S"))
    root = logging.getLogger("app")
    root.setLevel(level if level in logging.getLevelNamesMapping() else "INFO")
    root.addHandler(handler)
    root.propagate = False


def register(app: typer.Typer) -> None:
    app.command("serve")(serve)
