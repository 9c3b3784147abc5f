"""One simulated participant of `hai bench load`: a page that walks to its targets over the key websocket.

What it steers by is its latest committed row, read from the SQLite file by one thread
(`Eyes`; the server is not asked: that would add load which real browsers do not cause),
dead-reckoned with its own keys. It reads every message the server sends (the `state` of
each tick among them); with views it also does what the real page does with them: answers
each running tick's `state` with a `drawn` report and each clock probe at once.
"""

from __future__ import annotations

import asyncio
import json
import math
import random
import sqlite3
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.live.wire import DRAWN_BATCH, DRAWN_BATCH_S

if TYPE_CHECKING:
    from app.bench.harness import BenchServer

TASK_TIMEOUT = 40.0  # s on one task before the "experimenter" skips it
CONTROL_DT = 0.1  # s between a simulated participant's decisions
SEE_DT = 0.1  # s between reads of the participants' latest rows
INTERP_TICKS = 2  # static/client/participant.js draws the robot 0.1 s (two ticks) behind its stream
ANSWERS = {"safety": "5", "likeability": "4", "in_my_way": "3", "understood_me": "4", "comments": "bench"}


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


# --- what the simulated participants see ----------------------------------------------------


_LATEST = (
    "SELECT wall_time, px, py, p_yaw, target_x, target_y, task, tick FROM samples "
    "WHERE participant_id = ? AND phase = ? AND trial = ? ORDER BY tick DESC LIMIT 1"
)


class Eyes(threading.Thread):
    """One thread that reads each running participant's latest committed row (WAL: never blocks the writer)."""

    def __init__(self, db_path: Path):
        super().__init__(name="bench-eyes", daemon=True)
        self.db_path = db_path
        self.want: dict[str, tuple[str, int]] = {}  # participant -> (phase, trial) running
        self.seen: dict[str, tuple[tuple[str, int], tuple[Any, ...]]] = {}
        self.stop = threading.Event()
        self.errors = 0

    def run(self) -> None:
        conn = sqlite3.connect(self.db_path, timeout=5, check_same_thread=False)
        try:
            while not self.stop.wait(SEE_DT):
                for pid, key in list(self.want.items()):
                    try:
                        row = conn.execute(_LATEST, (pid, *key)).fetchone()
                    except sqlite3.Error:
                        self.errors += 1
                        continue
                    if row is not None:
                        self.seen[pid] = (key, row)
        finally:
            conn.close()


# --- one simulated participant -------------------------------------------------------------------


@dataclass
class Walker:
    slot: int
    pid: str
    path: str
    rng: random.Random
    pids: list[str] = field(default_factory=list)
    phase: str = ""
    trial: int = 0
    screen: str = "waiting"
    screen_url: str | None = None
    keys: str = ""
    key_log: list[tuple[float, str]] = field(default_factory=list)  # (wall time sent, held keys)
    task_seen: tuple[str, int, int] | None = None
    task_since: float = 0.0
    escape_until: float = 0.0
    escape_keys: str = ""
    stuck_ref: tuple[float, float, float] | None = None  # (wall, x, y)
    sent: int = 0
    errors_received: int = 0
    questionnaires: int = 0
    participants_done: int = 0
    states: int = 0  # state messages read
    state_bytes: int = 0
    drawn_sent: int = 0  # reports of what the page drew at a tick
    drawn_out: list[dict[str, Any]] = field(default_factory=list)  # reports waiting to go together, as the page's
    drawn_out_since: float = 0.0
    clock_answers: int = 0


@dataclass
class Ctx:
    srv: BenchServer
    eyes: Eyes
    stop: asyncio.Event
    ws_url: str
    field: Any
    http: Any  # httpx.AsyncClient
    views: bool = False  # the page draws its view: answers each tick's state with what it drew, and the clock probes


def _predict(row: tuple[Any, ...], key_log: list[tuple[float, str]], now: float, fld: Any) -> tuple[float, float, float]:
    """The avatar now: the last committed row's pose moved on with the keys sent since (no collisions)."""
    t_row, x, y, yaw = float(row[0]), float(row[1]), float(row[2]), float(row[3])
    held = ""
    marks: list[tuple[float, str]] = []
    for t, k in key_log:
        if t <= t_row:
            held = k
        else:
            marks.append((t, k))
    marks.append((now, held if not marks else marks[-1][1]))
    t = t_row
    for te, k in marks:
        span = max(0.0, te - t)
        fwd = (fld.walk_speed if "W" in held else 0.0) - (fld.back_speed if "S" in held else 0.0)
        turn = (fld.turn_speed if "A" in held else 0.0) - (fld.turn_speed if "D" in held else 0.0)
        n = max(1, int(span / 0.02))
        h = span / n
        for _ in range(n if (fwd or turn) else 0):
            yaw += turn * h
            x += fwd * h * math.cos(yaw)
            y += fwd * h * math.sin(yaw)
        t, held = max(t, te), k
    return x, y, yaw


def _steer(w: Walker, ctx: Ctx, now: float) -> str:
    """Keys to hold now: turn towards the target, walk when roughly facing it."""
    got = ctx.eyes.seen.get(w.pid)
    if got is None or got[0] != (w.phase, w.trial):
        return ""  # nothing logged of this phase yet
    row = got[1]
    task = (w.phase, w.trial, int(row[6]))
    if task != w.task_seen:
        w.task_seen, w.task_since, w.stuck_ref = task, now, None
    if now < w.escape_until:
        return w.escape_keys
    # Stuck against a pole or the robot (the prediction ignores collisions): step aside.
    px, py = float(row[1]), float(row[2])
    if w.stuck_ref is None or math.hypot(px - w.stuck_ref[1], py - w.stuck_ref[2]) > 0.3:
        w.stuck_ref = (now, px, py)
    elif now - w.stuck_ref[0] > 1.5 and "W" in w.keys:
        w.stuck_ref = (now, px, py)
        w.escape_keys = w.rng.choice(["WA", "WD"])
        w.escape_until = now + w.rng.uniform(0.6, 1.2)
        return w.escape_keys
    x, y, yaw = _predict(row, w.key_log, now, ctx.field)
    e = _wrap(math.atan2(float(row[5]) - y, float(row[4]) - x) - yaw)
    side = "A" if e > 0 else "D"
    if abs(e) > 0.5:
        return side
    if abs(e) > 0.12:
        return "W" + side
    return "W"


async def _send(ws: Any, w: Walker, msg: dict[str, Any]) -> None:
    await ws.send(json.dumps(msg))
    w.sent += 1


async def _set_keys(ws: Any, w: Walker, keys: str) -> None:
    if keys == w.keys:
        return
    w.keys = keys
    now = time.time()
    w.key_log.append((now, keys))
    if len(w.key_log) > 200:
        del w.key_log[:100]
    ms = time.monotonic() * 1000.0
    await _send(ws, w, {"type": "keys", "keys": keys, "t": ms, "now": ms})


async def _page(w: Walker, ctx: Ctx) -> str:
    """One open page (one key websocket) until the phase flow or the bench ends it."""
    import websockets

    w.screen, w.screen_url = "waiting", None
    async with websockets.connect(f"{ctx.ws_url}{w.path}/ws", open_timeout=30, close_timeout=5, max_size=2**20, compression=None) as ws:
        screens: asyncio.Queue[dict[str, Any]] = asyncio.Queue()

        robots: list[Any] = []  # the robot of the last few states: the page draws it INTERP behind

        async def read() -> None:
            async for raw in ws:
                m = json.loads(raw)
                kind = m.get("type")
                if kind == "state":
                    w.states += 1
                    w.state_bytes += len(raw)
                    if ctx.views:
                        await _drawn(ws, w, m, robots)
                elif kind == "clock":
                    if ctx.views:
                        await _send(ws, w, {"type": "clock", "server": m["server"], "now": time.monotonic() * 1000.0})
                        w.clock_answers += 1
                elif kind == "screen":
                    await screens.put(m)
                elif kind == "error":
                    w.errors_received += 1

        reader = asyncio.create_task(read())
        start_at: float | None = None
        look_until = focus_back = 0.0
        try:
            w.keys = ""
            while not ctx.stop.is_set():
                if reader.done():
                    return "closed"
                while not screens.empty():
                    m = screens.get_nowait()
                    w.screen, w.screen_url = m["screen"], m.get("url")
                    if w.screen in ("instructions", "paused"):
                        w.phase, w.trial = m.get("phase") or "", int(m.get("trial") or 0)
                        start_at = time.monotonic() + w.rng.uniform(0.5, 2.0)  # reading the screen
                        ctx.eyes.want.pop(w.pid, None)
                    elif w.screen == "running":
                        w.phase, w.trial = m.get("phase") or w.phase, int(m.get("trial") or 0)
                        ctx.eyes.want[w.pid] = (w.phase, w.trial)
                        w.task_seen, w.task_since = None, time.time()
                    else:
                        ctx.eyes.want.pop(w.pid, None)
                        if w.screen in ("questionnaire", "end"):
                            return w.screen
                        if w.screen in ("takeover", "refused"):
                            return w.screen
                now_m = time.monotonic()
                if w.screen in ("instructions", "paused") and start_at is not None and now_m >= start_at:
                    start_at = None
                    await _send(ws, w, {"type": "start"})
                if w.screen == "running":
                    now = time.time()
                    if w.task_seen is not None and now - w.task_since > TASK_TIMEOUT:
                        w.task_since = now
                        await ctx.http.post(
                            f"{ctx.srv.base}/admin/api/participants/{w.pid}/skip-task", headers={"Authorization": f"Bearer {ctx.srv.token}"}
                        )
                    if focus_back and now_m >= focus_back:
                        focus_back = 0.0
                        await _send(ws, w, {"type": "focus", "focused": True})
                    if not focus_back:
                        await _set_keys(ws, w, _steer(w, ctx, now))
                        if w.rng.random() < CONTROL_DT / 150.0:  # about once in 2.5 minutes
                            await _set_keys(ws, w, "")
                            await _send(ws, w, {"type": "focus", "focused": False})
                            w.keys = ""
                            focus_back = now_m + w.rng.uniform(0.3, 1.5)
                    if now_m < look_until:  # mouse-look: the page sends face yaw every frame
                        for _ in range(3):
                            await _send(ws, w, {"type": "face", "yaw": round(w.rng.uniform(-1.2, 1.2), 4)})
                    elif w.rng.random() < CONTROL_DT / 8.0:
                        look_until = now_m + w.rng.uniform(0.3, 1.0)
                try:
                    await asyncio.wait_for(ctx.stop.wait(), CONTROL_DT * w.rng.uniform(0.8, 1.2))
                except TimeoutError:
                    pass
            return "stop"
        finally:
            ctx.eyes.want.pop(w.pid, None)
            reader.cancel()
            await asyncio.gather(reader, return_exceptions=True)


async def _drawn(ws: Any, w: Walker, m: dict[str, Any], robots: list[Any]) -> None:
    """What the page does with each tick's state: report what it drew at the tick's time.

    The page's own prediction from its keys is the logged pose (the same kinematics on the
    same grid); the robot it drew is the one `INTERP` (two ticks) behind, as the page
    interpolates it. The server's work per report is the same whatever the numbers."""
    if m.get("seg") is not None and robots and robots[-1][0] != m["seg"]:
        robots.clear()
    robots.append((m.get("seg"), m.get("robot")))
    del robots[: -INTERP_TICKS - 1]
    if m.get("tick") is None or not m.get("running"):
        return
    x, y, yaw = m["pose"]
    face = _wrap(yaw + float(m.get("face") or 0.0))
    robot = robots[0][1]
    now = time.monotonic()
    if not w.drawn_out:
        w.drawn_out_since = now
    w.drawn_out.append({"seg": m["seg"], "tick": m["tick"], "pose": [x, y, yaw, face], "robot": robot, "head": None})
    w.drawn_sent += 1
    if len(w.drawn_out) >= DRAWN_BATCH or now - w.drawn_out_since >= DRAWN_BATCH_S:
        out, w.drawn_out = w.drawn_out, []
        await _send(ws, w, {"type": "drawn", "reports": out})


async def walker(w: Walker, ctx: Ctx, ready: asyncio.Event) -> None:
    first = True
    while not ctx.stop.is_set():
        if first:
            await asyncio.sleep(w.rng.uniform(0.0, 2.0))  # pages do not open in lockstep
        outcome_task = asyncio.create_task(_page(w, ctx))
        if first:
            first = False
            ready.set()
        outcome = await outcome_task
        if outcome == "questionnaire" and w.screen_url:
            await asyncio.sleep(w.rng.uniform(1.0, 3.0))  # answering takes a while
            r = await ctx.http.post(ctx.srv.base + w.screen_url, data=ANSWERS)
            w.questionnaires += int(r.status_code == 303)
        elif outcome == "end":
            w.participants_done += 1
            w.pid = f"load-{w.slot}-{len(w.pids)}"
            w.path = await asyncio.to_thread(ctx.srv.add, w.pid, conditions=None)
            w.pids.append(w.pid)
        elif outcome in ("takeover", "refused", "closed"):
            await asyncio.sleep(1.0)
