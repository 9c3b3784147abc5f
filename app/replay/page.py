"""The replay page: one HTML document with the trial's trace as a JSON data block.

Served to the experimenter (`/admin/participants/{id}/replay/{trial}`) it loads
static/replay.js and replay.css (the pages' CSP allows no inline script) and shows the
trial in 3D: viser's client in two frames, each playing the trial's viser recording
(app/replay/recording.py), which static/replay3d.js keeps at the timeline's time; the 2D
views are folded away below. Written as a file (`hai replay`) it inlines the scripts and
style and draws the 2D views, so it plays offline, e.g. as a paper's supplement; with
`--3d` the file also carries the two players, each with its recording (viser's
`as_html`, as an iframe's srcdoc): 2.5 MB instead of 0.5 MB for a 106 s trial.
"""

from __future__ import annotations

import html

from app.replay.trace import Trace
from app.settings import STATIC_DIR

STATIC = STATIC_DIR

_HEAD = """<header class="rp-head"><h1>Replay: participant {pid}, trial {trial}</h1>
<p>{condition} &middot; {status} &middot; {rows} ticks ({seconds:.1f} s active time) &middot; from the log alone</p></header>
"""
_VIEWS_2D = """<section class="rp-views">
  <figure><canvas id="rp-first" width="560" height="315" aria-label="first-person view"></canvas><figcaption>What the participant saw (first person)</figcaption></figure>
  <figure><canvas id="rp-top" width="420" height="315" aria-label="top-down view"></canvas><figcaption>Top-down: participant (blue), robot (grey), target (red)</figcaption></figure>
</section>
"""
_VIEWS_3D = """<section class="rp-views rp-3d">
  <figure><iframe id="rp-viser-first" data-rp-viser {first} width="560" height="315" title="first-person view (viser)"></iframe><figcaption>What the participant saw (first person, viser)</figcaption></figure>
  <figure><iframe id="rp-viser-top" data-rp-viser {top} width="420" height="315" title="top-down view (viser)"></iframe><figcaption>Top-down: participant (blue, with its view), robot, target (red)</figcaption></figure>
  <p id="rp-3d-note" class="rp-status"></p>
</section>
"""
_TIMELINE = """<section class="rp-timeline">
  <button id="rp-play" type="button">Play</button>
  <label>Speed <select id="rp-speed"><option>0.5</option><option selected>1</option><option>2</option><option>4</option><option>8</option></select>&times;</label>
  <span id="rp-time" class="rp-time">0.00 s</span>
  <div class="rp-track"><canvas id="rp-marks" width="980" height="22" aria-label="tasks and events"></canvas>
  <input id="rp-scrub" type="range" min="0" max="{last}" value="0" step="1" aria-label="time"></div>
  <p id="rp-status" class="rp-status"></p>
</section>
<section class="rp-plots"><canvas id="rp-plot" width="980" height="260" aria-label="c, a, est_c and est_a over time"></canvas></section>
"""


def _data_block(trace: Trace) -> str:
    # "</" must not end the data block early.
    return '<script type="application/json" id="hai-replay-data">' + trace.model_dump_json().replace("</", "<\\/") + "</script>"


def render(
    trace: Trace,
    *,
    offline: bool,
    static_url: str = "/static",
    viser_frames: tuple[str, str] | None = None,
    viser_docs: tuple[str, str] | None = None,
) -> str:
    """The page. The 3D views, first person and top-down: `viser_frames` (served), the URLs of
    the players; `viser_docs` (offline), the players themselves (`recording.record_html`)."""
    title = f"Replay {trace.participant_id} trial {trace.trial}"
    body = _HEAD.format(
        pid=html.escape(trace.participant_id),
        trial=trace.trial,
        condition=html.escape(trace.condition),
        status=html.escape(trace.status or "status unknown"),
        rows=len(trace.t),
        seconds=len(trace.t) * 0.05,
    )
    timeline = _TIMELINE.format(last=len(trace.t) - 1)
    if viser_frames is not None:
        frames: tuple[str, ...] | None = tuple(f'src="{html.escape(u, quote=True)}"' for u in viser_frames)
    elif viser_docs is not None:
        frames = tuple(f'srcdoc="{html.escape(d, quote=True)}"' for d in viser_docs)
    else:
        frames = None
    if frames is None:
        body += _VIEWS_2D + timeline
    else:
        body += (
            _VIEWS_3D.format(first=frames[0], top=frames[1])
            + timeline
            + f'<details class="rp-2d"><summary>2D views (drawn without WebGL)</summary>{_VIEWS_2D}</details>'
        )
    scripts = ("replay.js", "replay3d.js") if frames is not None else ("replay.js",)
    if offline:
        css = f"<style>{(STATIC / 'replay.css').read_text(encoding='utf-8')}</style>"
        js = "".join(f"<script>{(STATIC / name).read_text(encoding='utf-8')}</script>" for name in scripts)
    else:
        css = f'<link rel="stylesheet" href="{static_url}/replay.css">'
        js = "".join(f'<script src="{static_url}/{name}"></script>' for name in scripts)
    return (
        f'<!doctype html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f'<meta name="viewport" content="width=device-width, initial-scale=1"><link rel="icon" href="data:,">{css}</head>'
        f'<body class="rp">{body}{_data_block(trace)}{js}</body></html>\n'
    )
