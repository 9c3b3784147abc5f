"""The participant page's websocket: take-over, byte and rate limits, the page's clock, wire messages -> flow input.

The page sends held keys and the stick (with its event times), the face yaw, focus
changes, Start, its answers to the clock probes and what it drew at each tick; each is
checked against `app.live.wire` and handed to the participant's flow (input changes to its
inbox, for its next tick) or session. Refused messages are counted and answered with an
error at most 5 times a second; a page whose reports of what it drew the kinematics cannot
explain is closed (`CloseCode.BAD_REPORT`).

The page's clock against the server's (`ClockSync`, one per connection): the server
probes `{"type": "clock", "server": ms}` now and then; the page answers at once with its
own clock. The answer with the tightest bound gives the offset (as NTP does): its page
time lies between the probe's sending and its answer's arrival, so the offset's error is at
most half that round trip, plus the clocks' drift since. Every time the
page stamps (key and stick events) goes on the server's clock with it. The page is
untrusted: an answer to no probe, a page time that runs backwards or a round trip outside
(0, MAX_RTT) is refused and counted, and never moves the estimate.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import dataclass, field as dc_field
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError
from starlette.websockets import WebSocket, WebSocketDisconnect

from app.flow.avatar import Change
from app.live.clock import OverBudget, TokenBucket
from app.live.leases import LeaseBusy
from app.live.screens import refused_elsewhere, screen_message, taken_over
from app.live.session import LiveSession, close_flooding, events, send
from app.live.wire import (
    CLIENT_MESSAGE,
    CLOSE_POLICY,
    ClockMessage,
    CloseCode,
    DrawnMessage,
    FaceMessage,
    FocusMessage,
    KeysMessage,
    PingMessage,
    PreflightMessage,
    StartMessage,
    StickMessage,
    TelemetryMessage,
)
from app.schemas import ParticipantRecord
from experiments.data.records import Drawn


class _BadReports(Exception):
    """The page keeps reporting poses it cannot have drawn."""


if TYPE_CHECKING:
    from app.live.runtime import Runtime
    from app.live.wire import DrawnReport

log = logging.getLogger(__name__)

# Before the clocks are aligned, a key event may be stamped this much before it reached
# us (the page's own delay between the event and its sending).
MAX_CLIENT_DELAY = 0.2
ERROR_REPLY_INTERVAL = 0.2
YIELD_EVERY = 16
# Clock probes: a few at once when the page connects (the best of them bounds the offset),
# then one every PROBE_EVERY s to follow a changing network.
FIRST_PROBES, PROBE_GAP, PROBE_EVERY = 5, 0.1, 2.0
# Input changes a tick's inbox holds at most: a page at 20 Hz sends a few a tick; more
# means no tick is taking them (and memory must not grow with what a page sends).
INBOX_SETTLE = 32
# Reports of drawn poses the kinematics cannot explain before the page is closed.
BAD_REPORTS_CLOSE = 5
MAX_RTT = 5.0  # s; an answer later than this is a stalled page, not a sample
MAX_OUTSTANDING = 4
# How fast a sample's bound on the offset loosens as it ages: NTP's frequency tolerance,
# 15 ppm for each of the two clocks (RFC 5905, sec. 7.3: PHI).
DRIFT = 2 * 15e-6  # s/s


@dataclass
class ClockSync:
    """server clock - page clock, as in NTP: an answer that came back `rtt` after its probe
    puts the offset within rtt/2 of its midpoint, a bound that loosens by DRIFT as it ages.
    The tightest bound is kept, however old: a busy page answers late for minutes (a
    software-rendered page, 1-3 s), and a newer but looser sample would move the offset by
    up to half its round trip. An answer whose bounds exclude the estimate means the page's
    clock stepped (a suspended computer): the estimate starts again from it."""

    best: tuple[float, float, float] | None = None  # (rtt, offset, recv) s
    outstanding: dict[int, float] = dc_field(default_factory=dict)  # probe's server ms -> monotonic s
    refused: int = 0
    steps: int = 0
    _last_page: float = -1.0

    def probe(self, now: float) -> dict[str, object]:
        """A probe message to send now (monotonic s)."""
        ms = round(now * 1000.0, 3)
        self.outstanding[int(ms * 1000)] = now
        while len(self.outstanding) > MAX_OUTSTANDING:
            self.outstanding.pop(next(iter(self.outstanding)))
        return {"type": "clock", "server": ms}

    def answer(self, server_ms: float, page_ms: float, recv: float) -> bool:
        """The page's answer arrived at `recv`; False if it answers no probe or makes no sense."""
        sent = self.outstanding.pop(int(round(server_ms, 3) * 1000), None)
        rtt = recv - sent if sent is not None else -1.0
        page = page_ms / 1000.0
        if sent is None or not 0.0 < rtt < MAX_RTT or page < self._last_page:
            self.refused += 1
            return False
        self._last_page = page
        offset = sent + rtt / 2.0 - page
        if self.best is not None and abs(offset - self.best[1]) > rtt / 2.0 + self.bound(recv):
            self.steps += 1
            self.best = None
        if rtt / 2.0 < self.bound(recv):  # inf before any answer, or after a step
            self.best = (rtt, offset, recv)
        return True

    def bound(self, now: float) -> float:
        """How far the offset may be from the true one at `now`, s (inf before an answer)."""
        if self.best is None:
            return math.inf
        rtt, _, at = self.best
        return rtt / 2.0 + DRIFT * max(0.0, now - at)

    @property
    def rtt(self) -> float:
        """The round trip of the sample the offset comes from, s (0 before the first)."""
        return self.best[0] if self.best is not None else 0.0

    @property
    def offset(self) -> float:
        """server clock - page clock, s."""
        return self.best[1] if self.best is not None else 0.0

    def event_time(self, page_ms: float, send_ms: float, recv: float, max_back: float) -> float:
        """When an event at page time `page_ms`, sent at `send_ms`, happened on the server's
        clock: never after it arrived, nor more than `max_back` before (what a page that lies
        about its times can gain). Between, the page's time: a loaded machine delays a
        message well beyond half a round trip, in the page, the network and this loop. Before
        the first answer: only the page's own delay between the event and its sending."""
        if self.best is None:
            return recv - min(max((send_ms - page_ms) / 1000.0, 0.0), MAX_CLIENT_DELAY)
        return min(max(page_ms / 1000.0 + self.offset, recv - max_back), recv)

    def message(self) -> dict[str, object]:
        """What the page needs to map the server's times: the offset and the round trip, ms."""
        return {"type": "sync", "offset": round(self.offset * 1000.0, 3), "rtt": round(self.rtt * 1000.0, 3)}


async def serve_key_socket(runtime: Runtime, ws: WebSocket, record: ParticipantRecord, tab: str = "") -> None:
    """Serve the participant page's key/control websocket until it closes.

    `tab` names the page load; a tab that has been taken over stays retired (its view is
    refused from then on, docs/RELIABILITY.md)."""
    try:
        s = await runtime.session(record.id)
    except LeaseBusy as e:  # open on another server, which keeps it (the `refuse` rule)
        await ws.accept()
        await send(ws, {**refused_elsewhere(record.lang), "reason": str(e)})
        await ws.close(CloseCode.REFUSED)
        return
    if s is None or (tab and tab in s.retired_tabs):  # withdrawn meanwhile, or an old tab
        await ws.close(code=CLOSE_POLICY)
        return
    await ws.accept()
    if s.key_ws is not None:
        if runtime.settings.second_tab == "refuse":
            await send(ws, screen_message(s.flow, override="refused"))
            await ws.close(CloseCode.REFUSED)
            return
        old = s.key_ws
        s.key_ws = None
        if s.key_tab != tab:
            s.retire_tab(s.key_tab)
        runtime.pause(s, "a second tab took over")
        await send(old, taken_over(s.flow.record.lang))
        try:
            await old.close(CloseCode.TAKEN_OVER)
        except Exception:  # noqa: BLE001
            pass
    s.key_ws = ws
    s.key_tab = tab
    sync = ClockSync()
    s.drawn_bad = 0
    s.reports = False
    events.info("participant %s: page connected at %s", s.pid, s.flow.step.key)
    s.send_screen()
    s.send_state(None)
    prober = asyncio.get_running_loop().create_task(_probe_clock(s, ws, sync))
    try:
        await _receive(runtime, s, ws, sync)
    except WebSocketDisconnect:
        pass
    finally:
        prober.cancel()
        if s.key_ws is ws:
            s.release_rows(flush=True)
            events.info("participant %s: page disconnected at %s", s.pid, s.flow.step.key)
            s.key_ws = None
            s.idle_since = time.monotonic()
            s.flow.key_change("", time.monotonic())
            runtime.pause(s, "the page closed or lost its connection")


async def _receive(runtime: Runtime, s: LiveSession, ws: WebSocket, sync: ClockSync) -> None:
    settings = runtime.settings
    bucket = TokenBucket(settings.ws_rate_per_s, settings.ws_burst)
    over = OverBudget(settings.ws_close_after_s)
    limit = settings.ws_max_message_bytes
    last_error_reply = 0.0
    n = 0
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            return
        n += 1
        if n % YIELD_EVERY == 0:
            await asyncio.sleep(0)  # queued messages must not hold the loop from the others' ticks
        recv = time.monotonic()
        data = msg.get("text")
        problem = None
        # The budget first, before the message is even measured or parsed.
        if not bucket.take():
            problem = "rate limit exceeded"
            if over.refused(recv):
                log.warning("participant %s: key websocket over its message budget for %.1f s: closed", s.pid, over.seconds)
                await send(ws, {"type": "error", "reason": "too many messages: connection closed", "malformed": s.malformed})
                await close_flooding(ws, CloseCode.FLOOD)
                return
            # Read no more until the budget allows one: the excess then waits in the
            # sender's socket (uvicorn stops reading a connection whose queue is not drained)
            # instead of costing this loop, which every participant's ticks share.
            await asyncio.sleep(bucket.wait())
        elif data is None:
            problem = "binary messages are not accepted"
        elif len(data) > limit or len(data.encode("utf-8", "surrogatepass")) > limit:
            # the limit is in bytes; the cheap character count refuses most first
            problem = f"message larger than {limit} bytes"
        if problem is None:
            try:
                parsed = CLIENT_MESSAGE.validate_json(data)
            except (ValidationError, ValueError) as e:
                problem = "malformed message: " + (e.errors()[0]["msg"] if isinstance(e, ValidationError) else str(e))
            else:
                if s.key_ws is not ws:
                    return
                try:
                    _handle(runtime, s, sync, parsed, recv)
                except _BadReports:
                    events.info("participant %s: page closed: its reports of what it drew are impossible", s.pid)
                    await send(ws, {"type": "error", "reason": "impossible drawn poses: connection closed"})
                    await close_flooding(ws, CloseCode.BAD_REPORT)
                    return
                continue
        s.malformed += 1
        runtime.malformed_total += 1
        if recv - last_error_reply > ERROR_REPLY_INTERVAL:  # never let errors become a reply flood
            last_error_reply = recv
            await send(ws, {"type": "error", "reason": problem, "malformed": s.malformed})


async def _probe_clock(s: LiveSession, ws: WebSocket, sync: ClockSync) -> None:
    for _ in range(FIRST_PROBES):
        await send(ws, sync.probe(time.monotonic()))
        await asyncio.sleep(PROBE_GAP)
    while s.key_ws is ws:
        await send(ws, sync.probe(time.monotonic()))
        await asyncio.sleep(PROBE_EVERY)


def _handle(runtime: Runtime, s: LiveSession, sync: ClockSync, m: Any, recv: float) -> None:
    flow = s.flow
    back = runtime.settings.input_rewind
    # Input changes wait in the flow's inbox for its next tick (app/flow/avatar.py).
    if isinstance(m, KeysMessage):
        flow.keys.inbox.append(Change(sync.event_time(m.t, m.now, recv, back), m.seq, m.keys))
    elif isinstance(m, StickMessage):
        flow.keys.inbox.append(Change(sync.event_time(m.t, m.now, recv, back), m.seq, None, m.fwd, m.turn))
    if len(flow.keys.inbox) > INBOX_SETTLE:
        flow.keys.settle()  # no tick is coming soon (a pause, the instructions): applied now
    elif isinstance(m, ClockMessage):
        steps = sync.steps
        if sync.answer(m.server, m.now, recv):
            if sync.steps > steps:
                log.warning("participant %s: the page's clock stepped (no answer fits the offset any more): aligned again", s.pid)
            s.post(sync.message())
    elif isinstance(m, DrawnMessage):
        for report in m.reports:
            if not _drawn(s, report, runtime.settings.drawn_max_error):
                log.warning("participant %s: the page reported drawing a pose the kinematics cannot reach (%d so far)", s.pid, s.drawn_bad)
                if s.drawn_bad >= BAD_REPORTS_CLOSE:
                    raise _BadReports()
    elif isinstance(m, FaceMessage):
        flow.set_face(m.yaw)
    elif isinstance(m, FocusMessage):
        flow.focus(m.focused, time.monotonic())
    elif isinstance(m, StartMessage):
        runtime.start(s)
    elif isinstance(m, PingMessage):
        s.post({"type": "pong", "now": m.now, "server": round(time.monotonic() * 1000.0, 3)})
    elif isinstance(m, PreflightMessage):
        runtime.preflight(s, m.result())
    elif isinstance(m, TelemetryMessage):
        s.record_telemetry(m.values())


def _drawn(s: LiveSession, m: DrawnReport, max_error: float) -> bool:
    """The page's report of what it drew at tick (seg, tick), put into that tick's held row (the
    session's next tick sends it on); False if the kinematics cannot explain it (farther than
    `max_error` from the logged pose, or outside the field)."""
    s.reports = True  # from its first report on, this page's rows wait for the next ones
    for i, (key, row, until) in enumerate(s.pending):
        if key != (m.seg, m.tick):
            continue
        x, y, yaw, face = m.pose
        f = s.flow.settings.field
        if math.hypot(x - row.sample.px, y - row.sample.py) > max_error or abs(x) > f.width / 2 + 0.5 or abs(y) > f.height / 2 + 0.5:
            s.drawn_bad += 1
            return False
        robot = m.robot if m.robot is not None else (None, None, None)
        head = m.head if m.head is not None else (None,) * 7
        s.pending[i] = (key, row._replace(drawn=Drawn(x, y, yaw, face, *robot, m.age, *head)), until)
        s.drawn_rows += 1
        break
    return True
