"""`hai bench load`, short: a real server, real websockets, and no row lost; with --views the
pages answer the server's state stream as the real page does.

The speed targets (p99 lateness, memory growth) belong to the benchmark run itself
(docs/RELIABILITY.md, Load), not to a unit test on a shared machine.
"""

from __future__ import annotations

import json
import subprocess

import pytest

from hai_server import HAI, REPO

# What `hai bench load --json` promises to report (docs/RELIABILITY.md, Load).
REQUIRED_KEYS = ("lost_rows", "tick_late_ms_p99", "missed_ticks", "rss_mb_start", "rss_mb_end", "rss_growth_pct", "participants", "minutes")


@pytest.mark.slow
def test_bench_load_in_steps_loses_no_row_and_prints_one_line_per_step_and_the_ceiling_last() -> None:
    # One run with two steps (each on a fresh server): the single-N report is a step's line.
    r = subprocess.run(
        [*HAI, "bench", "load", "--participants", "3,5", "--minutes", "0.2", "--warmup", "1", "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    lines = [json.loads(x) for x in r.stdout.strip().splitlines()]
    assert [x.get("step") for x in lines[:-1]] == [3, 5]  # stdout holds nothing but the JSON lines
    for out in lines[:-1]:
        n = out["step"]
        assert set(REQUIRED_KEYS) <= set(out), out
        assert out["participants"] == n and out["minutes"] == 0.2
        assert out["lost_rows"] == 0, out
        assert out["rows"] > 0 and out["ticks"] > 0 and out["running_at_end"] == n
        assert out["integrity_check"] == "ok" and out["export_rows_match"] is True
        assert out["rows"] == out["writer_rows"]  # every row the writer committed is in the file
        assert out["error_replies"] == 0 and out["malformed_messages"] == 0  # the simulated pages send only valid messages
        # Without --views the pages read the state stream but report nothing: rows go out unreported.
        assert out["views"] is False and out["state_messages"] > 0, out
        assert out["drawn_sent"] == 0 and out["clock_answers"] == 0 and out["rows_with_drawn"] == 0, out
        for k in ("tick_late_ms_p99", "rss_mb_start", "rss_mb_end", "rss_growth_pct"):
            assert isinstance(out[k], (int, float)), (k, out[k])
        assert 0 <= out["server_loop_waited_for_cpu_pct"] <= 100, out
        assert out["server_cpu_cores"] > 0 and out["rss_mb_per_participant"] is not None and out["cpu_ms_per_tick"] > 0
        assert isinstance(out["holds"], bool) and (out["holds"] or out["why_not"])
    ceiling = lines[-1]
    assert ceiling["ceiling"] is True and [s["step"] for s in ceiling["steps"]] == [3, 5]
    held = [s["step"] for s in ceiling["steps"] if s["holds"]]
    assert ceiling["participants_within_budget"] == (held[-1] if held else 0)
    assert ceiling["participants_filling_one_core"] > 0
    assert "lost rows" in r.stderr and "ceiling:" in r.stderr  # the tables go to stderr with --json


@pytest.mark.slow
def test_bench_load_with_views_answers_every_state_with_a_drawn_report_that_lands_in_the_rows() -> None:
    r = subprocess.run(
        [*HAI, "bench", "load", "--participants", "3", "--minutes", "0.2", "--warmup", "1", "--views", "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["views"] is True and out["lost_rows"] == 0, out
    assert set(REQUIRED_KEYS) | {"cpu_pct_of_core_per_participant"} <= set(out), out
    # The pages read the server's state stream and answer each running tick's state and each clock probe.
    assert out["state_messages"] > 0 and out["drawn_sent"] > 0 and out["clock_answers"] > 0, out
    assert out["drawn_refused"] == 0 and out["error_replies"] == 0 and out["malformed_messages"] == 0, out
    # The reports reach the file: most rows carry what the page drew (a row waits for its report).
    assert out["rows"] > 0 and out["rows_with_drawn"] >= 0.9 * out["rows"], out
    # ... a few ticks to a message, as the page sends them: fewer messages than reports in all.
    assert out["messages_sent"] < out["drawn_sent"], out
    # What is measured is a trial: the robot's model runs in every row.
    assert out["rows_in_trials_pct"] == 100.0, out
    assert "server CPU per participant with views" in r.stderr
    # The machine, second by second (app/bench/machine.py): the 12 s split into seconds with and
    # without the hypervisor's steal, and the share of ticks over 5 ms agreeing with the p99.
    assert 10 <= out["seconds_with_steal"] + out["seconds_without_steal"] <= 13, out
    assert 0 <= out["machine_steal_pct"] <= 100, out
    over, p99 = out["late_over_budget_pct"], out["tick_late_ms_p99"]
    assert not (over < 0.5 and p99 > 5.0) and not (over > 2.0 and p99 <= 5.0), out
    # The whole run's share lies between its two parts' (it is their average, weighted by ticks).
    parts = [out[k] for k in ("late_over_budget_pct_without_steal", "late_over_budget_pct_with_steal") if out[k] is not None]
    assert parts and min(parts) - 1e-3 <= over <= max(parts) + 1e-3, out
    assert (out["seconds_with_steal"] == 0) == (out["late_over_budget_pct_with_steal"] is None), out
