"""Every websocket frame counts: uvicorn's websocket protocol with a budget per connection.

The application's budgets (`app.live.keysocket`, the viser proxy) see messages only. A ping
is answered by the `websockets` parser inside uvicorn, and a message sent as many tiny
fragments is reassembled there, before any of our code runs: 1.9 M pings in 10 s cost every
walking participant ~176 missed ticks without ever reaching a budget. So this protocol
counts what arrives on the wire, whatever it is, against two token buckets per connection
(frames and bytes a second, `ws_frames_per_s`/`ws_frame_burst`, `ws_bytes_per_s`/
`ws_byte_burst`), and

- parses at most `SLICE` bytes at a time and at most `SLICES_PER_TURN` slices per turn
  of the event loop: one connection's backlog is never parsed in one go (a 256 KiB read
  holds ~43,000 empty pings), so the loop's share one connection can take is bounded;
- over budget, stops reading the socket until the buckets allow more (the excess then
  waits in the sender's own socket, not in this process); and, as uvicorn does, parses
  no further while the application has a message unread, so a flood of messages meets
  the application's own budget (and its close, 4004 on the key socket) first;
- over budget for `ws_frame_close_after_s` (0.5 s) in a row, closes the connection (1008,
  policy violation) and drops what it had not parsed. A browser sends a handful of frames
  a second and a pong every 10 s; only a flood is over 400 frames a second for that long.

It keeps the HTTP side's connection slot (`app.web.netguard.GATE`) and gives it back when
the websocket ends.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol
from websockets.exceptions import InvalidState
from websockets.frames import Frame, Opcode

from app.web.netguard import GATE, Gate, refusals

SLICE = 2048
SLICES_PER_TURN = 4
#: Unparsed bytes held before reading stops (the kernel's buffers hold the rest).
MAX_PENDING = 64 * 1024


class Budget:
    """A token bucket that may go into debt (the frames of a slice are counted after parsing)."""

    def __init__(self, rate: float, burst: float, now: float) -> None:
        self.rate, self.burst = rate, burst
        self.level, self.t = burst, now

    def spend(self, amount: float, now: float) -> None:
        self.level = min(self.burst, self.level + (now - self.t) * self.rate) - amount
        self.t = now

    def wait(self, now: float) -> float:
        """Seconds until the bucket is out of debt (0: it is not)."""
        level = min(self.burst, self.level + (now - self.t) * self.rate)
        return 0.0 if level >= 0 else -level / self.rate


class WsLimits:
    """The per-connection budgets, set by `configure_ws` from the settings."""

    frames_per_s: float = 400.0
    frame_burst: float = 800.0
    bytes_per_s: float = 512 * 1024.0
    byte_burst: float = 2 * 1024 * 1024.0
    close_after_s: float = 1.0
    closed_floods: int = 0


def configure_ws(frames_per_s: float, frame_burst: int, bytes_per_s: float, byte_burst: int, close_after_s: float) -> None:
    WsLimits.frames_per_s, WsLimits.frame_burst = frames_per_s, float(frame_burst)
    WsLimits.bytes_per_s, WsLimits.byte_burst = bytes_per_s, float(byte_burst)
    WsLimits.close_after_s = close_after_s


class GuardedWebSocketProtocol(WebSocketsSansIOProtocol):
    gate: Gate = GATE

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        now = time.monotonic()  # not loop.time(): uvloop's is the start of the loop's turn, stale by a long parse
        self._frames = Budget(WsLimits.frames_per_s, WsLimits.frame_burst, now)
        self._bytes = Budget(WsLimits.bytes_per_s, WsLimits.byte_burst, now)
        self._pending = bytearray()
        self._over_since: float | None = None
        self._resume: asyncio.Handle | None = None
        self._throttled = False
        self._counted = 0
        self.frames_seen = 0

    def connection_made(self, transport: Any) -> None:
        super().connection_made(transport)
        self.gate.admit(transport)  # the upgraded HTTP connection's slot (or a new one)

    def connection_lost(self, exc: Exception | None) -> None:
        if self._resume is not None:
            self._resume.cancel()
            self._resume = None
        self._pending.clear()
        self.gate.release(self.transport)
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        self._pending += data
        if self._throttled or self._resume is not None:
            if len(self._pending) > MAX_PENDING:
                self.transport.pause_reading()
            return
        self._pump()

    def handle_events(self) -> None:
        events = self.conn.events_received()
        self._counted += sum(1 for e in events if isinstance(e, Frame))
        for event in events:
            self._dispatch(event)
        # The pongs of this slice's pings in one write (uvicorn writes one per ping: a send each).
        out = self.conn.data_to_send()
        if out and not self.transport.is_closing():
            self.transport.write(b"".join(out))

    def handle_ping(self) -> None:
        pass  # answered in `handle_events`, together

    def _dispatch(self, event: Any) -> None:
        # uvicorn's own dispatch (its `handle_events` reads the events itself, so it cannot be reused).
        if not isinstance(event, Frame):
            self.handle_connect(event)
        elif event.opcode == Opcode.CONT:
            self.handle_cont(event)
        elif event.opcode == Opcode.TEXT:
            self.handle_text(event)
        elif event.opcode == Opcode.BINARY:
            self.handle_bytes(event)
        elif event.opcode == Opcode.PING:
            self.handle_ping()
        elif event.opcode == Opcode.PONG:
            self.handle_pong(event)
        elif event.opcode == Opcode.CLOSE:
            self.handle_close(event)

    def _pump(self) -> None:
        self._resume = None
        self._throttled = False
        for _ in range(SLICES_PER_TURN):
            if not self._pending or self.transport.is_closing():
                self._pending.clear()
                return
            if self.read_paused:  # the app has a message unread: parse on when it reads (`receive`)
                return
            chunk = bytes(self._pending[:SLICE])
            del self._pending[:SLICE]
            self._counted = 0
            super().data_received(chunk)
            if not self.handshake_complete and not self.handshake_initiated:
                continue  # the handshake request is the HTTP side's to bound
            now = time.monotonic()
            self.frames_seen += self._counted
            self._frames.spend(self._counted, now)
            self._bytes.spend(len(chunk), now)
            wait = max(self._frames.wait(now), self._bytes.wait(now))
            if wait > 0:
                if self._over_since is None:
                    self._over_since = now
                left = self._over_since + WsLimits.close_after_s - now
                if left <= 0:
                    self._close_flood()
                    return
                self._hold(min(wait, left))  # wake at the deadline at the latest, so the close is on time
                return
            self._over_since = None
        if self._pending:  # the rest in a later turn of the loop, after the others' work
            self._hold(0.0)

    def send_text_now(self, data: bytes) -> bool:
        """Write one text message (`data`, UTF-8) at once, from the loop's own thread, without the ASGI send.

        That send is a chain of five coroutines behind a task of its own: per 50 ms state,
        a sixth of the server's CPU per participant (`hai bench load --views`). False when
        only the awaited send may write: the connection is not open, or not writable (the
        peer stopped reading and the transport's buffer is full), so that the caller's
        bounded queue, not the transport, holds what waits."""
        if (
            not self.writable.is_set()
            or self.disconnected
            or self.close_sent
            or not self.handshake_complete
            or self.initial_response is not None
        ):
            return False
        if self.transport.is_closing():
            return False
        try:
            self.conn.send_text(data)
        except InvalidState:
            return False
        self.transport.write(b"".join(self.conn.data_to_send()))
        return True

    async def receive(self) -> Any:
        message = await super().receive()
        if self._pending and self._resume is None and not self._throttled and not self.read_paused:
            self._resume = self.loop.call_soon(self._continue)
        return message

    def _hold(self, seconds: float) -> None:
        self._throttled = seconds > 0
        if self._throttled:
            self.transport.pause_reading()
        self._resume = self.loop.call_later(seconds, self._continue)

    def _continue(self) -> None:
        if self.transport.is_closing():
            return
        if not self.read_paused:  # uvicorn pauses reading itself while the app has a message unread
            self.transport.resume_reading()
        self._pump()

    def _close_flood(self) -> None:
        WsLimits.closed_floods += 1
        self.gate.refused["ws_flood"] = self.gate.refused.get("ws_flood", 0) + 1
        refusals(
            "ws-flood",
            "websocket closed: over its frame budget (%.0f frames/s, %.0f KiB/s) for %.1f s",
            WsLimits.frames_per_s,
            WsLimits.bytes_per_s / 1024,
            WsLimits.close_after_s,
        )
        self._pending.clear()
        if not self.close_sent:
            self.conn.fail(1008, "too many frames")
            self.transport.write(b"".join(self.conn.data_to_send()))
            self.close_sent = True
        self.queue.put_nowait({"type": "websocket.disconnect", "code": 1008, "reason": "too many frames"})
        self.transport.abort()
