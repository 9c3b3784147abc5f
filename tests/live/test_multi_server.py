"""Two `hai serve` processes on one PostgreSQL: concurrent arrivals, a tab moving between them, a kill.

Each participant is served by one process at a time (their lease in the database); the
tests check that every participant is served, the rotation stays balanced, no row is
lost, the export holds exactly what the database holds, and a participant whose server
was killed mid-trial continues on the other one.
"""

from __future__ import annotations

import csv
import random
import signal
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed

from hai_server import ServerProcess
from hai_wsclient import KeyClient

pytestmark = pytest.mark.postgres

N = 40
LEASE = {"HAI_LEASE_SECONDS": "3"}


def _create(srv: ServerProcess, pid: str, **extra: Any) -> str:
    body = {"id": pid, "skip_familiarization": True, "skip_practice": True, **extra}
    r = httpx.post(f"{srv.base_url}/admin/api/participants", json=body, headers={"authorization": f"Bearer {srv.admin_token}"}, timeout=30)
    assert r.status_code == 201, r.text
    return "/p/" + r.json()["link"].rstrip("/").rsplit("/", 1)[1]


def _begin(c: KeyClient) -> None:
    """From the trial's instructions to its running screen."""
    c.wait_for(type="screen", screen="instructions", timeout=30)
    c.start()
    c.wait_for(type="screen", screen="running", timeout=30)


def _resume(c: KeyClient) -> None:
    """Continue a paused trial and let it run for a second."""
    c.start()
    c.wait_for(type="screen", screen="running")
    time.sleep(1.0)


def _continued(srv: ServerProcess, pid: str, before: list[Any]) -> list[Any]:
    """After the page closed: the rows logged before stay, and the trial went on from the
    next tick with a `resumed` row. Returns the new rows."""
    time.sleep(0.8)
    after = _rows(srv, pid)
    assert after[: len(before)] == before
    new = after[len(before) :]
    assert new[0]["tick"] == before[-1]["tick"] + 1 and new[0]["event"] == "resumed"
    return new


def _visit(srv: ServerProcess, path: str, seconds: float, rng: random.Random, errors: list[str]) -> None:
    """One participant's page: start the trial, walk and turn for `seconds`, close (a pause)."""
    try:
        with KeyClient(srv.ws_url, path) as c:
            _begin(c)
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                c.keys(rng.choice(["W", "WA", "WD", "", "A"]))
                time.sleep(rng.uniform(0.1, 0.4))
    except Exception as e:  # noqa: BLE001 - reported by the test thread
        errors.append(f"{path}: {e!r}")


def _rows(srv: ServerProcess, pid: str) -> list[Any]:
    return srv.query("SELECT * FROM samples WHERE participant_id = ? ORDER BY tick", (pid,))


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_two_servers_on_one_postgresql(pg_url: str, start_server, tmp_path: Path) -> None:
    a = start_server(env=LEASE, data_dir=tmp_path / "a", database_url=pg_url)
    b = start_server(env=LEASE, data_dir=tmp_path / "b", database_url=pg_url)
    servers = [a, b]

    # 40 participants made on both servers at once: the rotation is one counter in the database.
    paths: dict[str, str] = {}
    lock = threading.Lock()

    def make(i: int) -> None:
        p = _create(servers[i % 2], f"M{i:02d}")
        with lock:
            paths[f"M{i:02d}"] = p

    makers = [threading.Thread(target=make, args=(i,)) for i in range(N)]
    for t in makers:
        t.start()
    for t in makers:
        t.join(60)
    assert len(paths) == N
    rotation = [r[0] for r in a.query("SELECT rotation_index FROM participants ORDER BY rotation_index")]
    assert rotation == list(range(N))  # each index once: balanced rows 1-4, ten times each

    # They arrive within ~2 s, each on one of the servers (as a proxy would spread them).
    errors: list[str] = []
    rng = random.Random(13)
    visits = []
    for i, pid in enumerate(sorted(paths)):
        srv = servers[i % 2]
        visits.append(threading.Thread(target=_visit, args=(srv, paths[pid], 2.5, random.Random(rng.random()), errors)))
    for t in visits:
        t.start()
        time.sleep(0.05)
    for t in visits:
        t.join(90)
    assert not errors, errors
    time.sleep(1.0)  # the pause ticks and their commits

    owners = {r[0]: r[1] for r in a.query("SELECT participant_id, owner FROM leases")}
    per_server = {o: sum(1 for v in owners.values() if v == o) for o in set(owners.values())}
    assert sorted(per_server.values()) == [N // 2, N // 2], per_server  # all served, half on each
    total = missed_total = 0
    for i, pid in enumerate(sorted(paths)):
        srv = servers[i % 2]
        rows = _rows(srv, pid)
        ticks = np.array([r["tick"] for r in rows])
        missed = srv.live(pid)["missed_ticks"]
        # 0 lost: every period from tick 0 to the pause has its row, or the server reported it missed.
        # The visit walked its 2.5 s (50 periods) whatever the load; how many of them a starved
        # loop missed is the sum's to bound, below.
        assert (np.diff(ticks) >= 1).all() and int(ticks[-1]) + 1 >= 40, ticks[-1]
        assert int(ticks[-1]) + 1 - len(rows) == missed, f"{pid}: rows missing beyond the {missed} missed ticks"
        assert rows[-1]["event"] == "paused"
        total += len(rows)
        missed_total += missed
    # Two servers, PostgreSQL and 40 clients share this machine's 2 cores (with whatever
    # else runs on it): timing under load is `hai bench load`'s to measure (README). This
    # test is about rows; it only refuses a loop that ran fewer than half of its periods.
    assert missed_total <= total, f"{missed_total} missed ticks beside {total} rows"
    written = sum(s.stats()["writer"]["rows"] for s in servers)
    assert written == total == a.query("SELECT count(*) FROM samples")[0][0]  # 0 lost: every row written is there, once

    # A second tab on the other server: today's rule (take-over) across processes.
    tab_path = _create(a, "TAB")
    with KeyClient(a.ws_url, tab_path) as first:
        _begin(first)
        first.keys("W")
        time.sleep(1.0)
        with KeyClient(b.ws_url, tab_path) as second:
            assert second.wait_for(type="screen", timeout=15)["screen"] == "paused"
            first.wait_for(type="screen", screen="takeover", timeout=5)
            second.start()
            second.wait_for(type="screen", screen="running")
            time.sleep(1.0)
    time.sleep(0.8)
    rows = _rows(b, "TAB")
    events = [r["event"] for r in rows]
    ticks = [r["tick"] for r in rows]
    assert all(b_ > a_ for a_, b_ in zip(ticks, ticks[1:]))  # one run of ticks over both servers, no tick twice
    k = next(i for i, e in enumerate(events) if "resumed" in e)
    assert "paused" in events[k - 1] and ticks[k] == ticks[k - 1] + 1  # a's last row, then b continues
    assert b.live("TAB")["tick"] >= ticks[-1]
    assert a.stats()["leases"]["handed_over"] == 1 and b.stats()["leases"]["taken_over"] == 1

    # Withdrawn through the other server: the one that has them commits and lets go first.
    assert b.query("SELECT owner FROM leases WHERE participant_id = 'M01'")[0][0] == b.stats()["leases"]["owner"]
    r = httpx.delete(
        f"{a.base_url}/admin/api/participants/M01",
        params={"confirm": "M01"},
        headers={"authorization": f"Bearer {a.admin_token}"},
        timeout=30,
    )
    assert r.status_code == 200, r.text
    time.sleep(1.0)
    for table in ("participants", "samples", "phases", "progress", "leases"):
        col = "id" if table == "participants" else "participant_id"
        assert a.query(f"SELECT count(*) FROM {table} WHERE {col} = 'M01'")[0][0] == 0, table

    # Killed mid-trial: the participant continues on the other server.
    crash_path = _create(a, "CRASH")
    c = KeyClient(a.ws_url, crash_path)
    _begin(c)
    c.keys("W")
    time.sleep(2.0)
    killed_at = a.kill()
    c.close()
    before = _rows(b, "CRASH")
    assert before and killed_at - before[-1]["wall_time"] < 1.0, "more than a second of rows lost in the kill"
    with KeyClient(b.ws_url, crash_path) as c2:
        m = c2.wait_for(type="screen", timeout=15)
        assert m["screen"] == "paused"
        _resume(c2)
    new = _continued(b, "CRASH", before)
    assert new[-1]["event"] == "paused"
    assert b.query("SELECT owner FROM leases WHERE participant_id = 'CRASH'")[0][0] == b.stats()["leases"]["owner"]

    # The export (from the CLI, on the shared database) holds exactly what the database holds.
    out = tmp_path / "export"
    b.cli("export", "--database-url", pg_url, "--out", str(out))
    samples = _csv(out / "samples.csv")
    assert len(samples) == b.query("SELECT count(*) FROM samples")[0][0]
    people = _csv(out / "participants.csv")
    # + TAB + CRASH; M01 stays as a withdrawal record without data (docs/DATA.md)
    assert len([p for p in people if p["lifecycle"] != "withdrawn"]) == N + 1
    assert [p["participant_id"] for p in people if p["lifecycle"] == "withdrawn"] == ["M01"]
    trials = _csv(out / "trials.csv")
    assert len(trials) == N + 1 and all(t["status"] == "running" for t in trials)
    crash_trial = next(t for t in trials if t["participant_id"] == "CRASH")
    assert int(crash_trial["n_pauses"]) == 1
    assert b.integrity() == "ok"
    listed = b.cli("participant", "list", "--database-url", pg_url).stdout.splitlines()
    assert sum("/p/" in line for line in listed) == N + 1  # every participant's link, from the shared database


def test_a_second_tab_on_another_server_is_refused_under_the_refuse_rule(pg_url: str, start_server, tmp_path: Path) -> None:
    env = {**LEASE, "HAI_SECOND_TAB": "refuse"}
    a = start_server(env=env, data_dir=tmp_path / "a", database_url=pg_url)
    b = start_server(env=env, data_dir=tmp_path / "b", database_url=pg_url)
    path = _create(a, "REF")
    with KeyClient(a.ws_url, path) as first:
        _begin(first)
        time.sleep(0.5)
        second = KeyClient(b.ws_url, path)
        assert second.wait_for(type="screen", timeout=15)["screen"] == "refused"
        with pytest.raises(ConnectionClosed):  # closed by the server after the refusal
            second.recv(timeout=5)
        assert second.conn.close_code == 4002
        second.close()
        first.send({"type": "ping", "now": 1.0})
        assert first.wait_for(type="pong")  # the first tab goes on, unaware
        time.sleep(0.5)
    time.sleep(1.0)  # the page closed: the phase pauses on a
    with KeyClient(b.ws_url, path) as again:  # now b takes the participant over
        assert again.wait_for(type="screen", timeout=15)["screen"] == "paused"
    rows = b.query("SELECT tick, event FROM samples WHERE participant_id = 'REF' ORDER BY tick")
    assert rows and rows[-1]["event"] == "paused"
    assert a.stats()["leases"]["handed_over"] == 1


def _freeze(srv: ServerProcess, seconds: float) -> None:
    """SIGSTOP for `seconds`: the server can renew no lease meanwhile (as if the database were unreachable)."""
    assert srv.proc is not None
    srv.proc.send_signal(signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        srv.proc.send_signal(signal.SIGCONT)


def test_a_server_whose_lease_went_stale_pauses_and_logs_the_pause_only_if_it_kept_the_lease(
    pg_url: str, start_server, tmp_path: Path
) -> None:
    a = start_server(env=LEASE, data_dir=tmp_path / "a", database_url=pg_url)
    b = start_server(env=LEASE, data_dir=tmp_path / "b", database_url=pg_url)

    # Frozen past the lease with nobody else asking: the trial pauses (its row says so) and continues.
    path = _create(a, "STALL")
    with KeyClient(a.ws_url, path) as c:
        _begin(c)
        c.keys("W")
        time.sleep(1.5)
        _freeze(a, 4.5)  # > the 3 s lease
        assert c.wait_for(type="screen", screen="paused", timeout=10)
        time.sleep(0.8)
        rows = _rows(a, "STALL")
        assert rows[-1]["event"] == "paused", "the stale lease stopped the ticks without a pause row"
        assert a.live("STALL")["status"] == "paused"
        _resume(c)
    _continued(a, "STALL", rows)

    # Frozen while the participant's page moves to the other server: that server takes the
    # lease once it expires, and the frozen one, on waking, drops its pause row instead of
    # writing into a trial it no longer serves.
    path = _create(a, "MOVED")
    first = KeyClient(a.ws_url, path)
    _begin(first)
    time.sleep(1.5)
    assert a.proc is not None
    a.proc.send_signal(signal.SIGSTOP)
    try:
        with KeyClient(b.ws_url, path) as second:
            assert second.wait_for(type="screen", timeout=20)["screen"] == "paused"
            frozen_rows = _rows(b, "MOVED")
            a.proc.send_signal(signal.SIGCONT)
            time.sleep(2.0)  # a wakes, fences its trial, polls and finds the lease gone
            assert _rows(b, "MOVED") == frozen_rows, "the stale server wrote into a trial it no longer serves"
            second.start()
            second.wait_for(type="screen", screen="running")
            time.sleep(1.0)
    finally:
        a.proc.send_signal(signal.SIGCONT)
        first.close()
    time.sleep(0.8)
    rows = _rows(b, "MOVED")
    ticks = [r["tick"] for r in rows]
    assert ticks == sorted(set(ticks)), "a tick logged twice"
    assert rows[len(frozen_rows)]["event"] == "resumed" and rows[len(frozen_rows)]["tick"] == frozen_rows[-1]["tick"] + 1
    assert "dropping its held pause row" in a.log()
    assert b.integrity() == "ok"
