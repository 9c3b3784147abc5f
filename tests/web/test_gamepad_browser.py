"""A standard gamepad (or a treadmill that presents as one) walks the participant in real Chromium.

Headless Chromium has no gamepads, so the test gives the page one before its scripts run:
navigator.getGamepads answers with a standard-mapped pad whose axes the test sets, and
`gamepadconnected` is dispatched as a browser does when a pad appears. Everything after
that is the real page (static/client/input.js's readPad) and the real server.
"""

from __future__ import annotations

import math
from typing import Any

import pytest

from app.settings import Settings
from evidence import until_paused
from hai_server import ServerProcess
from model.params import FieldConfig

pytestmark = pytest.mark.browser

DT = 0.05
FIELD = FieldConfig()

# A pad the page reads like a real one: 4 axes, 17 buttons, "standard" mapping.
PAD = """
(() => {
  const buttons = Array.from({ length: 17 }, () => ({ pressed: false, touched: false, value: 0 }));
  const pad = { id: "Injected pad (STANDARD GAMEPAD)", index: 0, connected: true, mapping: "standard",
                axes: [0, 0, 0, 0], buttons, timestamp: 0, vibrationActuator: null };
  Object.defineProperty(Navigator.prototype, "getGamepads", { configurable: true, value: () => [pad, null, null, null] });
  window.__pad = (axes) => { pad.axes = axes.slice(); pad.timestamp = performance.now(); };
  addEventListener("DOMContentLoaded", () => {
    const ev = new Event("gamepadconnected");
    Object.defineProperty(ev, "gamepad", { value: pad });
    dispatchEvent(ev);
  });
})();
"""

# input.js's dead zone: a raw axis of DEAD + s * (1 - DEAD) reads as the fraction s.
DEAD = 0.15
REWIND = Settings().input_rewind  # s: how far back the server puts a late input change


def raw(fraction: float) -> float:
    return math.copysign(DEAD + abs(fraction) * (1 - DEAD), fraction)


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def open_with_pad(browser: Any, link: str) -> Any:
    page = browser.new_page(viewport={"width": 480, "height": 270})
    page.add_init_script(PAD)
    page.goto(link)
    page.wait_for_function("() => window.__hai && window.__hai.viewReady && window.__hai.screen === 'instructions'", timeout=30_000)
    page.keyboard.press("Enter")
    page.wait_for_function("() => window.__hai.screen === 'running'", timeout=10_000)
    return page


def hold(page: Any, axes: list[float], seconds: float, fwd: float = 0.0, turn: float = 0.0) -> None:
    """Set the pad, wait until the page has sent the stick (fwd, turn) it reads, then hold it."""
    page.evaluate(f"() => window.__pad({axes})")
    page.wait_for_function(
        f"() => Math.abs(window.__hai.stickSent.fwd - {fwd}) < 1e-9 && Math.abs(window.__hai.stickSent.turn - {turn}) < 1e-9",
        timeout=15_000,
    )
    page.wait_for_timeout(int(seconds * 1000))


def steady(rows: list[Any], **want: float) -> list[tuple[Any, Any]]:
    """Consecutive row pairs whose whole 50 ms period had these stick values and no key."""
    out = []
    for a, b in zip(rows, rows[1:]):
        if b["tick"] != a["tick"] + 1 or b["keys"] != "" or a["keys"] != "":
            continue
        if all(a[k] == pytest.approx(v, abs=1e-9) and b[k] == pytest.approx(v, abs=1e-9) for k, v in want.items()):
            out.append((a, b))
    return out


def test_a_gamepad_walks_and_turns_at_analog_speed(server: ServerProcess, browser: Any) -> None:
    p = server.add_participant("pad-1", "--no-practice", "--conditions", "RW")  # familiarization: no robot
    page = open_with_pad(browser, p.link)
    assert page.evaluate("() => navigator.getGamepads()[0].mapping") == "standard"
    page.wait_for_timeout(800)  # software WebGL draws its first frames

    # Half the left stick forward (axis 1 is down-positive), then back to rest.
    hold(page, [0, -raw(0.5), 0, 0], 2.0, fwd=0.5)
    hold(page, [0, 0, 0, 0], 0.6)
    walked = server.live(p.id)["participant"]
    # Half the right stick to the right: turns clockwise at half the turning speed.
    hold(page, [0, 0, raw(0.5), 0], 1.5, turn=-0.5)
    hold(page, [0, 0, 0, 0], 0.6)
    # The full stick forward with W held as well: never faster than W alone.
    page.keyboard.down("KeyW")
    hold(page, [0, -1, 0, 0], 1.0, fwd=1.0)
    page.keyboard.up("KeyW")
    hold(page, [0, 0, 0, 0], 0.6)
    page.close()
    # The closed page pauses the walk: its pause row committed, every row before it is.
    rows = [r for r in until_paused(server, p.id) if r["phase"] == "familiarization"]
    assert {round(r["stick_fwd"], 2) for r in rows} >= {0.0, 0.5, 1.0}
    assert {round(r["stick_turn"], 2) for r in rows} >= {0.0, -0.5}

    # Half stick forward: 0.5 * walk_speed along the body yaw, every full period.
    fwd = steady(rows, stick_fwd=0.5, stick_turn=0.0)
    assert len(fwd) >= 20, f"only {len(fwd)} periods at half stick"
    for a, b in fwd:
        step = math.hypot(b["px"] - a["px"], b["py"] - a["py"])
        assert step == pytest.approx(0.5 * FIELD.walk_speed * DT, abs=1e-9)
        assert math.atan2(b["py"] - a["py"], b["px"] - a["px"]) == pytest.approx(b["p_yaw"], abs=1e-6)
        assert b["p_yaw"] == pytest.approx(a["p_yaw"], abs=1e-12)
    # In all it went as far as the stick was held at half: n rows end with it there, so
    # n - 1 .. n + 1 periods, give or take the server's rewind window (a stick change that
    # reaches the server late moves the pose of the periods it belonged to, whose rows had
    # already logged the stick as it was known then: the row after it jumps).
    start = FIELD.start
    walk = rows[: next(i for i, r in enumerate(rows) if r["stick_turn"] != 0)]
    n = sum(r["stick_fwd"] == pytest.approx(0.5) for r in walk)
    half = 0.5 * FIELD.walk_speed * DT
    assert (n - 1 - REWIND / DT) * half <= walked["x"] - start[0] <= (n + 1 + REWIND / DT) * half

    # Half stick right: -0.5 * turn_speed, standing still.
    turn = steady(rows, stick_fwd=0.0, stick_turn=-0.5)
    assert len(turn) >= 15, f"only {len(turn)} periods at half turn"
    for a, b in turn:
        assert wrap(b["p_yaw"] - a["p_yaw"]) == pytest.approx(-0.5 * FIELD.turn_speed * DT, abs=1e-9)
        assert (b["px"], b["py"]) == pytest.approx((a["px"], a["py"]), abs=1e-12)
    turned = wrap(rows[-1]["p_yaw"] - start[2])
    n = sum(r["stick_turn"] == pytest.approx(-0.5) for r in rows)
    assert (n + 1 + REWIND / DT) * -0.5 * FIELD.turn_speed * DT <= turned <= (n - 1 - REWIND / DT) * -0.5 * FIELD.turn_speed * DT

    # Full stick plus W: capped at W's speed, never the sum.
    both = [
        (a, b)
        for a, b in zip(rows, rows[1:])
        if b["tick"] == a["tick"] + 1
        and b["keys"] == "W"
        and a["keys"] == "W"
        and a["stick_fwd"] == pytest.approx(1.0)
        and b["stick_fwd"] == pytest.approx(1.0)
    ]
    assert len(both) >= 5, f"only {len(both)} periods with W and the full stick"
    w_rows = [r for r in rows if r["keys"] == "W"]
    dash = math.hypot(w_rows[-1]["px"] - w_rows[0]["px"], w_rows[-1]["py"] - w_rows[0]["py"])
    assert dash <= (len(w_rows) + REWIND / DT) * FIELD.walk_speed * DT
    for a, b in both:
        assert math.hypot(b["px"] - a["px"], b["py"] - a["py"]) == pytest.approx(FIELD.walk_speed * DT, abs=1e-9)

    # What the page drew walked with the same stick, along the same line. (How far the drawn
    # pose may lead the logged one is the network's business and tests/web/test_client_kinematics.py's:
    # on a machine this loaded the page draws a few frames a second and its input can reach the
    # server later than the rewind window.)
    # The turn after the walk can be drawn before the server hears of it: a row up to the
    # rewind window before the first row that logs it may show it drawn, so those are left out.
    settled_walk = walk[: max(0, len(walk) - int(REWIND / DT) - 1)]
    drawn_walk = [r for r in settled_walk if r["drawn_x"] is not None]
    assert len(drawn_walk) >= 3
    assert drawn_walk[-1]["drawn_x"] - drawn_walk[0]["drawn_x"] > 0.3
    # (Within a millimetre: the page re-predicts from each tick's logged pose, and a report is
    # interpolated between the frames around the tick.)
    assert all(abs(r["drawn_y"] - start[1]) < 1e-3 and abs(wrap(r["drawn_yaw"] - start[2])) < 1e-3 for r in drawn_walk)
    assert all(r["head_x"] is None for r in rows)  # no headset: the head columns stay empty
