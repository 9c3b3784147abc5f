"""One participant on this server: their flow, connections and view; carries out what the flow returns.

Everything here runs on the server's asyncio loop (viser's callbacks hop over to it), so
a session needs no locks. The only store calls are the writer's `append` and `submit`,
which queue and return at once.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field as dc_field
from typing import TYPE_CHECKING, Any

from starlette.websockets import WebSocket, WebSocketState

from app.flow import ParticipantFlow, SessionStatus, Step, StepKind, Transition
from app.flow.ops import RecordTelemetry
from app.flow.avatar import face_world
from app.live.rings import Ring
from app.live.screens import progress_message, screen_message
from app.live.wire import LiveSnapshot, PoseOut, StatePoint
from app.store import Store
from experiments.schema import split_events
from model.params import DT

#: Events the page marks with a short, neutral cue (static/participant.js): a task's
#: target reached, and walking into a wall, a pole or the robot.
CUES = ("reached", "bumped")

if TYPE_CHECKING:
    import viser

    from app.live.view import ParticipantScene

log = logging.getLogger(__name__)
#: One line per thing an experimenter would want in the server's log (never a token):
#: connections, starts, pauses, resumes, task and phase ends, aborts, skips, questionnaires.
events = logging.getLogger("app.events")


@dataclass
class Trails:
    """The monitor's last ~60 s, one entry per tick, in fixed memory."""

    maxlen: int
    participant: Ring = dc_field(init=False)
    robot: Ring = dc_field(init=False)
    state: Ring = dc_field(init=False)  # t, c, a, est_c, est_a

    def __post_init__(self) -> None:
        self.participant = Ring(self.maxlen, 2)
        self.robot = Ring(self.maxlen, 2)
        self.state = Ring(self.maxlen, 5)

    def clear(self) -> None:
        self.participant.clear()
        self.robot.clear()
        self.state.clear()


@dataclass
class LiveSession:
    flow: ParticipantFlow
    store: Store
    loop: asyncio.AbstractEventLoop
    trails: Trails
    key_ws: WebSocket | None = None
    viser_client: "viser.ClientHandle | None" = None
    scene: "ParticipantScene | None" = None
    proxy_close: Callable[[], Awaitable[None]] | None = None
    task: asyncio.Task[None] | None = None
    started_mono: float = 0.0  # the first tick time of the running phase
    lateness_ms: Ring = dc_field(default_factory=lambda: Ring(20 * 600))
    missed_ticks: int = 0
    malformed: int = 0
    rate_limited: int = 0
    frames: int = 0  # camera frames sent to the viser client
    committing: Transition | None = None  # waiting for its operations to commit
    key_tab: str = ""  # the page load that holds the key socket
    proxy_tab: str = ""  # ... and the one whose view is proxied
    retired_tabs: list[str] = dc_field(default_factory=list)  # taken over: their view is refused
    storage_down: bool = False  # the page shows the storage screen
    lease_valid: Callable[[], bool] = lambda: True  # False: another server may serve them now
    # A stale lease's pause row (and the tick's transition), held until the lease is known:
    # another server may serve this participant by now (`fence`).
    fenced: "tuple[tuple[Any, ...], Transition | None] | None" = None
    key_pending: float | None = None  # a key change not yet on its way to the view (monotonic s)
    key_frame_at: float | None = None  # when the first frame after it was pushed
    key_on_keys: bool = True  # whether that key change pushed the camera itself
    _last_key_push: float = -1.0
    _follow_up: asyncio.TimerHandle | None = None

    @property
    def pid(self) -> str:
        return self.flow.pid

    def retire_tab(self, tab: str) -> None:
        if tab and tab not in self.retired_tabs:
            self.retired_tabs = [*self.retired_tabs[-31:], tab]

    @property
    def ticking(self) -> bool:
        return self.flow.status is SessionStatus.RUNNING and self.task is not None

    # --- carrying out the flow ----------------------------------------------------------

    def carry_out(self, tr: Transition, then: Callable[[bool], None] | None = None) -> "asyncio.Future[bool]":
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
        futures = [self.store.submit(op, urgent=True) for op in tr.ops]
        self.loop.create_task(self._commit_then_apply(tr, futures, done, then))
        return done

    async def _commit_then_apply(self, tr: Transition, futures: list[Any], done: "asyncio.Future[bool]",
                                 then: Callable[[bool], None] | None) -> None:  # fmt: skip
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
        """The flow moves on; the page and the view follow."""
        moved = tr.after.step != tr.before.step
        self.flow.accept(tr)
        events.info("participant %s: %s %s%s", self.pid, tr.move, tr.before.step.key, f" -> {tr.after.step.key}" if moved else "")
        if moved:
            self.trails.clear()
        self.send_screen()
        if moved:
            self.render()

    def tick(self, t: float) -> bool:
        """One 50 ms period ending at t: the flow's tick, its row to the writer. True when the phase stops."""
        res = self.flow.tick(t, time.time())
        self.store.append(res.row)
        rec = res.record
        events = split_events(res.row[-1] or "")
        for cue in CUES:
            if cue in events:  # the same short cue in every condition; the row logs the event
                self.post({"type": "cue", "cue": cue})
        self.trails.participant.append((rec.participant.x, rec.participant.y))
        if rec.robot is not None:
            self.trails.robot.append((rec.robot.x, rec.robot.y))
        if rec.robot_state is not None and rec.robot_est is not None and self.flow.step.kind is StepKind.TRIAL:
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
        self.store.append(row)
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

    # --- what the page and the view show -----------------------------------------------

    def render(self, t: float | None = None) -> bool:
        """Show the scene at `t` (now if None); True if the camera moved."""
        if self.scene is None:
            return False
        try:
            moved = self.scene.frame(self.flow.scene(t))
            self.frames += 1
            # The key's frame is the first that moves the camera: an unchanged camera
            # sends viser nothing, so the next message written would not be this key's.
            if moved and self.key_pending is not None and self.key_frame_at is None:
                self.key_frame_at = time.monotonic()
            return moved
        except Exception:  # noqa: BLE001 - a dying viser client must not stop the ticks
            log.debug("participant %s: frame failed", self.pid, exc_info=True)
            return False

    def key_arrived(self, recv: float, on_keys: bool) -> None:
        """A key went down at `recv`: measured until the first frame that moves the camera is
        written out. (A release is not measured: it stops the view, which sends nothing.)"""
        if self.key_pending is None:
            self.key_pending, self.key_frame_at, self.key_on_keys = recv, None, on_keys

    def push_camera(self, t: float, min_interval: float, follow_ups: int, first_motion: float = 0.0) -> None:
        """The camera at once for a key change (avatar integrated to `t`), then `follow_ups`
        frames `min_interval` apart, so the first visible motion does not wait for the frame
        timer. Frames that move the camera are never closer than `min_interval`: a key storm
        cannot flood the view.

        A key that went down just now has moved the avatar by nothing yet, so its own frame
        sends no camera; its first follow-up then comes after `first_motion` instead (after
        `min_interval` if `first_motion` is 0)."""
        if self.scene is None:
            return
        moved = None
        if time.monotonic() - self._last_key_push >= min_interval:
            moved = self.render(t)
            if moved:  # after the frame: the interval is between camera moves sent
                self._last_key_push = time.monotonic()
        if self._follow_up is not None:
            self._follow_up.cancel()
        wait = max(min_interval - (time.monotonic() - self._last_key_push), 0.0)
        if moved is False:  # nothing shown yet (and nothing moved for min_interval)
            wait = first_motion if first_motion > 0.0 else min_interval
        self._follow_up = self.loop.call_later(wait, self._follow, min_interval, follow_ups)

    def _follow(self, min_interval: float, left: int) -> None:
        self._follow_up = None
        if left <= 0 or self.flow.status is not SessionStatus.RUNNING:
            return
        self.render(time.monotonic())
        self._last_key_push = time.monotonic()
        if left > 1:
            self._follow_up = self.loop.call_later(min_interval, self._follow, min_interval, left - 1)

    def view_written(self, now: float) -> tuple[float, float, bool] | None:
        """A viser message went out to the browser: (ms since the pending key change, ms since
        its frame was pushed, pushed on the key?) if that change's frame was in it."""
        if self.key_pending is None or self.key_frame_at is None:
            return None
        ms, wire_ms = (now - self.key_pending) * 1000.0, (now - self.key_frame_at) * 1000.0
        self.key_pending = self.key_frame_at = None
        return ms, wire_ms, self.key_on_keys

    def send_screen(self, override: str | None = None) -> None:
        if override is None and (self.storage_down or self.fenced is not None) and self.flow.status is not SessionStatus.RUNNING:
            override = "storage"
        self.post(screen_message(self.flow, override))

    def post(self, msg: dict[str, Any]) -> None:
        """Send without awaiting (from the tick loop)."""
        if self.key_ws is not None:
            self.loop.create_task(send(self.key_ws, msg))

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
            c0=cond.c0 if cond is not None and cond.kind == "model" else None,
            a0=cond.a0 if cond is not None and cond.kind == "model" else None,
            connected=self.key_ws is not None,
            status=str(flow.status) if online else "offline",
            malformed_messages=self.malformed,
            tick_late_ms_p99=self.lateness_ms.quantile(0.99),
            missed_ticks=self.missed_ticks,
            view_frames=self.frames,
        )


async def send(ws: WebSocket, msg: dict[str, Any]) -> None:
    try:
        if ws.client_state == WebSocketState.CONNECTED:
            await ws.send_text(json.dumps(msg))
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
    transport = getattr(getattr(ws._receive, "__self__", None), "transport", None)  # type: ignore[attr-defined]
    if transport is not None:
        transport.close()
