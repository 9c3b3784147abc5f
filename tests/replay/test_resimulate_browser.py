"""Trials driven through the real pages in headless Chromium, with a pause (the page
reloaded): `hai resimulate` reproduces every robot value of the log exactly, from the
export folder and from the live database; the experimenter's Replay page and `hai
replay` play the trial."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from hai_server import ServerProcess
from replay_checks import save_screenshot

pytestmark = pytest.mark.browser


def _wait_screen(page: Any, screen: str) -> None:
    page.wait_for_function(f"() => window.__hai && window.__hai.viewReady && window.__hai.screen === '{screen}'", timeout=30_000)


def _walk(server: ServerProcess, page: Any, pid: str, seconds: float, keys: tuple[str, ...]) -> None:
    for k in keys:
        page.keyboard.down(k)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        s = server.live(pid)
        me, robot = s["participant"], s["robot"]
        if robot and math.hypot(robot["x"] - me["x"], robot["y"] - me["y"]) < 0.6:
            break
        time.sleep(0.1)
    for k in keys:
        page.keyboard.up(k)


def drive_trial(server: ServerProcess, browser: Any, pid: str, condition: str) -> None:
    """Walk, reload the page (a pause), Continue, walk and turn, then the experimenter aborts."""
    p = server.add_participant(pid, "--no-familiarization", "--no-practice", "--conditions", condition)
    page = browser.new_page(viewport={"width": 640, "height": 360})
    page.goto(p.link)
    page.wait_for_function("() => window.__hai && window.__hai.viewReady && window.__hai.screen !== 'waiting'", timeout=30_000)
    page.keyboard.press("Enter")
    _wait_screen(page, "running")
    _walk(server, page, pid, 3.0, ("w",))
    page.reload()
    _wait_screen(page, "paused")
    page.keyboard.press("Enter")
    _wait_screen(page, "running")
    _walk(server, page, pid, 2.0, ("w", "a"))
    _walk(server, page, pid, 2.0, ("w",))
    r = httpx.post(f"{server.base_url}/admin/api/participants/{pid}/abort-trial", headers={"Authorization": f"Bearer {server.admin_token}"})
    assert r.json()["aborted"] is True
    page.wait_for_url(f"**{p.path}/questionnaire/1", timeout=30_000)
    page.close()


def test_browser_driven_trials_resimulate_exactly(start_server: Any, browser: Any, tmp_path: Path) -> None:
    server = start_server()  # its own database: exactly these two trials are re-simulated
    for pid, condition in (("resim-model", "psi=0.01"), ("resim-rw", "RW")):
        drive_trial(server, browser, pid, condition)
    rows = server.samples("resim-model")
    events = ";".join(r["event"] for r in rows)
    assert "paused" in events and "resumed" in events  # the reload paused the trial
    assert len({(round(r["rx"], 6), round(r["ry"], 6)) for r in rows}) > 10  # the robot moved
    out = tmp_path / "export"
    server.cli("export", "--out", str(out), "--data", str(server.data_dir))
    for source in (out, server.data_dir):
        proc = server.cli("resimulate", str(source), "--json", check=False, timeout=300)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        last = json.loads(proc.stdout.strip().splitlines()[-1])
        assert last == {"trials": 2, "mismatched": 0, "max_abs_dev": 0.0}, last

    # The experimenter's Replay page of the same trial, from the live database.
    ctx = browser.new_context(viewport={"width": 1020, "height": 900})
    page = ctx.new_page()
    page.goto(f"{server.base_url}/admin/login")
    page.fill("#token", server.admin_token)
    page.click("button[type=submit]")
    page.wait_for_url(server.base_url + "/admin")
    page.goto(f"{server.base_url}/admin/participants/resim-model")
    page.click("a[href='/admin/participants/resim-model/replay/1']")
    page.wait_for_url("**/replay/1")
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)  # a CSP refusal is logged here
    # Its timeline, plots and 3D views are checked on a browser-driven trial of its own
    # (test_replay3d_browser.py); here, that the details page leads to it and it loads clean.
    page.wait_for_function("() => window.__replay && window.__replay.ready", timeout=30_000)
    save_screenshot(page, "replay-resimulated.png")
    assert "psi=0.01" in page.inner_text(".rp-head") and errors == []
    page.goto(f"{server.base_url}/admin/participants/resim-model/replay/7")
    assert "no rows for participant 'resim-model' trial 7" in page.inner_text("main")
    ctx.close()
    html = tmp_path / "replay.html"
    server.cli("replay", str(out), "--participant", "resim-rw", "--trial", "1", "--out", str(html))
    assert '"condition":"RW"' in html.read_text()
