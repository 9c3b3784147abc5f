"""Hostile input on the participant page's websockets of the real server.

What the page (static/client/participant.js) sends on its websocket `/p/<token>/ws`, as
app/live/wire.py defines it: ``keys`` {keys, t, now}, ``stick`` {fwd, turn, t, now},
``face`` {yaw}, ``focus`` {focused}, ``start`` (Start / Continue / Enter), ``clock``
{server, now} (answers to the server's probes), ``drawn`` {seg, tick, pose, robot, head};
the server also answers ``ping`` {now} with a pong. There is no client-id handshake: the
token in the path names the participant, and the server speaks first (screen, state).

A fuzzed participant F and a bystander A run phases on the shared `server` at the same
time. Whatever F sends, each example checks that F's connection still answers, that the
server counted exactly the messages it had to refuse (oversize, binary, bad JSON, wrong
types, missing or extra fields, out of range, NaN/inf) and let the others through, and
that what got through is within the documented ranges. At the end A's rows have a row
for every tick it ran (gaps only where the server reports missed ticks), nobody was
paused, the server logged no failure of ours, and `PRAGMA integrity_check` is ok.
Frames that break the websocket protocol itself (over uvicorn's 1 MiB, invalid UTF-8 in
a text frame, a dropped TCP connection) close only F's connection; F then resumes.
"""

from __future__ import annotations

import json
import math
import os
import re
import socket
import sqlite3
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings, strategies as st
from pydantic import ValidationError
from websockets.exceptions import ConnectionClosed

from app.live.wire import (
    CLIENT_MESSAGE,
    DRAWN_BATCH,
    ClockMessage,
    DrawnMessage,
    FaceMessage,
    FocusMessage,
    KeysMessage,
    PingMessage,
    StartMessage,
    StickMessage,
)
from app.settings import Settings
from hai_server import ServerProcess, assert_every_tick_logged
from hai_wsclient import KeyClient

LIMIT = Settings().ws_max_message_bytes  # 2 KiB: larger messages are dropped and counted
RATE = 60.0  # messages/s this test sends to F at most: below the server's 240/s, so no drop is a rate drop

# --- the strategies ----------------------------------------------------------------------

ODD_TEXT = [
    "", " ", "w", "wasd", "WW", "WASD", "WASDWASD", "WASDWASDW", "Ｗ", "W\u0000", "W\u200b", "\u202eDSAW", "ẅ", "🤖", "W\n",
    " W", "W ", "null", "true", "1", "1.5", "-1", "NaN", "Infinity", "keys", "face", "focus", "start", "ping", "Keys", "KEYS",
    "ping\u0000", "\ufeffstart", "x" * 3000, "é" * 1500, "🤖" * 600,
]  # fmt: skip
ODD_NUMBERS = [
    math.nan, math.inf, -math.inf, -0.0, -1, -1e-300, 1e308, 5e-324, 2**53 + 1, 2**63, -(2**63), 10**30, 1e-7,
    math.pi / 2, math.pi / 2 + 1e-9, -math.pi / 2 - 1e-9, 1e6, 0.2,
]  # fmt: skip
text = st.text(st.characters(exclude_categories=("Cs",)), max_size=40)  # no lone surrogates: UTF-8 cannot carry them
weird = st.one_of(
    st.none(), st.booleans(), st.integers(-(10**25), 10**25), st.floats(allow_nan=True, allow_infinity=True),
    text, st.sampled_from(ODD_TEXT), st.sampled_from(ODD_NUMBERS),
    st.lists(st.integers(-3, 3), max_size=3), st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
)  # fmt: skip
page_ms = st.floats(0, 1e7, allow_nan=False)
VALID = {
    "keys": st.fixed_dictionaries(
        {"type": st.just("keys"), "keys": st.from_regex(r"W?A?S?D?", fullmatch=True), "t": page_ms, "now": page_ms}
    ),
    "face": st.fixed_dictionaries({"type": st.just("face"), "yaw": st.floats(-1.5, 1.5)}),
    "focus": st.fixed_dictionaries({"type": st.just("focus"), "focused": st.booleans()}),
    "start": st.just({"type": "start"}),
    "ping": st.fixed_dictionaries({"type": st.just("ping"), "now": page_ms}),
    "stick": st.fixed_dictionaries(
        {"type": st.just("stick"), "fwd": st.floats(-1, 1), "turn": st.floats(-1, 1), "t": page_ms, "now": page_ms}
    ),
    "clock": st.fixed_dictionaries({"type": st.just("clock"), "server": page_ms, "now": page_ms}),
    "drawn": st.fixed_dictionaries(
        {
            "type": st.just("drawn"),
            "reports": st.lists(
                st.fixed_dictionaries(
                    {
                        "seg": st.integers(0, 10**6),
                        "tick": st.integers(0, 10**6),
                        "pose": st.tuples(*[st.floats(-10, 10)] * 4).map(list),
                        "robot": st.one_of(st.none(), st.tuples(*[st.floats(-10, 10)] * 3).map(list)),
                        "head": st.one_of(st.none(), st.tuples(*[st.floats(-1, 1)] * 7).map(list)),
                    }
                ),
                min_size=1,
                max_size=8,
            ),
        }
    ),
}
valid_msg = st.one_of(*VALID.values())


@st.composite
def mutated(draw: st.DrawFn) -> Any:
    """A valid message with fields replaced by odd values, dropped, or added; or another JSON value."""
    if draw(st.integers(0, 7)) == 0:
        return draw(st.one_of(weird, st.lists(valid_msg, min_size=1, max_size=2)))  # not an object at all
    msg = dict(draw(valid_msg))
    for name in draw(st.lists(st.sampled_from([*msg, "type", "keys", "t", "now", "yaw", "focused", "extra"]), max_size=3)):
        how = draw(st.integers(0, 2))
        if how == 0:
            msg.pop(name, None)
        else:
            msg[name] = draw(weird)
    return msg


RAW = [
    '{"type":"face","yaw":NaN}', '{"type":"ping","now":Infinity}', '{"type":"ping","now":-Infinity}',
    '{"type":"ping","now":1' + "0" * 400 + "}", '{"type":"ping","now":1e-400}', '{"type":"face","yaw":-0}',
    '{"type":"keys","keys":"W","t":1,"now":1,"keys":"X"}', '{"type":"start","type":"keys"}', '{"type":"start","type":"start"}',
    '{"type":"keys","keys":"\\ud800","t":0,"now":0}', '{"type":"keys","keys":"\\u0057","t":0,"now":0}',
    "\ufeff" + '{"type":"start"}', '  {"type":"start"}\n', '{"type":"start"} {"type":"start"}', '{"type":"start",}',
    "{'type':'start'}", '{"type":"ping","now":0x10}', '{"type":"ping","now":01}', '{"type":"ping","now":.5}',
    "[" * 1000 + "]" * 1000, '{"a":' * 300 + "1" + "}" * 300, '{"type":"focus","focused":"true"}', '{"type":"ping","now":true}',
    '{"type":"ping","now":"1.5"}', "", " ", "null", "[]", "{}", '"start"', "0",
    '{"type":"start"}' + " " * LIMIT, '{"type":"keys","keys":"' + "W" * (LIMIT - 40) + '","t":0,"now":0}',
]  # fmt: skip


@st.composite
def text_frames(draw: st.DrawFn) -> str:
    kind = draw(st.integers(0, 9))
    if kind <= 1:
        return json.dumps(draw(valid_msg))
    if kind <= 5:
        return json.dumps(draw(mutated()), allow_nan=True, ensure_ascii=draw(st.booleans()))
    if kind == 6:
        return draw(st.sampled_from(RAW))
    if kind == 7:
        doc = json.dumps(draw(valid_msg))
        return doc[: draw(st.integers(0, len(doc) - 1))]  # cut short
    if kind == 8:
        return draw(st.text(max_size=60).filter(lambda s: not any(0xD800 <= ord(c) <= 0xDFFF for c in s)))
    n = draw(st.sampled_from([LIMIT + 1, LIMIT * 4, 60_000, 300_000]))  # oversize, up to uvicorn's 1 MiB
    return json.dumps({"type": "face", "yaw": 0.1, "pad": "x" * n})


binary_frames = st.one_of(
    st.binary(max_size=200),
    valid_msg.map(lambda m: json.dumps(m).encode()),  # a valid message, but as a binary frame
    st.sampled_from([b"\x00", b"\xff" * 10, os.urandom(64), b"\x93\x01\x02\x03", b"x" * (LIMIT + 1), b"x" * 200_000]),
)
frames = st.lists(st.one_of(text_frames(), text_frames(), text_frames(), binary_frames), min_size=1, max_size=6)


# --- the oracle -------------------------------------------------------------------------------


def refused(frame: str | bytes) -> tuple[bool, bool]:
    """(must be refused, may be refused) by the documented rules, with the server's own schema."""
    if isinstance(frame, bytes):
        return True, True
    if len(frame.encode()) > LIMIT:  # the limit counts UTF-8 bytes, not characters
        return True, True
    try:
        msg = CLIENT_MESSAGE.validate_json(frame)
    except (ValidationError, ValueError):
        return True, True
    _assert_sane(msg)
    return False, False


def _assert_sane(m: Any) -> None:
    """What the schema lets through must be within the documented ranges, whatever the JSON looked like."""
    if isinstance(m, KeysMessage):
        assert re.fullmatch(r"[WASD]{0,8}", m.keys), m
        assert math.isfinite(m.t) and math.isfinite(m.now) and m.t >= 0 and m.now >= 0, m
    elif isinstance(m, FaceMessage):
        assert math.isfinite(m.yaw) and abs(m.yaw) <= math.pi / 2, m
    elif isinstance(m, FocusMessage):
        assert m.focused in (True, False), m
    elif isinstance(m, PingMessage):
        assert math.isfinite(m.now) and m.now >= 0, m
    elif isinstance(m, StickMessage):
        assert -1 <= m.fwd <= 1 and -1 <= m.turn <= 1 and math.isfinite(m.t) and m.t >= 0, m
    elif isinstance(m, ClockMessage):
        assert math.isfinite(m.server) and math.isfinite(m.now) and m.server >= 0 and m.now >= 0, m
    elif isinstance(m, DrawnMessage):
        assert 1 <= len(m.reports) <= 2 * DRAWN_BATCH, m
        for r in m.reports:
            values = [*r.pose, *(r.robot or ()), *(r.head or ())]
            assert all(math.isfinite(v) and abs(v) <= 1e6 for v in values) and r.tick >= 0 and r.seg >= 0, m
    else:
        assert isinstance(m, StartMessage), m


# --- the two participants -----------------------------------------------------------------------


@dataclass
class Pair:
    server: ServerProcess
    a: KeyClient  # the bystander
    f: KeyClient  # the fuzzed participant
    a_id: str
    f_id: str
    f_path: str
    log_offset: int
    sent_at: list[float] = field(default_factory=list)
    errors: list[dict[str, Any]] = field(default_factory=list)
    pings: int = 0
    a_keys: int = 0
    a_last: float = 0.0

    def pace(self) -> None:
        """Stay below RATE messages/s towards F (one-second window)."""
        now = time.monotonic()
        self.sent_at = [t for t in self.sent_at if now - t < 1.0]
        if len(self.sent_at) >= RATE:
            time.sleep(1.0 - (now - self.sent_at[0]) + 0.01)
        self.sent_at.append(time.monotonic())

    def f_alive(self, timeout: float = 10.0) -> None:
        """F answers a ping (after everything sent before it); other messages are kept."""
        self.pings += 1
        token = 1_000_000.0 + self.pings
        self.pace()
        self.f.send({"type": "ping", "now": token})
        deadline = time.monotonic() + timeout
        while True:
            m = self.f.recv(timeout=max(0.01, deadline - time.monotonic()))
            if m.get("type") == "error":
                self.errors.append(m)
            if m.get("type") == "pong" and m.get("now") == token:
                return

    def walk_a(self) -> None:
        """The bystander changes keys now and then (and its messages are drained)."""
        if time.monotonic() - self.a_last < 0.4:
            return
        self.a_last = time.monotonic()
        self.a_keys += 1
        self.a.keys(["W", "WA", "W", "WD", "", "A"][self.a_keys % 6])
        try:
            while True:
                self.a.recv(timeout=0.001)
        except TimeoutError:
            pass

    def malformed(self, pid: str | None = None) -> int:
        return int(self.server.live(pid or self.f_id)["malformed_messages"])


def _started(c: KeyClient) -> None:
    c.wait_for(type="screen", screen="instructions")
    c.start()
    c.wait_for(type="screen", screen="running")


@pytest.fixture(scope="module")
def pair(server: ServerProcess) -> Iterator[Pair]:
    a_p = server.add_participant("wsfuzz-A", "--no-familiarization", "--no-practice", "--conditions", "psi=0.01")
    f_p = server.add_participant("wsfuzz-F", "--no-practice")
    a, f = KeyClient(server.ws_url, a_p.path), KeyClient(server.ws_url, f_p.path)
    try:
        _started(a)
        a.keys("W")
        _started(f)
        p = Pair(server, a, f, a_p.id, f_p.id, f_p.path, len(server.log_path.read_bytes()))
        yield p
        # After every test of this module that fuzzed, in whatever order they ran.
        _check_the_bystander_was_never_disturbed_and_the_database_is_sound(p)
    finally:
        a.close()
        f.close()


FUZZ = settings(
    max_examples=250,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example],
)


@FUZZ
@given(batch=frames)
def test_fuzz_key_websocket_messages(pair: Pair, batch: list[str | bytes]) -> None:
    before = pair.malformed()
    must = may = 0
    for fr in batch:
        m, y = refused(fr)
        must, may = must + m, may + y
        event("binary" if isinstance(fr, bytes) else "refused" if m else "accepted")
        pair.pace()
        pair.f.send(fr)
    pair.f_alive()
    pair.walk_a()
    got = pair.malformed() - before
    assert must <= got <= may, f"{got} messages counted as refused, expected {must}..{may}: {batch!r:.600}"


def test_error_replies_are_answers_with_a_reason_and_never_a_flood(pair: Pair) -> None:
    pair.f_alive()
    assert pair.errors, "refused messages were never answered"
    for e in pair.errors:
        assert isinstance(e["reason"], str) and e["reason"] and isinstance(e["malformed"], int), e
    counts = [e["malformed"] for e in pair.errors]
    assert counts == sorted(counts) and counts[-1] <= pair.malformed()
    time.sleep(0.25)  # the last error reply is older than the 0.2 s between replies
    pair.errors.clear()
    t0 = time.monotonic()
    for _ in range(50):
        pair.f.send("not json")
    pair.f_alive()
    assert 1 <= len(pair.errors) <= math.ceil((time.monotonic() - t0) / 0.2) + 1  # at most one every 0.2 s


def _closed_code(c: KeyClient, timeout: float = 10.0) -> int | None:
    deadline = time.monotonic() + timeout
    with pytest.raises(ConnectionClosed) as closed:
        while time.monotonic() < deadline:
            c.recv(timeout=max(0.01, deadline - time.monotonic()))
    return closed.value.rcvd.code if closed.value.rcvd is not None else None


@pytest.mark.parametrize("how", ["over 1 MiB", "invalid UTF-8 in a text frame", "TCP connection dropped"])
def test_protocol_violations_close_only_the_senders_connection(pair: Pair, how: str) -> None:
    server = pair.server
    n_a = len(server.samples(pair.a_id))
    if how == "over 1 MiB":
        pair.f.send("x" * (1 << 20 | 1))
        assert _closed_code(pair.f) == 1009  # message too big
    elif how == "invalid UTF-8 in a text frame":
        pair.f.conn.send(b'{"type":"start","x":"\xff\xfe"}', text=True)
        assert _closed_code(pair.f) == 1007  # invalid frame payload data
    else:
        sock = pair.f.conn.socket  # gone without a close frame, as when a laptop drops off the network
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        sock.shutdown(socket.SHUT_RDWR)
    # F's page reconnects as the real one does; the phase was paused and continues.
    pair.f.close()
    pair.f = KeyClient(server.ws_url, pair.f_path)
    deadline = time.monotonic() + 10
    while True:  # a "running" screen may come first: the pause is logged at the next tick
        screen = pair.f.recv(timeout=max(0.01, deadline - time.monotonic()))
        if screen.get("type") == "screen" and screen["screen"] != "running":
            break
    if screen["screen"] in ("paused", "instructions"):
        pair.f.start()
        pair.f.wait_for(type="screen", screen="running")
    pair.f_alive()
    pair.walk_a()
    pair.a.send({"type": "ping", "now": 7.0})
    assert pair.a.wait_for(type="pong")["now"] == 7.0  # the bystander's page was never closed
    deadline = time.monotonic() + 5
    while len(server.samples(pair.a_id)) < n_a + 10 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert len(server.samples(pair.a_id)) >= n_a + 10
    assert httpx.get(server.base_url + "/healthz", timeout=10).status_code == 200


def _check_the_bystander_was_never_disturbed_and_the_database_is_sound(pair: Pair) -> None:
    """Run by the `pair` fixture once the module's tests are done (any order, any subset)."""
    server = pair.server
    pair.a.send({"type": "ping", "now": 8.0})
    assert pair.a.wait_for(type="pong")["now"] == 8.0
    pair.f_alive()
    a_live = server.live(pair.a_id)
    assert a_live["status"] == "running" and a_live["connected"] and a_live["malformed_messages"] == 0
    # Each session's tick and missed ticks at one moment (`live`), compared with its rows up to
    # that tick: a loaded loop may miss a period after the moment, before the rows are read.
    f_live = server.live(pair.f_id)
    now = int(a_live["tick"])
    # A's row for a tick after now is committed: so is every row before it, A's and F's
    # (one writer, in order).
    deadline = time.monotonic() + 20
    while (server.query("SELECT max(tick) FROM samples WHERE participant_id = ?", (pair.a_id,))[0][0] or -1) <= now:
        assert time.monotonic() < deadline, "the bystander's rows stopped being committed"
        time.sleep(0.02)
    rows = server.samples(pair.a_id)
    assert {(r["phase"], r["trial"]) for r in rows} == {("trial", 1)}
    assert not any("paused" in r["event"] for r in rows)
    rows = [r for r in rows if r["tick"] <= now]
    ticks = np.array([r["tick"] for r in rows])
    assert_every_tick_logged(ticks, np.array([r["wall_time"] for r in rows]), a_live["missed_ticks"], min_rows=100)
    # F: every stored value finite and in the field; its own tick counts hold up too.
    f_rows = server.samples(pair.f_id)
    assert f_rows
    fld = Settings().field
    current = (f_rows[-1]["phase"], f_rows[-1]["trial"])  # F's phase then (it reaches no target)
    gaps = 0
    for key in {(r["phase"], r["trial"]) for r in f_rows}:
        t = np.array([r["tick"] for r in f_rows if (r["phase"], r["trial"]) == key and (key != current or r["tick"] <= f_live["tick"])])
        assert t[0] == 0 and (np.diff(t) >= 1).all()
        gaps += int((np.diff(t) - 1).sum())
    assert gaps == f_live["missed_ticks"], (gaps, f_live)
    for r in f_rows:
        for c in ("px", "py", "p_yaw", "p_face_yaw", "t", "wall_time"):
            assert math.isfinite(r[c]), (c, dict(r))
        assert abs(r["px"]) <= fld.width / 2 and abs(r["py"]) <= fld.height / 2
        assert re.fullmatch(r"W?A?S?D?", r["keys"]), r["keys"]
    # The server process is up and logged no failure of ours.
    assert server.proc is not None and server.proc.poll() is None
    new_log = server.log_path.read_bytes()[pair.log_offset :].decode(errors="replace")
    assert "tick loop failed" not in new_log and "Exception in ASGI application" not in new_log, new_log[-3000:]
    assert not re.search(r'File "[^"]*/app/[a-z_]+\.py"', new_log), new_log[-3000:]  # no traceback through our code
    conn = sqlite3.connect(server.data_dir / "hai.sqlite3", timeout=10)
    try:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        conn.close()
