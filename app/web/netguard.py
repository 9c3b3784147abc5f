"""Connections bounded below the application: uvicorn's HTTP protocol with limits and timeouts.

What an open link on the internet invites is a flood of connections, not of requests:
sockets that connect and say nothing, or send their headers a byte a minute, each hold a
descriptor until the process has none left, and then every new request fails (and
asyncio logs a traceback per failed `accept`). So, per TCP connection, before any route runs:

- **a total and a per-address limit** (`Gate`): over either, the connection is answered
  `503 Service Unavailable` with `Retry-After` at once and closed. The per-address limit
  does not apply to the trusted proxies (`trusted_proxies`: behind a reverse proxy every
  connection comes from it, which limits per client itself); a fifth more than the total
  is kept for them, so the lab's own machine and the proxy still get in when strangers
  hold the total. Both are sized to the process's descriptor limit, which
  `raise_fd_limit` lifts to the hard limit at start.
- **a header timeout**: a request's headers must be complete within `header_timeout_s`
  of the connection (or of the request's first byte on a kept-alive one); the body within
  `body_timeout_s` of the headers. A socket that never sends a request (never presents a
  token) is closed by the first.
- **one log line per refusal class** at most every `LOG_EVERY_S`, with the count since
  the last (`RateLimitedLog`), also for asyncio's own `accept` failures.

The slot a connection holds is keyed by its transport, so a connection upgraded to a
websocket keeps it (`app.web.wsguard` releases it when the websocket ends).
"""

from __future__ import annotations

import asyncio
import functools
import ipaddress
import logging
import random
import resource
import time
from dataclasses import dataclass, field
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

log = logging.getLogger("app.netguard")

LOG_EVERY_S = 10.0
RETRY_AFTER_S = 5
#: Descriptors kept for what is not a client connection (the database, viser's port, logs, files).
FD_RESERVE = 200 + 64  # and the refused connections that linger (MAX_LINGERING)
#: A participant with a 3D view holds about three descriptors: the key socket, the view's
#: socket, and the proxy's loopback connection to viser (both of its ends are ours).
FDS_PER_CONNECTION = 2
#: A refused connection is kept this long to let the client read its 503 before the close
#: (closing at once can reset the connection before the client has read it)...
REFUSED_LINGER_S = 1.0
#: ... but at most this many at a time: under a flood of connections they would hold every
#: descriptor, and an `accept` that finds none stops the server accepting anyone for a second.
MAX_LINGERING = 64


class RateLimitedLog:
    """At most one line per class every `every` seconds, saying how many happened since."""

    def __init__(self, logger: logging.Logger, every: float = LOG_EVERY_S) -> None:
        self.logger = logger
        self.every = every
        self._last: dict[str, float] = {}
        self._count: dict[str, int] = {}

    def __call__(self, kind: str, message: str, *args: Any) -> None:
        self._count[kind] = self._count.get(kind, 0) + 1
        now = time.monotonic()
        if now - self._last.get(kind, -1e9) >= self.every:
            n = self._count.pop(kind)
            self._last[kind] = now
            self.logger.warning("%s (%d in the last %.0f s)", message % args if args else message, n, self.every)


refusals = RateLimitedLog(log)


@functools.lru_cache(maxsize=4096)
def address_key(host: str) -> str:
    """One source: an IPv4 address, or an IPv6 /64 (one subscriber's usual allocation)."""
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return host
    if isinstance(ip, ipaddress.IPv6Address):
        if ip.ipv4_mapped is not None:
            return str(ip.ipv4_mapped)
        return str(ipaddress.ip_network(f"{ip}/64", strict=False))
    return str(ip)


@dataclass
class Gate:
    """The connections of this process, per source address and in total."""

    max_total: int = 1000
    #: Over `max_total`, the trusted addresses (the reverse proxy, the machine itself) may hold this many more.
    reserve: int = 250
    per_address: int = 128
    exempt: frozenset[str] = frozenset({"127.0.0.1", "::1"})
    header_timeout_s: float = 10.0
    body_timeout_s: float = 30.0
    _holders: dict[int, str] = field(default_factory=dict)
    _per: dict[str, int] = field(default_factory=dict)
    refused: dict[str, int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        return len(self._holders)

    def admit(self, transport: Any) -> str | None:
        """Take a slot for this connection; or the reason it gets none."""
        key = id(transport)
        if key in self._holders:  # an upgraded connection keeps its slot
            return None
        peer = transport.get_extra_info("peername")
        host = peer[0] if isinstance(peer, tuple) and peer else "unknown"
        source = address_key(host)
        exempt = host in self.exempt
        if len(self._holders) >= self.max_total + (self.reserve if exempt else 0):
            return self._refuse("total", "connection refused: the server holds its limit of %d connections", self.max_total)
        if not exempt and self._per.get(source, 0) >= self.per_address:
            return self._refuse("address", "connection refused: %s holds its limit of %d connections", source, self.per_address)
        self._holders[key] = source
        self._per[source] = self._per.get(source, 0) + 1
        return None

    def _refuse(self, kind: str, message: str, *args: Any) -> str:
        self.refused[kind] = self.refused.get(kind, 0) + 1
        refusals(kind, message, *args)
        return kind

    def release(self, transport: Any) -> None:
        source = self._holders.pop(id(transport), None)
        if source is not None:
            left = self._per.get(source, 1) - 1
            if left > 0:
                self._per[source] = left
            else:
                self._per.pop(source, None)

    def stats(self) -> dict[str, Any]:
        return {
            "connections": self.total,
            "max_connections": self.max_total,
            "per_address": self.per_address,
            "sources": len(self._per),
            "refused": dict(self.refused),
        }


#: The process's gate, configured by `configure` before the server starts.
GATE = Gate()


def raise_fd_limit() -> int:
    """Lift the soft descriptor limit to the hard one (systemd's default soft limit is 1,024); the result."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = hard if hard != resource.RLIM_INFINITY else max(soft, 65536)
    if want > soft:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))
            soft = want
        except (ValueError, OSError):
            pass
    return int(soft)


def configure(max_connections: int, per_address: int, trusted: list[str], header_timeout_s: float, body_timeout_s: float) -> Gate:
    """Set the process's gate; the total is sized to the descriptor limit (raised first)."""
    fds = raise_fd_limit()
    fit = max(20, (fds - FD_RESERVE) // FDS_PER_CONNECTION)
    room = min(fit, max_connections + max_connections // 4)  # the total and the trusted addresses' reserve
    GATE.max_total = room * 4 // 5
    GATE.reserve = room - GATE.max_total
    GATE.per_address = per_address
    GATE.exempt = frozenset(trusted)
    GATE.header_timeout_s = header_timeout_s
    GATE.body_timeout_s = body_timeout_s
    logging.getLogger("asyncio").addFilter(_AcceptFailures())
    if room < max_connections + max_connections // 4:
        log.warning("at most %d connections (descriptor limit %d), not %d", GATE.max_total, fds, max_connections)
    return GATE


class _AcceptFailures(logging.Filter):
    """asyncio logs a traceback for every `accept` that finds no descriptor left: one line instead."""

    def filter(self, record: logging.LogRecord) -> bool:
        if "socket.accept() out of system resource" in str(record.msg):
            refusals("accept", "accept failed: no descriptor left (%s)", record.exc_info[1] if record.exc_info else "")
            return False
        return True


def _refusal(status: int, text: str, retry_after: int | None) -> bytes:
    body = text.encode()
    head = [
        f"HTTP/1.1 {status} {'Service Unavailable' if status == 503 else 'Request Timeout'}",
        "content-type: text/plain; charset=utf-8",
        f"content-length: {len(body)}",
        "connection: close",
        "cache-control: no-store",
    ]
    if retry_after is not None:
        head.append(f"retry-after: {retry_after}")
    return ("\r\n".join(head) + "\r\n\r\n").encode() + body


BUSY = _refusal(503, "the server is busy; please try again in a few seconds\n", RETRY_AFTER_S)
SLOW = _refusal(408, "the request did not arrive in time\n", None)


class GuardedHttpProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with the gate and the header and body timeouts."""

    gate: Gate = GATE
    lingering = 0  # refused connections waiting for their client to read the 503

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._timer: asyncio.TimerHandle | None = None
        self._refused = False

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        if self.gate.admit(transport) is not None:
            self._refused = True
            transport.write(BUSY)
            if GuardedHttpProtocol.lingering < MAX_LINGERING:
                # The client reads its 503 before the close; whatever it sends meanwhile is discarded.
                GuardedHttpProtocol.lingering += 1
                self.loop.call_later(REFUSED_LINGER_S, self._end_linger)
            else:
                transport.close()
            return
        # Spread over 10 %: a burst of sockets opened together must not all be closed in one turn of the loop.
        self._arm(self.gate.header_timeout_s * random.uniform(1.0, 1.1), "header")

    def _end_linger(self) -> None:
        GuardedHttpProtocol.lingering -= 1
        self.transport.close()

    def data_received(self, data: bytes) -> None:
        if self._refused:
            return
        super().data_received(data)

    def _arm(self, seconds: float, what: str) -> None:
        self._disarm()
        self._timer = self.loop.call_later(seconds, self._expired, what)

    def _disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _expired(self, what: str) -> None:
        self._timer = None
        if self.transport.is_closing():
            return
        limit = self.gate.header_timeout_s if what == "header" else self.gate.body_timeout_s
        refusals(
            f"slow-{what}",
            "connection closed: its request %s did not arrive within %.0f s",
            what + "s" if what == "header" else what,
            limit,
        )
        self.gate.refused[f"slow_{what}"] = self.gate.refused.get(f"slow_{what}", 0) + 1
        if self.cycle is None or not self.cycle.response_started:
            self.transport.write(SLOW)
        self.transport.close()

    def on_message_begin(self) -> None:
        super().on_message_begin()
        if self._timer is None:  # a kept-alive connection's next request: its headers have the same time
            self._arm(self.gate.header_timeout_s, "header")

    def on_headers_complete(self) -> None:
        self._disarm()
        super().on_headers_complete()
        if not (self.parser.should_upgrade() and self._should_upgrade()):
            self._arm(self.gate.body_timeout_s, "body")

    def on_message_complete(self) -> None:
        self._disarm()
        super().on_message_complete()

    def handle_websocket_upgrade(self) -> None:
        self._disarm()
        super().handle_websocket_upgrade()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        self.gate.release(self.transport)
        super().connection_lost(exc)
