"""`hai replay`: a logged trial as a self-contained HTML page that plays offline (app/replay)."""

from __future__ import annotations

import webbrowser
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from app.cli.common import fail
from app.cli.logsource import open_log

if TYPE_CHECKING:
    from app.replay.trace import Trace


def replay(
    source: Path = typer.Argument(..., help="export folder, or a data folder (its live database)", show_default=False),
    participant: str = typer.Option(..., "--participant", help="participant ID"),
    trial: int = typer.Option(..., "--trial", min=1, help="trial number (1, 2, ...)"),
    out: Path | None = typer.Option(None, "--out", help="HTML file to write (default: replay-<participant>-trial<N>.html here)"),
    open_page: bool = typer.Option(False, "--open", help="open the page in the default browser"),
    viser_out: Path | None = typer.Option(
        None, "--viser", help="also write viser's scene recording of the trial (.viser; docs/REPLAY.md says how to play it)"
    ),
    with_3d: bool = typer.Option(False, "--3d", help="the HTML file also shows the trial in 3D through viser's client (inlined; WebGL)"),
    view: str = typer.Option(
        "first-person", "--view", help="the recording's camera: first-person or top-down (with the participant's avatar)"
    ),
) -> None:
    """Write the trial's replay: first-person and top-down views, a timeline with tasks and
    events, and the robot's c, a, est_c, est_a synced to it, in one file with no network;
    with --viser, also the trial as a viser scene recording."""
    from app.replay import VIEWS
    from app.replay.page import render
    from app.replay.trace import TraceError, trial_trace

    if view not in VIEWS:
        fail(f"--view {view!r}: one of {', '.join(VIEWS)}")
    if viser_out is None and view != VIEWS[0]:
        fail("--view is the camera of the --viser recording: give --viser FILE.viser too")

    log = open_log(source)
    try:
        trace = trial_trace(log.samples, log.trials, log.config, participant, trial)
    except TraceError as e:
        fail(str(e))
    path = out or Path(f"replay-{participant}-trial{trial}.html")
    try:
        path.write_text(render(trace, offline=True, viser_docs=_players(trace) if with_3d else None), encoding="utf-8")
    except OSError as e:
        fail(f"{path}: {e.strerror or e}")
    typer.echo(f"wrote {path} ({len(trace.t)} ticks of {participant} trial {trial}, {trace.condition})")
    if viser_out is not None:
        from app.replay.recording import record

        try:
            viser_out.write_bytes(record(trace, view))  # type: ignore[arg-type]
        except OSError as e:
            fail(f"{viser_out}: {e.strerror or e}")
        typer.echo(f"wrote {viser_out} (viser scene recording, {view}, {trace.t[-1] - trace.t[0]:.1f} s)")
    if open_page:
        webbrowser.open(path.resolve().as_uri())


def _players(trace: Trace) -> tuple[str, str]:
    from app.replay.recording import record_html

    return record_html(trace, "first-person"), record_html(trace, "top-down")


def register(app: typer.Typer) -> None:
    app.command("replay")(replay)
