"""`hai replay` on a simulated export writes one HTML file that plays offline in Chromium:
scrubbing moves the first-person and top-down views and the plots; Play and Pause work."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from app.cli.main import app
from replay_checks import check_3d_views_follow, check_replay_page, save_screenshot

pytestmark = pytest.mark.browser


def test_replay_file_of_a_simulated_trial(browser: Any, one_trial_export: Path, tmp_path: Path) -> None:
    export = one_trial_export
    out = tmp_path / "replay.html"
    r = CliRunner().invoke(app, ["replay", str(export), "--participant", "sim-001", "--trial", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    html = out.read_text()
    assert "<script src=" not in html and '<link rel="stylesheet"' not in html  # nothing to fetch: plays offline
    page = browser.new_page(viewport={"width": 1020, "height": 900})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("request", lambda req: None if req.url.startswith(("file:", "data:")) else errors.append(f"fetched {req.url}"))
    page.goto(out.as_uri())
    check_replay_page(page, screenshot="replay-simulated.png")
    assert errors == []
    page.close()


# Two viser clients on software WebGL: 70 s alone in CI; beside another suite (load 15-20) over 300 s.
@pytest.mark.timeout(900)
def test_replay_file_with_3d_views_plays_offline_in_viser(browser: Any, one_trial_export: Path, tmp_path: Path) -> None:
    """`--3d`: the file also carries viser's client twice, each with its recording, and the
    timeline drives both, still with nothing fetched."""
    export = one_trial_export
    out = tmp_path / "replay3d.html"
    r = CliRunner().invoke(app, ["replay", str(export), "--participant", "sim-001", "--trial", "1", "--out", str(out), "--3d"])
    assert r.exit_code == 0, r.output
    page = browser.new_page(viewport={"width": 1020, "height": 900})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on(
        "request", lambda req: None if req.url.startswith(("file:", "data:", "blob:", "about:")) else errors.append(f"fetched {req.url}")
    )
    page.goto(out.as_uri())
    check_3d_views_follow(page)
    save_screenshot(page, "replay-3d-offline.png")
    page.evaluate("() => window.__replay.seek(0)")
    check_replay_page(page)
    assert errors == []
    page.close()


def test_replay_of_a_missing_trial_is_a_clear_error(one_trial_export: Path) -> None:
    r = CliRunner().invoke(app, ["replay", str(one_trial_export), "--participant", "sim-001", "--trial", "2"])
    assert r.exit_code == 2 and "no rows for participant 'sim-001' trial 2" in r.output and "sim-001 trial 1" in r.output
