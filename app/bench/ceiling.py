"""`hai bench load --participants 25,50,100,200`: one run per step, then where one server process breaks.

Each step is a full `hai bench load` run on a fresh server (one process: one asyncio loop
carries every participant's ticks, so what it holds is what one core holds; its writer
thread adds a little beside). A step holds when its tick lateness p99 is
within the 5 ms budget, no row is lost and at most 0.1 % of the periods were missed. The
ceiling is the largest step that holds (the first that does not is where it breaks).
Beside it, the server's CPU time per tick it ran (``cpu_ms_per_tick``, from the least
starved step) and how many participants' 20 ticks a second would fill one core
(``participants_filling_one_core``, no headroom): on a shared machine the kernel may give
the server less than a core, and then a step breaks for want of CPU, not for its cost.
The machine's load average is printed beside each step, and the hypervisor's steal with
the ticks over 5 ms in the seconds without it and with it (app/bench/machine.py).
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

from app.bench.load import TARGETS, fmt_figure, run_load

BUDGET_P99_MS = TARGETS["tick_late_ms_p99"]
MAX_MISSED_FRACTION = 0.001


def holds(r: dict[str, Any]) -> tuple[bool, str]:
    """Whether one step stayed within the budget, and if not, why."""
    why = []
    if r["tick_late_ms_p99"] is None or r["tick_late_ms_p99"] > BUDGET_P99_MS:
        why.append(f"tick lateness p99 {r['tick_late_ms_p99']} ms > {BUDGET_P99_MS:g} ms")
    if r["lost_rows"]:
        why.append(f"{r['lost_rows']} lost rows")
    periods = max(1, r["periods"])
    if r["missed_ticks"] / periods > MAX_MISSED_FRACTION:
        why.append(f"{r['missed_ticks']} missed of {periods} periods (> {100 * MAX_MISSED_FRACTION:g} %)")
    return not why, "; ".join(why)


def run_steps(counts: list[int], minutes: float, *, json_out: bool, warmup: float, views: bool = False) -> dict[str, Any]:
    steps = []
    for n in counts:
        print(
            f"--- step: {n} participants (load average {os.getloadavg()[0]:.2f}) ---",
            file=sys.stderr if json_out else sys.stdout,
            flush=True,
        )
        r = run_load(n, minutes, json_out=False, warmup=warmup, to_stderr=json_out, views=views)
        ok, why = holds(r)
        ticks_per_s = r["ticks"] / (minutes * 60.0)
        # CPU per tick run: the server's cost that does not depend on how much CPU the
        # machine left it (a starved server runs fewer ticks, not cheaper ones).
        cpu_ms = 1000.0 * r["server_cpu_cores"] / ticks_per_s if ticks_per_s else None
        step = {"step": n, "holds": ok, "why_not": why, "cpu_ms_per_tick": round(cpu_ms, 4) if cpu_ms else None, **r}
        steps.append(step)
        if json_out:
            print(json.dumps(step, sort_keys=True), flush=True)
    held = [s for s in steps if s["holds"]]
    broke = next((s for s in steps if not s["holds"]), None)
    best = held[-1] if held else None
    per = best["cpu_pct_of_core_per_participant"] if best else None
    # From the step with the fewest missed periods (the least starved): participants whose
    # 20 ticks a second would fill one core, with no headroom for the 5 ms budget.
    least = min(steps, key=lambda s: s["missed_ticks"] / max(1, s["periods"]))
    full_core = int(1000.0 / (20 * least["cpu_ms_per_tick"])) if least["cpu_ms_per_tick"] else None
    ceiling = {
        "ceiling": True,
        "views": views,
        "participants_within_budget": best["step"] if best else 0,
        "breaks_at": broke["step"] if broke else None,
        "breaks_because": broke["why_not"] if broke else None,
        "budget_p99_ms": BUDGET_P99_MS,
        "cpu_pct_of_core_per_participant": per,
        "participants_per_core_from_cpu": int(100 // per) if per else None,
        "rss_mb_per_participant": best["rss_mb_per_participant"] if best else None,
        "cpu_ms_per_tick": least["cpu_ms_per_tick"],
        "participants_filling_one_core": full_core,
        "cpu_measured_at_step": least["step"],
        "rows_in_trials_pct": min(s["rows_in_trials_pct"] for s in steps),
        "steps": [
            {
                k: s[k]
                for k in (
                    "step",
                    "holds",
                    "tick_late_ms_p99",
                    "missed_ticks",
                    "periods",
                    "lost_rows",
                    "server_cpu_cores",
                    "server_loop_waited_for_cpu_pct",
                    "machine_steal_pct",
                    "late_over_budget_pct_without_steal",
                    "late_over_budget_pct_with_steal",
                    "cpu_pct_of_core_per_participant",
                    "cpu_ms_per_tick",
                    "rows_in_trials_pct",
                    "rss_mb_end",
                    "load_avg_1m",
                )
            }
            for s in steps
        ],
        "minutes_per_step": minutes,
        "cpus": os.cpu_count(),
    }
    out = sys.stderr if json_out else sys.stdout
    print(
        f"{'N':>5} {'late p99 ms':>12} {'missed':>8} {'lost':>5} {'CPU cores':>10} {'%core/p':>8} {'waited %':>9} {'steal %':>8} "
        f"{'>5ms % (no steal/steal)':>24} {'MiB/p':>7} {'load':>6}  holds",
        file=out,
    )
    for s in steps:
        print(
            f"{s['step']:>5} {s['tick_late_ms_p99'] or float('nan'):>12.2f} {s['missed_ticks']:>8} {s['lost_rows']:>5} "
            f"{s['server_cpu_cores']:>10.3f} {s['cpu_pct_of_core_per_participant']:>8.2f} {s['server_loop_waited_for_cpu_pct']:>9.1f} "
            f"{fmt_figure(s['machine_steal_pct']):>8} {fmt_figure(s['late_over_budget_pct_without_steal']) + ' / ' + fmt_figure(s['late_over_budget_pct_with_steal']):>24} "
            f"{s['rss_mb_per_participant']:>7.2f} "
            f"{s['load_avg_1m']:>6.2f}  {'yes' if s['holds'] else 'no: ' + s['why_not']}",
            file=out,
        )
    print(
        f"ceiling: {ceiling['participants_within_budget']} participants within p99 <= {BUDGET_P99_MS:g} ms"
        + (f"; breaks at {broke['step']} ({broke['why_not']})" if broke else "; did not break in these steps")
        + f"; {least['cpu_ms_per_tick']} ms CPU per tick (at {least['step']}): {full_core} participants would fill one core",
        file=out,
    )
    if json_out:
        print(json.dumps(ceiling, sort_keys=True), flush=True)
    return ceiling
