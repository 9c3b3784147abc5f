"""What a replay page must do in Chromium: scrubbing moves the views and the plots, Play plays."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

CANVASES = ("rp-first", "rp-top", "rp-plot", "rp-marks")


def canvas_hashes(page: Any) -> dict[str, str]:
    urls = page.evaluate(f"() => {list(CANVASES)}.map((id) => document.getElementById(id).toDataURL())")
    return {c: hashlib.sha256(u.encode()).hexdigest() for c, u in zip(CANVASES, urls)}


def save_screenshot(page: Any, name: str) -> None:
    """A full-page screenshot into $HAI_SCREENSHOT_DIR, when it is set (docs/images/ comes from there)."""
    if os.environ.get("HAI_SCREENSHOT_DIR"):
        out = Path(os.environ["HAI_SCREENSHOT_DIR"])
        out.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(out / name), full_page=True)


def wait_until_idle(page: Any, timeout_ms: int = 60_000) -> None:
    """Until the page's thread runs animation frames again (ten in a row under 100 ms apart).

    The served page's 3D views (viser's client in same-origin frames, so on the page's
    thread) compile their shaders and re-render after a scrub; with Chromium's software
    WebGL that holds the thread for seconds. The 2D player keeps time by the clock, but
    only on frames it gets, so timing it starts once the views are done.
    """
    page.wait_for_function(
        """() => new Promise((done) => {
            let last = performance.now(), fast = 0;
            function f(now) { fast = now - last < 100 ? fast + 1 : 0; last = now; if (fast >= 10) done(true); else requestAnimationFrame(f); }
            requestAnimationFrame(f);
        })""",
        timeout=timeout_ms,
    )


def check_replay_page(page: Any, screenshot: str | None = None) -> dict[str, Any]:
    page.wait_for_function("() => window.__replay && window.__replay.ready", timeout=30_000)
    n = page.evaluate("() => Number(document.getElementById('rp-scrub').max) + 1")
    before, x0 = canvas_hashes(page), page.evaluate("() => window.__replay.cursorX")
    assert page.evaluate("() => window.__replay.index") == 0
    # Scrub with the mouse to 60 % of the timeline.
    box = page.locator("#rp-scrub").bounding_box()
    page.mouse.click(box["x"] + 0.6 * box["width"], box["y"] + box["height"] / 2)
    i = page.evaluate("() => window.__replay.index")
    assert abs(i - 0.6 * (n - 1)) <= 0.05 * n, (i, n)
    after = canvas_hashes(page)
    moved = [c for c in CANVASES if before[c] != after[c]]
    assert moved == list(CANVASES), f"only {moved} changed when scrubbing"
    assert page.evaluate("() => window.__replay.cursorX") > x0 + 100
    label = page.inner_text("#rp-time")
    assert "tick " in label and " s" in label
    if screenshot:
        save_screenshot(page, screenshot)
    # Play at x8 from the start: the index runs in real time (160 ticks a second).
    page.evaluate("() => window.__replay.seek(0)")
    wait_until_idle(page)
    page.select_option("#rp-speed", "8")
    page.click("#rp-play")
    page.wait_for_timeout(1000)
    page.click("#rp-play")  # pause
    played = page.evaluate("() => window.__replay.index")
    assert 40 <= played <= 400, played
    page.wait_for_timeout(300)
    assert page.evaluate("() => window.__replay.index") == played  # paused
    return {"n": n, "played": played}
