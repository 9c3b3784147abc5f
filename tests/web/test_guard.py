"""Every websocket frame counts and every connection is bounded (app/web/wsguard.py,
app/web/netguard.py), and wrong tokens lock out their source only (app/web/limits.py).

Real sockets against a real `hai serve`: ping floods and 1-byte fragments with two
participants walking beside them, silent and slow (a byte at a time) connections,
connections over the per-address and total limits, and wrong tokens from rotating
X-Forwarded-For addresses.
"""

from __future__ import annotations

import base64
import os
import select
import socket
import time

import httpx

from evidence import walking_pair
from hai_server import ServerProcess

PING = bytes([0x89, 0x80]) + b"\0\0\0\0"  # an empty ping, masked (zero key)


def _frag(first: bool, fin: bool) -> bytes:
    return bytes([(0x80 if fin else 0) | (0x01 if first else 0x00), 0x81]) + b"\0\0\0\0a"


def _ws(server: ServerProcess, path: str) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", server.port), timeout=5)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(4096)
    assert head.startswith(b"HTTP/1.1 101"), head[:200]
    return s


def _flood(s: socket.socket, chunk: bytes, seconds: float) -> float | None:
    """Send `chunk` again and again: seconds until the server closed the connection (None: it did not)."""
    s.settimeout(1.0)
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < seconds:
            s.sendall(chunk)
    except OSError:
        return time.monotonic() - t0
    finally:
        s.close()
    return None


def _flood_test(server: ServerProcess, prefix: str, chunk: bytes) -> None:
    walkers = walking_pair(server, prefix)
    try:
        before = [server.live(pid)["missed_ticks"] for pid, _ in walkers]
        bot = server.add_participant(f"{prefix}-bot")
        closed = [_flood(_ws(server, f"{bot.path}/ws"), chunk, 5.0) for _ in range(3)]
        time.sleep(0.5)
        after = [server.live(pid)["missed_ticks"] for pid, _ in walkers]
        assert all(c is not None and c < 1.0 for c in closed), closed  # each flood closed within a second
        assert [a - b for a, b in zip(after, before)] <= [2, 2] and max(a - b for a, b in zip(after, before)) <= 2, (before, after)
        for pid, _ in walkers:  # the walkers' own sockets are untouched: still running
            assert server.live(pid)["status"] == "running", server.live(pid)
        stats = server.stats()["connections"]
        assert stats["refused"].get("ws_flood", 0) >= 3
    finally:
        for _, c in walkers:
            c.close()


def test_a_ping_flood_is_closed_within_a_second_and_the_walkers_miss_no_tick(server: ServerProcess) -> None:
    _flood_test(server, "pingflood", PING * 10_000)


def test_one_message_in_1_byte_fragments_is_closed_within_a_second(server: ServerProcess) -> None:
    n = 512 * 1024
    _flood_test(server, "fragments", _frag(True, False) + _frag(False, False) * (n - 2) + _frag(False, True))


def _read_all(s: socket.socket, timeout: float) -> tuple[bytes, float]:
    """Everything the server sends until it closes: (bytes, seconds to the close)."""
    s.settimeout(timeout)
    t0 = time.monotonic()
    got = b""
    try:
        while chunk := s.recv(4096):
            got += chunk
    except TimeoutError:
        return got, float("inf")
    except ConnectionResetError:
        pass
    return got, time.monotonic() - t0


def _conn(server: ServerProcess, source: str) -> socket.socket:
    s = socket.socket()
    s.bind((source, 0))
    s.connect(("127.0.0.1", server.port))
    return s


def test_silent_and_slow_sockets_are_closed_and_over_the_address_limit_refused_with_503(start_server) -> None:  # type: ignore[no-untyped-def]
    srv: ServerProcess = start_server(env={"HAI_HEADER_TIMEOUT_S": "1.5", "HAI_BODY_TIMEOUT_S": "1.5", "HAI_CONNECTIONS_PER_ADDRESS": "20"})
    silent = [_conn(srv, "127.0.0.9") for _ in range(20)]
    over = _conn(srv, "127.0.0.9")
    got, _ = _read_all(over, 3)
    assert got.startswith(b"HTTP/1.1 503") and b"retry-after: 5" in got.lower(), got[:300]
    # Another address, and the machine itself, still get in while these are held.
    assert httpx.get(srv.base_url + "/healthz").status_code == 200
    other = _conn(srv, "127.0.0.10")
    other.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
    assert _read_all(other, 3)[0].startswith(b"HTTP/1.1 200")
    # Slowloris: headers a byte at a time keep coming, yet the connection ends at the header time-out.
    slow = _conn(srv, "127.0.0.11")
    t0 = time.monotonic()
    request = b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"a" * 200
    closed_at = None
    for byte in request:
        readable, _, _ = select.select([slow], [], [], 0.1)
        if readable:  # the server's 408, then its close
            closed_at = time.monotonic() - t0
            assert slow.recv(4096).startswith(b"HTTP/1.1 408")
            break
        slow.send(bytes([byte]))
    assert closed_at is not None and 1.4 < closed_at < 2.5, closed_at
    # A body trickling in is cut at the body time-out.
    body = _conn(srv, "127.0.0.12")
    body.sendall(
        b"POST /admin/login HTTP/1.1\r\nHost: x\r\nContent-Type: application/x-www-form-urlencoded\r\nContent-Length: 1000\r\n\r\nt"
    )
    got, took = _read_all(body, 5)
    assert got.startswith(b"HTTP/1.1 408") and 1.4 < took < 2.5, (got[:200], took)
    for s in silent:  # the silent ones were closed by the header time-out (with 408)
        got, took = _read_all(s, 3)
        assert got.startswith(b"HTTP/1.1 408") and took < 3, (got[:100], took)
    refused = srv.stats()["connections"]["refused"]
    assert refused["address"] == 1 and refused["slow_header"] >= 21 and refused["slow_body"] == 1, refused
    log = srv.log_path.read_text()
    assert "Traceback" not in log
    assert log.count("holds its limit of 20 connections") == 1  # one line per refusal class, rate-limited
    assert 1 <= log.count("did not arrive within") <= 2


def test_over_the_total_limit_strangers_get_503_and_the_trusted_addresses_still_get_in(start_server) -> None:  # type: ignore[no-untyped-def]
    srv: ServerProcess = start_server(env={"HAI_MAX_CONNECTIONS": "40", "HAI_HEADER_TIMEOUT_S": "30"})
    total = srv.stats()["connections"]["max_connections"]
    assert total == 40
    held = [_conn(srv, f"127.0.0.{20 + i % 5}") for i in range(total)]  # silent: they hold their slots
    time.sleep(0.3)
    stranger = _conn(srv, "127.0.0.30")
    got, took = _read_all(stranger, 3)
    assert got.startswith(b"HTTP/1.1 503") and b"retry-after" in got.lower() and took < 2, (got[:200], took)
    assert httpx.get(srv.base_url + "/healthz").status_code == 200  # 127.0.0.1 is trusted: its reserve
    for s in held:
        s.close()


def test_wrong_tokens_from_rotating_addresses_never_lock_out_the_right_one(start_server) -> None:  # type: ignore[no-untyped-def]
    srv: ServerProcess = start_server(env={"HAI_LOGIN_PER_MINUTE": "10"})
    url = f"{srv.base_url}/admin/api/participants"
    right = {"Authorization": f"Bearer {srv.admin_token}"}
    wrong_codes, right_codes = [], []
    with httpx.Client() as c:
        for i in range(120):  # 8 wrong a second for 15 s, each from another forwarded address
            xff = f"203.0.{i // 250}.{i % 250 + 1}"
            wrong_codes.append(c.get(url, headers={"Authorization": f"Bearer guess-{i}", "X-Forwarded-For": xff}).status_code)
            if i % 8 == 0:
                right_codes.append(c.get(url, headers={**right, "X-Forwarded-For": "198.51.100.7"}).status_code)
    assert right_codes == [200] * 15, right_codes
    assert set(wrong_codes) == {401}
    # One forwarded address over its limit is locked out, and only it.
    codes = [httpx.get(url, headers={"Authorization": "Bearer g", "X-Forwarded-For": "203.0.113.9"}).status_code for _ in range(7)]
    assert codes[:5] == [401] * 5 and codes[5:] == [429, 429], codes
    assert httpx.get(url, headers={**right, "X-Forwarded-For": "198.51.100.7"}).status_code == 200
    # X-Forwarded-For from an address that is not a trusted proxy is ignored: its own address counts.
    t = httpx.HTTPTransport(local_address="127.0.0.40")
    with httpx.Client(transport=t) as c:
        codes = [c.get(url, headers={"Authorization": "Bearer g", "X-Forwarded-For": f"192.0.2.{i}"}).status_code for i in range(7)]
    assert codes[:5] == [401] * 5 and codes[5:] == [429, 429], codes
