"""One SQLite file has one server whatever path reaches it; a server whose clock is off the
database's refuses to start, with the figure (docs/RELIABILITY.md, Durability)."""

from __future__ import annotations

import os
import shutil
import subprocess

import httpx
import pytest

from hai_server import HAI, REPO, ServerProcess, free_port


def _serve(env: dict[str, str], *args: str, prefix: list[str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*(prefix or []), *HAI, "serve", "--port", str(free_port()), *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=60
    )


def test_a_second_server_reaching_the_same_sqlite_file_by_another_path_exits_3(server: ServerProcess, tmp_path) -> None:  # type: ignore[no-untyped-def]
    db = server.data_dir / "hai.sqlite3"
    link = tmp_path / "elsewhere.sqlite3"
    link.symlink_to(db)
    hard = tmp_path / "hard.sqlite3"
    os.link(db, hard)
    env = {k: v for k, v in server.env.items() if k != "HAI_DATA"}
    for url, named in ((f"sqlite:///{db}", db), (f"sqlite:///{link}", db), (f"sqlite:///{hard}", hard)):
        r = _serve(env, "--data", str(tmp_path / "other-folder"), "--database-url", url)
        assert r.returncode == 3, (url, r.returncode, r.stderr[-2000:])
        assert f"already using the database {named.resolve()}" in r.stderr, r.stderr
        if named == db:  # a hard link is another name: the lock holds, but the holder's note is under the first
            assert f"pid {server.proc.pid}" in r.stderr  # type: ignore[union-attr]
    assert httpx.get(server.base_url + "/healthz").json() == {"ok": True, "storage": "ok"}  # the first carries on


@pytest.mark.postgres
def test_a_server_whose_clock_is_61_minutes_ahead_of_the_database_refuses_to_start(pg_url: str, tmp_path) -> None:  # type: ignore[no-untyped-def]
    faketime = shutil.which("faketime")
    assert faketime, "faketime is missing: `make test` installs it (apt-get install faketime)"
    env = {
        **os.environ,
        "HAI_ADMIN_TOKEN": "test-admin-token-0123456789abcdef",
        "HAI_DATABASE_URL": pg_url,
        "FAKETIME_DONT_FAKE_MONOTONIC": "1",
    }
    env.pop("HAI_CONFIG", None)
    r = _serve(env, "--data", str(tmp_path / "d"), prefix=[faketime, "-f", "+61m"])
    assert r.returncode != 0
    line = next((ln for ln in r.stderr.splitlines() if "off the database's" in ln), "")
    assert line, r.stderr[-2000:]
    skew = float(line.split("clock is ", 1)[1].split(" s off", 1)[0])
    assert 3650 < skew < 3670, line
    assert "±5 s is allowed" in line
    # The same server on the right clock starts (the check measures, it does not refuse all).
    srv = ServerProcess(tmp_path / "d2", database_url=pg_url).start()
    try:
        assert httpx.get(srv.base_url + "/healthz").status_code == 200
    finally:
        srv.stop()
