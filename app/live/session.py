"""One participant on this server: their flow and page, their phase's 20 Hz loop (`run`);
carries out what the flow returns.

Everything here runs on the server's asyncio loop, so a session needs no locks. The only
store calls are the writer's `append` and `submit`, which queue and return at once.

The page draws the participant's own motion itself (static/client/); the session streams
what the server decides (the robot, the target, the logged pose) once a tick, and holds
each tick's row for the page's report of what it drew at that tick's time (the page's
socket puts it in the row): a row waits for its report at most `drawn_wait` before it
goes to the writer without one.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field as dc_field
from typing import Any

import msgspec
from starlette.websockets import WebSocket, WebSocketState

from app.flow import ParticipantFlow, SceneView, SessionStatus, Step, StepKind, Transition
from app.flow.ops import RecordTelemetry
from app.live.clock import TickStats
from app.live.leases import LeaseWindow
from app.live.rings import Ring, Trails
from app.live.screens import progress_message, screen_message
from app.live.wire import LiveSnapshot, PoseOut, StatePoint
from app.settings import Settings
from app.store import Store
from experiments.data.records import NOT_DRAWN, StoredRow
from model.geometry import face_world
from model.params import DT

#: Events the page marks with a short, neutral cue (static/participant.js): a task's
#: target reached, and walking into a wall, a pole or the robot.
CUES = ("reached", "bumped")

log = logging.getLogger(__name__)
#: One line per thing an experimenter would want in the server's log (never a token):
#: connections, starts, pauses, resumes, task and phase ends, aborts, skips, questionnaires.
events = logging.getLogger("app.events")


#: The shortest wait handed to the loop's timer: uvloop's timers count whole milliseconds from
#: the start of the loop's turn, so they can fire up to a millisecond early, and a shorter
#: wait would fire at once and spin the loop until the deadline.
MIN_WAIT_S = 0.001


async def sleep_until(deadline: float) -> None:
    """Until the monotonic clock reaches `deadline`, never before it.

    The loop's own timer: a thread of our own that slept to the microsecond and woke the
    loop through its self-pipe kept ticks 0.1 ms closer to their deadlines, and cost a
    fifth of the server's CPU per participant at 25 participants (a thread switch, the
    GIL and a pipe write per wake-up; `hai bench load --views`). A wake-up that comes
    early (uvloop's timers, see MIN_WAIT_S) waits again for the rest.
    """
    while (left := deadline - time.monotonic()) > 0:
        await asyncio.sleep(max(left, MIN_WAIT_S))


@dataclass
class LiveSession:
    flow: ParticipantFlow
    store: Store
    loop: asyncio.AbstractEventLoop
    trails: Trails
    key_ws: WebSocket | None = None
    task: asyncio.Task[None] | None = None
    started_mono: float = 0.0  # the first tick time of the running phase
    lateness_ms: Ring = dc_field(default_factory=lambda: Ring(20 * 600))
    missed_ticks: int = 0
    malformed: int = 0
    states: int = 0  # state messages streamed to the page
    committing: Transition | None = None  # waiting for its operations to commit
    key_tab: str = ""  # the page load that holds the key socket
    retired_tabs: list[str] = dc_field(default_factory=list)  # taken over: they are refused
    storage_down: bool = False  # the page shows the storage screen
    lease: LeaseWindow = dc_field(default_factory=LeaseWindow)  # past it, another server may serve them
    # A stale lease's pause row (and the tick's transition), held until the lease is known:
    # another server may serve this participant by now (`fence`).
    fenced: tuple[StoredRow, Transition | None] | None = None
    # The stream's segment: a new one whenever the flow (not the input) sets the pose (a
    # new step, a start or resume), so the page knows to take the server's pose.
    seg: int = 0
    drawn_wait: float = Settings.model_fields["drawn_wait"].default  # the runtime passes the server's
    pending: deque[tuple[tuple[int, int], StoredRow, float]] = dc_field(default_factory=deque)  # (seg, tick), row, held until
    reports: bool = False  # this page reports what it drew (its rows wait for the report)
    drawn_rows: int = 0  # rows that went out with the page's report
    drawn_bad: int = 0  # reports the kinematics cannot explain
    in_flight: int = 0  # messages handed to the socket and not yet written
    sent_now: int = 0  # messages written at once (`send_now`), without a task
    states_dropped: int = 0  # tick states not sent to a page that stopped reading
    idle_since: float = dc_field(default_factory=time.monotonic)  # the page's last close (or the load)

    @property
    def pid(self) -> str:
        return self.flow.pid

    def retire_tab(self, tab: str) -> None:
        if tab and tab not in self.retired_tabs:
            self.retired_tabs = [*self.retired_tabs[-31:], tab]

    def idle(self, now: float, after: float) -> bool:
        """No page, nothing running or committing, for `after` seconds: memory the store can give back."""
        quiet = self.key_ws is None and self.committing is None and self.fenced is None and not self.pending
        stopped = self.flow.status is not SessionStatus.RUNNING and (self.task is None or self.task.done())
        return quiet and stopped and now - self.idle_since >= after

    @property
    def ticking(self) -> bool:
        return self.flow.status is SessionStatus.RUNNING and self.task is not None

    # --- carrying out the flow ----------------------------------------------------------

    def carry_out(self, tr: Transition, then: Callable[[bool], None] | None = None) -> asyncio.Future[bool]:
        """The database first: queue the transition's operations (after the rows logged
        before them), and apply it to memory only once they have committed and held.

        Until then the session is `committing` and takes no other move. A transition
        without operations (a pause) is applied at once. `then(applied)` runs after."""
        done: asyncio.Future[bool] = self.loop.create_future()
        if not tr.ops:
            self.apply(tr)
            done.set_result(True)
            if then is not None:
                then(True)
            return done
        self.committing = tr
        self.release_rows(flush=True)  # the rows logged before the move go first
        futures = [self.store.submit(op, urgent=True) for op in tr.ops]
        self.loop.create_task(self._commit_then_apply(tr, futures, done, then))
        return done

    async def _commit_then_apply(
        self, tr: Transition, futures: list[Any], done: asyncio.Future[bool], then: Callable[[bool], None] | None
    ) -> None:
        held = True
        try:
            for f in futures:
                held = bool(await asyncio.wrap_future(f)) and held
        except Exception as e:  # noqa: BLE001 - the writer stopped (shutdown during a storage fault)
            log.error("participant %s: %s not stored: %s", self.pid, tr.move, e)
            held = False
        if self.committing is tr:
            self.committing = None
        ok = held and self.flow.progress == tr.before
        if ok:
            self.apply(tr)
        else:
            if held:
                log.error("participant %s: %s committed but the flow moved meanwhile", self.pid, tr.move)
            else:
                log.warning("participant %s: %s did not hold in the database; memory unchanged", self.pid, tr.move)
            self.send_screen()
        if not done.done():
            done.set_result(ok)
        if then is not None:
            then(ok)

    def apply(self, tr: Transition) -> None:
        """The flow moves on; the page follows."""
        moved = tr.after.step != tr.before.step
        self.flow.accept(tr)
        events.info("participant %s: %s %s%s", self.pid, tr.move, tr.before.step.key, f" -> {tr.after.step.key}" if moved else "")
        if moved:
            self.trails.clear()
        self.seg += 1  # a new step, a start or a resume: the pose is the flow's, not the input's
        self.send_screen()
        self.send_state(None)

    async def run(self, t0: float, stats: TickStats) -> None:
        """The running phase's drift-free 20 Hz loop (deadline = t0 + k * 50 ms), until it stops.

        A tick's lateness is its actual start minus its deadline; a period the loop misses
        entirely is skipped, not caught up, and leaves a gap in ``tick``."""
        k = 0
        try:
            while True:
                deadline = t0 + k * DT
                if deadline > time.monotonic():
                    await sleep_until(deadline)
                now = time.monotonic()
                if now >= self.lease.until:
                    log.error("participant %s: this server's lease is stale; pausing, the pause row held back", self.pid)
                    self.fence(deadline)
                    return
                late = now - deadline
                if late >= DT:
                    # Whole periods missed: not caught up, they leave a gap in `tick`.
                    n = int(late // DT)
                    k += n
                    deadline += n * DT
                    late = now - deadline
                    self.flow.skip_periods(n)
                    self.missed_ticks += n
                    stats.missed += n
                stats.ticks += 1
                ended = self.tick(deadline, late, stats)
                k += 1
                if ended:
                    return
        except asyncio.CancelledError:
            raise
        except Exception:
            log.exception("participant %s: tick loop failed; pausing", self.pid)
            self.halt()

    def tick(self, t: float, late: float, stats: TickStats) -> bool:
        """One 50 ms period ending at t, begun `late` s after it: the flow's tick, its row to the
        writer, the histories. True when the phase stops."""
        res = self.flow.tick(t, time.time())
        self.hold_row(res.row, res.record.tick)
        self.send_state(t, res.record.tick, res.view)
        rec = res.record
        for cue in CUES:
            if cue in res.events:  # the same short cue in every condition; the row logs the event
                self.post({"type": "cue", "cue": cue})
        self.lateness_ms.append(late * 1000.0)
        stats.lateness_ms.append(late * 1000.0)
        self.trails.participant.append((rec.participant.x, rec.participant.y))
        if rec.robot is not None:
            self.trails.robot.append((rec.robot.x, rec.robot.y))
        if rec.robot_state is not None and rec.robot_est is not None and res.in_trial:
            self.trails.state.append((rec.tick * DT, *rec.robot_state, *rec.robot_est))
        if res.transition is not None:
            self.task = None  # this tick was the loop's last
            self.carry_out(res.transition)
            return True
        if res.task_ended:
            self.post(progress_message(self.flow))
        return False

    def fence(self, t: float) -> None:
        """This server's lease went stale mid-phase (a frozen process, an unreachable database):
        the phase pauses at this tick, but its row and any move it makes wait in `fenced`,
        for another server may already have taken the participant over. The next renewal
        that finds the lease still ours commits them (`unfence`); a lost lease drops them with
        the session. The page shows the storage screen meanwhile."""
        self.task = None
        self.flow.request_pause()
        res = self.flow.tick(t, time.time())
        tr = res.transition
        if tr is not None and not tr.ops:
            self.apply(tr)  # the pause itself: memory only
            tr = None
        self.fenced = (res.row, tr)
        self.send_screen()

    def unfence(self) -> None:
        """The lease was renewed and is still ours: the held pause row goes to the writer."""
        if self.fenced is None:
            return
        row, tr = self.fenced
        self.fenced = None
        self.release_rows(flush=True)
        self.to_writer(row)
        if tr is not None:
            self.carry_out(tr)
        else:
            self.send_screen()

    def halt(self) -> None:
        """The tick loop failed: stop without a row, as if paused."""
        self.task = None
        if self.flow.status is SessionStatus.RUNNING:
            self.carry_out(self.flow.halt())

    def stop_ticking(self) -> None:
        if self.task is not None and self.task is not asyncio.current_task():
            self.task.cancel()
        self.task = None

    def record_telemetry(self, report: tuple[str, int, dict[str, Any]]) -> None:
        """The page's measurements of one of this participant's phases, for trials.csv."""
        phase, trial, values = report
        step = Step(StepKind(phase), trial if phase == StepKind.TRIAL else 0)
        if self.flow.plan.phase(step) is not None:
            self.store.submit(RecordTelemetry(self.pid, step, tuple(values.items())))

    # --- the stream to the page and what it drew -------------------------------------------

    def send_state(self, t: float | None, tick: int | None = None, view: SceneView | None = None) -> None:
        """What the server decides, for the page to draw: the logged pose (the page takes it at
        a new segment), the robot and the target; `t`, `tick` and `view` are the tick's (None: no tick)."""
        if self.key_ws is None:
            return
        view = view if view is not None else self.flow.scene(None)
        p, r = view.pose, view.robot
        self.states += 1
        self.post({
            "type": "state", "seg": self.seg, "tick": tick,
            "t": round(t * 1000.0, 3) if t is not None else None,
            "pose": [round(p.x, 6), round(p.y, 6), round(p.yaw, 6)], "face": round(view.face_offset, 6),
            "robot": [round(r.x, 6), round(r.y, 6), round(r.yaw, 6)] if r is not None else None,
            "target": view.target, "running": view.running, "ack": view.ack,
        }, droppable=t is not None)  # fmt: skip

    def hold_row(self, row: StoredRow, tick: int) -> None:
        """A tick's row waits (at most `drawn_wait`) for the page's report of what it drew then
        (app/live/keysocket.py puts it in the row); the rows before it that have theirs, or
        waited long enough, go to the writer."""
        if self.key_ws is None or not self.reports or self.drawn_wait <= 0:
            self.release_rows(flush=True)
            self.to_writer(row)
            return
        self.pending.append(((self.seg, tick), row, time.monotonic() + self.drawn_wait))
        self.release_rows()

    def release_rows(self, flush: bool = False) -> None:
        """Rows to the writer in order: those reported on, those that waited long enough, or all."""
        now = time.monotonic()
        while self.pending:
            key, row, until = self.pending[0]
            if not (flush or row.drawn is not NOT_DRAWN or until <= now):
                return
            self.pending.popleft()
            self.to_writer(row)

    def to_writer(self, row: StoredRow) -> None:
        writer = self.store.writer
        if writer is not None:
            writer.append(row.head + row.drawn)  # the row's cells (`StoredRow.cells`)

    def send_screen(self, override: str | None = None) -> None:
        if override is None and (self.storage_down or self.fenced is not None) and self.flow.status is not SessionStatus.RUNNING:
            override = "storage"
        self.post(screen_message(self.flow, override))

    def post(self, msg: dict[str, Any], droppable: bool = False) -> None:
        """Send without awaiting (from the tick loop). A page that stops reading must not
        pile up sends: past MAX_IN_FLIGHT unsent messages the droppable ones (each tick's
        state, which the next one supersedes) are dropped and counted."""
        if self.key_ws is None:
            return
        if self.in_flight == 0 and send_now(self.key_ws, msg):
            self.sent_now += 1
            return
        if droppable and self.in_flight >= MAX_IN_FLIGHT:
            self.states_dropped += 1
            return
        self.in_flight += 1
        self.loop.create_task(self._send(self.key_ws, msg))

    async def _send(self, ws: WebSocket, msg: dict[str, Any]) -> None:
        try:
            await send(ws, msg)
        finally:
            self.in_flight -= 1

    # --- the experimenter's monitor -----------------------------------------------------

    def snapshot(self) -> LiveSnapshot:
        flow = self.flow
        run = flow.phase.run if flow.phase is not None else None
        robot = run.robot.pose if (run is not None and run.robot is not None) else None
        in_phase = run is not None and not run.done
        # The questionnaire and the end are pages of their own: the 3D page is closed then.
        online = self.key_ws is not None or flow.status in (SessionStatus.RUNNING, SessionStatus.END, SessionStatus.QUESTIONNAIRE)
        pose = flow.pose
        trial = flow.step.trial
        cond = flow.record.conditions[trial - 1] if 1 <= trial <= len(flow.record.conditions) else None
        return LiveSnapshot(
            participant_id=self.pid,
            phase=str(flow.step.kind),
            trial=flow.step.trial,
            task=(run.task_index + 1) if in_phase else 0,
            n_tasks=len(run.targets) if run is not None else 0,
            target=run.target if in_phase else None,
            target_xy=tuple(run.target_position()) if in_phase else None,  # type: ignore[arg-type]
            participant=PoseOut(x=pose.x, y=pose.y, yaw=pose.yaw),
            face_yaw=face_world(pose.yaw, flow.face_offset),
            robot=PoseOut(x=robot.x, y=robot.y, yaw=robot.yaw) if robot is not None else None,
            participant_trail=list(self.trails.participant),
            robot_trail=list(self.trails.robot),
            state_history=[StatePoint(t=t, c=c, a=a, est_c=ec, est_a=ea) for t, c, a, ec, ea in self.trails.state],
            tick=run.tick if run is not None else 0,
            condition=cond.spec() if cond is not None else None,
            psi=cond.psi if cond is not None else None,
            c0=cond.initial[0] if cond is not None and cond.initial is not None else None,
            a0=cond.initial[1] if cond is not None and cond.initial is not None else None,
            connected=self.key_ws is not None,
            status=str(flow.status) if online else "offline",
            malformed_messages=self.malformed,
            tick_late_ms_p99=self.lateness_ms.quantile(0.99),
            missed_ticks=self.missed_ticks,
            view_frames=self.states,
            sent_at_once=self.sent_now,
            states_dropped=self.states_dropped,
        )


# msgspec's encoder: a fifth of json.dumps's time on a state, and NaN as null (json.dumps writes
# NaN, which the page's JSON.parse refuses).
_encode = msgspec.json.Encoder().encode
# A second of the stream: a page further behind than this is not reading.
MAX_IN_FLIGHT = 20


def send_now(ws: WebSocket, msg: dict[str, Any]) -> bool:
    """Write `msg` at once through the server's websocket protocol (`send_text_now` in
    app/web/wsguard.py), without a task; False: the awaited `send` must take it (the socket
    is not open or not writable). Only when nothing is in flight, so messages keep their order."""
    if ws.client_state != WebSocketState.CONNECTED or ws.application_state != WebSocketState.CONNECTED:
        return False
    write = getattr(_protocol(ws), "send_text_now", None)
    return write is not None and bool(write(_encode(msg)))


def _protocol(ws: WebSocket) -> Any:
    """uvicorn's websocket protocol behind `ws` (the ASGI receive callable's owner), or None."""
    return getattr(ws._receive, "__self__", None)  # type: ignore[attr-defined]


async def send(ws: WebSocket, msg: dict[str, Any]) -> None:
    try:
        if ws.client_state == WebSocketState.CONNECTED:
            await ws.send_text(_encode(msg).decode())
    except Exception:  # noqa: BLE001 - a closing socket
        pass


async def close_flooding(ws: WebSocket, code: int) -> None:
    """Close a flooding websocket without reading what it has queued.

    A graceful close makes uvicorn read (and parse, to discard) everything the peer sent
    until its close reply: megabytes of tiny frames, a burst of CPU on the loop all
    participants share. So: the close frame, then the TCP connection is closed at once:
    `transport.close()` stops reading at once but still flushes what is being written (the
    close frame); `abort()` would discard that too, leaving the peer without the close code.
    (uvicorn's websocket protocol is the ASGI receive callable's owner; without it, the
    graceful close is all there is.)"""
    try:
        await ws.close(code)
    except Exception:  # noqa: BLE001 - already closing
        pass
    transport = getattr(_protocol(ws), "transport", None)
    if transport is not None:
        transport.close()
