"""The experimenter's Replay page shows the trial in 3D through viser: viser's client, framed
twice (first person, top-down), plays the trial's recording and follows the page's timeline
(a scrub moves both 3D views). The player and the recordings are the experimenter's only."""

from __future__ import annotations

import html
import time
from typing import Any

import httpx
import numpy as np
import pytest

from hai_server import ServerProcess
from replay_checks import FRAMES, STEP_MS, check_3d_views_follow, check_replay_page, save_screenshot, settled

pytestmark = pytest.mark.browser


def _drive_short_trial(server: ServerProcess, browser: Any, pid: str) -> None:
    """Walk forward and turn for a few seconds in Chromium, then the experimenter aborts the trial."""
    p = server.add_participant(pid, "--no-familiarization", "--no-practice", "--conditions", "psi=0.01")
    page = browser.new_page(viewport={"width": 640, "height": 360})
    page.goto(p.link)
    page.wait_for_function("() => window.__hai && window.__hai.viewReady && window.__hai.screen !== 'waiting'", timeout=STEP_MS)
    page.keyboard.press("Enter")
    page.wait_for_function("() => window.__hai && window.__hai.screen === 'running'", timeout=STEP_MS)
    for keys, seconds in ((("w",), 2.5), (("w", "a"), 1.5), (("w",), 1.5)):
        for k in keys:
            page.keyboard.down(k)
        time.sleep(seconds)
        for k in keys:
            page.keyboard.up(k)
    r = httpx.post(f"{server.base_url}/admin/api/participants/{pid}/abort-trial", headers={"Authorization": f"Bearer {server.admin_token}"})
    assert r.json()["aborted"] is True
    page.wait_for_url(f"**{p.path}/questionnaire/1", timeout=STEP_MS)
    page.close()


# Two viser clients on software WebGL: 80 s alone in CI; beside another suite (load 15-20) over 300 s.
@pytest.mark.timeout(900)
def test_replay_page_plays_the_trial_in_viser_and_follows_the_timeline(start_server: Any, browser: Any) -> None:
    server = start_server()
    _drive_short_trial(server, browser, "rp3d")
    ctx = browser.new_context(viewport={"width": 1020, "height": 900})
    page = ctx.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)  # CSP refusals land here
    page.goto(f"{server.base_url}/admin/login")
    page.fill("#token", server.admin_token)
    page.click("button[type=submit]")
    page.wait_for_url(server.base_url + "/admin")
    page.goto(f"{server.base_url}/admin/participants/rp3d/replay/1")
    start = check_3d_views_follow(page)
    save_screenshot(page, "replay.png")
    # Scrubbing back to the start brings the first view back to where it began.
    page.evaluate("() => window.__replay.seek(0)")
    page.wait_for_function("() => window.__replay3d.views.every((v) => v.shown === 0)", timeout=STEP_MS)
    back = settled(page, FRAMES[0])
    assert (np.abs(back - start[FRAMES[0]]).max(axis=2) > 40).mean() < 0.01
    # The 2D player below still plays (timeline, plots, the folded 2D views).
    check_replay_page(page)
    # Paused again, the 3D views are shown (also where slow WebGL set them aside) at the paused tick.
    page.wait_for_function(
        "() => window.__replay3d.views.every((v) => v.shown === window.__replay.index && v.frame.closest('figure').style.contentVisibility === '')",
        timeout=STEP_MS,
    )
    assert errors == [], errors
    ctx.close()


def test_the_player_and_the_recordings_are_the_experimenters_only(start_server: Any) -> None:
    server = start_server()
    server.add_participant("rp3e", "--no-practice")
    c = httpx.Client(base_url=server.base_url, timeout=30, follow_redirects=False)
    for path in ("/admin/replay-player", "/admin/participants/rp3e/replay/1/first-person.viser"):
        r = c.get(path)
        assert r.status_code in (303, 401, 403), (path, r.status_code)
        assert "<title>Viser</title>" not in r.text and b"durationSeconds" not in r.content
    auth = {"Authorization": f"Bearer {server.admin_token}"}
    r = c.get("/admin/replay-player", headers=auth)
    assert r.status_code == 200 and "<title>Viser</title>" in r.text
    # Framed by our own pages only; the Replay page may frame it.
    assert "frame-ancestors 'self'" in r.headers["content-security-policy"] and r.headers["x-frame-options"] == "SAMEORIGIN"
    r = c.get("/admin/participants/rp3e/replay/1/side.viser", headers=auth)
    assert r.status_code == 404
    r = c.get("/admin/participants/rp3e/replay/1/top-down.viser", headers=auth)
    assert r.status_code == 404 and "no rows for participant 'rp3e' trial 1" in html.unescape(r.text)
