"""A scripted participant page: the page's websocket without a browser.

Like a real page it reads everything the server sends as it comes (the server streams a
state every tick), in a thread of its own; `recv` and `wait_for` take from what it read.
It answers no clock probe and reports nothing it drew: the server then treats it as an
old page (input stamped by its own delay, rows not held for reports).
"""

from __future__ import annotations

import json
import queue
import socket
import ssl as ssl_module
import threading
import time
from ssl import SSLContext
from typing import Any
from urllib.parse import urlsplit

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect


class SerialTLS:
    """TLS over a TCP socket for a client that reads in one thread and writes in another, as
    websockets' sync client does: the TLS state is touched under one lock, and only the
    socket's blocking read happens outside it. A plain `ssl.SSLSocket` used so failed in a
    proxied test with "[SSL] internal error": OpenSSL forbids using one connection from two
    threads at once, and CPython 3.11 does not prevent it. Only what websockets calls is
    here; the rest (timeouts, shutdown, close) is the TCP socket's."""

    def __init__(self, sock: socket.socket, context: SSLContext, server_hostname: str):
        self.sock = sock
        self._in, self._out = ssl_module.MemoryBIO(), ssl_module.MemoryBIO()
        self._tls = context.wrap_bio(self._in, self._out, server_hostname=server_hostname)
        self._lock = threading.Lock()
        while True:  # the handshake, before any other thread has the socket
            try:
                self._tls.do_handshake()
                break
            except ssl_module.SSLWantReadError:
                self._flush()
                self._feed(self.sock.recv(65536))
        self._flush()

    def _flush(self) -> None:
        data = self._out.read()
        if data:
            self.sock.sendall(data)

    def _feed(self, raw: bytes) -> None:
        if raw:
            self._in.write(raw)
        else:
            self._in.write_eof()

    def recv(self, n: int) -> bytes:
        while True:
            with self._lock:
                try:
                    data = self._tls.read(n)
                except ssl_module.SSLWantReadError:
                    data = None
                except (ssl_module.SSLZeroReturnError, ssl_module.SSLEOFError):
                    return b""
                self._flush()  # reading may have something to answer (a key update)
            if data is not None:
                return data
            raw = self.sock.recv(65536)  # outside the lock: a send may go meanwhile
            with self._lock:
                self._feed(raw)

    def sendall(self, data: bytes) -> None:
        with self._lock:
            self._tls.write(data)  # into memory: never short, never waits
            self._flush()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.sock, name)


def _tls_socket(ws_url: str, context: SSLContext, timeout: float) -> SerialTLS:
    u = urlsplit(ws_url)
    assert u.hostname is not None and u.port is not None, ws_url
    sock = socket.create_connection((u.hostname, u.port), timeout=timeout)
    tls = SerialTLS(sock, context, u.hostname)
    sock.settimeout(None)
    return tls


class KeyClient:
    def __init__(self, ws_url: str, path: str, ssl: SSLContext | None = None, open_timeout: float = 10.0):
        # ssl: for wss:// through a TLS proxy (tests/deploy/), e.g. one that trusts its test
        # certificate; the TLS is SerialTLS's, under a ws:// address for websockets.
        url = f"{ws_url}{path}/ws"
        if ssl is None:
            self.conn: ClientConnection = connect(url, open_timeout=open_timeout, close_timeout=2)
        else:
            sock = _tls_socket(url, ssl, open_timeout)
            self.conn = connect(url.replace("wss://", "ws://", 1), sock=sock, open_timeout=open_timeout, close_timeout=2)  # type: ignore[arg-type]
        self.t0 = time.monotonic()
        self.messages: list[dict[str, Any]] = []
        self._inbox: queue.Queue[dict[str, Any] | ConnectionClosed] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            while True:
                raw = self.conn.recv()
                try:
                    self._inbox.put(json.loads(raw))
                except ValueError:
                    continue
        except ConnectionClosed as e:
            self._inbox.put(e)
        except Exception:  # noqa: BLE001 - closed from this side
            pass

    def now_ms(self) -> float:
        return (time.monotonic() - self.t0) * 1000.0

    def send(self, msg: dict[str, Any] | str | bytes) -> None:
        self.conn.send(msg if isinstance(msg, (str, bytes)) else json.dumps(msg))

    def keys(self, keys: str) -> None:
        t = self.now_ms()
        self.send({"type": "keys", "keys": keys, "t": t, "now": t})

    def start(self) -> None:
        self.send({"type": "start"})

    def recv(self, timeout: float = 5.0) -> dict[str, Any]:
        """The next message the server sent; TimeoutError if none came, ConnectionClosed
        (again on every later call) once the connection has closed."""
        try:
            m = self._inbox.get(timeout=timeout)
        except queue.Empty:
            raise TimeoutError(f"no message within {timeout} s") from None
        if isinstance(m, ConnectionClosed):
            self._inbox.put(m)
            raise m
        self.messages.append(m)
        return m

    def wait_for(self, timeout: float = 10.0, **match: Any) -> dict[str, Any]:
        """The next message whose fields equal `match` (others are kept in .messages)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no message matching {match}; got {self.messages[-5:]}")
            m = self.recv(timeout=left)
            if all(m.get(k) == v for k, v in match.items()):
                return m

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:  # noqa: BLE001
            pass

    def __enter__(self) -> KeyClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
