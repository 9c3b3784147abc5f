"""`hai bench server`, short: key-down to changed pixels in Chromium, and `--rtt-ms`'s delaying proxy.

Whether the round trip stays out of key-to-pixels is the benchmark's own figure (README,
Measured speed), not a unit test's on a shared machine; here: the proxy really delays
(lower bounds, which load cannot make pass) and the report has its keys.
"""

from __future__ import annotations

import json
import subprocess

import pytest

from hai_server import HAI, REPO


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.timeout(900)
def test_bench_server_rtt_puts_the_delay_between_the_browser_and_the_server_and_pairs_the_presses() -> None:
    r = subprocess.run(
        [*HAI, "bench", "server", "--n", "1", "--duration", "1", "--presses", "8", "--rtt-ms", "120", "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=850,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["browser_error"] is None and out["rtt_ms"] == 120, out
    # The proxy adds the round trip to an HTTP request, and the delayed page's clock sync sees it.
    assert out["proxy_added_http_rtt_ms"] >= 115, out
    assert out["delayed_page_rtt_ms"] >= 115 and out["delayed_page_rtt_ms"] > out["page_rtt_ms"], out
    # Both pages drew their own motion: each press changed pixels, measured in pairs.
    assert out["key_to_pixels_samples"] >= 6, out
    assert 0 < out["key_to_pixels_ms_p50"] <= out["key_to_pixels_ms_p95"], out
    assert 0 < out["key_to_pixels_delayed_ms_p50"] <= out["key_to_pixels_delayed_ms_p95"], out
    d, lo, hi = out["delayed_minus_direct_ms_p50"]
    assert lo <= d <= hi, out
    assert isinstance(out["p50_within_one_frame"], bool) and out["frame_ms"] > 0, out
    assert out["drawn_refused"] == 0, out  # the pages' reports of what they drew all held
    # What each page drew is compared with the log row by row; the delayed page's rows near a key change are set apart.
    direct, delayed = out["drawn_vs_logged"], out["drawn_vs_logged_delayed"]
    assert direct["reported"] > 0 and direct["near_change"] == 0 and direct["other_cm_p99"] is not None, out
    assert delayed["reported"] > 0 and delayed["near_change"] > 0 and delayed["near_excess_cm_or_deg_max"] is not None, out
    # Away from key changes the delayed page draws what is logged. (When it re-predicted from
    # states that had not heard of a change yet, its view stepped back and forth by up to
    # 6 cm, and 8 % of these rows were over 1 cm or 1 degree.) Rows at a stalled frame show
    # the frozen frame and are counted apart: two suites side by side starved the page to
    # 12-19 frames/s, and 3.5 % of its rows were over.
    away = delayed["reported"] - delayed["near_change"] - delayed["stalled"]
    assert delayed["other_over_1cm_or_1deg"] <= 0.02 * away, out
    assert "camera" not in r.stdout, out  # no server camera any more: none of its figures
    assert "delayed minus direct (paired, interleaved)" in r.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--rtt-ms", "-5"], "--rtt-ms"), (["--rtt-ms", "3000"], "--rtt-ms"), (["--rtt-ms", "100", "--no-browser"], "--no-browser")],
)
def test_bench_server_refuses_an_impossible_round_trip_with_a_clear_message(args: list[str], message: str) -> None:
    r = subprocess.run([*HAI, "bench", "server", *args], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    assert message in r.stdout + r.stderr
