"""`hai bench server`: the tick loop under load, and key-down to changed pixels in a real browser.

1. A real `hai serve` subprocess on free loopback ports with a fresh data folder.
2. For each N: N participants (model robots, the heaviest condition) connect over real
   websockets, start their trial and keep changing keys at random; the server's own
   lateness record (actual tick start minus deadline) gives p50/p99 and missed ticks.
3. One participant's page in headless Chromium (``?measure=1``) while `BROWSER_N` - 1
   simulated participants keep the server busy: the page records each key-down's event
   time and the time of every frame whose pixels changed; the latency is the first changed
   frame after a key-down (nothing else moves in familiarization), with the browser's frame
   rate beside it. The page draws its own motion from local input, so no server time is
   in it. With ``--rtt-ms N`` a second participant's page reaches the server through a
   delaying TCP proxy on loopback (`app.bench.netdelay`, N/2 ms each way, for all its
   traffic: the page, its scripts, the websocket); the presses alternate between the two
   pages, and the delayed page's latency minus the direct one's is reported with a paired
   bootstrap 95 % interval. Releases are not measured.

The last line with ``--json`` is one JSON object.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import random
import sys
import threading
import time
from pathlib import Path
from typing import Any

from app.bench.drawn import drawn_vs_logged
from app.bench.harness import CLIENT_NICE, SERVER_NICE, BenchServer, autogroup_nice, priority, rounded
from app.chromium import CHROMIUM, CHROMIUM_ARGS

TARGETS = {"p99_n1": 2.0, "p99_n50": 5.0, "missed": 0}
# Software WebGL on 2 cores draws ~12 frames/s at 640x360 and ~30 at 320x180; the frame
# time, not the server, then dominates key-to-camera. A lab browser has a GPU.
VIEWPORT = {"width": 480, "height": 270}
BROWSER_N = 10  # participants on the server while the browser measures (the browser is one)


async def _participant(ws_url: str, path: str, started: asyncio.Event, stop: asyncio.Event, rng: random.Random) -> int:
    """One simulated page: start the trial, then change keys every 0.15-0.6 s."""
    import websockets

    sent = 0
    async with websockets.connect(f"{ws_url}{path}/ws", open_timeout=20, max_size=2**20, compression=None) as ws:

        async def drain() -> None:
            async for _ in ws:
                pass

        reader = asyncio.create_task(drain())
        await asyncio.sleep(rng.uniform(0, 0.05))  # pages do not start in lockstep
        await ws.send(json.dumps({"type": "start"}))
        started.set()
        t0 = time.monotonic()
        choices = ["W", "WA", "WD", "", "A", "D", "S", "W"]
        while not stop.is_set():
            now = (time.monotonic() - t0) * 1000
            await ws.send(json.dumps({"type": "keys", "keys": rng.choice(choices), "t": now, "now": now}))
            sent += 1
            if rng.random() < 0.3:
                await ws.send(json.dumps({"type": "face", "yaw": rng.uniform(-1.5, 1.5)}))
                sent += 1
            try:
                await asyncio.wait_for(stop.wait(), rng.uniform(0.15, 0.6))
            except TimeoutError:
                pass
        reader.cancel()
    return sent


async def _load(srv: BenchServer, n: int, duration: float) -> dict[str, Any]:
    paths = [srv.add(f"bench-{n}-{i}") for i in range(n)]
    stop = asyncio.Event()
    events = [asyncio.Event() for _ in paths]
    rng = random.Random(n)
    ws_url = srv.base.replace("http://", "ws://")
    tasks = [asyncio.create_task(_participant(ws_url, p, e, stop, random.Random(rng.random()))) for p, e in zip(paths, events)]
    await asyncio.wait_for(asyncio.gather(*(e.wait() for e in events)), 60)
    await asyncio.sleep(1.0)  # all loops running
    await asyncio.to_thread(srv.reset)
    await asyncio.sleep(duration)
    st = await asyncio.to_thread(srv.stats)
    stop.set()
    sent = sum(await asyncio.gather(*tasks))
    return {
        "n": n,
        "ticks": st["ticks"],
        "expected_ticks": int(n * duration / 0.05),
        "tick_late_ms_p50": st["tick_late_ms_p50"],
        "tick_late_ms_p99": st["tick_late_ms_p99"],
        "tick_late_ms_max": st["tick_late_ms_max"],
        "missed_ticks": st["missed_ticks"],
        "messages_sent": sent,
        "writer_max_commit_ms": (st.get("writer") or {}).get("max_commit_ms"),
    }


def _settle(page: Any, quiet_frames: int = 20, timeout: float = 30.0) -> None:
    """Wait until the page drew `quiet_frames` frames in a row without a change.

    Software WebGL compiles the scene's shaders for seconds after it arrives, drawing
    nothing meanwhile; measuring then would time the compiler, not the camera.
    """
    js = "() => [window.__hai.measure.changes.length, window.__hai.measure.frames]"
    t0 = time.monotonic()
    before, since = page.evaluate(js)
    while time.monotonic() - t0 < timeout:
        n, frames = page.evaluate(js)
        if n != before:
            before, since = n, frames
        elif frames - since >= quiet_frames:
            return
        page.wait_for_timeout(100)


async def _background(srv: BenchServer, n: int, ready: threading.Event, done: threading.Event) -> None:
    """`n` simulated participants (no 3D view) until `done` is set."""
    paths = [srv.add(f"bench-bg-{i}") for i in range(n)]
    stop = asyncio.Event()
    events = [asyncio.Event() for _ in paths]
    ws_url = srv.base.replace("http://", "ws://")
    tasks = [asyncio.create_task(_participant(ws_url, p, e, stop, random.Random(i))) for i, (p, e) in enumerate(zip(paths, events))]
    await asyncio.wait_for(asyncio.gather(*(e.wait() for e in events)), 60)
    ready.set()
    while not done.is_set():
        await asyncio.sleep(0.1)
    stop.set()
    await asyncio.gather(*tasks)


def _q(xs: list[float], p_: float) -> float | None:
    xs = sorted(xs)
    return round(xs[min(len(xs) - 1, int(math.ceil(p_ * len(xs)) - 1))], 1) if xs else None


def _difference(delayed: list[float], direct: list[float], q: float) -> list[float] | None:
    """Delayed minus direct at quantile `q`, with a paired 95 % bootstrap interval (the i-th
    press of each page was made back to back, so pairs are resampled): a few dozen presses
    against a frame time of tens of ms is noisy, and the claim is "no later"."""
    n = min(len(delayed), len(direct))
    if n < 8:
        return None
    import numpy as np
    from scipy.stats import bootstrap

    def stat(a: Any, b: Any, axis: int = -1) -> Any:
        return np.quantile(a, q, axis=axis) - np.quantile(b, q, axis=axis)

    a, b = np.asarray(delayed[:n]), np.asarray(direct[:n])
    ci = bootstrap((a, b), stat, paired=True, vectorized=True, n_resamples=4000, method="percentile", random_state=0).confidence_interval
    return [round(float(stat(a, b)), 1), round(float(ci.low), 1), round(float(ci.high), 1)]


def _open_page(browser: Any, url: str) -> Any:
    """A participant's page in its own browser context (its own cookies), running its
    familiarization walk, drawn and quiet."""
    page = browser.new_context(viewport=VIEWPORT).new_page()
    page.goto(url)
    page.wait_for_function("() => window.__hai && window.__hai.viewReady && window.__hai.screen === 'instructions'", timeout=60_000)
    page.keyboard.press("Enter")
    page.wait_for_function("() => window.__hai.screen === 'running'", timeout=20_000)
    return page


def _press(page: Any, key: str) -> float | None:
    """Hold `key` 250 ms: its key-down (page event time) to the first frame with changed pixels, ms."""
    n_down = page.evaluate("() => window.__hai.measure.keydowns.length")
    page.keyboard.down(key)
    page.wait_for_timeout(250)
    page.keyboard.up(key)
    page.wait_for_timeout(450)  # the view settles: no changed frames
    t_down, changes = page.evaluate("(n) => [window.__hai.measure.keydowns[n], window.__hai.measure.changes.slice(-60)]", n_down)
    after = [c for c in changes if t_down is not None and c > t_down]
    return after[0] - t_down if after else None


def _median_get(base: str, n: int = 7) -> float:
    """The median round trip of `GET /healthz` on one kept-alive connection, s."""
    import statistics

    import httpx

    times = []
    with httpx.Client(base_url=base, timeout=10) as c:
        c.get("/healthz").raise_for_status()  # the connection is open
        for _ in range(n):
            t = time.monotonic()
            c.get("/healthz").raise_for_status()
            times.append(time.monotonic() - t)
    return statistics.median(times)


def _own_browser_sessions() -> list[int]:
    """Our Chromium's session leaders (Playwright starts the browser in a session of its own)."""
    me, found = os.getpid(), []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text().rsplit(")", 1)[1].split()
            cmd = (d / "cmdline").read_bytes().split(b"\0")[0].decode()
        except OSError:
            continue
        pid, ppid, sid = int(d.name), int(stat[1]), int(stat[3])
        if sid == pid and Path(cmd).name.startswith("chrom"):
            chain = ppid
            for _ in range(4):  # chromium <- node (Playwright's driver) <- us
                if chain in (me, 0, 1):
                    break
                try:
                    chain = int((Path("/proc") / str(chain) / "stat").read_text().rsplit(")", 1)[1].split()[1])
                except OSError:
                    break
            if chain == me:
                found.append(pid)
    return found


def _browser_latency(srv: BenchServer, repeats: int = 120, rtt_ms: float | None = None) -> dict[str, Any]:
    """Key-down (page event time) to the first frame with changed pixels, in the participant's page.

    With `rtt_ms`, a second participant's page reaches the server through `DelayProxy`
    (rtt_ms / 2 each way); the presses alternate between the two pages (ABBA: each pair's
    order swaps), so both are measured under the same load in the same run."""
    if not Path(CHROMIUM).exists():
        return {"error": f"{CHROMIUM} not found"}
    from playwright.sync_api import sync_playwright

    from app.bench.netdelay import DelayProxy

    arms = ["direct"] + (["delayed"] if rtt_ms is not None else [])
    paths = {a: srv.add(f"bench-browser-{a}", conditions=None, familiarization=True) for a in arms}
    proxy = DelayProxy(srv.port, rtt_ms / 2000.0) if rtt_ms is not None else None
    base = {"direct": srv.base, "delayed": f"http://127.0.0.1:{proxy.port}" if proxy else ""}
    # The delay in place, measured apart from the browser (whose busy main thread would add its own).
    added = None if proxy is None else _median_get(base["delayed"]) - _median_get(base["direct"])
    ready, done = threading.Event(), threading.Event()
    bg = threading.Thread(target=lambda: asyncio.run(_background(srv, BROWSER_N - len(arms), ready, done)), daemon=True)
    lat: dict[str, list[float | None]] = {a: [] for a in arms}
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            # The browser stands for the participant's own computer: like the server, it
            # does not share its CPU with the simulated participants (nor, as far as the
            # kernel allows, with other sessions' work on a shared machine).
            browser_niced = [autogroup_nice(pid, SERVER_NICE) for pid in _own_browser_sessions()]
            try:
                pages = {a: _open_page(b, f"{base[a]}{paths[a]}?measure=1") for a in arms}
                for page in pages.values():
                    _settle(page)
                bg.start()
                ready.wait(60)
                time.sleep(1.0)
                # The round trip each page's clock sync measured (the server's probes): the delay is in place.
                rtt_seen = {a: round(1000.0 * float(pg.evaluate("() => window.__hai.rtt || 0")), 1) for a, pg in pages.items()}
                frames0 = {a: pg.evaluate("() => window.__hai.measure.frames") for a, pg in pages.items()}
                t0 = time.monotonic()
                for i in range(repeats):
                    key = ("KeyD", "KeyA", "KeyW", "KeyS")[i % 4]  # turn back and forth, walk forth and back
                    order = arms if (i // 2) % 2 == 0 or len(arms) == 1 else arms[::-1]
                    for a in order:
                        lat[a].append(_press(pages[a], key))
                secs = time.monotonic() - t0
                fps = {a: (pg.evaluate("() => window.__hai.measure.frames") - frames0[a]) / secs for a, pg in pages.items()}
                st = srv.stats()
            finally:
                done.set()
                b.close()
    finally:
        if proxy is not None:
            proxy.close()
    bg.join(30)
    db = srv.dir / "data" / "hai.sqlite3"
    drawn = {a: drawn_vs_logged(db, f"bench-browser-{a}", 0.0 if a == "direct" else (rtt_ms or 0.0) / 2000.0) for a in arms}
    # Pairs where either press saw no changed frame are dropped together (a pair is one comparison).
    keep = [k for k in range(repeats) if all(lat[a][k] is not None for a in arms)]
    got = {a: [float(lat[a][k]) for k in keep] for a in arms}  # type: ignore[arg-type]
    frame_ms = 1000.0 / min(fps.values()) if min(fps.values()) > 0 else None
    out: dict[str, Any] = {
        "samples": len(keep), "presses": repeats, "server_n": BROWSER_N, "viewport": f"{VIEWPORT['width']}x{VIEWPORT['height']}",
        "key_to_pixels_ms_p50": _q(got["direct"], 0.50), "key_to_pixels_ms_p95": _q(got["direct"], 0.95),
        "browser_fps": round(fps["direct"], 1), "frame_ms": round(frame_ms, 1) if frame_ms else None,
        "page_rtt_ms": rtt_seen["direct"], "drawn_rows": st.get("drawn_rows"), "drawn_refused": st.get("drawn_bad"),
        "browser_priority": f"autogroup nice {SERVER_NICE}" if browser_niced and all(browser_niced) else "normal",
        "drawn_vs_logged": drawn["direct"], "drawn_vs_logged_delayed": drawn.get("delayed"),
    }  # fmt: skip
    if rtt_ms is not None:
        d50 = _difference(got["delayed"], got["direct"], 0.50)
        out.update({
            "rtt_ms": rtt_ms, "delayed_page_rtt_ms": rtt_seen["delayed"], "delayed_browser_fps": round(fps["delayed"], 1),
            "key_to_pixels_delayed_ms_p50": _q(got["delayed"], 0.50), "key_to_pixels_delayed_ms_p95": _q(got["delayed"], 0.95),
            "delayed_minus_direct_ms_p50": d50, "delayed_minus_direct_ms_p95": _difference(got["delayed"], got["direct"], 0.95),
            # The target: the round trip adds less than one display frame to the median (the
            # frame measured here, the slower page's; a 60 Hz display's is 16.7 ms).
            "p50_within_one_frame": None if d50 is None or frame_ms is None else abs(d50[0]) <= frame_ms,
            "proxy_connections": proxy.connections if proxy else 0, "proxy_added_http_rtt_ms": round(1000.0 * added, 1) if added is not None else None,
        })  # fmt: skip
    return out


def run_bench(
    counts: list[int], *, duration: float, json_out: bool, browser: bool, presses: int = 120, rtt_ms: float | None = None
) -> dict[str, Any]:
    srv = BenchServer()
    try:
        # The simulated participants stand for browsers on other computers: on this one
        # machine they yield the CPU to the server rather than compete with it.
        own = os.getpriority(os.PRIO_PROCESS, 0)
        os.setpriority(os.PRIO_PROCESS, 0, max(own, CLIENT_NICE))
        try:
            rows = [asyncio.run(_load(srv, n, duration)) for n in counts]
        finally:
            try:
                os.setpriority(os.PRIO_PROCESS, 0, own)
            except OSError:  # not permitted to raise it back: the browser runs a little slower
                pass
        br = _browser_latency(srv, presses, rtt_ms) if browser else {"skipped": True}
    finally:
        srv.close()
    result: dict[str, Any] = {
        "tick_late_ms_p99": {str(r["n"]): rounded(r["tick_late_ms_p99"]) for r in rows},
        "tick_late_ms_p50": {str(r["n"]): rounded(r["tick_late_ms_p50"]) for r in rows},
        "tick_late_ms_max": {str(r["n"]): rounded(r["tick_late_ms_max"]) for r in rows},
        "missed_ticks": {str(r["n"]): r["missed_ticks"] for r in rows},
        "ticks": {str(r["n"]): r["ticks"] for r in rows},
        **{
            k: br.get(k)
            for k in (
                "key_to_pixels_ms_p50",
                "key_to_pixels_ms_p95",
                "browser_fps",
                "frame_ms",
                "page_rtt_ms",
                "rtt_ms",
                "key_to_pixels_delayed_ms_p50",
                "key_to_pixels_delayed_ms_p95",
                "delayed_browser_fps",
                "delayed_page_rtt_ms",
                "proxy_added_http_rtt_ms",
                "delayed_minus_direct_ms_p50",
                "delayed_minus_direct_ms_p95",
                "p50_within_one_frame",
                "drawn_refused",
                "browser_priority",
                "drawn_vs_logged",
                "drawn_vs_logged_delayed",
            )
        },
        "key_to_pixels_samples": br.get("samples"),
        "browser_server_n": br.get("server_n"),
        "browser_viewport": br.get("viewport"),
        "browser_error": br.get("error"),
        "duration_s": duration,
        "server_priority": priority(srv),
        "cpus": os.cpu_count(),
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }
    _print_table(rows, br, priority(srv), json_out)
    if json_out:
        print(json.dumps(result, sort_keys=True))
    return result


def _ci(d: list[float] | None) -> str:
    return "n/a" if d is None else f"{d[0]:+g} ms (95 % CI {d[1]:+g} to {d[2]:+g})"


def _print_table(rows: list[dict[str, Any]], br: dict[str, Any], prio: str, quiet: bool) -> None:
    out = sys.stderr if quiet else sys.stdout
    print(f"hai bench server: {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}, server priority {prio}", file=out)
    print(f"{'N':>4} {'ticks':>7} {'late p50 ms':>12} {'late p99 ms':>12} {'max ms':>8} {'missed':>7} {'commit ms':>10}  target", file=out)
    for r in rows:
        tgt = TARGETS["p99_n1"] if r["n"] <= 1 else TARGETS["p99_n50"] if r["n"] >= 50 else None
        ok = (r["tick_late_ms_p99"] or 0) <= tgt and r["missed_ticks"] == 0 if tgt is not None else r["missed_ticks"] == 0
        tgt_s = f"p99<={tgt:g}, 0 missed" if tgt is not None else "0 missed"
        print(
            f"{r['n']:>4} {r['ticks']:>7} {r['tick_late_ms_p50'] or 0:>12.3f} {r['tick_late_ms_p99'] or 0:>12.3f} "
            f"{r['tick_late_ms_max'] or 0:>8.2f} {r['missed_ticks']:>7} {r['writer_max_commit_ms'] or 0:>10.2f}  {tgt_s} {'ok' if ok else 'MISSED'}",
            file=out,
        )
    if "error" in br:
        print(f"browser: {br['error']}", file=out)
    elif not br.get("skipped"):
        print(
            f"browser (Chromium at {br.get('browser_priority')}, software WebGL, {br.get('viewport')}, {br.get('browser_fps')} frames/s, a frame "
            f"{br.get('frame_ms')} ms, {br.get('server_n')} participants on the server): key-down to changed pixels "
            f"p50 {br['key_to_pixels_ms_p50']} ms, p95 {br['key_to_pixels_ms_p95']} ms ({br['samples']} of {br['presses']} presses; "
            f"the page's clock sync saw a round trip of {br.get('page_rtt_ms')} ms)",
            file=out,
        )
        if "rtt_ms" in br:
            within = br.get("p50_within_one_frame")
            print(
                f"through a proxy delaying each direction {br['rtt_ms'] / 2:g} ms (it adds {br.get('proxy_added_http_rtt_ms')} ms "
                f"to an HTTP round trip; the page's clock sync saw {br.get('delayed_page_rtt_ms')} ms; "
                f"{br.get('delayed_browser_fps')} frames/s): p50 "
                f"{br['key_to_pixels_delayed_ms_p50']} ms, p95 {br['key_to_pixels_delayed_ms_p95']} ms; delayed minus direct "
                f"(paired, interleaved): p50 {_ci(br.get('delayed_minus_direct_ms_p50'))}, p95 "
                f"{_ci(br.get('delayed_minus_direct_ms_p95'))}; target |p50 difference| <= one frame: "
                f"{'ok' if within else 'MISSED' if within is not None else 'n/a'}",
                file=out,
            )
        for label, d in (("direct", br.get("drawn_vs_logged")), ("delayed", br.get("drawn_vs_logged_delayed"))):
            if d and d.get("reported"):
                print(
                    f"drawn vs logged ({label}): {d['reported']} of {d['rows']} rows reported; away from key changes p99 "
                    f"{d['other_cm_p99']} cm, {d['other_deg_p99']} deg ({d['other_over_1cm_or_1deg']} over 1 cm or 1 deg); "
                    f"{d['near_change']} rows within a one-way delay of a change, {d['near_over_bound']} over what that delay walks "
                    f"+ 1 cm (or turns + 1 deg); {d['stalled']} at a stalled frame, apart",
                    file=out,
                )
