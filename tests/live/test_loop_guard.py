"""No database call on the event loop: the store refuses one from the loop's thread (strict_loop).

The server tests all run with ``HAI_STRICT_LOOP=1`` (tests/support/hai_server.py), so a
store call on the loop anywhere on their paths fails them; the last test here drives one
participant through every kind of move and checks the server's own count stays at 0.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import httpx
import pytest

from app.flow import StartPhase, Step, StepKind
from app.schemas import ParticipantCreate
from app.settings import Settings
from app.store import Store, StoreOnLoopError
from hai_server import ServerProcess
from hai_wsclient import KeyClient


def test_the_store_refuses_calls_from_the_guarded_thread_and_serves_others(tmp_path: Path) -> None:
    st = Store(Settings(data=tmp_path), writer=True)
    try:
        st.create_participant(ParticipantCreate(id="G", conditions="RW", skip_familiarization=True, skip_practice=True))
        st.guard_thread(threading.get_ident(), strict=True)
        for call in (
            lambda: st.get_participant("G"),
            lambda: st.load_participant("G"),
            lambda: st.sample_count(),
            lambda: st.apply(StartPhase("G", Step(StepKind.TRIAL, 1), 1.0)),
        ):
            with pytest.raises(StoreOnLoopError, match="on the event loop"):
                call()
        assert st.calls_on_loop == 4
        # What the loop may do: queue rows and operations for the writer thread.
        fut = st.submit(StartPhase("G", Step(StepKind.TRIAL, 1), 1.0), urgent=True)
        assert fut.result(5) is True
        got: list[object] = []
        worker = threading.Thread(target=lambda: got.append(st.get_participant("G")))
        worker.start()
        worker.join(5)
        assert got and got[0].status == "trial 1 running"  # type: ignore[union-attr]
        st.guard_thread(threading.get_ident(), strict=False)
        assert st.get_participant("G") is not None and st.calls_on_loop == 5  # logged and counted, not refused
    finally:
        st.guard_thread(None)
        st.close()


def test_a_whole_participant_runs_without_a_database_call_on_the_loop(server: ServerProcess) -> None:
    stats = server.stats()
    assert stats["store_loop_guard"] == "strict"
    p = server.add_participant("guard-1", "--no-practice", "--conditions", "psi=0.01")
    auth = {"Authorization": f"Bearer {server.admin_token}"}
    assert httpx.get(p.link).status_code == 200
    with KeyClient(server.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="instructions")
        c.start()
        c.wait_for(type="screen", screen="running")
        c.keys("W")
        time.sleep(0.5)
        r = httpx.post(f"{server.base_url}/admin/api/participants/{p.id}/skip-task", headers=auth)
        assert r.json()["skipped"] is True
        assert httpx.get(f"{server.base_url}/admin/api/live/{p.id}", headers=auth).json()["status"] == "running"
    time.sleep(0.3)  # closed: the next tick pauses
    with KeyClient(server.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="paused")
        c.start()
        c.wait_for(type="screen", screen="running")
        time.sleep(0.3)
        r = httpx.post(f"{server.base_url}/admin/api/participants/{p.id}/abort-trial", headers=auth)  # familiarization
        assert r.json()["aborted"] is True
        c.wait_for(type="screen", screen="instructions")  # trial 1
        c.start()
        c.wait_for(type="screen", screen="running")
        time.sleep(0.3)
        httpx.post(f"{server.base_url}/admin/api/participants/{p.id}/abort-trial", headers=auth)
        q = c.wait_for(type="screen", screen="questionnaire")
    answers = {"safety": "5", "likeability": "6", "in_my_way": "2", "understood_me": "4", "comments": ""}
    assert httpx.get(server.base_url + q["url"]).status_code == 200
    assert httpx.post(server.base_url + q["url"], data=answers).status_code == 303
    assert "Thank you" in httpx.get(p.link).text
    for page in ("/admin", f"/admin/participants/{p.id}", "/admin/questionnaire", "/admin/export", f"/admin/monitor/{p.id}"):
        assert httpx.get(server.base_url + page, headers=auth).status_code == 200, page
    stats = server.stats()
    assert stats["store_calls_on_loop"] == 0, stats
    assert "ran on the event loop" not in server.log()
