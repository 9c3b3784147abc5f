"""`hai bench model|server|load|fit|perception|estimate`: speed and load measured against targets (code in app/bench)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from app.cli.common import fail

bench = typer.Typer(help="Measure speed against targets; the last line printed is one JSON object with --json.", no_args_is_help=True)


@bench.command("model")
def bench_model(as_json: bool = typer.Option(False, "--json", help="print one JSON line last")) -> None:
    """Time one robot tick, the grid search against a plain loop, and a simulated trial."""
    from app.bench.model import TARGETS, run

    result = run()
    if not as_json:
        typer.echo(f"{'measure':<24}{'value':>12}{'target':>12}")
        for k, v in result.items():
            target = TARGETS.get(k)
            sign = "<=" if k == "tick_us_p99" else ">="
            typer.echo(f"{k:<24}{v!s:>12}{(sign + ' ' + str(target)) if target else '':>12}")
    typer.echo(json.dumps(result) if as_json else "")


@bench.command("server")
def bench_server(
    json_out: bool = typer.Option(False, "--json", help="last line: one JSON object"),
    duration: float = typer.Option(8.0, help="seconds measured per N"),
    ns: str = typer.Option("1,10,50", "--n", help="numbers of simulated participants"),
    browser: bool = typer.Option(True, help="also measure key-down to changed pixels in Chromium"),
    presses: int = typer.Option(120, min=8, help="key presses in the browser (with --rtt-ms: in each of the two pages)"),
    rtt_ms: float | None = typer.Option(
        None,
        "--rtt-ms",
        min=0,
        max=2000,
        help="also measure a page behind a proxy that delays each direction by N/2 ms (paired with the direct page)",
    ),
) -> None:
    """Tick lateness with N simulated participants, and key-down to changed pixels in a real browser."""
    from app.bench.server import run_bench

    try:
        counts = [int(x) for x in ns.split(",") if x.strip()]
    except ValueError:
        fail(f"--n must be numbers separated by commas, got {ns!r}")
    if rtt_ms is not None and not browser:
        fail("--rtt-ms measures the browser: it cannot go with --no-browser")
    run_bench(counts, duration=duration, json_out=json_out, browser=browser, presses=presses, rtt_ms=rtt_ms)


@bench.command("load")
def bench_load(
    participants: str = typer.Option(
        "50", "--participants", help="simulated participants at once; steps like 25,50,100,200 find the ceiling"
    ),
    minutes: float = typer.Option(5.0, "--minutes", min=0.01, help="measured minutes (after the warm-up)"),
    warmup: float = typer.Option(10.0, "--warmup", min=0.0, help="seconds between all phases running and the start of the measurement"),
    json_out: bool = typer.Option(False, "--json", help="last line: one JSON object"),
    views: bool = typer.Option(
        False, "--views", help="each page also answers every tick's state with what it drew, and the clock probes, as the real page does"
    ),
) -> None:
    """N participants over real websockets for M minutes: lost rows, tick lateness, server CPU and memory.

    With several N (``--participants 25,50,100,200``) each is a run on a fresh server, one
    JSON line each with --json, and the ceiling (where it breaks) last.
    """
    try:
        counts = [int(x) for x in participants.split(",") if x.strip()]
    except ValueError:
        fail(f"--participants must be numbers separated by commas, got {participants!r}")
    if not counts or min(counts) < 1:
        fail("--participants: at least one number, each >= 1")
    if len(counts) == 1:
        from app.bench.load import run_load

        run_load(counts[0], minutes, json_out=json_out, warmup=warmup, views=views)
        return
    from app.bench.ceiling import run_steps

    run_steps(counts, minutes, json_out=json_out, warmup=warmup, views=views)


@bench.command("attack")
def bench_attack(
    kind: str = typer.Option(..., "--kind", help="ping-flood, fragments, silent-sockets, slow-sockets, export or link-flood"),
    seconds: float = typer.Option(10.0, "--seconds", min=1.0, max=600.0, help="how long the attack lasts"),
    settle: float = typer.Option(10.0, "--settle", min=0.0, max=600.0, help="seconds after the attack before memory is read again"),
    json_out: bool = typer.Option(False, "--json", help="last line: one JSON object"),
    fd_limit: int = typer.Option(
        0,
        "--fd-limit",
        min=0,
        help="start the server under this descriptor limit, soft and hard (systemd's soft default: 1024); 0: inherited",
    ),
) -> None:
    """Three participants walk while an attacker floods: missed ticks, lost rows, memory (docs/RELIABILITY.md)."""
    from app.bench.attack import KINDS, run_attack

    if kind not in KINDS:
        fail(f"--kind must be one of {', '.join(KINDS)}, got {kind!r}")
    run_attack(kind, seconds, settle=settle, json_out=json_out, fd_limit=fd_limit or None)


@bench.command("fit")
def bench_fit(
    json_out: bool = typer.Option(
        False,
        "--json",
        help='last line: {"seeds", "trials", "psi_corr", "c0_corr", "pooled_psi_corr", "pooled_c0_corr", their _low/_high, coverages, "seconds"}',
    ),
    seeds: str = typer.Option(
        "2001",
        "--seeds",
        help="simulation seeds, comma-separated, e.g. 2001,2002,2003,2004,2005 (the fit's constants were set on 1001-1002)",
    ),
    out: Path | None = typer.Option(None, "--out", help="also write the per-trial fits with the truth (CSV)"),
    figure: Path | None = typer.Option(None, "--figure", help="also draw fitted against true and a few trials' profiles (PNG)"),
    cache: Path | None = typer.Option(
        None, "--cache", help="folder keeping each seed's fits as it finishes: a run over many seeds resumes"
    ),
    workers: int = typer.Option(2, min=1, help="processes simulating and fitting"),
) -> None:
    """Recovery of psi and c0 by `hai fit` on the paper's design simulated with known participants."""
    from experiments.fitting.fit_recovery import recovery

    try:
        chosen = tuple(int(x) for x in seeds.split(",") if x.strip())
    except ValueError:
        fail(f"--seeds must be integers separated by commas, got {seeds!r}")
    if not chosen:
        fail("--seeds: at least one seed")
    try:
        result, table = recovery(chosen, progress=not json_out, workers=workers, cache=cache)
    except ValueError as err:
        fail(str(err))
    if out is not None:
        table.to_csv(out, index=False)
    if figure is not None:
        from experiments.fitting.fit_figures import recovery_figure

        recovery_figure(table, table.attrs.get("fits", {}), figure)
    if not json_out:
        for k, v in result.items():
            typer.echo(f"{k:<16}{v}")
    typer.echo(json.dumps(result) if json_out else "")


def _seeds(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        fail(f"--seeds must be integers separated by commas, got {text!r}")
    if not seeds:
        fail("--seeds: at least one seed")
    return seeds


@bench.command("perception")
def bench_perception(
    json_out: bool = typer.Option(False, "--json", help='last line: {"accept_corr", "speed_error_sd", ..., "per_seed"}'),
    seeds: str = typer.Option("1,2,3,4,5", "--seeds", help="seeds, comma-separated: one trial per paper condition each"),
    locomotion: str = typer.Option("keyboard", help="keyboard or treadmill"),
    sources: bool = typer.Option(
        False,
        "--sources",
        help="replay each part of the perception on the same ticks: what each costs, and the judgment calls halved and doubled",
    ),
    visibility: bool = typer.Option(
        False,
        "--visibility",
        help="the same people and trials with the 90 deg field of view and all-seeing: a_void, movement, share in view",
    ),
    out: Path | None = typer.Option(None, "--out", help="also write the result (JSON)"),
) -> None:
    """The simulated participant's perception against the truth: within 3.6 m, the correlation of
    its estimate of the robot's acceptance with the estimate from true poses; the seen speed's error SD."""
    from experiments.simulation.perception import perception_check
    from experiments.simulation.perception_sources import perception_sources, sources_table

    if locomotion not in ("keyboard", "treadmill"):
        fail(f"--locomotion must be keyboard or treadmill; got {locomotion!r}")
    if sources and visibility:
        fail("--sources and --visibility are two runs: give one")
    if visibility:
        from experiments.simulation.perception import visibility_effect, visibility_summary

        r = visibility_summary(visibility_effect(_seeds(seeds), locomotion=locomotion))
        if not json_out:
            typer.echo(f"the 90 deg field of view minus all-seeing, paired by seed over {len(r['seeds'])} seeds (mean [95 % interval]):")
            for cond, c in r["conditions"].items():
                a, m = c["a_void_fov90_minus_all"], c["movement_fov90_minus_all"]
                typer.echo(
                    f"  {cond}: a_void {a['mean']:+.3f} [{a['low']:+.3f}, {a['high']:+.3f}], movement {m['mean']:+.2f} m "
                    f"[{m['low']:+.2f}, {m['high']:+.2f}]; robot in view {c['in_view']['fov90']['mean']:.0%} of ticks"
                )
    elif sources:
        r = perception_sources(_seeds(seeds), locomotion=locomotion)
        if not json_out:
            typer.echo(sources_table(r))
    else:
        r = perception_check(_seeds(seeds), locomotion=locomotion)
        if not json_out:
            typer.echo(
                f"acceptance estimate, seen vs true poses, within 3.6 m: r = {r['accept_corr']} (lowest seed {r['accept_corr_min_seed']}; target >= 0.8)"
            )
            typer.echo(f"seen speed error SD: {r['speed_error_sd']} m/s (within 3.6 m {r['speed_error_sd_within_onset']}; target <= 0.1)")
            for p in r["per_seed"]:
                typer.echo(
                    f"  seed {p['seed']}: r {p['accept_corr']}, speed error SD {p['speed_error_sd']} m/s, {p['ticks_within_onset']} ticks within 3.6 m"
                )
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(r, indent=1) + "\n", encoding="utf-8")
    typer.echo(json.dumps(r) if json_out else "")


@bench.command("estimate")
def bench_estimate(
    json_out: bool = typer.Option(False, "--json", help='last line: {"simulated": {method: ...}, "server": ...}'),
    seeds: str = typer.Option("1,2,3,4,5", "--seeds", help="simulation seeds: 3 trials per model-robot condition each"),
    server: bool = typer.Option(True, help="also drive a page over a real server's key websocket"),
    minutes: float = typer.Option(3.0, min=0.2, help="minutes the page drives the server"),
) -> None:
    """How steady the robot's estimate of a keyboard participant is, per h: share of ticks at |est| >= 0.99
    and strong sign flips (<= -0.5 to >= +0.5) per minute; targets <= 5 % and <= 2 a minute."""
    from experiments.simulation.stability import simulated_stability

    out: dict[str, object] = {"simulated": simulated_stability(_seeds(seeds), methods=("one-step", "window", "held"))}
    if server:
        from app.bench.keyboard import run_keyboard_trial

        out["server"] = run_keyboard_trial(minutes)
    if not json_out:
        sim = out["simulated"]
        assert isinstance(sim, dict)
        for method, v in sim.items():
            for col in ("est_a", "est_c"):
                p = v["pooled"][col]
                typer.echo(
                    f"simulated {method:<9}{col}: saturated {p['saturated']:.1%}, strong flips {p['flips_per_min']:.2f}/min ({p['trials']} trials)"
                )
        if server:
            srv = out["server"]
            assert isinstance(srv, dict)
            for label, v in [
                ("server (logged, " + srv["logged_method"] + ")", srv["logged"]),
                *[(f"server re-run {m}", x) for m, x in srv["rerun"].items()],
            ]:
                for col in ("est_a", "est_c"):
                    if col in v and v[col].get("trials"):
                        typer.echo(f"{label:<28}{col}: saturated {v[col]['saturated']:.1%}, strong flips {v[col]['flips_per_min']:.2f}/min")
    typer.echo(json.dumps(out) if json_out else "")


def register(app: typer.Typer) -> None:
    app.add_typer(bench, name="bench")
