"""One participant's connection cannot slow the others.

A flooding websocket is closed once it has been over its message budget for a second,
whatever it floods with (key changes, or reports of what it drew); reconnecting is
rate-limited per token; meanwhile two walking participants beside it miss no tick.
"""

from __future__ import annotations

import json
import time

from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from app.settings import Settings
from evidence import walking_pair
from hai_server import ServerProcess
from hai_wsclient import KeyClient


def _missed(server: ServerProcess, walkers: list[tuple[str, KeyClient]]) -> list[int]:
    return [server.live(pid)["missed_ticks"] for pid, _ in walkers]


def _flood(conn, msg: str | bytes, seconds: float) -> tuple[int, float, int | None]:  # type: ignore[no-untyped-def]
    """Send as fast as possible until closed or `seconds` pass: (sent, time to close, code)."""
    t0 = time.monotonic()
    sent = 0
    try:
        while time.monotonic() - t0 < seconds:
            for _ in range(100):
                conn.send(msg)
            sent += 100
    except ConnectionClosed:
        pass
    try:  # the server's close frame, if it has come
        while True:
            conn.recv(timeout=2)
    except ConnectionClosed:
        pass
    except TimeoutError:
        return sent, time.monotonic() - t0, None
    return sent, time.monotonic() - t0, conn.protocol.close_rcvd.code if conn.protocol.close_rcvd else None


def test_a_key_socket_flood_is_closed_and_the_others_miss_no_tick(start_server) -> None:
    server: ServerProcess = start_server()  # its own: a flood must not leave the shared server's state to later tests
    walkers = walking_pair(server, "kflood")
    flooder = server.add_participant("kflood-x", "--no-familiarization", "--no-practice", "--conditions", "psi=0.005")
    before = _missed(server, walkers)
    conn = connect(f"{server.ws_url}{flooder.path}/ws", open_timeout=5)
    msg = json.dumps({"type": "face", "yaw": 0.1})
    sent, took, code = _flood(conn, msg, 8.0)
    # Closed for flooding, after about a second. The close frame (4004) is sent, but the
    # server then closes its socket with the flood still unread in its receive buffer, so
    # the kernel may answer with a reset, which can discard the frame before the client
    # reads it: the code is 4004 or absent; what must hold is that the server closed it.
    # The frame budget below the app (app/web/wsguard.py) may close it first: 1008.
    assert code in (4004, 1008, None), (sent, took, code)
    # Each close has its own time: the app's after `ws_close_after_s` (1 s) over its message
    # budget, the frame guard's after `ws_frame_close_after_s` (0.5 s) over its frame budget;
    # with no code either may have closed it. Never before the earlier of the two.
    limits = Settings()
    soonest = {4004: limits.ws_close_after_s, 1008: limits.ws_frame_close_after_s}.get(
        code, min(limits.ws_close_after_s, limits.ws_frame_close_after_s)
    )
    assert 0.9 * soonest <= took < 4.0, (took, code)
    mid = _missed(server, walkers)
    # Reconnecting at once, 300 times: rate-limited per token (HTTP 403 before the lookup).
    refused = 0
    for _ in range(300):
        try:
            connect(f"{server.ws_url}{flooder.path}/ws", open_timeout=5).close()
        except InvalidStatus as e:
            assert e.response.status_code == 403
            refused += 1
    assert refused >= 280
    after = _missed(server, walkers)
    for _, c in walkers:
        c.close()
    assert mid == before, f"missed ticks of the walking participants during the flood ({sent} messages): {before} -> {mid}"
    assert after == before, f"missed ticks of the walking participants during 300 reconnects: {before} -> {after}"


def test_a_flood_of_drawn_reports_is_closed_and_the_others_miss_no_tick(start_server) -> None:
    server: ServerProcess = start_server()  # its own: a flood must not leave the shared server's state to later tests
    walkers = walking_pair(server, "dflood")
    flooder = server.add_participant("dflood-x", "--no-familiarization", "--no-practice", "--conditions", "psi=0.005")
    before = _missed(server, walkers)
    conn = connect(f"{server.ws_url}{flooder.path}/ws", open_timeout=5)
    report = json.dumps(
        {"type": "drawn", "reports": [{"seg": 0, "tick": 0, "pose": [0.0, 0.0, 0.0, 0.0], "robot": [0.0, 0.0, 0.0], "head": None}]}
    )
    t0 = time.monotonic()
    closed = False
    try:
        while time.monotonic() - t0 < 8.0:
            for _ in range(100):
                conn.send(report)
    except (ConnectionClosed, OSError):
        closed = True
    took = time.monotonic() - t0
    assert closed and took < 4.0, took
    after = _missed(server, walkers)
    for _, c in walkers:
        c.close()
    assert after == before, f"missed ticks of the walking participants during the flood: {before} -> {after}"


def test_rapid_reconnect_and_start_cycles_are_one_interruption(server: ServerProcess, tmp_path) -> None:
    # A page reloaded over and over mid-trial (within the per-token connect burst): every
    # cycle pauses and resumes the trial, and samples.csv keeps each of those rows, but
    # trials.csv counts one interruption, not one per cycle (docs/DATA.md, n_pauses).
    import csv

    p = server.add_participant("recycle", "--no-familiarization", "--no-practice", "--conditions", "psi=0.005")
    cycles = 8
    for i in range(cycles):
        with KeyClient(server.ws_url, p.path) as c:
            c.wait_for(type="screen", screen="instructions" if i == 0 else "paused")
            c.start()
            c.wait_for(type="screen", screen="running")
        time.sleep(0.1)
    time.sleep(0.6)
    rows = server.samples(p.id)
    resumed = [r["tick"] for r in rows if "resumed" in r["event"]]
    assert len(resumed) == cycles - 1 and sum("paused" in r["event"] for r in rows) == cycles
    assert max(b - a for a, b in zip(resumed, resumed[1:])) < 20, f"a cycle ran a second or more: resumes at ticks {resumed}"
    out = tmp_path / "export"
    server.cli("export", "--out", str(out), "--data", str(server.data_dir))
    with open(out / "trials.csv", newline="") as f:
        trial = next(t for t in csv.DictReader(f) if t["participant_id"] == "recycle")
    assert int(trial["n_pauses"]) == 1
