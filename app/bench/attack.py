"""`hai bench attack --kind K`: three participants walk a trial while an attacker does K.

A real `hai serve` (`app.bench.harness.BenchServer`), three walkers of `hai bench load`
(`app.bench.walker`), a warm-up, then the attack for `--seconds` from a separate process
(at nice 10, like the walkers: it stands for other computers), then a recovery of
`--settle` seconds. Measured: each walker's missed ticks during the attack and recovery
(the server's own counter), rows lost (`app.bench.load`'s accounting after a clean stop),
the server's RSS before the attack and after the recovery, `/healthz` answered during the
attack, the server log's growth, and what the attacker saw (frames sent, how soon it was
closed, refusals). The attacks (`app.bench.attacks`):

- ``ping-flood``: websockets to an attacker's own participant link sending empty pings
  as fast as the socket takes them, reconnecting when closed;
- ``fragments``: one 512 KiB text message in 1-byte fragments, again and again;
- ``silent-sockets``: 1,000 TCP connections from 20 loopback addresses that never send a byte;
- ``slow-sockets``: 2,250 connections sending their headers a byte every 2 s (slowloris);
- ``export``: three web exports of a 300,000-row study at once, repeatedly;
- ``none``: no attack, the control: what the machine's own noise costs the walkers.

``--json``: the last line is one JSON object.
"""

from __future__ import annotations

import asyncio
import json
import multiprocessing
import os
import random
import signal
import subprocess
import sys
import time
from typing import Any

from app.bench.load import _account
from app.bench.machine import cpu_seconds, rss_mb
from app.bench.walker import Ctx, Eyes, Walker, walker

KINDS = ("none", "ping-flood", "fragments", "silent-sockets", "slow-sockets", "export", "link-flood")
# link-flood: the participants the bots mint are evicted this long after their page closed
# (the setting's default is 600 s; a bench settles for seconds, not ten minutes).
LINK_FLOOD_EVICT_S = 5.0
TARGETS = {"missed_ticks_per_walker": 2, "lost_rows": 0, "rss_growth_pct": 10.0}


def _attacker(kind: str, base: str, paths: list[str], seconds: float, token: str, out: Any) -> None:
    import resource

    from app.bench import attacks

    try:
        os.nice(10)
    except OSError:
        pass
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))  # 2,250 sockets need more than systemd's 1,024
    out.send(attacks.run(kind, base, paths, seconds, token))


async def _health(base: str, stop: asyncio.Event) -> dict[str, Any]:
    """/healthz once a second from the walkers' own address: a new request must still get through."""
    import httpx

    ok = failed = 0
    worst = 0.0
    async with httpx.AsyncClient(timeout=5) as http:
        while not stop.is_set():
            t = time.monotonic()
            try:
                r = await http.get(base + "/healthz")
                ok += int(r.status_code == 200)
                failed += int(r.status_code != 200)
            except httpx.HTTPError:
                failed += 1
            worst = max(worst, time.monotonic() - t)
            try:
                await asyncio.wait_for(stop.wait(), 1.0)
            except TimeoutError:
                pass
    return {"healthz_ok": ok, "healthz_failed": failed, "healthz_worst_s": round(worst, 3)}


async def _drive(srv: Any, kind: str, seconds: float, settle: float, warmup: float, log: Any) -> dict[str, Any]:
    import httpx

    from app.settings import Settings

    fld = Settings(data=srv.dir / "data").field
    walkers = []
    for i in range(3):
        pid = f"walk-{i}-0"
        walkers.append(
            Walker(slot=i, pid=pid, path=srv.add(pid, conditions=None, familiarization=False), rng=random.Random(2000 + i), pids=[pid])
        )
    bots = [srv.add(f"bot-{i}", conditions=None) for i in range(4)]
    if kind == "link-flood":
        from app.schemas import StudyConfig

        bots = [srv.store.create_study(StudyConfig(name="bench-link")).token]
    if kind == "export":
        from app.bench.attacks import fill_rows

        await asyncio.to_thread(fill_rows, srv.store, 300_000)
    eyes = Eyes(srv.store.settings.db_path)
    eyes.start()
    stop = asyncio.Event()
    auth = {"Authorization": f"Bearer {srv.token}"}
    async with httpx.AsyncClient(timeout=30) as http:
        ctx = Ctx(srv, eyes, stop, srv.base.replace("http://", "ws://"), fld, http)
        readies = [asyncio.Event() for _ in walkers]
        tasks = [asyncio.create_task(walker(w, ctx, r)) for w, r in zip(walkers, readies)]

        async def missed() -> dict[str, int]:
            out = {}
            for w in walkers:
                for pid in w.pids:
                    r = await http.get(f"{srv.base}/admin/api/live/{pid}", headers=auth)
                    out[pid] = int(r.json()["missed_ticks"]) if r.status_code == 200 else 0
            return out

        try:
            await asyncio.wait_for(asyncio.gather(*(r.wait() for r in readies)), 60)
            t_warm = time.monotonic()
            while time.monotonic() - t_warm < 60 and (await asyncio.to_thread(srv.stats))["running"] < 3:
                await asyncio.sleep(0.5)
            await asyncio.sleep(warmup)
            rss_before = rss_mb(srv.proc.pid)
            log_before = (srv.dir / "serve.log").stat().st_size
            before = await missed()
            running_before = (await asyncio.to_thread(srv.stats))["running"]
            print(
                f"  warmed up: {running_before} walking, server RSS {rss_before:.1f} MiB; attack {kind} for {seconds:g} s",
                file=log,
                flush=True,
            )
            parent, child = multiprocessing.get_context("fork").Pipe()
            proc = multiprocessing.get_context("fork").Process(
                target=_attacker, args=(kind, srv.base, bots, seconds, srv.token, child), daemon=True
            )
            health_stop = asyncio.Event()
            health = asyncio.create_task(_health(srv.base, health_stop))
            t0, cpu0 = time.monotonic(), cpu_seconds(srv.proc.pid)
            proc.start()
            rss_peak = rss_before
            while proc.is_alive() and time.monotonic() - t0 < seconds + 600:  # an export under way is waited for
                await asyncio.sleep(0.5)
                rss_peak = max(rss_peak, rss_mb(srv.proc.pid))
            cpu_attack = (cpu_seconds(srv.proc.pid) - cpu0) / (time.monotonic() - t0)
            attack = parent.recv() if parent.poll(5) else {"error": "the attacker sent no result"}
            proc.join(5)
            health_stop.set()
            seen = await health
            t_settle = time.monotonic()
            while time.monotonic() - t_settle < settle:
                await asyncio.sleep(0.5)
                rss_peak = max(rss_peak, rss_mb(srv.proc.pid))
            rss_after = rss_mb(srv.proc.pid)
            after = await missed()
            running_after = (await asyncio.to_thread(srv.stats))["running"]
            st_after = await asyncio.to_thread(srv.stats)
            guard = st_after.get("connections")
            sessions = {"loaded_after": st_after.get("loaded"), "evicted": st_after.get("evicted")}
        finally:
            stop.set()
            await asyncio.wait_for(asyncio.gather(*tasks, return_exceptions=True), 60)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and (await asyncio.to_thread(srv.stats))["running"]:
            await asyncio.sleep(0.2)
        await asyncio.sleep(max(0.6, 2 * srv.store.settings.commit_interval))
        live = {}
        for w in walkers:
            for pid in w.pids:
                r = await http.get(f"{srv.base}/admin/api/live/{pid}", headers=auth)
                r.raise_for_status()
                live[pid] = r.json()
    eyes.stop.set()
    eyes.join(5)
    per_walker = [after.get(p, 0) - before.get(p, 0) for p in after]
    return {
        "kind": kind, "attack_s": seconds, "settle_s": settle, "attack": attack, **seen,
        "missed_ticks_per_walker": per_walker, "walking_before": running_before, "walking_after": running_after,
        "rss_mb_before": round(rss_before, 1), "rss_mb_after": round(rss_after, 1), "rss_mb_peak": round(rss_peak, 1),
        "rss_growth_pct": round((rss_after - rss_before) / rss_before * 100.0, 2),
        "server_cpu_cores_during_attack": round(cpu_attack, 3), "log_bytes": (srv.dir / "serve.log").stat().st_size - log_before, "connections": guard, "sessions": sessions, "live": live,
    }  # fmt: skip


def _server(fd_limit: int | None, env: dict[str, str] | None = None) -> Any:
    """The server, started under a descriptor limit of `fd_limit` (soft and hard: it cannot raise it)."""
    import resource

    from app.bench.harness import BenchServer

    if fd_limit is None:
        return BenchServer(env)
    own = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (fd_limit, fd_limit))  # inherited by the server
    try:
        return BenchServer(env)
    finally:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, own)  # raising the hard limit back needs root
        except (ValueError, OSError):
            pass


def run_attack(
    kind: str, seconds: float, *, settle: float = 10.0, warmup: float = 5.0, json_out: bool, fd_limit: int | None = None
) -> dict[str, Any]:
    from app.bench.harness import CLIENT_NICE, SERVER_NICE

    log = sys.stderr if json_out else sys.stdout
    load_start = os.getloadavg()
    t_begin = time.monotonic()
    env = {"HAI_IDLE_EVICT_SECONDS": str(LINK_FLOOD_EVICT_S)} if kind == "link-flood" else None
    srv = _server(fd_limit, env)
    own = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        print(
            f"hai bench attack: {kind}, 3 walking participants, {os.cpu_count()} CPUs (load {load_start[0]:.2f}), "
            f"server pid {srv.proc.pid} at {'nice ' + str(SERVER_NICE) if srv.niced else 'normal priority'}",
            file=log,
            flush=True,
        )
        os.setpriority(os.PRIO_PROCESS, 0, max(own, CLIENT_NICE))
        try:
            got = asyncio.run(asyncio.wait_for(_drive(srv, kind, seconds, settle, warmup, log), 900 + seconds + settle))
        finally:
            try:
                os.setpriority(os.PRIO_PROCESS, 0, own)
            except OSError:
                pass
        srv.proc.send_signal(signal.SIGINT)
        try:
            rc = srv.proc.wait(30)
        except subprocess.TimeoutExpired:
            srv.proc.kill()
            rc = None
        live = got.pop("live")
        acc = _account(srv.store.settings.db_path, {p: s for p, s in live.items() if p.startswith("walk-")})
        tail = (srv.dir / "serve.log").read_text(errors="replace").splitlines()[-8:]
    finally:
        srv.close()
    result = {
        **got, "lost_rows": acc["lost_rows"], "rows": acc["rows_total"], "integrity_check": acc["integrity"],
        "server_exit_code": rc, "server_log_tail": tail,
        "ok": max(got["missed_ticks_per_walker"] or [0]) <= TARGETS["missed_ticks_per_walker"] and acc["lost_rows"] == 0
        and got["rss_growth_pct"] <= TARGETS["rss_growth_pct"],
        "server_fd_limit": fd_limit, "server_env": env or {}, "cpus": os.cpu_count(), "load_avg_1m_start": round(load_start[0], 2), "load_avg_1m_end": round(os.getloadavg()[0], 2),
        "wall_s": round(time.monotonic() - t_begin, 1),
    }  # fmt: skip
    print(
        f"  missed ticks per walker {result['missed_ticks_per_walker']} (target <= 2), lost rows {result['lost_rows']}, "
        f"RSS {result['rss_mb_before']} -> {result['rss_mb_after']} MiB ({result['rss_growth_pct']:+.1f} %, peak "
        f"{result['rss_mb_peak']}), healthz {result['healthz_ok']} ok / {result['healthz_failed']} failed, "
        f"log +{result['log_bytes']} B; attacker: {json.dumps(result['attack'])}",
        file=log,
        flush=True,
    )
    if json_out:
        print(json.dumps(result, sort_keys=True))
    return result
