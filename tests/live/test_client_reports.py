"""What the page reports and how the server takes it: the clock, late input, drawn poses.

A scripted page on the real websocket (a real `hai serve` on loopback): it answers the
server's clock probes at once with its own clock, sends input with event times, and
reports what it "drew" at each tick. The test process and the server share the machine's
monotonic clock, so the page's clock here is that clock shifted by a known amount: it reads
0 when this module loads, as a page's performance.now() does when the page loads.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from app.live.wire import DRAWN_BATCH, CloseCode
from evidence import until_paused
from hai_server import ServerProcess

#: s: the page's clock reads the monotonic clock minus this. Not a constant: the monotonic clock
#: counts from the machine's boot, and a page's clock is never negative (the server refuses
#: negative times), so a fixed shift failed on a machine up for less than the shift.
PAGE_SHIFT = time.monotonic()


class Page:
    """A page that answers probes and, given `draw`, reports each tick's drawn pose.

    `one_way` (s) puts a network between it and the server: what the server sends reaches
    the page that much later, and what the page sends reaches the server that much later."""

    def __init__(
        self,
        server: ServerProcess,
        path: str,
        draw: Callable[[dict[str, Any]], list[float]] | None = None,
        one_way: float = 0.0,
        batch: int = 1,
    ):
        self.conn = connect(f"{server.ws_url}{path}/ws", open_timeout=10, close_timeout=2)
        self.draw = draw
        self.batch = batch  # reports per message, as the page sends them together
        self.out: list[dict[str, Any]] = []
        self.one_way = one_way
        self.messages: list[dict[str, Any]] = []
        self.close_code: int | None = None
        self.lock = threading.Lock()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def now_ms(self) -> float:
        return (time.monotonic() - PAGE_SHIFT) * 1000.0

    def send(self, msg: dict[str, Any]) -> None:
        if self.one_way > 0:
            threading.Timer(self.one_way, self._send_now, (msg,)).start()
        else:
            self._send_now(msg)

    def _send_now(self, msg: dict[str, Any]) -> None:
        with self.lock:
            try:
                self.conn.send(json.dumps(msg))
            except ConnectionClosed:
                pass

    def _answer_probe(self, server_ms: float) -> None:
        self.send({"type": "clock", "server": server_ms, "now": self.now_ms()})

    def _read(self) -> None:
        try:
            while True:
                m = json.loads(self.conn.recv())
                if m["type"] == "clock":
                    if self.one_way > 0:  # it reaches the page one way later
                        threading.Timer(self.one_way, self._answer_probe, (m["server"],)).start()
                    else:
                        self._answer_probe(m["server"])
                elif m["type"] == "state" and self.draw is not None and m["tick"] is not None and m["running"]:
                    self.out.append({"seg": m["seg"], "tick": m["tick"], "pose": self.draw(m), "robot": m["robot"]})
                    if len(self.out) >= self.batch:
                        out, self.out = self.out, []
                        self.send({"type": "drawn", "reports": out})
                self.messages.append(m)
        except ConnectionClosed as e:
            self.close_code = e.rcvd.code if e.rcvd is not None else None
        except Exception:  # noqa: BLE001 - the test closed it
            pass

    def wait(self, pred: Callable[[dict[str, Any]], bool], timeout: float = 10.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            for m in self.messages[seen:]:
                if pred(m):
                    return m
            seen = len(self.messages)
            time.sleep(0.01)
        raise TimeoutError(f"no such message; last: {self.messages[-3:]}")

    def running(self) -> None:
        self.wait(lambda m: m["type"] == "screen" and m["screen"] == "instructions")
        self.send({"type": "start"})
        self.wait(lambda m: m["type"] == "screen" and m["screen"] == "running")

    def close(self) -> None:
        self.conn.close()


def test_the_page_clock_is_aligned_by_the_probes(server: ServerProcess) -> None:
    p = server.add_participant("clock-1")
    page = Page(server, p.path)
    try:
        sync = page.wait(lambda m: m["type"] == "sync")
        # server - page = PAGE_SHIFT, within half the round trip the server measured
        assert abs(sync["offset"] - PAGE_SHIFT * 1000.0) <= sync["rtt"] / 2 + 1.0, sync
        assert 0 < sync["rtt"] < 500
    finally:
        page.close()


def test_an_answer_to_no_probe_moves_nothing(server: ServerProcess) -> None:
    p = server.add_participant("clock-2")
    page = Page(server, p.path)
    try:
        first = page.wait(lambda m: m["type"] == "sync")
        page.send({"type": "clock", "server": 12.5, "now": page.now_ms() + 5e6})  # a probe never sent
        time.sleep(0.3)
        later = [m for m in page.messages if m["type"] == "sync"]
        assert all(abs(m["offset"] - first["offset"]) < 50 for m in later), later
    finally:
        page.close()


@pytest.mark.parametrize("one_way", [0.04, 0.08])
def test_a_key_that_arrives_late_is_put_where_it_happened(server: ServerProcess, one_way: float) -> None:
    # A network of `one_way` each way: the key reaches the server that much after the page
    # took it (and the clock probes measured the round trip): the logged walk lasts from
    # the press to the release as the page had them, not as they arrived.
    p = server.add_participant(f"late-key-{int(one_way * 1000)}")
    page = Page(server, p.path, one_way=one_way)
    try:
        page.wait(lambda m: m["type"] == "sync" and m["rtt"] >= 2000 * one_way)
        page.running()
        time.sleep(0.3)
        x0 = page.wait(lambda m: m["type"] == "state" and m["running"] and m["tick"] is not None)["pose"][0]
        down = page.now_ms()
        page.send({"type": "keys", "keys": "W", "t": down, "now": down})
        time.sleep(0.6)
        up = page.now_ms()
        page.send({"type": "keys", "keys": "", "t": up, "now": up})
        time.sleep(0.5 + one_way)
        x1 = page.messages[-1]["pose"][0] if page.messages[-1]["type"] == "state" else None
        x1 = x1 if x1 is not None else [m for m in page.messages if m["type"] == "state"][-1]["pose"][0]
        walked = x1 - x0
        assert walked == pytest.approx(1.2 * (up - down) / 1000.0, abs=0.01), (walked, (up - down) / 1000.0)
    finally:
        page.close()


@pytest.mark.parametrize("batch", [1, DRAWN_BATCH], ids=["one a message", "batched as the page sends them"])
def test_drawn_reports_land_in_the_rows_of_their_ticks(server: ServerProcess, batch: int) -> None:
    p = server.add_participant(f"drawn-{batch}")
    page = Page(server, p.path, draw=lambda m: [m["pose"][0] + 0.004, m["pose"][1] - 0.002, m["pose"][2], m["pose"][2]], batch=batch)
    try:
        page.running()
        page.send({"type": "keys", "keys": "WA", "t": page.now_ms(), "now": page.now_ms()})
        time.sleep(1.5)
        page.send({"type": "keys", "keys": "", "t": page.now_ms(), "now": page.now_ms()})
        time.sleep(1.0)
    finally:
        page.close()
    rows = [r for r in until_paused(server, p.id) if r["phase"] == "familiarization"]
    reported = [r for r in rows if r["drawn_x"] is not None]
    assert len(reported) >= 0.8 * len(rows) > 20, (len(reported), len(rows))
    for r in reported:
        assert r["drawn_x"] == pytest.approx(r["px"] + 0.004, abs=1e-5) and r["drawn_y"] == pytest.approx(r["py"] - 0.002, abs=1e-5)
        assert r["head_x"] is None  # no headset
    assert {r["stick_fwd"] for r in rows} == {0.0}


def test_impossible_drawn_poses_close_the_page_and_leave_the_log_alone(server: ServerProcess) -> None:
    p = server.add_participant("drawn-bad")
    page = Page(server, p.path, draw=lambda m: [m["pose"][0] + 5.0, m["pose"][1], 0.0, 0.0])
    try:
        page.running()
        deadline = time.monotonic() + 5.0
        while page.close_code is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert page.close_code == CloseCode.BAD_REPORT
    finally:
        page.close()
    rows = [r for r in until_paused(server, p.id) if r["phase"] == "familiarization"]
    assert rows and all(r["drawn_x"] is None for r in rows)
    start = rows[0]
    assert all(math.hypot(r["px"] - start["px"], r["py"] - start["py"]) < 1e-9 for r in rows)  # no key: nobody moved
    assert server.live(p.id)["status"] != "running"  # the closed page paused the walk


def test_a_reading_page_gets_its_messages_written_at_once_and_in_order(server: ServerProcess) -> None:
    # Each tick's state goes straight to the socket (`send_now`), not through a task and
    # the ASGI send's coroutines, while the page reads; the order is the ticks'.
    p = server.add_participant("sent-at-once")
    page = Page(server, p.path)
    try:
        page.running()
        page.send({"type": "keys", "keys": "W", "t": page.now_ms(), "now": page.now_ms()})
        time.sleep(1.5)
        live = server.live(p.id)
    finally:
        page.close()
    assert live["view_frames"] > 20 and live["states_dropped"] == 0
    assert live["sent_at_once"] >= 0.95 * live["view_frames"], live
    ticks = [m["tick"] for m in page.messages if m["type"] == "state" and m["tick"] is not None]
    assert len(ticks) > 20 and ticks == sorted(ticks) and len(set(ticks)) == len(ticks)
