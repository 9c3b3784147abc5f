"""A page's input changes wait in its flow's inbox for the next tick; with no tick coming
they are applied at once, so what a page sends never piles up (app/live/keysocket.py)."""

from __future__ import annotations

from pathlib import Path

from app.live.keysocket import INBOX_SETTLE
from hai_wsclient import KeyClient
from inproc_server import InProcessServer


def test_a_page_that_is_not_ticking_never_piles_up_its_input(tmp_path: Path) -> None:
    srv = InProcessServer(tmp_path / "data").start()
    try:
        p = srv.add_participant("P1", "--no-familiarization", "--no-practice", "--conditions", "psi=0.005")
        page = KeyClient(srv.ws_url, p.path)
        page.wait_for(type="screen", screen="instructions")
        sent = 200  # within the socket's burst: every one is taken
        for k in range(1, sent + 1):
            t = page.now_ms()
            page.send({"type": "keys", "keys": "W" if k % 2 else "", "t": t, "now": t, "seq": k})
        page.send({"type": "ping", "now": page.now_ms()})
        page.wait_for(type="pong")  # handled after every key message before it
        keys = srv.app.state.runtime.sessions["P1"].flow.keys
        assert len(keys.inbox) <= INBOX_SETTLE
        # Each message changed the keys (W, none, W, ...): applied, or still waiting, not lost.
        assert len(keys.events) + len(keys.inbox) == sent
        page.conn.close()
    finally:
        srv.stop()
