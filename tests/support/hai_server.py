"""A real `hai serve` subprocess for the tests, with helpers for its CLI and database."""

from __future__ import annotations

import json
import os
import random
import shlex
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from app.chromium import CHROMIUM_ARGS  # noqa: F401 (re-exported to conftest: one list of the flags this machine's Chromium needs)

REPO = Path(__file__).resolve().parents[2]
HAI = [str(Path(sys.executable).with_name("hai"))]
ADMIN_TOKEN = "test-admin-token-0123456789abcdef"


def niced_chromium(folder: Path, chromium: str) -> Path:
    """A launcher running Chromium below the server under test.

    Software WebGL keeps both cores of the test machine busy; at equal priority it
    delays the server's 20 Hz loop by tens of ms. In a lab the participant's browser
    runs on its own computer, so this keeps the test about the server. As root the server
    runs at nice -10 (`_raise_priority`) and Chromium at 0, level with the test processes:
    setpriv drops CAP_SYS_NICE, with which Chromium raised its GPU and compositor threads
    to -8, beside the server (a nice of 15 did not hold either: it reset most threads to 0).
    Not root, the server cannot rise, so Chromium goes down to 15.
    """
    path = folder / "chromium"
    root = os.geteuid() == 0 and shutil.which("setpriv")
    lower = "setpriv --bounding-set -sys_nice --inh-caps -sys_nice" if root else "nice -n 15"
    path.write_text(f'#!/bin/sh\nexec {lower} {shlex.quote(chromium)} "$@"\n')
    path.chmod(0o755)
    return path


_HANDED_OUT: set[int] = set()


def free_port() -> int:
    """A free loopback port below Linux's ephemeral range (32768-60999), never the same twice
    in a session. A port from bind(0) comes from that range, and between this check and the
    server's bind an outgoing connection (a client, PostgreSQL) could take it: the server
    then failed to start with "address already in use". Under pytest-xdist each worker
    draws from its own slice of the range, so two workers never hand out the same port."""
    rng = random.Random()
    lo, hi = _port_range()
    for _ in range(200):
        port = rng.randint(lo, hi)
        if port in _HANDED_OUT:
            continue
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        _HANDED_OUT.add(port)
        return port
    raise RuntimeError(f"no free loopback port in {lo}-{hi}")


def _port_range(lo: int = 20000, hi: int = 32000) -> tuple[int, int]:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")  # gw0, gw1, ... under pytest-xdist
    if not worker.startswith("gw"):
        return lo, hi
    n = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    size = (hi - lo) // n
    k = int(worker[2:]) % n
    return lo + k * size, lo + (k + 1) * size - 1


SERVER_NICE = -10


def _raise_priority() -> None:
    """Run the server above the test machine's other work, as on a lab's own server.

    This 2-core machine is shared with other test runs and the browser's software
    renderer; at equal priority they delay the 20 Hz loop by tens of ms. Without the
    permission (not root) the server simply runs at normal priority.
    """
    try:
        os.setpriority(os.PRIO_PROCESS, 0, SERVER_NICE)
    except OSError:
        pass


@dataclass
class Participant:
    id: str
    link: str

    @property
    def token(self) -> str:
        return self.link.rstrip("/").rsplit("/", 1)[1]

    @property
    def path(self) -> str:
        return f"/p/{self.token}"


class ServerProcess:
    """A running `hai serve` subprocess and helpers around its data folder."""

    def __init__(self, data_dir: Path, env_extra: dict[str, str] | None = None, database_url: str | None = None,
                 hai: list[str] | None = None, cwd: Path | None = None):  # fmt: skip
        # hai, cwd: another install's `hai`, run from outside the checkout (tests/deploy/test_wheel.py).
        self.hai = hai or HAI
        self.cwd = cwd or REPO
        self.data_dir = data_dir
        self.database_url = database_url  # None: the SQLite file in the data folder
        self.port = free_port()
        self.admin_token = ADMIN_TOKEN
        self.base_url = f"http://127.0.0.1:{self.port}"
        self.ws_url = f"ws://127.0.0.1:{self.port}"
        self.env = {
            **os.environ,
            "HAI_ADMIN_TOKEN": ADMIN_TOKEN,
            "HAI_BASE_URL": self.base_url,
            "HAI_DATA": str(data_dir),
            # Every server test is also a test that no database call runs on the event loop:
            # one would raise there (and show in /api/runtime/stats as store_calls_on_loop).
            "HAI_STRICT_LOOP": "1",
            # The suite's fuzzers send thousands of wrong tokens from one address; the login
            # limit itself is tested on a server of its own (tests/web/test_limits.py).
            "HAI_LOGIN_PER_MINUTE": "1000000",
            # ... and many arrivals on a study link from 127.0.0.1 (the arrival limits: tests/web/test_study_link.py).
            "HAI_ARRIVALS_PER_MINUTE": "1000000",
            "HAI_STUDY_ARRIVALS_PER_MINUTE": "1000000",
            **(env_extra or {}),
        }
        self.env.pop("HAI_DATABASE_URL", None)
        if database_url is not None:
            self.env["HAI_DATABASE_URL"] = database_url
        if "HAI_CONFIG" not in (env_extra or {}):
            self.env.pop("HAI_CONFIG", None)
        self.proc: subprocess.Popen[bytes] | None = None
        self.log_path = data_dir.parent / f"serve-{self.port}.log"

    # --- lifecycle ---------------------------------------------------------------------

    def start(self, timeout: float = 120.0) -> ServerProcess:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(
            [*self.hai, "serve", "--port", str(self.port), "--data", str(self.data_dir)],
            cwd=self.cwd,
            env=self.env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=_raise_priority,
        )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"hai serve exited with {self.proc.returncode}:\n{self.log()}")
            try:
                if httpx.get(self.base_url + "/healthz", timeout=1.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"hai serve did not come up in {timeout} s:\n{self.log()}")

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-5000:]
        except OSError:
            return ""

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc = None

    def kill(self) -> float:
        """SIGKILL (no clean-up at all); returns the wall time of the kill."""
        assert self.proc is not None
        t = time.time()
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)
        self.proc = None
        return t

    # --- the CLI and the data ----------------------------------------------------------

    def cli(self, *args: str, check: bool = True, timeout: float = 60) -> subprocess.CompletedProcess[str]:
        """`hai ARGS` with this server's environment. Our own `hai` runs in this process
        (`cli_in_process`); another install's (the wheel test's) as a command."""
        if self.hai == HAI and self.cwd == REPO:
            r = cli_in_process(args, self.env)
        else:
            r = subprocess.run([*self.hai, *args], cwd=self.cwd, env=self.env, capture_output=True, text=True, timeout=timeout)
        if check and r.returncode != 0:
            raise AssertionError(f"hai {' '.join(args)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
        return r

    def add_participant(self, participant_id: str, *args: str) -> Participant:
        """`hai participant add ID ARGS...` against this server's data folder."""
        r = self.cli("participant", "add", participant_id, "--data", str(self.data_dir), *args)
        link = r.stdout.strip().splitlines()[0]
        assert link.startswith(self.base_url + "/p/"), r.stdout
        return Participant(participant_id, link)

    def db(self) -> sqlite3.Connection:
        assert self.database_url is None, "db() is the SQLite file; use query() on PostgreSQL"
        conn = sqlite3.connect(self.data_dir / "hai.sqlite3", timeout=10)
        conn.row_factory = sqlite3.Row
        return conn

    def query(self, sql: str, params: tuple[Any, ...] = ()) -> list[Any]:
        """Rows (by index and by column name) of `sql` with ``?`` placeholders, on either back end."""
        return query(self.data_dir, self.database_url, sql, params)

    def integrity(self) -> str:
        if self.database_url is None:
            return str(self.query("PRAGMA integrity_check")[0][0])
        failures = self.query("SELECT coalesce(checksum_failures, 0) FROM pg_stat_database WHERE datname = current_database()")
        return "ok" if not failures[0][0] else f"{failures[0][0]} checksum failures"

    def samples(self, participant_id: str) -> list[Any]:
        return self.query("SELECT * FROM samples WHERE participant_id = ? ORDER BY phase, trial, tick", (participant_id,))

    def live(self, participant_id: str) -> dict[str, Any]:
        """The experimenter's live snapshot (runtime.live through /admin/api/live)."""
        r = httpx.get(f"{self.base_url}/admin/api/live/{participant_id}", headers={"Authorization": f"Bearer {self.admin_token}"})
        r.raise_for_status()
        return json.loads(r.text)

    def stats(self) -> dict[str, Any]:
        r = httpx.get(self.base_url + "/api/runtime/stats", headers={"Authorization": f"Bearer {self.admin_token}"})
        r.raise_for_status()
        return json.loads(r.text)


def cli_in_process(args: tuple[str, ...], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """`hai ARGS` through the very Typer app the `hai` command runs, in this process, with
    `env`'s HAI_* variables (and no others of ours): the same options, validation, store and
    output, without starting an interpreter and importing the whole app (a second or more
    on the test machine, for each of the suite's ~200 calls)."""
    from typer.testing import CliRunner

    from app.cli.main import app

    ours = {k: v for k, v in env.items() if k.startswith("HAI_")}
    ours |= {k: None for k in os.environ if k.startswith("HAI_") and k not in ours}
    res = CliRunner().invoke(app, list(args), env=ours)
    err = res.stderr
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        err += "".join(traceback.format_exception(res.exception))
    return subprocess.CompletedProcess(["hai", *args], res.exit_code, res.stdout, err)


class PgRow(dict):
    """A PostgreSQL row readable like sqlite3.Row: by column name and by position."""

    def __init__(self, names: list[str], values: tuple[Any, ...]):
        super().__init__(zip(names, values))
        self._values = values

    def __getitem__(self, k: Any) -> Any:
        return self._values[k] if isinstance(k, int) else super().__getitem__(k)

    def __eq__(self, other: object) -> bool:
        return tuple(self._values) == tuple(other) if not isinstance(other, dict) else dict.__eq__(self, other)

    def __iter__(self):  # type: ignore[override]
        return iter(self._values)

    def keys(self):  # type: ignore[override]
        return list(dict.keys(self))


def query(data_dir: Path, database_url: str | None, sql: str, params: tuple[Any, ...] = ()) -> list[Any]:
    if database_url is None:
        conn = sqlite3.connect(data_dir / "hai.sqlite3", timeout=10)
        conn.row_factory = sqlite3.Row
        try:
            return conn.execute(sql, params).fetchall()
        finally:
            conn.close()
    import psycopg

    with psycopg.connect(database_url.replace("postgresql+psycopg://", "postgresql://"), autocommit=True) as c:
        cur = c.execute(sql.replace("?", "%s"), params)
        if cur.description is None:
            return []
        names = [d.name for d in cur.description]
        return [PgRow(names, tuple(r)) for r in cur.fetchall()]


def assert_every_tick_logged(ticks: np.ndarray, wall: np.ndarray, missed_reported: int, min_rows: int = 20) -> None:
    """A row for every tick the loop ran: ticks 0, 1, 2, ... 50 ms apart.

    The only gaps allowed are periods the server itself reports as missed (docs/DATA.md:
    not caught up); on this shared 2-core VM other jobs can stall every process for
    100 ms and more, so a rare one is tolerated, but each must be accounted for.
    """
    assert len(ticks) >= min_rows and ticks[0] == 0
    steps = np.diff(ticks)
    assert (steps >= 1).all(), "a tick logged twice or out of order"
    gaps = int((steps - 1).sum())
    assert gaps == missed_reported, f"{gaps} ticks without a row, the server reports {missed_reported} missed"
    assert gaps <= 0.02 * len(ticks), f"{gaps} missed ticks in {len(ticks)}: the loop cannot keep up"
    dw = np.diff(wall) / steps
    assert abs(np.median(dw) - 0.05) < 0.002  # drift-free 20 Hz
