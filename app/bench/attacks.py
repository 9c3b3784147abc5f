"""The attacker of `hai bench attack`: raw sockets, run in its own process (`attacks.run`).

Each attack returns what it saw: frames or bytes sent, connections made, how soon the
server closed them, and its refusals (HTTP status codes).
"""

from __future__ import annotations

import base64
import os
import selectors
import socket
import statistics
import threading
import time
from typing import Any
from urllib.parse import urlsplit

PING = bytes([0x89, 0x80]) + b"\0\0\0\0"  # an empty ping, masked with a zero key (still a masked frame)


def _frag(first: bool, fin: bool) -> bytes:
    op = 0x01 if first else 0x00
    return bytes([(0x80 if fin else 0) | op, 0x81]) + b"\0\0\0\0" + b"a"


def handshake(base: str, path: str, source: str = "127.0.0.1", timeout: float = 10.0) -> tuple[socket.socket | None, int]:
    """A websocket's opening handshake over a raw socket: (socket, 101) or (None, the refusal's status)."""
    u = urlsplit(base)
    s = socket.create_connection((u.hostname, u.port), timeout=timeout, source_address=(source, 0))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: {u.netloc}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        got = s.recv(4096)
        if not got:
            break
        head += got
    try:
        status = int(head.split(b" ", 2)[1])
    except (IndexError, ValueError):
        status = 0
    if status != 101:
        s.close()
        return None, status
    return s, 101


def _flood_ws(base: str, path: str, chunk: bytes, frames_per_chunk: int, until: float, out: dict[str, Any]) -> None:
    while time.monotonic() < until:
        try:
            s, status = handshake(base, path)
        except OSError:
            out["connect_errors"] += 1
            time.sleep(0.2)
            continue
        if s is None:
            out["refused"][str(status)] = out["refused"].get(str(status), 0) + 1
            time.sleep(0.5)
            continue
        out["connections"] += 1
        t0 = time.monotonic()
        s.settimeout(2.0)
        try:
            while time.monotonic() < until:
                s.sendall(chunk)
                out["frames"] += frames_per_chunk
        except OSError:
            out["closed_after_s"].append(round(time.monotonic() - t0, 3))
        finally:
            s.close()


def ws_flood(base: str, paths: list[str], seconds: float, chunk: bytes, frames_per_chunk: int) -> dict[str, Any]:
    out: dict[str, Any] = {"connections": 0, "frames": 0, "closed_after_s": [], "refused": {}, "connect_errors": 0}
    until = time.monotonic() + seconds
    threads = [threading.Thread(target=_flood_ws, args=(base, p + "/ws", chunk, frames_per_chunk, until, out)) for p in paths]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    closed = out["closed_after_s"]
    out["closed"] = len(closed)
    out["closed_after_s_max"] = max(closed) if closed else None
    out["closed_after_s_p50"] = statistics.median(closed) if closed else None
    out["frames_per_s"] = round(out["frames"] / seconds)
    out["closed_after_s"] = closed[:20]
    return out


def _sources(n: int) -> list[str]:
    return [f"127.0.0.{2 + i}" for i in range(n)]


def hold_sockets(base: str, seconds: float, count: int, sources: int, slow: bool) -> dict[str, Any]:
    """`count` connections from `sources` addresses, silent or sending headers a byte every 2 s;
    each one the server closes is opened again. What the server answered, and when it closed them."""
    u = urlsplit(base)
    sel = selectors.DefaultSelector()
    opened: dict[socket.socket, float] = {}
    out: dict[str, Any] = {"opened": 0, "closed_by_server": 0, "status": {}, "connect_errors": 0, "held_max": 0}
    lifetimes: list[float] = []
    request = f"GET /healthz HTTP/1.1\r\nHost: {u.netloc}\r\nX-Slow: ".encode()
    addrs = _sources(sources)
    until = time.monotonic() + seconds
    next_byte = time.monotonic()

    def open_one(i: int) -> None:
        try:
            s = socket.socket()
            s.setblocking(False)
            s.bind((addrs[i % len(addrs)], 0))
            s.connect_ex((u.hostname, u.port))
        except OSError:
            out["connect_errors"] += 1
            return
        opened[s] = time.monotonic()
        sel.register(s, selectors.EVENT_READ, [0, b""])
        out["opened"] += 1

    for i in range(count):
        open_one(i)
    while time.monotonic() < until:
        for key, _ in sel.select(timeout=0.2):
            s = key.fileobj
            try:
                got = s.recv(4096)  # type: ignore[union-attr]
            except OSError:
                got = b""
            if got:
                key.data[1] += got
                continue
            head = key.data[1]
            status = head.split(b" ", 2)[1].decode() if head.startswith(b"HTTP/") else "closed"
            out["status"][status] = out["status"].get(status, 0) + 1
            out["closed_by_server"] += 1
            lifetimes.append(time.monotonic() - opened.pop(s))  # type: ignore[arg-type]
            sel.unregister(s)
            s.close()  # type: ignore[union-attr]
            open_one(out["opened"])
        out["held_max"] = max(out["held_max"], len(opened))
        if slow and time.monotonic() >= next_byte:
            next_byte = time.monotonic() + 2.0
            for _, key in list(sel.get_map().items()):
                state = key.data
                piece = request[state[0] : state[0] + 1] if state[0] < len(request) else b"a"
                state[0] += 1
                try:
                    key.fileobj.send(piece)  # type: ignore[union-attr]
                except OSError:
                    pass
    for s in list(opened):
        s.close()
    out["still_open_at_end"] = len(opened)
    out["lifetime_s_p50"] = round(statistics.median(lifetimes), 2) if lifetimes else None
    out["lifetime_s_max"] = round(max(lifetimes), 2) if lifetimes else None
    return out


def exports(base: str, token: str, seconds: float, at_once: int = 3) -> dict[str, Any]:
    """`at_once` experimenters downloading the whole export again and again."""
    import httpx

    out: dict[str, Any] = {"downloads": 0, "bytes": 0, "status": {}, "seconds": []}
    until = time.monotonic() + seconds

    def one() -> None:
        with httpx.Client(timeout=300, headers={"Authorization": f"Bearer {token}"}) as http:
            while time.monotonic() < until:
                t0 = time.monotonic()
                with http.stream("GET", base + "/admin/export.zip") as r:
                    n = sum(len(b) for b in r.iter_bytes())
                out["status"][str(r.status_code)] = out["status"].get(str(r.status_code), 0) + 1
                out["downloads"] += int(r.status_code == 200)
                out["bytes"] += n
                out["seconds"].append(round(time.monotonic() - t0, 2))
                if r.status_code != 200:
                    time.sleep(1.0)

    threads = [threading.Thread(target=one) for _ in range(at_once)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return out


def fill_rows(store: Any, rows: int) -> None:
    """A study's worth of sample rows (`rows` in all) for the export attack, written directly."""
    import sqlite3

    conn = sqlite3.connect(store.settings.db_path, timeout=30)
    try:
        cols = [r[1] for r in conn.execute("PRAGMA table_info(samples)")]
        pid = conn.execute("SELECT participant_id, phase, trial FROM phases WHERE participant_id LIKE 'bot-%' LIMIT 1").fetchone()
        base = {c: 0.0 for c in cols}
        base.update(participant_id=pid[0], phase=pid[1], trial=pid[2], event="", task=0)
        sql = f"INSERT INTO samples ({', '.join(cols)}) VALUES ({', '.join('?' for _ in cols)})"
        batch = []
        for tick in range(rows):
            base["tick"] = tick
            base["wall_time"] = 1.8e9 + tick * 0.05
            batch.append(tuple(base[c] for c in cols))
            if len(batch) == 20_000:
                conn.executemany(sql, batch)
                batch.clear()
        conn.executemany(sql, batch)
        conn.commit()
    finally:
        conn.close()


def link_flood(base: str, study_token: str, seconds: float, sources: int = 20) -> dict[str, Any]:
    """Bots through the study link from `sources` addresses, each with a new platform ID: each
    one minted opens its page's websocket (the server loads the participant) and leaves."""
    import httpx

    out: dict[str, Any] = {"minted": 0, "sockets": 0, "status": {}, "errors": 0}
    lock = threading.Lock()
    # The clients first (each loads the CA bundle: seconds for 20 in a niced process), then the clock.
    clients = [httpx.Client(base_url=base, transport=httpx.HTTPTransport(local_address=src), timeout=10) for src in _sources(sources)]
    until = time.monotonic() + seconds

    def bot(src: str, k: int) -> None:
        with clients[k] as http:
            n = 0
            while time.monotonic() < until:
                n += 1
                try:
                    r = http.get(f"/s/{study_token}", params={"PROLIFIC_PID": f"bot{k}x{n}", "STUDY_ID": "s", "SESSION_ID": f"{k}-{n}"})
                except httpx.HTTPError:
                    with lock:
                        out["errors"] += 1
                    continue
                with lock:
                    out["status"][str(r.status_code)] = out["status"].get(str(r.status_code), 0) + 1
                if r.status_code != 303:
                    time.sleep(0.5)
                    continue
                with lock:
                    out["minted"] += 1
                try:
                    ws, status = handshake(base, r.headers["location"].split("?")[0] + "/ws", source=src)
                except OSError:
                    ws = None
                if ws is not None:
                    with lock:
                        out["sockets"] += 1
                    ws.settimeout(2.0)
                    try:
                        ws.recv(4096)  # the first screen: the session is loaded
                    except OSError:
                        pass
                    ws.close()

    threads = [threading.Thread(target=bot, args=(src, k)) for k, src in enumerate(_sources(sources))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return out


def run(kind: str, base: str, paths: list[str], seconds: float, token: str) -> dict[str, Any]:
    if kind == "none":
        time.sleep(seconds)
        return {}
    if kind == "ping-flood":
        return ws_flood(base, paths, seconds, PING * 10_000, 10_000)
    if kind == "fragments":
        n = 512 * 1024
        return ws_flood(base, paths[:1], seconds, _frag(True, False) + _frag(False, False) * (n - 2) + _frag(False, True), n)
    if kind == "silent-sockets":
        return hold_sockets(base, seconds, 1000, 20, slow=False)
    if kind == "slow-sockets":
        return hold_sockets(base, seconds, 2250, 20, slow=True)
    if kind == "export":
        return exports(base, token, seconds)
    if kind == "link-flood":
        return link_flood(base, paths[0], seconds)  # paths: the study link's token
    raise ValueError(f"unknown attack {kind!r}")
