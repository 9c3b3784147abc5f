"""Walking into something is logged as `bumped`, once per contact (issue 15: a cue on the page)."""

from __future__ import annotations

from experiments.data.schema import split_events
from flows import Clock, fresh, start


def _events(flow, clock, n: int) -> list[tuple[str, ...]]:
    out = []
    for _ in range(n):
        res = flow.tick(*clock.tick())
        logged = split_events(res.row.sample.event)
        assert res.events == set(logged), (res.events, logged)  # the live loop's cues read these, the row is what is logged
        out.append(logged)
    return out


def test_walking_into_a_pole_logs_one_bump_per_contact() -> None:
    flow, clock = fresh(), Clock()  # familiarization: no robot; the start faces +x beside pole 1
    start(flow, clock)
    flow.key_change("S", clock.mono)  # backwards into pole 1, 0.6 m behind the start
    events = _events(flow, clock, 40)
    bumps = [i for i, ev in enumerate(events) if "bumped" in ev]
    assert len(bumps) == 1, bumps  # pressing on against the pole is one contact
    assert bumps[0] > 0  # the first ticks walk freely
    flow.key_change("", clock.mono)
    _events(flow, clock, 2)
    flow.key_change("S", clock.mono)  # back against it: a new contact
    assert sum("bumped" in ev for ev in _events(flow, clock, 10)) == 1


def test_free_walking_and_turning_log_no_bump() -> None:
    flow, clock = fresh(), Clock()
    start(flow, clock)
    flow.key_change("A", clock.mono)
    assert not any("bumped" in ev for ev in _events(flow, clock, 20))
    flow.key_change("W", clock.mono)
    assert not any("bumped" in ev for ev in _events(flow, clock, 10))
