"""This process's participant leases: claim one before serving a participant, renew, hand over.

Several `hai serve` processes may share one database (PostgreSQL); each participant is
served by one of them at a time, the holder of their lease (`app/store/leases.py`).

* **Claim** (`claim`, when a participant is first loaded here): take the lease if it is
  free, ours, expired, or held by a dead process on this machine. Otherwise ask the
  holder (``takeover`` or ``refuse``, the ``second_tab`` rule) and wait for its answer, or
  for the lease to expire (a crashed holder on another machine), at most
  ``lease_seconds`` + 3 s. ``peek`` (the experimenter's views) never asks.
* **Renew and listen** (`run`, a background task): every 0.5 s this process lists its
  leases and any requests for them, and renews them every quarter of ``lease_seconds``.
* **Hand over**: asked to give a participant up, the holder closes their page with the
  take-over screen (or, under ``refuse`` with a page open, says no), pauses the phase,
  waits for its last tick, commits every buffered row and only then deletes the lease.
  The next process loads the participant from the database with all of it.

A process that could not renew its leases for ``lease_seconds`` - 1 s (it was frozen,
or the database was unreachable) logs no further rows for anyone (`valid`), because
another server may have taken them over: each running phase pauses at its next tick and
holds that pause row back (`LiveSession.fence`). The next renewal that finds a lease still
ours commits the row and the participant may continue; a lease found lost ends the session
here, dropping the row (the other server has the participant from the last committed row).

On SQLite there is nothing to share: one server per data folder is enforced by the
folder's lock file (`app/store/folder_lock.py`), so this process is the sole holder of
every participant and no lease is written. That matters: a lease is a write, and a
write lock held elsewhere for longer than the lease (a storage fault the writer rides
out with rows kept in memory, docs/RELIABILITY.md) must not fence the trials.
"""

from __future__ import annotations

import asyncio
import logging
import math
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from app.store.leases import process_owner

if TYPE_CHECKING:
    from app.live.runtime import Runtime

log = logging.getLogger(__name__)

POLL_S = 0.5
FENCE_MARGIN_S = 1.0
CLAIM_RETRY_S = 0.2


class LeaseBusy(Exception):
    """Another live server process serves this participant and keeps them."""

    def __init__(self, refused: bool):
        super().__init__("refused by the server that has this participant" if refused else "held by another server")
        self.refused = refused


@dataclass
class LeaseWindow:
    """Until when (monotonic s) this process may log rows for the participants it holds: the
    renewals move it on, and every session's tick compares the clock with it."""

    until: float = math.inf


class Leases:
    def __init__(self, runtime: Runtime):
        self.rt = runtime
        self.owner = process_owner(secrets.token_hex(4))
        self.ttl = runtime.settings.lease_seconds
        self.handovers = 0
        self.takeovers = 0
        self.shared = not runtime.settings.is_sqlite  # several processes may serve one database
        if self.shared and runtime.store.writer is not None:
            runtime.store.writer.fence(self.owner)
        self._claimed_at: dict[str, float] = {}
        self._handing: dict[str, asyncio.Event] = {}
        self._task: asyncio.Task[None] | None = None
        # How long this process may act on its leases without having renewed them: after a
        # stall (a frozen process, an unreachable database) another server may hold them.
        self.window = LeaseWindow(time.monotonic() + self.ttl - FENCE_MARGIN_S if self.shared else math.inf)

    def valid(self) -> bool:
        """May this process still log rows for the participants it holds?"""
        return time.monotonic() < self.window.until

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        if not self.shared:
            return
        self._task = loop.create_task(self.run(), name="hai-leases")

    async def stop(self) -> None:
        """A clean stop: every lease goes (after the caller committed the sessions' rows)."""
        if not self.shared:
            return
        if self._task is not None:
            self._task.cancel()
        try:
            await asyncio.to_thread(self.rt.store.lease_release, self.owner)
        except Exception:
            log.exception("releasing this server's leases failed; they expire in %.0f s", self.ttl)

    async def claim(self, pid: str, mode: str) -> bool:
        """Hold `pid`'s lease (True); `peek`: False if another process has it. Raises LeaseBusy."""
        if not self.shared:
            return True
        handing = self._handing.get(pid)
        if handing is not None:
            await handing.wait()
        deadline = time.monotonic() + self.ttl + 3.0
        asked = False
        while True:
            st = await asyncio.to_thread(self.rt.store.lease_take, pid, self.owner, self.ttl, mode)
            if st.taken:
                # After the commit: a poll that began before it may not have seen the lease.
                self._claimed_at[pid] = time.monotonic()
                if asked:
                    self.takeovers += 1
                    log.info("participant %s: taken over from %s", pid, st.holder)
                return True
            if mode == "peek":
                return False
            if st.refused:
                raise LeaseBusy(refused=True)
            if time.monotonic() > deadline:
                raise LeaseBusy(refused=False)
            asked = True
            await asyncio.sleep(CLAIM_RETRY_S)

    async def run(self) -> None:
        last_renew = 0.0
        while True:
            t0 = time.monotonic()
            renew = t0 - last_renew >= self.ttl / 4
            try:
                held = await asyncio.to_thread(self.rt.store.lease_poll, self.owner, self.ttl if renew else None)
            except asyncio.CancelledError:
                raise
            except Exception:
                log.exception("renewing this server's leases failed")
                await asyncio.sleep(POLL_S)
                continue
            if renew:
                last_renew = t0
                self.window.until = t0 + self.ttl - FENCE_MARGIN_S
            for pid in list(self.rt.sessions):
                if pid not in held and pid not in self._handing and self._claimed_at.get(pid, 0.0) < t0:
                    s = self.rt.sessions.get(pid)
                    dropped = " and dropping its held pause row" if s is not None and s.fenced is not None else ""
                    log.error(
                        "participant %s: this server lost their lease (stalled > %.0f s); ending the session here%s", pid, self.ttl, dropped
                    )
                    await self.rt.release_session(pid, flush=False)
                elif renew and pid in held:
                    s = self.rt.sessions.get(pid)
                    if s is not None and s.fenced is not None:
                        log.warning("participant %s: lease renewed after a stall; the phase stays paused", pid)
                        s.unfence()
            for pid, mode in held.items():
                if mode is not None and pid not in self._handing:
                    self._handing[pid] = asyncio.Event()
                    asyncio.get_running_loop().create_task(self._hand_over(pid, mode))
            await asyncio.sleep(max(0.0, POLL_S - (time.monotonic() - t0)))

    async def let_go(self, pid: str, drop: Callable[[], object]) -> None:
        """`drop` the idle session and release its lease; a load meanwhile waits (as for a hand-over)."""
        if not self.shared:
            drop()
            return
        ev = self._handing.setdefault(pid, asyncio.Event())
        try:
            drop()
            await asyncio.to_thread(self.rt.store.lease_release, self.owner, pid)
        except Exception:
            log.exception("participant %s: releasing the lease of an idle session failed; it expires in %.0f s", pid, self.ttl)
        finally:
            if self._handing.get(pid) is ev:
                self._handing.pop(pid, None)
            ev.set()

    async def _hand_over(self, pid: str, mode: str) -> None:
        try:
            s = self.rt.sessions.get(pid)
            if mode == "refuse" and s is not None and s.key_ws is not None:
                await asyncio.to_thread(self.rt.store.lease_refuse, self.owner, pid)
                return
            await self.rt.release_session(pid, flush=True)
            await asyncio.to_thread(self.rt.store.lease_release, self.owner, pid)
            self.handovers += 1
            log.info("participant %s: handed over to another server", pid)
        except Exception:
            log.exception("participant %s: handing over failed", pid)
        finally:
            ev = self._handing.pop(pid, None)
            if ev is not None:
                ev.set()
