"""`hai serve`'s app under uvicorn in a thread of the test process, on loopback ports.

For the storage fault tests: the test reaches the server's own database engine to inject
a fault at the SQLite layer (`SqliteFull`). Everything else is as in `hai serve`: the
same `create_app`, a real uvicorn on a real port, a real SQLite file, strict loop guard.
The helpers (`add_participant`, `query`, `live`, ...) are `ServerProcess`'s.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import httpx
import uvicorn
from sqlalchemy import Engine, event

from app.cli.serve import uvicorn_config
from app.settings import Settings
from app.web import create_app
from hai_server import ADMIN_TOKEN, ServerProcess


class InProcessServer(ServerProcess):
    """`as_served`: uvicorn with `hai serve`'s protocols and budgets (app/cli/serve.py's
    `uvicorn_config`); otherwise uvicorn's own, which the fault tests need no more than."""

    def __init__(self, data_dir: Path, as_served: bool = False, **settings: Any):
        super().__init__(data_dir)
        self.settings = Settings(
            data=data_dir,
            port=self.port,
            admin_token=ADMIN_TOKEN,
            base_url=self.base_url,
            strict_loop=True,
            **settings,
        )
        self.app = create_app(self.settings)
        if as_served:
            config = uvicorn_config(self.app, self.settings)
        else:
            config = uvicorn.Config(self.app, host="127.0.0.1", port=self.port, log_level="warning", lifespan="on",
                                    ws_max_size=1 << 20, ws_per_message_deflate=False, access_log=False)  # fmt: skip
        self.uvicorn = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.uvicorn.run, name="uvicorn", daemon=True)

    @property
    def store(self) -> Any:
        return self.app.state.store

    def start(self, timeout: float = 30.0) -> InProcessServer:
        self.thread.start()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                httpx.get(self.base_url + "/healthz", timeout=1.0)
                return self
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("the in-process server did not come up")

    def stop(self) -> None:
        self.uvicorn.should_exit = True
        self.thread.join(20)

    def healthz(self) -> dict[str, Any]:
        return httpx.get(self.base_url + "/healthz", timeout=5).json()


class SqliteFull:
    """A full disk, as SQLite sees it: ``PRAGMA max_page_count`` set to the file's current
    size on every connection the writer takes, so the next page it needs fails with
    SQLITE_FULL ("database or disk is full"), the same error code from the same write path
    as a filesystem out of space. Switched off, the limit goes back to SQLite's default."""

    def __init__(self, engine: Engine) -> None:
        self.on = False
        event.listen(engine, "checkout", self._checkout)

    def _checkout(self, dbapi_conn: Any, _record: Any, _proxy: Any) -> None:
        cur = dbapi_conn.cursor()
        try:
            if self.on:
                n = cur.execute("PRAGMA page_count").fetchone()[0]
                cur.execute(f"PRAGMA max_page_count = {int(n)}")
            else:
                cur.execute("PRAGMA max_page_count = 1073741823")
        finally:
            cur.close()
