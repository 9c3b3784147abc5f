"""The camera on a key change: pushed at once with the avatar integrated to the key's arrival,
followed by two frames, never more often than `camera_min_interval` however fast keys come.

The session is the real one on a real event loop; only the viser client is replaced by a
recorder of the frames it would send (a browser is what `hai bench server` measures).
"""

from __future__ import annotations

import asyncio
import time

import pytest

from app.live.session import LiveSession, Trails
from app.flow import SessionStatus
from flows import Clock, fresh, start


class Recorder:
    def __init__(self) -> None:
        self.frames: list[tuple[float, float]] = []  # (when sent, avatar x shown)

    def frame(self, view) -> bool:  # noqa: ANN001 - the flow's SceneView
        moved = not self.frames or self.frames[-1][1] != view.pose.yaw
        self.frames.append((time.monotonic(), view.pose.yaw))
        return moved  # as ParticipantScene.frame: did the camera move


def _session(loop: asyncio.AbstractEventLoop) -> tuple[LiveSession, Recorder]:
    flow = fresh(skip_familiarization=True, skip_practice=True)
    clock = Clock(mono=time.monotonic(), wall=time.time())
    start(flow, clock)
    assert flow.status is SessionStatus.RUNNING
    s = LiveSession(flow, store=None, loop=loop, trails=Trails(maxlen=10))  # type: ignore[arg-type]
    rec = Recorder()
    s.scene = rec  # type: ignore[assignment]
    return s, rec


def test_a_key_change_pushes_the_camera_at_once_then_two_follow_ups() -> None:
    async def run() -> list[tuple[float, float]]:
        s, rec = _session(asyncio.get_running_loop())
        t_key = time.monotonic()
        s.flow.key_change("A", t_key)  # turning left from now on
        s.push_camera(t_key, 0.01, 2)
        assert len(rec.frames) == 1 and rec.frames[0][0] - t_key < 0.005  # at once, not at a timer slot
        await asyncio.sleep(0.06)
        return rec.frames

    frames = asyncio.run(run())
    assert len(frames) == 3
    gaps = [b[0] - a[0] for a, b in zip(frames, frames[1:])]
    assert all(g >= 0.0095 for g in gaps), gaps
    yaws = [f[1] for f in frames]
    assert yaws[0] < yaws[1] < yaws[2]  # each follow-up shows the turn integrated further


def test_a_key_down_whose_own_frame_shows_no_motion_gets_its_first_motion_sooner() -> None:
    """Integrated to its own arrival, a key that just went down has turned the avatar by
    nothing: that frame moves no camera (viser sends nothing), so the first frame that shows
    the turn comes `first_motion` later, not a whole `min_interval`."""

    async def run() -> list[tuple[float, float]]:
        s, rec = _session(asyncio.get_running_loop())
        s.render(time.monotonic())  # the view as it stands
        t_key = time.monotonic()
        s.flow.key_change("A", t_key)
        s.push_camera(t_key, 0.05, 2, first_motion=0.002)
        await asyncio.sleep(0.03)  # well inside min_interval
        return [f for f in rec.frames if f[0] >= t_key]

    frames = asyncio.run(run())
    assert len(frames) == 2, frames  # the key's own frame, and the first motion; not yet the third
    (t0, yaw0), (t1, yaw1) = frames
    assert yaw1 > yaw0  # it shows the turn
    assert 0.0015 <= t1 - t0 < 0.025, t1 - t0  # after first_motion, long before min_interval (50 ms)


@pytest.mark.parametrize("first_motion", [0.0, 0.002])
def test_a_key_storm_cannot_flood_the_view(first_motion: float) -> None:
    async def run() -> list[tuple[float, float]]:
        s, rec = _session(asyncio.get_running_loop())
        t_end = time.monotonic() + 0.2
        keys = ["W", "WA", "", "D"]
        i = 0
        while time.monotonic() < t_end:  # ~thousands of key changes in 0.2 s
            now = time.monotonic()
            s.flow.key_change(keys[i % 4], now)
            s.push_camera(now, 0.01, 2, first_motion)
            i += 1
            if i % 50 == 0:
                await asyncio.sleep(0)
        await asyncio.sleep(0.05)
        return rec.frames

    frames = asyncio.run(run())
    # Frames that move the camera (the ones viser sends): at most one per min interval over
    # the 0.25 s (the storm and its follow-ups). The frames' own time stamps are left alone:
    # on a loaded machine the process can be descheduled between a decision and its frame.
    moving = [b for a, b in zip(frames, frames[1:]) if b[1] != a[1]]
    assert 3 <= len(moving) <= 0.25 / 0.01 + 1, len(moving)
    # A frame that moves nothing sends nothing, but costs a render: bounded too.
    assert len(frames) <= 2 * (0.25 / 0.01 + 1), len(frames)


def test_key_to_camera_is_measured_to_the_first_frame_that_moves_the_camera() -> None:
    """viser sends nothing for an unchanged camera, so a frame that does not move it must not
    end the measurement: the next message written would not carry this key's view."""

    async def run() -> None:
        s, rec = _session(asyncio.get_running_loop())
        s.render(time.monotonic())  # the view as it stands
        t_key = time.monotonic()
        s.key_arrived(t_key, True)
        s.render(s.flow.keys.since)  # no key held yet in this frame: the camera stays
        assert s.key_frame_at is None
        assert s.view_written(time.monotonic()) is None  # an earlier message: not this key's
        s.flow.key_change("A", t_key)
        await asyncio.sleep(0.005)
        s.render(time.monotonic())  # turned: this frame carries the key
        assert s.key_frame_at is not None
        got = s.view_written(time.monotonic())
        assert got is not None and got[2] is True
        ms, wire_ms, _ = got
        assert ms >= 5.0 and 0.0 <= wire_ms <= ms
        assert s.view_written(time.monotonic()) is None  # one measurement per key

    asyncio.run(run())


def test_only_a_key_going_down_starts_a_key_to_camera_measurement() -> None:
    """The key socket's handler: a press (a key added to the held set) is measured; a release
    is not (the view just stops, which sends viser nothing to time)."""
    from types import SimpleNamespace

    from app.live.keysocket import _handle
    from app.live.wire import KeysMessage

    async def run() -> list[bool]:
        s, _ = _session(asyncio.get_running_loop())
        runtime = SimpleNamespace(camera_on_keys=False)  # the handler reads only this here
        seen = []
        for keys in ("W", "WA", "W", ""):
            s.key_pending = s.key_frame_at = None
            _handle(runtime, s, KeysMessage(type="keys", keys=keys, t=0.0, now=0.0), time.monotonic())  # type: ignore[arg-type]
            seen.append(s.key_pending is not None)
        return seen

    assert asyncio.run(run()) == [True, True, False, False]
