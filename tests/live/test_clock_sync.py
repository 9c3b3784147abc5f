"""The page's clock against the server's (`ClockSync`): which answer the offset comes from.

Pure: probes and answers at chosen times, no server. The page's clock here reads the
server's minus TRUE_OFFSET; each answer is stamped somewhere inside its round trip.
"""

from __future__ import annotations

import pytest

from app.live.keysocket import DRIFT, ClockSync

TRUE_OFFSET = -1000.0  # s: server clock - page clock (a page time is never negative)


def exchange(sync: ClockSync, sent: float, rtt: float, page_at: float = 0.5, true_offset: float = TRUE_OFFSET) -> bool:
    """A probe sent at `sent`, answered `page_at` of the way through a round trip of `rtt`."""
    probe = sync.probe(sent)
    page_ms = (sent + page_at * rtt - true_offset) * 1000.0
    return sync.answer(float(probe["server"]), page_ms, sent + rtt)  # type: ignore[arg-type]


def test_the_offset_is_within_half_the_round_trip_of_the_truth() -> None:
    sync = ClockSync()
    for page_at in (0.0, 0.2, 1.0):
        one = ClockSync()
        assert exchange(one, 10.0, 0.08, page_at)
        assert abs(one.offset - TRUE_OFFSET) <= 0.04 + 1e-9
    assert exchange(sync, 10.0, 0.08) and sync.offset == pytest.approx(TRUE_OFFSET, abs=1e-9)


def test_a_tight_old_answer_outweighs_loose_new_ones() -> None:
    # A software-rendered page under load answers every probe late, by 0.3-3 s, for minutes
    # after one quick answer: the offset stays the quick one's (the late ones, answered at
    # their end, would move it by half their round trip).
    sync = ClockSync()
    assert exchange(sync, 0.0, 0.077, page_at=0.5)
    quick = sync.offset
    for i, rtt in enumerate([0.176, 0.388, 0.319, 0.913, 1.281, 0.860, 0.784, 0.431, 2.100, 1.681]):
        assert exchange(sync, 2.0 * (i + 1), rtt, page_at=1.0)
        assert sync.offset == quick and sync.rtt == pytest.approx(0.077)
    assert sync.bound(22.0) == pytest.approx(0.077 / 2 + DRIFT * (22.0 - 0.077))  # answered at 0.077 s


def test_a_tighter_answer_takes_over() -> None:
    sync = ClockSync()
    assert exchange(sync, 0.0, 0.3, page_at=1.0)
    assert exchange(sync, 2.0, 0.01, page_at=0.5)
    assert sync.offset == pytest.approx(TRUE_OFFSET, abs=1e-9) and sync.rtt == pytest.approx(0.01)


def test_an_old_answer_gives_way_once_the_drift_could_have_outgrown_a_new_one() -> None:
    sync = ClockSync()
    assert exchange(sync, 0.0, 0.02)
    later = 0.02 / 2 / DRIFT  # by then the old bound has doubled
    assert exchange(sync, later + 1.0, 0.025)
    assert sync.rtt == pytest.approx(0.025)


def test_a_page_clock_that_stepped_starts_the_estimate_again() -> None:
    # A suspended computer: the page's clock is 30 s behind where it was. No answer is
    # consistent with the old estimate any more; the new one is taken, however loose.
    sync = ClockSync()
    assert exchange(sync, 0.0, 0.01)
    assert exchange(sync, 60.0, 0.5, true_offset=TRUE_OFFSET + 30.0)
    assert sync.steps == 1 and abs(sync.offset - (TRUE_OFFSET + 30.0)) <= 0.25


def test_answers_to_no_probe_or_running_backwards_are_refused() -> None:
    sync = ClockSync()
    assert exchange(sync, 0.0, 0.01)
    assert not sync.answer(12.5, 0.0, 1.0)  # no such probe
    probe = sync.probe(2.0)
    assert not sync.answer(float(probe["server"]), -5e6, 2.01)  # type: ignore[arg-type]  # the page's clock ran backwards
    assert sync.refused == 2 and sync.offset == pytest.approx(TRUE_OFFSET, abs=0.005)


def test_input_goes_where_the_page_had_it_within_the_rewind_window() -> None:
    sync = ClockSync()
    assert exchange(sync, 0.0, 0.01)
    page_ms = lambda server_s: (server_s - TRUE_OFFSET) * 1000.0  # noqa: E731
    # A loaded machine held the message 0.3 s (page, network, this loop): still where it happened.
    assert sync.event_time(page_ms(5.0), page_ms(5.0), 5.3, max_back=0.5) == pytest.approx(5.0, abs=0.006)
    # Never after it arrived, nor more than the rewind window before.
    assert sync.event_time(page_ms(5.5), page_ms(5.5), 5.3, max_back=0.5) == 5.3
    assert sync.event_time(page_ms(1.0), page_ms(1.0), 5.3, max_back=0.5) == pytest.approx(4.8)
    # Before any answer: only the page's own delay between the event and its sending.
    fresh = ClockSync()
    assert fresh.event_time(1000.0, 1100.0, 7.0, max_back=0.5) == pytest.approx(6.9)
