"""`hai bench load`: N participants over real websockets for M minutes.

What it does:

1. A real `hai serve` subprocess on free loopback ports with a fresh data folder, started
   by `app.bench.harness.BenchServer` (the same one `hai bench server` uses; the server runs
   at nice -10 when permitted, its session's autogroup too, and the simulated participants'
   session at autogroup nice -5: on a shared machine neither waits for other sessions).
2. N participants (three trials from the balanced rotation: the robot's model runs then, so
   the figures are a trial's; no familiarization or practice) connect
   to their key websocket `/p/<token>/ws` and walk: each one steers towards its current
   target (a pole or the robot's object), so tasks are reached and phases progress; after
   a trial it answers the questionnaire over HTTP and reconnects, as the page does; a slot
   whose participant has finished starts a new participant. They also look around (face
   yaw bursts, like mouse-look) and now and then lose focus. What a simulated participant
   "sees" is its latest committed row, read from the SQLite file (the server is not asked:
   that would add load which real browsers do not cause), dead-reckoned with its own keys.
   A task still not reached after `TASK_TIMEOUT` s is skipped through the experimenter API.
   Every page reads what the server streams to it (a `state` message each tick: the
   logged pose, the robot, the target; screens, progress, cues, clock probes). With
   ``--views`` each page also does what the real page (static/client/participant.js)
   does with that stream: it answers each running tick's `state` with a `drawn` report
   (the pose and robot it drew at the tick's time) and each clock probe at once, so the
   server also aligns clocks, validates reports and puts them into the held rows. Drawing
   is the participant's computer's work and is left out. Without ``--views`` the rows go
   to the writer unreported after the server's `drawn_wait`.
3. After a warm-up the server's timing record is reset and the server's memory is read;
   the run lasts `--minutes`, while the machine's CPU counters and the server's /metrics
   are read once a second (the hypervisor's steal, `app/bench/machine.py`); then the
   memory is read again, the participants close their pages (the server logs `paused`),
   the server is stopped cleanly (SIGINT) and the file is checked (lost rows,
   `PRAGMA integrity_check`, the export).

Lost rows, per participant: the server's own count of the ticks it ran, compared with
the rows in the SQLite file after the clean stop. After all pages have closed (nothing
ticks any more) the live snapshot of each participant gives its current phase's tick
counter (the next tick number: the highest tick run + 1, missed periods included) and
its missed periods; a finished phase's ticks are its highest stored tick + 1, whose
row must carry the phase's last `reached`/`skipped` (the row that ended it). So

    expected = sum over phases (highest tick + 1) - missed ticks        (the server's view)
    lost     = expected - rows in the file

A gap in `tick` that the server did not report as missed, a missing last row, or a row
never committed all count. The writer's own committed-row counter and a full export
(`samples.csv` rows per participant) are compared as well.

``--json``: the last line is one JSON object.
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.bench.machine import cpu_seconds, rss_mb, runqueue_wait_s, sample_each_second, split_by_steal
from app.bench.walker import Ctx, Eyes, Walker, walker

if TYPE_CHECKING:
    from app.bench.harness import BenchServer

TARGETS = {"lost_rows": 0, "tick_late_ms_p99": 5.0, "rss_growth_pct": 10.0}
VIEWS_CPU_PCT = 1.0  # issue 28: the server's CPU per participant with the page drawing its view, % of a core


# --- the run -----------------------------------------------------------------------------------


async def _drive(srv: BenchServer, n: int, minutes: float, warmup: float, log: Any, views: bool = False) -> dict[str, Any]:
    import httpx

    from app.settings import Settings

    fld = Settings(data=srv.dir / "data").field
    walkers = []
    for i in range(n):
        pid = f"load-{i}-0"
        path = srv.add(pid, conditions=None)
        walkers.append(Walker(slot=i, pid=pid, path=path, rng=random.Random(1000 + i), pids=[pid]))
    eyes = Eyes(srv.store.settings.db_path)
    eyes.start()
    stop = asyncio.Event()
    out: dict[str, Any] = {}
    async with httpx.AsyncClient(timeout=30) as http:
        ctx = Ctx(srv, eyes, stop, srv.base.replace("http://", "ws://"), fld, http, views=views)
        readies = [asyncio.Event() for _ in walkers]
        tasks = [asyncio.create_task(walker(w, ctx, r)) for w, r in zip(walkers, readies)]
        try:
            await asyncio.wait_for(asyncio.gather(*(r.wait() for r in readies)), 60)
            # Warm-up: every page open and its phase running.
            t_warm = time.monotonic()
            while time.monotonic() - t_warm < 60:
                st = await asyncio.to_thread(srv.stats)
                if st["running"] >= n:
                    break
                await asyncio.sleep(0.5)
            await asyncio.sleep(warmup)
            await asyncio.to_thread(srv.reset)
            rss_start = rss_mb(srv.proc.pid)
            cpu_start, t_cpu = cpu_seconds(srv.proc.pid), time.monotonic()
            wait_start = runqueue_wait_s(srv.proc.pid)
            print(
                f"  warmed up: {st['running']} phases running, server RSS {rss_start:.1f} MiB; measuring for {minutes:g} min",
                file=log,
                flush=True,
            )
            series = [(0.0, rss_start)]
            t0 = time.monotonic()
            duration = minutes * 60.0
            machine = asyncio.create_task(sample_each_second(http, srv.base, t0 + duration, TARGETS["tick_late_ms_p99"] / 1000.0))
            while (left := duration - (time.monotonic() - t0)) > 0:
                await asyncio.sleep(min(10.0, left))
                el = time.monotonic() - t0
                series.append((el, rss_mb(srv.proc.pid)))
                if int(el) % 60 < 10 and el < duration - 1:
                    st = await asyncio.to_thread(srv.stats)
                    print(
                        f"  {el / 60:4.1f} min: RSS {series[-1][1]:.1f} MiB, {st['running']} running, "
                        f"late p99 {st['tick_late_ms_p99'] or 0:.2f} ms, missed {st['missed_ticks']}",
                        file=log,
                        flush=True,
                    )
            rss_end = rss_mb(srv.proc.pid)
            cpu_share = (cpu_seconds(srv.proc.pid) - cpu_start) / (time.monotonic() - t_cpu)
            waited_share = (runqueue_wait_s(srv.proc.pid) - wait_start) / (time.monotonic() - t_cpu)
            st_run = await asyncio.to_thread(srv.stats)
            running_at_end = st_run["running"]
            steal = split_by_steal(await machine)
        finally:
            stop.set()
            await asyncio.wait_for(asyncio.gather(*tasks, return_exceptions=True), 60)
        # Every page is closed: the server pauses each running phase at its next tick.
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            st_idle = await asyncio.to_thread(srv.stats)
            if st_idle["running"] == 0:
                break
            await asyncio.sleep(0.2)
        await asyncio.sleep(max(0.6, 2 * srv.store.settings.commit_interval))  # the last rows are committed
        st_idle = await asyncio.to_thread(srv.stats)
        auth = {"Authorization": f"Bearer {srv.token}"}
        live = {}
        for w in walkers:
            for pid in w.pids:
                r = await http.get(f"{srv.base}/admin/api/live/{pid}", headers=auth)
                r.raise_for_status()
                live[pid] = r.json()
    eyes.stop.set()
    eyes.join(5)
    out.update(
        rss_start=rss_start,
        rss_end=rss_end,
        cpu_share=cpu_share,
        waited_share=waited_share,
        rss_series=series,
        stats_run=st_run,
        stats_idle=st_idle,
        live=live,
        walkers=walkers,
        running_at_end=running_at_end,
        eyes_errors=eyes.errors,
        steal=steal,
    )
    return out


def _account(db_path: Path, live: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Lost rows per participant: the server's tick counters against the rows in the file."""
    conn = sqlite3.connect(db_path)
    try:
        integrity = conn.execute("PRAGMA integrity_check").fetchone()[0]
        rows_total = conn.execute("SELECT count(*) FROM samples").fetchone()[0]
        per: dict[str, dict[str, Any]] = {}
        for pid, snap in live.items():
            phases = conn.execute("SELECT phase, trial, status, targets FROM phases WHERE participant_id = ?", (pid,)).fetchall()
            expected = rows = gaps = unverified = 0
            # The phase the session is in (its counter is live even while paused); after the
            # last phase or in a questionnaire there is none ("questionnaire"/"end" match no phase).
            current = (snap["phase"], snap["trial"])
            for phase, trial, status, targets in phases:
                count, top = conn.execute(
                    "SELECT count(*), max(tick) FROM samples WHERE participant_id = ? AND phase = ? AND trial = ?",
                    (pid, phase, trial),
                ).fetchone()
                rows += count
                if count:
                    gaps += int(top) + 1 - count  # tick counts from 0 in every phase
                if (phase, trial) == current:
                    expected += int(snap["tick"])  # the server's next tick number = highest run + 1
                elif count:
                    expected += int(top) + 1
                    last = conn.execute(
                        "SELECT task, event FROM samples WHERE participant_id = ? AND phase = ? AND trial = ? AND tick = ?",
                        (pid, phase, trial, top),
                    ).fetchone()
                    ends = any(e in (last[1] or "").split(";") for e in ("reached", "skipped"))
                    if status == "aborted":
                        pass  # ended by the experimenter: any tick may be the last
                    elif not (status == "done" and ends and int(last[0]) == len(json.loads(targets))):
                        unverified += 1  # the row that ended the phase is missing (or it never ended)
            expected -= int(snap["missed_ticks"])
            per[pid] = {
                "expected": expected,
                "rows": rows,
                "lost": expected - rows + unverified,
                "gaps": gaps,
                "missed": int(snap["missed_ticks"]),
                "unverified_ends": unverified,
            }
        progress = conn.execute(
            "SELECT sum(event LIKE '%reached%'), sum(event LIKE '%skipped%'), sum(event LIKE '%focus_lost%') FROM samples"
        ).fetchone()
        done = conn.execute("SELECT count(*) FROM phases WHERE status = 'done'").fetchone()[0]
        drawn = conn.execute("SELECT count(*) FROM samples WHERE drawn_x IS NOT NULL").fetchone()[0]
        in_trials = conn.execute("SELECT count(*) FROM samples WHERE phase = 'trial'").fetchone()[0]
        return {
            "rows_in_trials": int(in_trials),
            "integrity": integrity,
            "rows_total": int(rows_total),
            "per": per,
            "rows_drawn": int(drawn),
            "lost_rows": sum(max(0, p["lost"]) for p in per.values()),
            "extra_rows": sum(max(0, -p["lost"]) for p in per.values()),
            "tasks_reached": int(progress[0] or 0),
            "tasks_skipped": int(progress[1] or 0),
            "focus_lost": int(progress[2] or 0),
            "phases_done": int(done),
        }
    finally:
        conn.close()


def _export_counts(store: Any, folder: Path) -> dict[str, int]:
    import pandas as pd

    store.export(folder / "export")
    s = pd.read_csv(folder / "export" / "samples.csv", usecols=["participant_id"], dtype=str)
    return {str(k): int(v) for k, v in s["participant_id"].value_counts().items()}


def _pct(a: float, b: float) -> float:
    return (b - a) / a * 100.0 if a else float("nan")


def run_load(
    participants: int, minutes: float, *, json_out: bool, warmup: float = 10.0, to_stderr: bool = False, views: bool = False
) -> dict[str, Any]:
    from app.bench.harness import CLIENT_GROUP_NICE, CLIENT_NICE, BenchServer, client_session_priority, priority, rounded

    log = sys.stderr if (json_out or to_stderr) else sys.stdout
    t_begin = time.monotonic()
    srv = BenchServer()
    rss_idle = rss_mb(srv.proc.pid)  # started, no participant yet
    own = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        print(
            f"hai bench load: {participants} participants{' with views (drawn reports, clock answers)' if views else ''} for {minutes:g} min on {os.cpu_count()} CPUs "
            f"(load {os.getloadavg()[0]:.2f}), server pid {srv.proc.pid} at "
            f"{priority(srv)}",
            file=log,
            flush=True,
        )
        # The simulated participants stand for browsers on other computers: they yield the CPU to the server.
        os.setpriority(os.PRIO_PROCESS, 0, max(own, CLIENT_NICE))
        try:
            # Bounded in time: warm-up, the run, and generous margins for start-up and the end.
            limit = 120 + warmup + minutes * 60 + 5 * participants
            with client_session_priority() as clients_first:
                got = asyncio.run(asyncio.wait_for(_drive(srv, participants, minutes, warmup, log, views), limit))
        finally:
            try:
                os.setpriority(os.PRIO_PROCESS, 0, own)
            except OSError:
                pass
        # A clean stop (Ctrl-C): the server commits what it buffered and exits.
        srv.proc.send_signal(signal.SIGINT)
        try:
            rc = srv.proc.wait(30)
        except subprocess.TimeoutExpired:
            srv.proc.kill()
            rc = None
        acc = _account(srv.store.settings.db_path, got["live"])
        with tempfile.TemporaryDirectory(prefix="hai-bench-load-") as tmp:
            exported = _export_counts(srv.store, Path(tmp))
    finally:
        srv.close()
    walkers: list[Walker] = got["walkers"]
    st, idle = got["stats_run"], got["stats_idle"]
    export_match = all(exported.get(pid, 0) == p["rows"] for pid, p in acc["per"].items()) and sum(exported.values()) == acc["rows_total"]
    writer_rows = (idle.get("writer") or {}).get("rows")
    result: dict[str, Any] = {
        "lost_rows": acc["lost_rows"],
        "tick_late_ms_p99": rounded(st["tick_late_ms_p99"]),
        "missed_ticks": st["missed_ticks"],
        "rss_mb_start": round(got["rss_start"], 1),
        "rss_mb_end": round(got["rss_end"], 1),
        "rss_growth_pct": round(_pct(got["rss_start"], got["rss_end"]), 2),
        "participants": participants,
        "minutes": minutes,
        "server_cpu_cores": round(got["cpu_share"], 3),
        # The loop ready to run but without a CPU (other processes: on this machine, the
        # simulated pages themselves): tick lateness beyond the server's own doing.
        "server_loop_waited_for_cpu_pct": round(100 * got["waited_share"], 2),
        "cpu_pct_of_core_per_participant": round(100 * got["cpu_share"] / participants, 3),
        # The hypervisor's share of the machine's CPU time during the run, and the ticks over
        # the 5 ms budget in the seconds it took none and in those it took some (app/bench/machine.py).
        **got["steal"],
        # The same for every tick run (20 a second each): a starved server runs fewer ticks, not
        # cheaper ones, and the figure above then flatters it.
        "cpu_pct_of_core_per_participant_at_20hz": round(100 * got["cpu_share"] / (st["ticks"] / (minutes * 60.0) / 20.0), 3)
        if st["ticks"]
        else None,
        "rss_mb_idle": round(rss_idle, 1),
        "rss_mb_per_participant": round((got["rss_end"] - rss_idle) / participants, 3),
        "periods": st["ticks"] + st["missed_ticks"],
        "tick_late_ms_p50": rounded(st["tick_late_ms_p50"]),
        "tick_late_ms_max": rounded(st["tick_late_ms_max"]),
        "ticks": st["ticks"],
        "expected_ticks": int(participants * minutes * 60 / 0.05),
        "running_at_end": got["running_at_end"],
        "rss_mb_max": round(max(v for _, v in got["rss_series"]), 1),
        "rows": acc["rows_total"],
        # The robot's model (its estimate of the participant above all) runs in trials only:
        # the CPU figures are a trial's when this is near 100.
        "rows_in_trials_pct": round(100.0 * acc["rows_in_trials"] / max(1, acc["rows_total"]), 1),
        "writer_rows": writer_rows,
        # The loop's garbage-collection passes since the server started (app/live/gcpace.py):
        # by generation, how many and the longest in ms.
        "gc_passes": (st.get("gc") or {}).get("passes"),
        "gc_slowest_ms": (st.get("gc") or {}).get("slowest_ms"),
        "writer_errors": (idle.get("writer") or {}).get("errors"),
        "extra_rows": acc["extra_rows"],
        "unreported_gaps": sum(max(0, p["gaps"] - p["missed"]) for p in acc["per"].values()),
        "export_rows_match": export_match,
        "integrity_check": acc["integrity"],
        "server_exit_code": rc,
        "participant_ids": len(acc["per"]),
        "tasks_reached": acc["tasks_reached"],
        "tasks_skipped": acc["tasks_skipped"],
        "focus_lost": acc["focus_lost"],
        "phases_done": acc["phases_done"],
        "questionnaires": sum(w.questionnaires for w in walkers),
        "participants_finished": sum(w.participants_done for w in walkers),
        "messages_sent": sum(w.sent for w in walkers),
        "views": views,
        "state_messages": sum(w.states for w in walkers),
        "state_mib": round(sum(w.state_bytes for w in walkers) / 2**20, 2),
        # With views: the pages' reports of what they drew, and how many rows in the file carry one.
        "drawn_sent": sum(w.drawn_sent for w in walkers),
        "clock_answers": sum(w.clock_answers for w in walkers),
        "rows_with_drawn": acc["rows_drawn"],
        "drawn_refused": idle.get("drawn_bad"),
        "error_replies": sum(w.errors_received for w in walkers),
        "malformed_messages": idle.get("malformed_messages"),
        "server_priority": priority(srv),
        "clients_session_priority": f"autogroup nice {CLIENT_GROUP_NICE}" if clients_first else "normal",
        "cpus": os.cpu_count(),
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "wall_s": round(time.monotonic() - t_begin, 1),
    }
    _print_table(result, got["rss_series"], log)
    if json_out:
        print(json.dumps(result, sort_keys=True))
    return result


def fmt_figure(v: float | None) -> str:
    """A figure for a printed table: '-' where there is none."""
    return "-" if v is None else f"{v:g}"


# A printed table: its f-strings line up with the columns they print.
# fmt: off
def _print_table(r: dict[str, Any], series: list[tuple[float, float]], out: Any) -> None:
    def ok(good: bool) -> str:
        return "ok" if good else "MISSED"

    p99 = r["tick_late_ms_p99"]
    lines = [
        ("lost rows", f"{r['lost_rows']}", f"{TARGETS['lost_rows']}", ok(r["lost_rows"] == 0)),
        ("tick lateness p99", f"{p99 if p99 is not None else float('nan'):.3f} ms", f"<= {TARGETS['tick_late_ms_p99']:g} ms",
         ok(p99 is not None and p99 <= TARGETS["tick_late_ms_p99"])),
        ("server RSS start -> end", f"{r['rss_mb_start']:.1f} -> {r['rss_mb_end']:.1f} MiB ({r['rss_growth_pct']:+.1f} %)",
         f"<= +{TARGETS['rss_growth_pct']:g} %", ok(r["rss_growth_pct"] <= TARGETS["rss_growth_pct"])),
        ("missed ticks", f"{r['missed_ticks']} of {r['ticks'] + r['missed_ticks']}", "", ""),
        ("server CPU", f"{r['server_cpu_cores']:.3f} cores ({r['cpu_pct_of_core_per_participant']:.2f} % of a core per participant)", "", ""),
        ("server loop waiting for a CPU", f"{r['server_loop_waited_for_cpu_pct']:.1f} % of the time (other processes ran)", "", ""),
        ("the hypervisor's steal", f"{fmt_figure(r['machine_steal_pct'])} % of the machine's CPU time; ticks over 5 ms: "
                                   f"{fmt_figure(r['late_over_budget_pct_without_steal'])} % in the {r['seconds_without_steal']} s without steal, "
                                   f"{fmt_figure(r['late_over_budget_pct_with_steal'])} % in the {r['seconds_with_steal']} s with", "", ""),
        ("memory per participant", f"{r['rss_mb_per_participant']:.2f} MiB (idle server {r['rss_mb_idle']:.1f} MiB)", "", ""),
        ("tick lateness p50 / max", f"{r['tick_late_ms_p50']} / {r['tick_late_ms_max']} ms", "", ""),
        ("rows in the file", f"{r['rows']} (writer committed {r['writer_rows']}, errors {r['writer_errors']}; "
                             f"export {'matches' if r['export_rows_match'] else 'DIFFERS'})", "", ""),
        ("integrity_check", f"{r['integrity_check']} (server exit code {r['server_exit_code']})", "ok", ok(r["integrity_check"] == "ok")),
        ("progress", f"{r['tasks_reached']} tasks reached, {r['tasks_skipped']} skipped, {r['phases_done']} phases done, "
                     f"{r['questionnaires']} questionnaires, {r['participants_finished']} participants finished", "", ""),
        ("messages", f"{r['messages_sent']} sent, {r['error_replies']} error replies, {r['malformed_messages']} malformed", "", ""),
        ("state stream", f"{r['state_messages']} state messages read, {r['state_mib']} MiB", "", ""),
        ("3D views", f"{r['drawn_sent']} drawn reports sent ({r['drawn_refused']} refused), {r['clock_answers']} clock answers; "
                     f"{r['rows_with_drawn']} of {r['rows']} rows carry a report" if r["views"]
                     else "pages send no drawn reports (--views: they answer each tick's state, as the page does)", "", ""),
        *([("server CPU per participant with views", f"{r['cpu_pct_of_core_per_participant']:.2f} % of a core "
            f"({r['cpu_pct_of_core_per_participant_at_20hz']} % for 20 ticks a second)",
            f"<= {VIEWS_CPU_PCT:g} %", ok(max(r["cpu_pct_of_core_per_participant"], r["cpu_pct_of_core_per_participant_at_20hz"] or 0) <= VIEWS_CPU_PCT))]
          if r["views"] else []),
    ]
    print(f"hai bench load: {r['participants']} participants, {r['minutes']:g} min measured, {r['cpus']} CPUs, "
          f"load {r['load_avg_1m']:.2f}, server {r['server_priority']}, simulated participants' session "
          f"{r['clients_session_priority']}", file=out)
    w = max(len(a) for a, *_ in lines)
    v = max(len(b) for _, b, c, _ in lines if c)
    print(f"  {'':<{w}}  {'measured':<{v}}  {'target':<10}", file=out)
    for a, b, c, d in lines:
        print(f"  {a:<{w}}  {b:<{v}}  {c:<10} {d}".rstrip() if c else f"  {a:<{w}}  {b}", file=out)
    if len(series) > 2:
        print("  server RSS over the run (MiB): " + ", ".join(f"{t / 60:.1f} min {m:.0f}" for t, m in series[:: max(1, len(series) // 10)]), file=out)
    print("  lost rows = per participant, the server's ticks (sum over phases of the highest tick + 1, from its live "
          "counters for the current phase, minus its missed ticks) minus the rows in the SQLite file after a clean stop",
          file=out)
# fmt: on
