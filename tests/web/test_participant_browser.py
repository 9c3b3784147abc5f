"""The participant page in real headless Chromium against a real `hai serve`."""

from __future__ import annotations

import io
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from PIL import Image

from app.scene import FRAME_STALL, POLE_HEIGHT, POLE_RADIUS
from app.settings import EYE_HEIGHT, HORIZONTAL_FOV_DEG
from hai_server import Participant, ServerProcess, assert_every_tick_logged
from model.params import FieldConfig
from model.tasks import parse_target

H_FOV = math.radians(HORIZONTAL_FOV_DEG)

pytestmark = pytest.mark.browser

# Set HAI_SCREENSHOT_DIR (e.g. to docs/images) to also save the participant-*.png shots;
# a plain test run leaves the committed pictures alone.
IMAGES = Path(os.environ["HAI_SCREENSHOT_DIR"]) if os.environ.get("HAI_SCREENSHOT_DIR") else None
VIEWPORT = {"width": 800, "height": 450}


def open_page(browser: Any, p: Participant) -> Any:
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(p.link)
    page.wait_for_function("() => window.__hai && window.__hai.viewReady && window.__hai.screen !== 'waiting'", timeout=30_000)
    return page


def start(page: Any) -> None:
    page.keyboard.press("Enter")
    try:
        page.wait_for_function("() => window.__hai.screen === 'running'", timeout=10_000)
    except Exception:
        print(
            page.evaluate(
                "() => JSON.stringify({s: window.__hai.screen, b: window.__hai.button, v: window.__hai.viewReady, ws: !!window.__hai.ws})"
            )
        )
        raise


def live(server: ServerProcess, pid: str) -> dict[str, Any]:
    return server.live(pid)


def red_mask(png: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Pixels where red dominates: the lit and the shaded side of the red target.

    A fixed brightness cut (r > 150) missed the shaded side, which is most of a far pole.
    """
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 80) & (r > 2 * g) & (r > 2 * b), img


def pole_on_screen(
    pose: tuple[float, float, float], pole: tuple[float, float], width: int, height: int
) -> tuple[float, float, float] | None:
    """Where the pole must appear: (column, half-width in px, visible area in px), or None if behind.

    The pinhole of app/live/view.py: horizontal fov 90 deg, so the focal length is
    width / 2 in both axes; the eye at EYE_HEIGHT looking level.
    """
    x, y, yaw = pose
    dx, dy = pole[0] - x, pole[1] - y
    depth = dx * math.cos(yaw) + dy * math.sin(yaw)
    side = -dx * math.sin(yaw) + dy * math.cos(yaw)  # + is to the left
    if depth <= POLE_RADIUS:
        return None
    f = (width / 2) / math.tan(H_FOV / 2)
    col = width / 2 - f * side / depth
    half = f * POLE_RADIUS / depth
    top = height / 2 - f * (POLE_HEIGHT - EYE_HEIGHT) / depth
    bottom = height / 2 + f * EYE_HEIGHT / depth
    cols = max(0.0, min(col + half, width) - max(col - half, 0.0))
    rows = max(0.0, min(bottom, height) - max(top, 0.0))
    return col, half, cols * rows


def red_at_pole(red: np.ndarray, pose: tuple[float, float, float], pole: tuple[float, float]) -> tuple[int, float, float]:
    """(red pixels in the pole's predicted columns, its predicted visible area, its column).

    The band is 4 px wider on each side than the projection, for antialiasing and rounding.
    """
    height, width = red.shape
    seen = pole_on_screen(pose, pole, width, height)
    assert seen is not None, f"pole {pole} is behind the pose {pose}"
    col, half, area = seen
    return int(red[:, max(0, int(col - half) - 4) : int(col + half) + 5].sum()), area, col


def save(png: bytes, name: str) -> None:
    if IMAGES is None:
        return
    IMAGES.mkdir(parents=True, exist_ok=True)
    (IMAGES / name).write_bytes(png)


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def steer_to_target(page: Any, server: ServerProcess, pid: str, timeout: float = 180.0) -> None:
    """Hold keys like a participant would until the first task is reached."""
    held: set[str] = set()

    def hold(keys: set[str]) -> None:
        for k in held - keys:
            page.keyboard.up(k)
        for k in keys - held:
            page.keyboard.down(k)
        held.clear()
        held.update(keys)

    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            s = live(server, pid)
            if s["task"] != 1:
                return
            x, y, yaw = s["participant"]["x"], s["participant"]["y"], s["participant"]["yaw"]
            tx, ty = s["target_xy"]
            want = math.atan2(ty - y, tx - x)
            if s["robot"]:
                rx, ry = s["robot"]["x"], s["robot"]["y"]
                to_robot = math.atan2(ry - y, rx - x)
                off = wrap(to_robot - want)
                if math.hypot(rx - x, ry - y) < 2.0 and abs(off) < 0.8:
                    want -= math.copysign(0.9, off)  # walk around it
            err = wrap(want - yaw)
            keys = {"KeyW"} if abs(err) < 0.6 else set()
            if abs(err) > 0.12:
                keys.add("KeyA" if err > 0 else "KeyD")
            hold(keys)
            time.sleep(0.08)
        raise AssertionError(f"target not reached in {timeout} s: {live(server, pid)}")
    finally:
        hold(set())


def test_a_trial_in_the_browser(start_server, browser: Any, tmp_path: Path) -> None:
    # Its own server, whose rows wait up to 2 s for the page's reports (0.6 s by default): this
    # test checks that a report lands in its row and matches it; how late a starved page's
    # reports come is `hai bench load --views`'s to measure (with two suites side by side, load
    # 20, 209 of 431 rows got theirs within 0.6 s).
    server: ServerProcess = start_server(env={"HAI_DRAWN_WAIT": "2.0"})
    p = server.add_participant("browser-1", "--no-familiarization", "--no-practice", "--conditions", "psi=0.01", "--seed", "6")
    targets = json.loads(server.query("SELECT targets FROM phases WHERE participant_id = ? AND phase = 'trial'", (p.id,))[0][0])
    page = open_page(browser, p)
    text = page.inner_text(".hai-screen")
    assert "The robot cannot determine the target color and knows nothing about its given task." in text
    assert "The robot is currently handing off the objects it is holding." in text
    assert "Trial 1 of 1" in text
    save(page.screenshot(), "participant-instructions.png")
    start(page)
    assert page.inner_text(".hai-progress") == "Trial 1 of 1 \u2014 Task 1 of 10"
    page.wait_for_timeout(1500)  # let software rendering draw the view

    # The first-person view: not blank, and the red target is in it.
    png = page.screenshot()
    save(png, "participant-trial.png")
    red, img = red_mask(png)
    assert img.std() > 20, "the view is blank"
    assert targets[0].startswith("pole:")
    s = live(server, p.id)["participant"]
    k = parse_target(targets[0]).index
    assert k is not None
    in_band, area, col = red_at_pole(red, (s["x"], s["y"], s["yaw"]), FieldConfig().poles[k])
    assert in_band > 0.5 * area, f"the red target is not where it must be (column {col:.0f}: {in_band} of {area:.0f} px red)"

    s0 = live(server, p.id)
    steer_to_target(page, server, p.id)
    s1 = live(server, p.id)
    # The server streams one state (robot, target, logged pose) per tick to the page.
    ran = (s1["tick"] - s0["tick"]) - (s1["missed_ticks"] - s0["missed_ticks"])  # a missed period runs no tick
    states = s1["view_frames"] - s0["view_frames"]
    assert ran > 0 and states >= ran, f"{states} states streamed in {ran} ticks"
    page.wait_for_timeout(600)  # the reaching row is committed within 0.25 s
    assert page.inner_text(".hai-progress") == "Trial 1 of 1 \u2014 Task 2 of 10"
    # Reaching it was marked on the page with the neutral cue (the row logs `reached`).
    assert "reached" in page.evaluate("() => window.__hai.cues")
    # A reload resumes where the participant is: paused, then Continue.
    page.reload()
    page.wait_for_function("() => window.__hai && window.__hai.viewReady && window.__hai.screen === 'paused'", timeout=30_000)
    assert "Task 2 of 10" in page.inner_text(".hai-progress")
    save(page.screenshot(), "participant-paused.png")
    start(page)
    page.wait_for_timeout(500)
    page.close()
    # Closing the tab pauses the trial: wait for its paused row (evidence, not a sleep that a
    # loaded machine can outlast).
    deadline = time.monotonic() + 20
    while not (rows := server.samples(p.id))[-1]["event"].endswith("paused"):
        assert time.monotonic() < deadline, [(r["tick"], r["event"]) for r in rows[-4:]]
        time.sleep(0.1)

    ticks = np.array([r["tick"] for r in rows])
    wall = np.array([r["wall_time"] for r in rows])
    assert_every_tick_logged(ticks, wall, live(server, p.id)["missed_ticks"], min_rows=100)
    first = [r for r in rows if r["task"] == 1]
    assert "task_start" in first[0]["event"] and "reached" in first[-1]["event"]
    assert rows[-1]["event"].endswith("paused"), [
        (r["tick"], r["event"], r["wall_time"]) for r in rows[-4:]
    ]  # closing the tab paused the trial
    assert [r["event"] for r in rows].count("resumed") == 1  # after the reload
    k = int(targets[0].split(":")[1])
    pole = FieldConfig().poles[k]
    last = first[-1]
    assert math.hypot(last["px"] - pole[0], last["py"] - pole[1]) <= 0.6 + 1e-9

    # The participant moved as the keys demand: one tick with W held the whole period
    # is 1.2 m/s * 50 ms along the body yaw (unless something blocked), A turns at 90 deg/s.
    # Rows next to a key change are left out, and so is a row marked `late_input`: a change
    # that reached the server after the tick it happened in is put back where it happened
    # (app/flow/avatar.py), so the row after it also carries what the late arrival had
    # missed (a few mm on loopback), even when the keys column could not show the change (a
    # tap inside one tick).
    full_steps = 0
    for prev, a, b in zip(rows, rows[1:], rows[2:]):
        if b["tick"] != a["tick"] + 1 or not prev["keys"] == a["keys"] == b["keys"] or "late_input" in b["event"]:
            continue  # across a missed period (counted above), at a key change, or a late one
        step = math.hypot(b["px"] - a["px"], b["py"] - a["py"])
        dyaw = wrap(b["p_yaw"] - a["p_yaw"])
        keys = b["keys"]  # held at some time during the 50 ms ending at row b
        if keys == "":
            assert step == pytest.approx(0.0, abs=1e-12) and dyaw == pytest.approx(0.0, abs=1e-12)
        elif keys == "W":
            assert step <= 0.06 + 1e-9 and dyaw == pytest.approx(0.0, abs=1e-12)
            if step == pytest.approx(0.06, abs=1e-9):  # not blocked or sliding: along the body yaw
                heading = math.atan2(b["py"] - a["py"], b["px"] - a["px"])
                assert abs(wrap(heading - b["p_yaw"])) < 1e-6
            full_steps += step == pytest.approx(0.06, abs=1e-9)
        elif keys in ("A", "D"):
            assert step == pytest.approx(0.0, abs=1e-12)
            assert 0 < abs(dyaw) <= math.pi / 2 * 0.05 + 1e-9 and (dyaw > 0) == (keys == "A")
    # Enough rows of a whole period's walk for the check above to mean something: a loaded
    # machine's steering changes keys more often: beside another suite it gave 46 on the way.
    assert full_steps > 20
    path = sum(math.hypot(b["px"] - a["px"], b["py"] - a["py"]) for a, b in zip(rows, rows[1:]))
    assert path > 10

    # The model robot moved and its state changed (psi = 0.01 closes the gap to its estimate).
    rxy = np.array([(r["rx"], r["ry"]) for r in rows])
    assert np.ptp(rxy, axis=0).max() > 0.3
    c = np.array([r["r_c"] for r in first])
    a_ = np.array([r["r_a"] for r in first])
    assert c[0] == pytest.approx(0.5, abs=0.02) and (np.abs(c - 0.5).max() > 0.05 or np.abs(a_ - 0.5).max() > 0.05)
    assert all(r["est_c"] is not None for r in first)
    assert {r["condition"] for r in rows} == {"psi=0.01"}

    # What the participant saw is logged: the page drew its own pose from its own keys, and
    # on loopback (no network delay) it is the logged one (docs/DATA.md, drawn_*).
    # Rows whose frame on screen was older than FRAME_STALL (the page's frames stalled) show the
    # frozen frame: they differ by what the stall walked, and are left out of the quantiles.
    # Most rows carry the page's report (a report later than drawn_wait, e.g. from a page drawing
    # a few frames a second in software GL, leaves its row without one).
    drawn = [r for r in rows if r["drawn_x"] is not None]
    assert len(drawn) > 0.6 * len(rows), (len(drawn), len(rows))
    live_rows = [r for r in drawn if r["drawn_age"] <= FRAME_STALL]
    err = np.array([math.hypot(r["drawn_x"] - r["px"], r["drawn_y"] - r["py"]) for r in live_rows])
    # The frame on screen at the tick's time is `drawn_age` old: the logged pose has walked on
    # since by at most that times the walking speed (a loaded machine draws a few frames a second).
    walked = np.array([r["drawn_age"] for r in live_rows]) * FieldConfig().walk_speed  # the server runs the default field
    beyond = err - walked
    print(
        f"drawn - logged over {len(err)} rows: p50 {np.median(err):.5f}, p99 {np.quantile(err, 0.99):.4f}, "
        f"beyond the frame's age p99 {np.quantile(beyond, 0.99):.4f}, max {err.max():.4f} m"
    )
    # Most rows agree exactly; next to key changes the page and the server place a change a
    # few ms apart (the clocks' alignment), which the next tick's state corrects.
    assert np.median(beyond) <= 0.001 and np.quantile(beyond, 0.99) <= 0.05, (np.median(beyond), np.quantile(beyond, 0.99))
    # The robot is drawn interpolated, two ticks behind: a few cm while it moves (its reset to
    # home at a task's start is drawn 0.1 s late, a metre off for those rows).
    robot_err = [math.hypot(r["drawn_rx"] - r["rx"], r["drawn_ry"] - r["ry"]) for r in drawn if r["drawn_rx"] is not None]
    assert robot_err and np.median(robot_err) < 0.15, np.median(robot_err)

    out = tmp_path / "export"
    server.cli("export", "--out", str(out), "--data", str(server.data_dir))
    from experiments.data.schema import SAMPLE_COLUMNS, TASK_COLUMNS

    assert (out / "samples.csv").read_text().splitlines()[0].split(",")[: len(SAMPLE_COLUMNS)] == list(SAMPLE_COLUMNS)
    tasks = (out / "tasks.csv").read_text().splitlines()
    assert tasks[0].split(",")[: len(TASK_COLUMNS)] == list(TASK_COLUMNS)
    mine = [t.split(",") for t in tasks[1:] if t.startswith("browser-1,")]
    assert len(mine) == 2  # the reached task and the one paused by the reload and the close
    assert [m[TASK_COLUMNS.index("interrupted")] for m in mine] == ["0", "1"]


def test_two_participants_at_once_are_isolated(server: ServerProcess, browser: Any) -> None:
    # Familiarization (no robot to block the walk), different seeds: different red poles.
    a = server.add_participant("iso-a", "--no-practice", "--conditions", "psi=0.001", "--seed", "1")
    b = server.add_participant("iso-b", "--no-practice", "--conditions", "RW", "--seed", "2")
    q = "SELECT targets FROM phases WHERE participant_id = ? AND phase = 'familiarization'"
    ta = json.loads(server.query(q, (a.id,))[0][0])[0]
    tb = json.loads(server.query(q, (b.id,))[0][0])[0]
    assert ta != tb
    small = {"width": 480, "height": 270}  # two software-rendered pages on 2 cores
    ctx_a, ctx_b = browser.new_context(viewport=small), browser.new_context(viewport=small)
    try:
        pa, pb = ctx_a.new_page(), ctx_b.new_page()
        for page, part in ((pa, a), (pb, b)):
            page.goto(part.link)
        for page in (pa, pb):
            page.wait_for_function("() => window.__hai && window.__hai.viewReady && window.__hai.screen === 'instructions'", timeout=30_000)
            start(page)
        pa.keyboard.down("KeyW")
        pb.keyboard.down("KeyD")
        pa.wait_for_timeout(3000)
        pa.keyboard.up("KeyW")
        pb.keyboard.up("KeyD")
        pa.wait_for_timeout(1200)
        shot_a, shot_b = pa.screenshot(), pb.screenshot()
        save(shot_a, "participant-a.png")
        save(shot_b, "participant-b.png")
        la, lb = live(server, a.id), live(server, b.id)
    finally:
        ctx_a.close()
        ctx_b.close()
    time.sleep(0.5)
    ra, rb = server.samples(a.id), server.samples(b.id)
    assert {r["participant_id"] for r in ra} == {a.id} and {r["phase"] for r in ra + rb} == {"familiarization"}
    assert {r["target"] for r in ra} == {ta} and {r["target"] for r in rb} == {tb}
    # A walked straight (+x), B only turned right: each log and pose follows its own keys.
    # (How far depends on when each busy page got its key events, not on the server.)
    assert {r["keys"] for r in ra} == {"", "W"} and {r["keys"] for r in rb} == {"", "D"}
    assert ra[-1]["px"] - ra[0]["px"] > 1.0 and abs(ra[-1]["p_yaw"]) < 1e-9 and abs(ra[-1]["py"]) < 1e-9
    turned = sum(wrap(q["p_yaw"] - p_["p_yaw"]) for p_, q in zip(rb, rb[1:]))
    # (How far B turned depends on when its busy page delivered the key-up.)
    assert abs(rb[-1]["px"] - rb[0]["px"]) < 1e-9 and turned < -1.0
    assert la["participant"]["x"] == pytest.approx(ra[-1]["px"]) and lb["participant"]["yaw"] == pytest.approx(rb[-1]["p_yaw"])
    # Each view shows its own red pole exactly when its own pose puts it in the 90 deg view.
    poles = FieldConfig().poles
    for rows, target, shot in ((ra, ta, shot_a), (rb, tb, shot_b)):
        pole = poles[int(target.split(":")[1])]
        x, y = pole
        off = wrap(math.atan2(y - rows[-1]["py"], x - rows[-1]["px"]) - rows[-1]["p_yaw"])
        red, _ = red_mask(shot)
        if abs(off) < math.radians(40):
            in_band, area, col = red_at_pole(red, (rows[-1]["px"], rows[-1]["py"], rows[-1]["p_yaw"]), pole)
            # Its own red pole, in the column its own pose puts it, and no other red.
            assert in_band > 0.5 * area, f"{target} at {math.degrees(off):.0f} deg: {in_band} of {area:.0f} px red at column {col:.0f}"
            assert red.sum() - in_band < 20, f"red outside {target}'s column {col:.0f}"
        elif abs(off) > math.radians(50):
            assert red.sum() < 20, f"red in view though {target} is at {math.degrees(off):.0f} deg"
    assert abs(wrap(math.atan2(poles[int(ta.split(":")[1])][1], 7 + 6.4))) < math.radians(40)  # A's is ahead


def test_questionnaire_form_and_end_page_in_the_browser(server: ServerProcess, browser: Any) -> None:
    p = server.add_participant("browser-q", "--no-familiarization", "--no-practice", "--conditions", "RW")
    page = open_page(browser, p)
    start(page)
    r = httpx.post(
        f"{server.base_url}/admin/api/participants/{p.id}/abort-trial", headers={"Authorization": f"Bearer {server.admin_token}"}
    )
    assert r.json()["aborted"] is True
    # The page goes to the questionnaire by itself.
    page.wait_for_url(f"**{p.path}/questionnaire/1", timeout=10_000)
    assert "Questionnaire 1 of 1" in page.inner_text(".hai-progress")
    save(page.screenshot(full_page=True), "participant-questionnaire.png")
    for item, v in (("safety", 6), ("likeability", 5), ("in_my_way", 2), ("understood_me", 3)):
        page.check(f"input[name={item}][value='{v}']")
    page.fill("textarea[name=comments]", "It stopped when I came close.")
    page.click("button[type=submit]")
    page.wait_for_url(f"**{p.path}", timeout=10_000)
    assert "Thank you" in page.inner_text("h1")
    save(page.screenshot(), "participant-end.png")
    page.close()
    rows = server.query("SELECT item, answer FROM questionnaire_answers WHERE participant_id = ? ORDER BY item", (p.id,))
    assert {r["item"]: r["answer"] for r in rows} == {
        "comments": "It stopped when I came close.",
        "in_my_way": "2",
        "likeability": "5",
        "safety": "6",
        "understood_me": "3",
    }


def test_only_movement_input_moves_the_view(server: ServerProcess, browser: Any) -> None:
    p = server.add_participant("no-orbit", "--no-practice")  # familiarization: nothing else moves
    page = browser.new_page(viewport={"width": 480, "height": 270})
    page.goto(p.link + "?measure=1")
    page.wait_for_function("() => window.__hai && window.__hai.viewReady && window.__hai.screen === 'instructions'", timeout=30_000)
    start(page)
    # Let the view settle: software WebGL compiles the scene's shaders for seconds (no
    # frames meanwhile), so wait for 20 drawn frames in a row without a change.
    js = "() => [window.__hai.measure.changes.length, window.__hai.measure.frames]"
    t_start = time.monotonic()
    before, since = page.evaluate(js)
    while True:
        n, frames = page.evaluate(js)
        if n != before:
            before, since = n, frames
        elif frames - since >= 20:
            break
        assert time.monotonic() - t_start < 30, "the view never settled"
        page.wait_for_timeout(100)
    pose0 = live(server, p.id)["participant"]
    # What moves the camera in 3D viewers: the wheel (dolly), keyboard shortcuts ...
    page.mouse.move(240, 135)
    page.mouse.wheel(0, 600)
    page.mouse.wheel(0, -300)
    for key in ("KeyQ", "KeyE", "Shift", "Space", "KeyR", "PageUp", "Equal", "Minus"):
        page.keyboard.press(key)
    # Not a sleep: 20 frames drawn since, each of which would have shown a change.
    drawn = page.evaluate("() => window.__hai.measure.frames")
    page.wait_for_function(f"() => window.__hai.measure.frames >= {drawn + 20}", timeout=30_000)
    after = page.evaluate("() => window.__hai.measure.changes.length")
    assert after == before, f"{after - before} frames changed without a movement key"
    # ... and drags (orbit, pan): they reach only our layer, where a drag is mouse-look,
    # which turns the face (logged) but never the body or the position.
    page.mouse.down()
    page.mouse.move(400, 60, steps=8)
    page.mouse.up()
    page.mouse.down(button="right")
    page.mouse.move(100, 200, steps=8)
    page.mouse.up(button="right")
    page.wait_for_timeout(800)
    s = live(server, p.id)
    assert s["participant"] == pose0
    if page.evaluate("() => document.pointerLockElement !== null"):
        assert s["face_yaw"] != pose0["yaw"]
    else:
        assert page.evaluate("() => window.__hai.measure.changes.length") == after
    after = page.evaluate("() => window.__hai.measure.changes.length")
    # ... while a movement key does move it.
    page.keyboard.down("KeyA")
    page.wait_for_timeout(600)
    page.keyboard.up("KeyA")
    page.wait_for_timeout(400)
    assert page.evaluate("() => window.__hai.measure.changes.length") > after
    assert live(server, p.id)["participant"]["yaw"] > 0.3
    page.close()
