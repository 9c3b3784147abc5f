"""All live sessions of one server process (``app.state.runtime``), and the experimenter's controls.

A participant is loaded once: their stored record is read in a worker thread, the flow
is rebuilt from it (`ParticipantFlow.restore`, which also resumes a phase after a crash),
and from then on the flow lives in memory and the store is only written to.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from app.flow import IllegalMove, Move, ParticipantFlow, SessionStatus, Transition
from app.live.clock import ConnectLimiter, TickStats, free_slot
from app.live.gcpace import GcPacer
from app.live.leases import Leases
from app.live.rings import Trails
from app.live.screens import ended, taken_over
from app.live.session import LiveSession, events, send
from app.live.wire import CloseCode, LiveSnapshot
from app.schemas import PreflightResult
from app.settings import Settings
from app.store import Store
from model.params import DT

if TYPE_CHECKING:
    from starlette.websockets import WebSocket

log = logging.getLogger(__name__)

#: How long an experimenter's or participant's request waits for its move to commit.
COMMIT_WAIT_S = 3.0
STORAGE_POLL_S = 0.2


class Runtime:
    def __init__(self, settings: Settings, store: Store):
        self.settings = settings
        self.store = store
        self.sessions: dict[str, LiveSession] = {}
        self.loop: asyncio.AbstractEventLoop | None = None
        self.connects = ConnectLimiter(settings.connect_rate_per_s, settings.connect_burst)
        self.tick_stats = TickStats()
        self.malformed_total = 0
        self.leases = Leases(self)
        self._loading: dict[tuple[str, str], asyncio.Task[LiveSession | None]] = {}
        self._forgotten: dict[str, int] = {}  # participant -> withdrawals while they were loading
        self.storage = "ok"  # the writer's state, as last seen on the loop
        self._watch: asyncio.Task[None] | None = None
        self._evictor: asyncio.Task[None] | None = None
        self.evicted = 0
        self.gc = GcPacer(young_s=settings.gc_pace_s)

    # --- lifecycle -------------------------------------------------------------------------

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """Run on `loop`: from now on a store call on its thread is a bug the store reports."""
        self.loop = loop
        self.store.guard_thread(threading.get_ident(), strict=self.settings.strict_loop)
        self._watch = loop.create_task(self._watch_storage(), name="storage-watch")
        self._evictor = loop.create_task(self._evict_idle(), name="idle-evict")
        self.leases.start(loop)
        self.gc.start(loop)

    async def _watch_storage(self) -> None:
        """The writer's state, followed on the loop: unavailable storage pauses every trial at once."""
        while True:
            await asyncio.sleep(STORAGE_POLL_S)
            try:
                self.follow_storage(self.store.storage_state())
            except Exception:
                log.exception("storage watcher")

    async def _evict_idle(self) -> None:
        """Give back the memory of participants who left (or never started): a link opened
        by a bot or a preview, a page closed mid-study. Their record is all in the store; a
        return reloads it as after a restart."""
        after = self.settings.idle_evict_seconds
        while True:
            await asyncio.sleep(min(30.0, after / 4))
            try:
                await self.evict_idle(time.monotonic())
            except Exception:
                log.exception("evicting idle sessions")

    async def evict_idle(self, now: float) -> int:
        """Drop every session idle for `idle_evict_seconds` once its rows are committed; how many."""
        after = self.settings.idle_evict_seconds
        idle = [s for s in self.sessions.values() if s.idle(now, after)]
        if not idle or self.storage != "ok":
            return 0
        w = self.store.writer
        if w is not None and not await asyncio.wrap_future(w.submit(None, urgent=True)):
            return 0  # their rows are not all committed: keep them
        n = 0
        for s in idle:
            if self.sessions.get(s.pid) is s and s.idle(time.monotonic(), after):
                await self.leases.let_go(s.pid, lambda pid=s.pid: self._drop_idle(pid))
                n += 1
        if n:
            _give_back_memory()
            log.info("evicted %d idle session(s) from memory (no page for %.0f s); %d loaded", n, after, len(self.sessions))
        return n

    def _drop_idle(self, pid: str) -> None:
        # Counted as it leaves memory: releasing a shared lease awaits the database after
        # this, and the monitor's stats must not read a session gone but not yet counted.
        if self.sessions.pop(pid, None) is not None:
            self.evicted += 1

    def follow_storage(self, state: str) -> None:
        if state == self.storage:
            return
        before, self.storage = self.storage, state
        w = self.store.writer
        detail = w.last_error if w is not None and w.last_error else "writes are waiting"
        if state == "unavailable":
            log.error("storage unavailable (%s): pausing every running phase; rows are kept in memory", detail)
            for s in self.sessions.values():
                s.storage_down = True
                if not s.flow.request_pause():
                    s.send_screen()
        elif state == "degraded":
            log.warning("storage degraded (%s): rows wait in memory, trials go on", detail)
        if state != "unavailable" and before == "unavailable":
            log.warning("storage available again: participants can continue")
            for s in self.sessions.values():
                s.storage_down = False
                s.send_screen()

    async def shutdown(self) -> None:
        """A clean stop pauses running phases (their last row says ``paused``)."""
        for task in (self._watch, self._evictor):
            if task is not None:
                task.cancel()
        self.gc.stop()
        for s in list(self.sessions.values()):
            s.flow.request_pause()
        tasks = [s.task for s in self.sessions.values() if s.task is not None]
        if tasks:
            await asyncio.wait(tasks, timeout=1.0)
        for t in tasks:
            t.cancel()
        if self.store.writer is not None:
            await asyncio.to_thread(self.store.writer.flush)
        await self.leases.stop()

    # --- sessions -------------------------------------------------------------------------

    async def session(self, pid: str, mode: str | None = None) -> LiveSession | None:
        """The participant's live session, loaded from the store on first use (None: no such participant).

        Loading first claims their lease (`app/live/leases.py`): `mode` is what to ask of
        another server that has them, ``takeover`` or ``refuse`` (default: the ``second_tab``
        rule; raises `LeaseBusy` if they stay there), or ``peek`` (None if they are there).
        """
        s = self.sessions.get(pid)
        if s is not None:
            return s
        mode = mode or self.settings.second_tab
        key = (pid, mode)
        task = self._loading.get(key)
        if task is None:
            task = asyncio.get_running_loop().create_task(self._load(pid, self._forgotten.get(pid, 0), mode))
            self._loading[key] = task
            task.add_done_callback(lambda _t: self._loading.pop(key, None))
        return await asyncio.shield(task)

    async def _load(self, pid: str, generation: int, mode: str) -> LiveSession | None:
        if not await self.leases.claim(pid, mode):
            return None
        s = self.sessions.get(pid)  # loaded meanwhile by a request of another mode
        if s is not None:
            return s
        snapshot = await asyncio.to_thread(self.store.load_participant, pid)
        if snapshot is None:
            return None
        flow, ops = ParticipantFlow.restore(snapshot, self.settings, time.time())
        for op in ops:  # the store first: bring it in line before anyone sees the session
            await asyncio.wrap_future(self.store.submit(op, urgent=True))
        if self._forgotten.get(pid, 0) != generation:
            return None  # withdrawn while loading
        assert self.loop is not None
        s = LiveSession(flow, self.store, self.loop, Trails(maxlen=int(self.settings.trail_seconds / DT)), lease=self.leases.window,
                        drawn_wait=self.settings.drawn_wait)  # fmt: skip
        s.storage_down = self.storage == "unavailable"
        return self.sessions.setdefault(pid, s)

    async def release_session(self, pid: str, *, flush: bool) -> None:
        """Give a participant up to another server: their page gets the take-over screen, a
        running phase pauses (its last row says so) and, with `flush`, every row is committed."""
        s = self.sessions.get(pid)
        if s is None:
            return
        if s.key_ws is not None:
            old, s.key_ws = s.key_ws, None
            await send(old, taken_over(s.flow.record.lang))
            try:
                await old.close(CloseCode.TAKEN_OVER)
            except Exception:  # noqa: BLE001
                pass
        self.pause(s, "another server takes over")
        if s.task is not None and not s.task.done():
            await asyncio.wait([s.task], timeout=2.0)
        s.stop_ticking()
        self.sessions.pop(pid, None)
        if flush and self.store.writer is not None:
            await asyncio.to_thread(self.store.writer.flush)

    def loaded(self, pid: str) -> LiveSession | None:
        return self.sessions.get(pid)

    def current_step(self, pid: str) -> str | None:
        """The live step if the participant is loaded on this server (else ask the store)."""
        s = self.sessions.get(pid)
        return s.flow.step.key if s is not None else None

    def set_language(self, pid: str, lang: str) -> None:
        """The participant switched language (?lang=): a loaded flow shows it from now on."""
        s = self.sessions.get(pid)
        if s is not None:
            s.flow.record = s.flow.record.model_copy(update={"lang": lang})
            s.send_screen()

    def start(self, s: LiveSession) -> bool:
        """Enter / Start / Continue on the page: the ticks begin once the start is committed."""
        if (s.task is not None and not s.task.done()) or s.committing is not None:
            return False  # still finishing the pause tick, or a move waits for the database
        if self.storage == "unavailable" or s.fenced is not None or not self.leases.valid():
            s.send_screen("storage")
            return False
        try:
            tr = s.flow.start(time.time(), time.monotonic())
        except IllegalMove:
            return False

        def begin(applied: bool) -> None:
            if not applied or s.task is not None or self.sessions.get(s.pid) is not s:
                return
            now = time.monotonic()
            t0 = free_slot(now, (o.started_mono for o in self.sessions.values() if o.ticking))
            s.started_mono = t0
            assert self.loop is not None
            s.task = self.loop.create_task(s.run(t0, self.tick_stats), name=f"tick-{s.pid}")

        s.carry_out(tr, begin)
        return True

    def pause(self, s: LiveSession, reason: str) -> None:
        if s.flow.request_pause():
            log.info("participant %s: pausing (%s)", s.pid, reason)

    # --- consent and the preflight check ----------------------------------------------------

    async def consent(self, pid: str, accept: bool) -> bool:
        """The consent page's answer; the store first. False if no consent is due."""
        s = await self.session(pid)
        if s is None:
            return False
        try:
            tr = s.flow.consent(accept, time.time())
        except IllegalMove:
            return False
        return await self._commit_then_apply(s, tr)

    def preflight(self, s: LiveSession, result: PreflightResult) -> None:
        """The page's measurements: passed on to familiarization, or screened out."""
        try:
            tr = s.flow.preflight(result, time.time())
        except IllegalMove:
            return
        assert self.loop is not None
        self.loop.create_task(self._commit_then_apply(s, tr))

    async def _commit_then_apply(self, s: LiveSession, tr: Transition) -> bool:
        applied = True
        for op in tr.ops:
            applied = await asyncio.wrap_future(self.store.submit(op, urgent=True)) and applied
        if not applied or s.flow.progress != tr.before:
            return False
        s.apply(tr)
        return True

    # --- the questionnaire ---------------------------------------------------------------

    async def submit_questionnaire(self, pid: str, trial: int, answers: Mapping[str, str]) -> bool | None:
        """Store one trial's answers once and move on; False if already submitted or not due,
        None if the storage has not committed them yet (they are kept and will be).

        The store first: the flow moves on only once the answers are committed.
        """
        s = await self.session(pid)
        if s is None:
            return False
        if s.committing is not None:
            return None
        try:
            tr = s.flow.submit_questionnaire(trial, answers, time.time())
        except IllegalMove:
            return False
        return await _within(s.carry_out(tr), COMMIT_WAIT_S)

    # --- the experimenter's side (app/web/admin.py) -----------------------------------

    def active_ids(self) -> list[str]:
        """Participants with an open page or a running phase on this server."""
        return sorted(pid for pid, s in self.sessions.items() if s.key_ws is not None or s.flow.status is SessionStatus.RUNNING)

    async def live(self, pid: str) -> LiveSnapshot | None:
        s = await self.session(pid, "peek")
        return s.snapshot() if s is not None else None

    async def skip_task(self, pid: str) -> bool:
        """End the current task at the next tick, marked ``skipped``."""
        s = await self.session(pid, "peek")
        ok = s is not None and s.flow.skip_task()
        if ok:
            events.info("participant %s: experimenter skipped task at %s", pid, s.flow.step.key)  # type: ignore[union-attr]
        return ok

    async def abort_trial(self, pid: str) -> bool | None:
        """Abort the current phase (a trial goes on to its questionnaire).

        True once the abort is committed; None if the storage has not committed it within
        a few seconds (it stays queued and is applied, once, when it does)."""
        s = await self.session(pid, "peek")
        if s is None or s.committing is not None:
            return False if s is None or s.committing.move is not Move.ABORT else None
        try:
            tr = s.flow.abort(time.time(), time.monotonic())
        except IllegalMove:
            return False
        events.info("participant %s: experimenter aborted %s", pid, s.flow.step.key)
        s.stop_ticking()
        done = await _within(s.carry_out(tr), COMMIT_WAIT_S)
        if done is False and s.flow.status is SessionStatus.RUNNING and s.task is None and s.committing is None:
            s.carry_out(s.flow.halt())  # the abort did not hold: stopped, not left running without ticks
        return done

    def forget(self, pid: str) -> None:
        """Drop a participant's live state (before withdrawal deletes their data)."""
        self._forgotten[pid] = self._forgotten.get(pid, 0) + 1
        s = self.sessions.pop(pid, None)
        if self.store.writer is not None:
            self.store.writer.drop_participant(pid)
        if s is None:
            return
        s.stop_ticking()
        if s.key_ws is not None and self.loop is not None:
            self.loop.create_task(_close_forgotten(s.key_ws, s.flow.record.lang))

    # --- measurements (bench server) -------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        lat = self.tick_stats.lateness_ms
        w = self.store.writer
        return {
            "ticks": self.tick_stats.ticks,
            "missed_ticks": self.tick_stats.missed,
            "tick_late_ms_p50": lat.quantile(0.50),
            "tick_late_ms_p99": lat.quantile(0.99),
            "tick_late_ms_max": lat.quantile(1.0),
            "drawn_rows": sum(s.drawn_rows for s in self.sessions.values()),
            "drawn_bad": sum(s.drawn_bad for s in self.sessions.values()),
            "running": sum(1 for s in self.sessions.values() if s.flow.status is SessionStatus.RUNNING),
            "loaded": len(self.sessions),
            "evicted": self.evicted,
            "malformed_messages": self.malformed_total,
            "gc": {"passes": list(self.gc.passes), "slowest_ms": [round(ms, 2) for ms in self.gc.slowest_ms]},
            "store_calls_on_loop": self.store.calls_on_loop,
            "store_loop_guard": "strict" if self.settings.strict_loop else "log",
            "storage": self.store.storage_state(),
            "leases": {"owner": self.leases.owner, "handed_over": self.leases.handovers, "taken_over": self.leases.takeovers},
            "writer": None
            if w is None
            else {
                "commits": w.commits,
                "rows": w.rows_written,
                "errors": w.errors,
                "max_commit_ms": round(w.max_commit_ms, 2),
                "pending_rows": w.pending_rows(),
                "rows_refused": w.rows_refused,
                "rows_fenced": w.rows_fenced,
                "last_error": w.last_error,
            },
        }

    def reset_stats(self) -> None:
        self.tick_stats.reset()


def _give_back_memory() -> None:
    """Return the freed heap to the system: glibc keeps it otherwise, and the server's RSS
    (what a lab's monitoring and an out-of-memory killer see) stays at its peak."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: the memory is reused, only not returned
        pass


async def _within(fut: asyncio.Future[bool], timeout: float) -> bool | None:
    """The move's outcome, or None if it has not committed within `timeout` (it goes on waiting)."""
    try:
        return await asyncio.wait_for(asyncio.shield(fut), timeout)
    except TimeoutError:
        return None


async def _close_forgotten(ws: WebSocket, lang: str) -> None:
    await send(ws, ended(lang))
    try:
        await ws.close(CloseCode.FORGOTTEN)
    except Exception:  # noqa: BLE001
        pass
