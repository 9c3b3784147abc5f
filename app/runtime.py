"""The participants' live side: phase flow, the 20 Hz tick loop, key input, viser views.

Everything here runs on the server's asyncio loop (viser's callbacks hop over to it), so
a session's state needs no locks. Each running phase has one task that ticks on a
drift-free schedule (deadline = start + k * 50 ms): a tick's lateness is its actual start
minus its deadline; a period the task misses entirely is skipped, not caught up, and
leaves a gap in ``tick``. Between ticks the task draws extra camera frames (view_hz),
integrating the avatar to the frame time, so the view moves faster than the log.

Pause and resume follow SPEC §5: closing the page, losing the connection, a second
tab taking over or the 3D view dropping pauses a running phase. The tick that notices
it is logged with ``paused`` and no rows follow; ``Continue`` on the page logs the next
row with ``resumed``, the robot back at home and the participant where they were.
"""

from __future__ import annotations

import asyncio
import heapq
import json
import logging
import math
import secrets
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field as dc_field
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError
from starlette.websockets import WebSocket, WebSocketDisconnect, WebSocketState

from app.rings import Ring
from app.schemas import (
    CLIENT_MESSAGE,
    FaceMessage,
    FocusMessage,
    KeysMessage,
    LiveSnapshot,
    ParticipantRecord,
    PingMessage,
    PoseOut,
    StartMessage,
    StatePoint,
)
from app.session import (
    INSTRUCTIONS,
    MAX_CLIENT_DELAY,
    PAUSED_LINES,
    PAUSED_ROBOT_LINE,
    KeyInput,
    PhaseState,
    Step,
    Trails,
    face_world,
    integrate,
    make_phase,
    restore_phase,
    sample_row,
)
from app.settings import Settings
from app.storage import Store, steps_for
from model.geometry import Pose, facing
from model.params import DT

if TYPE_CHECKING:
    import viser

    from app.viser_scene import ParticipantScene

log = logging.getLogger(__name__)

CLOSE_TAKEN_OVER = 4001
CLOSE_REFUSED = 4002
CLOSE_FORGOTTEN = 4003


class PreciseTimer:
    """Wakes coroutines at monotonic deadlines with sub-millisecond precision.

    asyncio's own timers wait in epoll, whose timeout is whole milliseconds rounded up:
    every tick would start 0-1 ms late by construction. One thread sleeps until the
    earliest deadline (the OS sleeps to the microsecond) and hands the wake-up to the
    loop, which its self-pipe delivers at once.
    """

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, asyncio.AbstractEventLoop, asyncio.Future[None]]] = []
        self._cond = threading.Condition()
        self._seq = 0
        self._thread = threading.Thread(target=self._run, name="hai-timer", daemon=True)
        self._thread.start()

    async def sleep_until(self, deadline: float) -> None:
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[None] = loop.create_future()
        with self._cond:
            self._seq += 1
            heapq.heappush(self._heap, (deadline, self._seq, loop, fut))
            if self._heap[0][1] == self._seq:
                self._cond.notify()
        await fut

    def _run(self) -> None:
        with self._cond:
            while True:
                if not self._heap:
                    self._cond.wait()
                    continue
                wait = self._heap[0][0] - time.monotonic()
                if wait > 0:
                    self._cond.wait(wait)
                    continue
                _, _, loop, fut = heapq.heappop(self._heap)
                try:
                    loop.call_soon_threadsafe(_wake, fut)
                except RuntimeError:  # the loop has closed
                    pass


def _wake(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


TIMER = PreciseTimer()


class TokenBucket:
    """Per-connection rate limit: `rate` messages/s sustained, `burst` at once."""

    def __init__(self, rate: float, burst: int):
        self.rate, self.burst = rate, float(burst)
        self.tokens = float(burst)
        self.t = time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


@dataclass
class Session:
    """One participant on this server."""

    record: ParticipantRecord
    steps: list[str]
    step: Step
    trails: Trails
    status: str = "instructions"  # instructions, running, paused, questionnaire, end
    phase: PhaseState | None = None
    pose: Pose = Pose(0.0, 0.0, 0.0)
    face_offset: float = 0.0
    keys: KeyInput = dc_field(default_factory=KeyInput)
    pending_events: list[str] = dc_field(default_factory=list)
    key_ws: WebSocket | None = None
    viser_client: "viser.ClientHandle | None" = None
    scene: "ParticipantScene | None" = None
    proxy_close: Callable[[], Awaitable[None]] | None = None
    task: asyncio.Task[None] | None = None
    pause_requested: bool = False
    lateness_ms: Ring = dc_field(default_factory=lambda: Ring(20 * 600))
    missed_ticks: int = 0
    malformed: int = 0
    rate_limited: int = 0
    frames: int = 0  # camera frames sent to the viser client
    started_mono: float = 0.0

    @property
    def pid(self) -> str:
        return self.record.id


class Runtime:
    """All live sessions of one server process (``app.state.runtime``)."""

    def __init__(self, settings: Settings, store: Store):
        self.settings = settings
        self.store = store
        self.sessions: dict[str, Session] = {}
        self.loop: asyncio.AbstractEventLoop | None = None
        self.viser: "viser.ViserServer | None" = None
        self._proxy_links: dict[str, str] = {}  # nonce -> participant id, for viser clients
        self.frames_per_tick = max(1, round(settings.view_hz * DT))
        # Every tick's lateness on this server (bench server reads and resets it).
        self.all_lateness_ms = Ring(500_000)
        self.all_missed = 0
        self.all_ticks = 0
        self.malformed_total = 0

    # --- lifecycle -------------------------------------------------------------------------

    def bind(self, loop: asyncio.AbstractEventLoop, viser_server: "viser.ViserServer | None") -> None:
        self.loop = loop
        self.viser = viser_server
        if viser_server is not None:
            viser_server.on_client_connect(self._viser_connected)
            viser_server.on_client_disconnect(self._viser_disconnected)

    async def shutdown(self) -> None:
        """A clean stop pauses running phases (their last row says ``paused``)."""
        for s in list(self.sessions.values()):
            if s.status == "running":
                s.pause_requested = True
        tasks = [s.task for s in self.sessions.values() if s.task is not None]
        if tasks:
            await asyncio.wait(tasks, timeout=1.0)
        for t in tasks:
            t.cancel()

    # --- sessions -------------------------------------------------------------------------

    def _load(self, pid: str) -> Session | None:
        s = self.sessions.get(pid)
        if s is not None:
            return s
        rec = self.store.get_participant(pid)
        if rec is None:
            return None
        s = Session(
            record=rec,
            steps=steps_for(rec),
            step=Step(rec.step),
            trails=Trails(maxlen=int(self.settings.trail_seconds / DT)),
        )
        s.pose = Pose(*self.settings.field.start)
        self.sessions[pid] = s
        self._enter_step(s)
        return s

    def session_for(self, record: ParticipantRecord) -> Session:
        s = self._load(record.id)
        assert s is not None
        return s

    def current_step(self, pid: str) -> str | None:
        """The live step if the participant is on this server, else the stored one."""
        s = self.sessions.get(pid)
        return s.step.key if s is not None else self.store.step(pid)

    def _enter_step(self, s: Session) -> None:
        """Set up the session for its current step (also after a restart)."""
        st = s.step
        if st.name == "end":
            s.status, s.phase = "end", None
            return
        if st.name == "questionnaire":
            s.status, s.phase = "questionnaire", None
            return
        ph = self.store.phase(s.pid, st.name, st.trial)
        if ph is None:  # inconsistent data: skip forward rather than trap the participant
            log.error("participant %s: no stored phase for step %s", s.pid, st.key)
            self._advance(s)
            return
        if ph.status in ("done", "aborted"):
            self._advance(s)
            return
        s.phase = make_phase(self.settings, s.record, ph, resumes=ph.resumes)
        s.pose = s.phase.run.participant
        s.face_offset = 0.0
        s.trails.clear()
        if ph.status == "running":
            # The phase was under way when the server stopped: continue it like a pause.
            restore_phase(s.phase, self.store.last_sample(s.pid, ph.phase, ph.trial))
            s.pose = s.phase.run.participant
            if s.phase.run.done:
                self._finish_phase(s, "done")
                return
            s.status = "paused"
        else:
            s.status = "instructions"

    def _advance(self, s: Session) -> None:
        i = s.steps.index(s.step.key)
        s.step = Step(s.steps[min(i + 1, len(s.steps) - 1)])
        self._enter_step(s)

    def _finish_phase(self, s: Session, status: str) -> None:
        """End the current phase (done or aborted) and move on; the DB follows via the writer."""
        assert s.step.is_phase
        here = s.step.key
        nxt = s.steps[s.steps.index(here) + 1]
        name, trial = s.step.name, s.step.trial
        self.store.run(self.store.op_end_phase(s.pid, name, trial, status, time.time(), here, nxt))
        if s.task is not None and s.task is not asyncio.current_task():
            s.task.cancel()
        s.task = None
        s.pause_requested = False
        self._advance(s)
        self._send_screen(s)
        self._render(s)

    # --- starting, pausing ---------------------------------------------------------------

    def start(self, s: Session) -> bool:
        """Enter / Start / Continue on the page."""
        if s.status not in ("instructions", "paused") or s.phase is None:
            return False
        if s.task is not None and not s.task.done():
            return False  # still finishing the pause tick
        assert self.loop is not None
        now = time.monotonic()
        ph = s.phase
        if s.status == "instructions":
            self.store.run(self.store.op_start_phase(s.pid, ph.record.phase, ph.record.trial, time.time()))
        else:
            ph.run.interrupt()  # robot home (SPEC §5); the participant stays
            ph.resume_pending = True
            self.store.run(self.store.op_resumed(s.pid, ph.record.phase, ph.record.trial))
        s.status = "running"
        s.pause_requested = False
        s.keys.advance(now, s.keys.current())
        s.keys.since = now
        t0 = self._free_slot(now)
        s.started_mono = t0
        s.task = self.loop.create_task(self._ticker(s, t0), name=f"tick-{s.pid}")
        self._send_screen(s)
        return True

    SLOTS = 50  # 1 ms slots of the 50 ms period

    def _free_slot(self, now: float) -> float:
        """The first tick time, within 50 ms of now, in the least used 1 ms slot of the period.

        Sessions whose ticks fall in the same millisecond wait for each other; spreading
        them over the period keeps every tick close to its deadline with many participants.
        """
        used = [0] * self.SLOTS
        for o in self.sessions.values():
            if o.status == "running" and o.task is not None:
                used[int((o.started_mono % DT) * 1000) % self.SLOTS] += 1
        here = int(now * 1000) % self.SLOTS
        best = min(range(self.SLOTS), key=lambda b: (used[b], (b - here) % self.SLOTS))
        wait_ms = (best - here) % self.SLOTS
        return (math.floor(now * 1000) + wait_ms) / 1000.0 + 0.0005

    def pause(self, s: Session, reason: str) -> None:
        if s.status == "running":
            log.info("participant %s: pausing (%s)", s.pid, reason)
            s.pause_requested = True

    # --- the tick loop ---------------------------------------------------------------------

    async def _ticker(self, s: Session, t0: float) -> None:
        m = self.frames_per_tick
        sub = DT / m
        k = 0  # sub-slot index; every m-th is a tick
        last_t = t0
        try:
            while True:
                deadline = t0 + k * sub
                if deadline > time.monotonic():
                    await TIMER.sleep_until(deadline)
                now = time.monotonic()
                if k % m:
                    self._render(s, now)
                    k += 1
                    continue
                late = now - deadline
                if late >= DT:
                    # Whole periods missed: not caught up, they leave a gap in `tick`.
                    n = int(late // DT)
                    k += n * m
                    deadline += n * DT
                    late = now - deadline
                    if s.phase is not None:
                        s.phase.run.tick += n
                    s.missed_ticks += n
                    self.all_missed += n
                s.lateness_ms.append(late * 1000.0)
                self.all_lateness_ms.append(late * 1000.0)
                self.all_ticks += 1
                ended = self._tick(s, deadline, last_t)
                last_t = deadline
                k += 1
                if ended:
                    return
                self._render(s, deadline)
        except asyncio.CancelledError:
            raise
        except Exception:  # noqa: BLE001 - one participant's bug must not stop the server
            log.exception("participant %s: tick loop failed; pausing", s.pid)
            s.status = "paused"
            s.task = None
            self._send_screen(s)

    def _tick(self, s: Session, t: float, t_prev: float) -> bool:
        """One 50 ms period ending at t: integrate, step the phase, log. True when the loop ends."""
        ph = s.phase
        assert ph is not None
        run = ph.run
        robot_xy = (run.robot.pose.x, run.robot.pose.y) if run.robot is not None else None
        keys_logged = s.keys.held_during(t)
        pose, held = integrate(s.pose, s.keys.held, s.keys.events, s.keys.since, t, self.settings, robot_xy)
        s.keys.advance(t, held)
        pausing = s.pause_requested
        extra = list(s.pending_events)
        s.pending_events.clear()
        if ph.resume_pending:
            extra.insert(0, "resumed")
            ph.resume_pending = False
        if pausing:
            extra.append("paused")
        rec = run.step(pose)
        s.pose = rec.participant
        fw = face_world(s.pose.yaw, s.face_offset)
        row = sample_row(s.pid, ph, rec, time.time(), fw, keys_logged, extra)
        if self.store.writer is not None:
            self.store.writer.append(row)
        ph.started = True
        s.trails.participant.append((s.pose.x, s.pose.y))
        if rec.robot is not None:
            s.trails.robot.append((rec.robot.x, rec.robot.y))
        if rec.robot_state is not None and rec.robot_est is not None and ph.record.phase == "trial":
            s.trails.state.append((rec.tick * DT, *rec.robot_state, *rec.robot_est))
        if "reached" in rec.events or "skipped" in rec.events:
            if run.done:
                s.task = None
                self._finish_phase(s, "done")
                return True
            self._send_progress(s)
        if pausing:
            s.status = "paused"
            s.pause_requested = False
            s.task = None
            s.keys.reset(t)
            self._send_screen(s)
            return True
        return False

    # --- the view ------------------------------------------------------------------------

    def _view_pose(self, s: Session, t: float | None) -> Pose:
        """The avatar now: the last tick's pose integrated to `t` with the keys since (not logged)."""
        if t is None or s.status != "running" or s.phase is None:
            return s.pose
        run = s.phase.run
        robot_xy = (run.robot.pose.x, run.robot.pose.y) if run.robot is not None else None
        pose, _ = integrate(s.pose, s.keys.held, s.keys.events, s.keys.since, t, self.settings, robot_xy)
        return pose

    def _render(self, s: Session, t: float | None = None) -> None:
        if s.scene is None:
            return
        run = s.phase.run if s.phase is not None else None
        robot = run.robot.pose if (run is not None and run.robot is not None) else None
        target = run.target if (run is not None and not run.done and s.status in ("running", "paused", "instructions")) else None
        if s.status == "instructions":
            target = None  # nothing is red before the phase starts
            if robot is not None:  # shown at home facing the participant, as it will start
                home = self.settings.field.home
                robot = Pose(home[0], home[1], facing(home, (s.pose.x, s.pose.y)))
        try:
            s.scene.frame(self._view_pose(s, t), s.face_offset, robot, target)
            s.frames += 1
        except Exception:  # noqa: BLE001 - a dying viser client must not stop the ticks
            log.debug("participant %s: frame failed", s.pid, exc_info=True)

    # --- the key websocket ---------------------------------------------------------------

    async def key_socket(self, ws: WebSocket, record: ParticipantRecord) -> None:
        """Serve the participant page's key/control websocket until it closes."""
        s = self.session_for(record)
        await ws.accept()
        if s.key_ws is not None:
            if self.settings.second_tab == "refuse":
                await self._send(ws, self._screen_msg(s, override="refused"))
                await ws.close(CLOSE_REFUSED)
                return
            old = s.key_ws
            s.key_ws = None
            self.pause(s, "a second tab took over")
            await self._send(old, {"type": "screen", "screen": "takeover", "title": "Opened elsewhere",
                                   "lines": ["This experiment is now open in another tab or window.", "You can close this one."],
                                   "button": None, "progress": ""})
            try:
                await old.close(CLOSE_TAKEN_OVER)
            except Exception:  # noqa: BLE001
                pass
            if s.proxy_close is not None:
                await s.proxy_close()
        s.key_ws = ws
        bucket = TokenBucket(self.settings.ws_rate_per_s, self.settings.ws_burst)
        self._send_screen(s)
        await self._send(ws, {"type": "view", "ready": s.scene is not None})
        limit = self.settings.ws_max_message_bytes
        last_error_reply = 0.0
        try:
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                recv = time.monotonic()
                data = msg.get("text")
                problem = None
                if data is None:
                    problem = "binary messages are not accepted"
                elif len(data) > limit or len(data.encode("utf-8", "surrogatepass")) > limit:
                    # the limit is in bytes; the cheap character count refuses most first
                    problem = f"message larger than {limit} bytes"
                elif not bucket.take():
                    s.rate_limited += 1
                    problem = "rate limit exceeded"
                if problem is None:
                    try:
                        parsed = CLIENT_MESSAGE.validate_json(data)
                    except (ValidationError, ValueError) as e:
                        problem = "malformed message: " + (e.errors()[0]["msg"] if isinstance(e, ValidationError) else str(e))
                    else:
                        if s.key_ws is not ws:
                            break
                        self._handle(s, parsed, recv)
                        continue
                s.malformed += 1
                self.malformed_total += 1
                if recv - last_error_reply > 0.2:  # never let errors become a reply flood
                    last_error_reply = recv
                    await self._send(ws, {"type": "error", "reason": problem, "malformed": s.malformed})
        except WebSocketDisconnect:
            pass
        finally:
            if s.key_ws is ws:
                s.key_ws = None
                self._key_change(s, "", time.monotonic())
                self.pause(s, "the page closed or lost its connection")

    def _handle(self, s: Session, m: Any, recv: float) -> None:
        assert self.loop is not None
        if isinstance(m, KeysMessage):
            # The page stamps the event; keep only its own delay, so clocks need not agree.
            delay = min(max((m.now - m.t) / 1000.0, 0.0), MAX_CLIENT_DELAY)
            t = recv - delay
            self._key_change(s, m.keys, t)
            if s.status == "running":
                self._render(s, time.monotonic())  # show the change now, not at the next frame slot
        elif isinstance(m, FaceMessage):
            s.face_offset = m.yaw
        elif isinstance(m, FocusMessage):
            if not m.focused:
                self._key_change(s, "", time.monotonic())
            if s.status == "running":
                s.pending_events.append("focus_gained" if m.focused else "focus_lost")
        elif isinstance(m, StartMessage):
            self.start(s)
        elif isinstance(m, PingMessage):
            self._post(s, {"type": "pong", "now": m.now})

    def _key_change(self, s: Session, keys: str, t: float) -> None:
        if keys != s.keys.current():
            s.keys.change(keys, t)

    async def _send(self, ws: WebSocket, msg: dict[str, Any]) -> None:
        try:
            if ws.client_state == WebSocketState.CONNECTED:
                await ws.send_text(json.dumps(msg))
        except Exception:  # noqa: BLE001 - a closing socket
            pass

    def _post(self, s: Session, msg: dict[str, Any]) -> None:
        """Send without awaiting (from the tick loop)."""
        if s.key_ws is not None and self.loop is not None:
            self.loop.create_task(self._send(s.key_ws, msg))

    # --- what the page shows ---------------------------------------------------------------

    def progress_text(self, s: Session) -> str:
        st = s.step
        n_trials = len(s.record.conditions)
        if st.name == "questionnaire":
            return f"Questionnaire {st.trial} of {n_trials}"
        if st.name == "end":
            return "Finished"
        if s.phase is None:
            return ""
        run = s.phase.run
        n = len(run.targets)
        i = min(run.task_index + 1, n)
        if st.name == "trial":
            return f"Trial {st.trial} of {n_trials} \u2014 Task {i} of {n}"
        return f"{st.name.capitalize()} \u2014 Walk {i} of {n}"

    def _screen_msg(self, s: Session, override: str | None = None) -> dict[str, Any]:
        screen = override or s.status
        msg: dict[str, Any] = {"type": "screen", "screen": screen, "progress": self.progress_text(s), "button": None,
                               "title": "", "lines": [], "phase": s.step.name, "trial": s.step.trial}
        if screen == "instructions":
            title, lines = INSTRUCTIONS[s.step.name]
            if s.step.name == "trial":
                title = f"Trial {s.step.trial} of {len(s.record.conditions)}"
            msg.update(title=title, lines=lines + ["Press Enter or click Start when you are ready."], button="Start")
        elif screen == "paused":
            lines = list(PAUSED_LINES)
            if s.step.name != "familiarization":
                lines[-1] += " " + PAUSED_ROBOT_LINE
            msg.update(title="Paused", lines=lines + ["Press Enter or click Continue when you are ready."], button="Continue")
        elif screen == "questionnaire":
            msg.update(title="Questionnaire", lines=["Please answer a few questions about the robot."],
                       url=f"/p/{s.record.token}/questionnaire/{s.step.trial}")
        elif screen == "end":
            msg.update(title="Thank you!", lines=["You have finished the experiment. You may close this window now."],
                       url=f"/p/{s.record.token}")
        elif screen == "refused":
            msg.update(title="Already open", lines=["This experiment is already open in another tab or window.",
                                                     "Close the other one, then reload this page."])
        elif screen == "running":
            msg.update(title="", lines=[])
        return msg

    def _send_screen(self, s: Session) -> None:
        self._post(s, self._screen_msg(s))

    def _send_progress(self, s: Session) -> None:
        self._post(s, {"type": "progress", "progress": self.progress_text(s)})

    # --- viser clients -------------------------------------------------------------------

    def new_proxy_link(self, pid: str) -> str:
        """A one-time nonce the proxy puts into viser's websocket path to name the participant."""
        nonce = secrets.token_urlsafe(16)
        self._proxy_links[nonce] = pid
        return nonce

    def drop_proxy_link(self, nonce: str) -> None:
        self._proxy_links.pop(nonce, None)

    def set_proxy_closer(self, pid: str, closer: Callable[[], Awaitable[None]] | None) -> Callable[[], Awaitable[None]] | None:
        """The newest proxied view of a participant; returns the one it replaces."""
        s = self.sessions.get(pid)
        if s is None:
            return None
        old, s.proxy_close = s.proxy_close, closer
        return old

    def _nonce_of(self, client: "viser.ClientHandle") -> str | None:
        # viser 1.1 keeps each client's websocket in its server's _live_connections; the
        # request path carries our nonce. (No public API names the connection's request.)
        assert self.viser is not None
        try:
            conn = self.viser._websock_server._live_connections[client.client_id]  # type: ignore[attr-defined]
            path = conn.request.path
        except (AttributeError, KeyError):
            return None
        from urllib.parse import parse_qs, urlsplit

        return (parse_qs(urlsplit(path).query).get("hai") or [None])[0]

    async def _viser_connected(self, client: "viser.ClientHandle") -> None:
        # Runs on viser's own event loop thread.
        nonce = self._nonce_of(client)
        pid = self._proxy_links.get(nonce) if nonce else None
        if pid is None or self.loop is None:
            return
        self.loop.call_soon_threadsafe(self._attach_viser, pid, client)

    async def _viser_disconnected(self, client: "viser.ClientHandle") -> None:
        if self.loop is not None:
            self.loop.call_soon_threadsafe(self._detach_viser, client)

    def _attach_viser(self, pid: str, client: "viser.ClientHandle") -> None:
        from app.viser_scene import ParticipantScene

        s = self.sessions.get(pid)
        if s is None:
            return
        try:
            scene = ParticipantScene(client, self.settings.field)
        except Exception:  # noqa: BLE001
            log.exception("participant %s: building the scene failed", pid)
            return
        s.viser_client, s.scene = client, scene
        self._render(s)
        self._post(s, {"type": "view", "ready": True})

    def _detach_viser(self, client: "viser.ClientHandle") -> None:
        for s in self.sessions.values():
            if s.viser_client is client:
                s.viser_client, s.scene = None, None
                self.pause(s, "the 3D view disconnected")
                self._post(s, {"type": "view", "ready": False})

    # --- the experimenter's side (app/routers/admin.py) ----------------------------------

    def active_ids(self) -> list[str]:
        """Participants with an open page or a running phase on this server."""
        return sorted(pid for pid, s in self.sessions.items() if s.key_ws is not None or s.status == "running")

    def live(self, participant_id: str) -> LiveSnapshot | None:
        s = self.sessions.get(participant_id) or self._load(participant_id)
        if s is None:
            return None
        run = s.phase.run if s.phase is not None else None
        robot = run.robot.pose if (run is not None and run.robot is not None) else None
        in_phase = run is not None and not run.done
        status = s.status if (s.key_ws is not None or s.status in ("running", "end")) else "offline"
        return LiveSnapshot(
            participant_id=s.pid,
            phase=s.step.name,
            trial=s.step.trial,
            task=(run.task_index + 1) if in_phase else 0,
            n_tasks=len(run.targets) if run is not None else 0,
            target=run.target if in_phase else None,
            target_xy=tuple(run.target_position()) if in_phase else None,  # type: ignore[arg-type]
            participant=PoseOut(x=s.pose.x, y=s.pose.y, yaw=s.pose.yaw),
            face_yaw=face_world(s.pose.yaw, s.face_offset),
            robot=PoseOut(x=robot.x, y=robot.y, yaw=robot.yaw) if robot is not None else None,
            participant_trail=list(s.trails.participant),
            robot_trail=list(s.trails.robot),
            state_history=[StatePoint(t=t, c=c, a=a, est_c=ec, est_a=ea) for t, c, a, ec, ea in s.trails.state],
            tick=run.tick if run is not None else 0,
            connected=s.key_ws is not None,
            status=status,
            malformed_messages=s.malformed,
            tick_late_ms_p99=s.lateness_ms.quantile(0.99),
            missed_ticks=s.missed_ticks,
            view_frames=s.frames,
        )

    def skip_task(self, participant_id: str) -> bool:
        """End the current task at the next tick, marked ``skipped``."""
        s = self.sessions.get(participant_id) or self._load(participant_id)
        if s is None or s.phase is None or s.status not in ("running", "paused") or s.phase.run.done:
            return False
        s.phase.run.skip()
        return True

    def abort_trial(self, participant_id: str) -> bool:
        """Abort the current phase (a trial goes on to its questionnaire)."""
        s = self.sessions.get(participant_id) or self._load(participant_id)
        if s is None or not s.step.is_phase or s.phase is None:
            return False
        # A phase not yet begun is recorded as aborted too, so that it is not offered again.
        if s.task is not None:
            s.task.cancel()
            s.task = None
        self._finish_phase(s, "aborted")
        return True

    def forget(self, participant_id: str) -> None:
        """Drop a participant's live state (before withdrawal deletes their data)."""
        s = self.sessions.pop(participant_id, None)
        if s is None:
            return
        if s.task is not None:
            s.task.cancel()
        if self.store.writer is not None:
            self.store.writer.drop_participant(participant_id)
        if s.key_ws is not None and self.loop is not None:
            ws = s.key_ws
            self.loop.create_task(self._close_forgotten(ws))
        if s.proxy_close is not None and self.loop is not None:
            self.loop.create_task(s.proxy_close())

    async def _close_forgotten(self, ws: WebSocket) -> None:
        await self._send(ws, {"type": "screen", "screen": "end", "title": "Ended", "lines": ["This session has ended."],
                              "button": None, "progress": ""})
        try:
            await ws.close(CLOSE_FORGOTTEN)
        except Exception:  # noqa: BLE001
            pass

    def refresh(self, participant_id: str) -> None:
        """Re-read the stored step (after a questionnaire was submitted)."""
        s = self.sessions.get(participant_id)
        if s is None or s.status == "running":
            return
        step = self.store.step(participant_id)
        if step is not None and step != s.step.key:
            s.step = Step(step)
            self._enter_step(s)
            self._send_screen(s)

    # --- measurements (bench server) -------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        lat = self.all_lateness_ms
        w = self.store.writer
        return {
            "ticks": self.all_ticks,
            "missed_ticks": self.all_missed,
            "tick_late_ms_p50": lat.quantile(0.50),
            "tick_late_ms_p99": lat.quantile(0.99),
            "tick_late_ms_max": lat.quantile(1.0),
            "running": sum(1 for s in self.sessions.values() if s.status == "running"),
            "malformed_messages": self.malformed_total,
            "writer": None if w is None else {"commits": w.commits, "rows": w.rows_written, "errors": w.errors,
                                                "max_commit_ms": round(w.max_commit_ms, 2)},
        }

    def reset_stats(self) -> None:
        self.all_lateness_ms.clear()
        self.all_missed = 0
        self.all_ticks = 0

