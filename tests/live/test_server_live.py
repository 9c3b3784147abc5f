"""The running server over HTTP and websockets (no browser): access, robustness, flow."""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from evidence import Bystander
from hai_server import ServerProcess, assert_every_tick_logged
from hai_wsclient import KeyClient
from model.params import FieldConfig


def _count(server: ServerProcess, pid: str) -> int:
    return int(server.query("SELECT count(*) FROM samples WHERE participant_id = ?", (pid,))[0][0])


def _wait_rows(server: ServerProcess, pid: str, n: int, timeout: float = 10.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        c = _count(server, pid)
        if c >= n:
            return c
        time.sleep(0.1)
    raise AssertionError(f"{pid}: only {_count(server, pid)} rows after {timeout} s, wanted {n}")


def test_unknown_token_is_a_404_that_names_no_participant(server: ServerProcess) -> None:
    p = server.add_participant("http-known")
    for path in (
        "/p/AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA",
        "/p/" + p.token[:-1] + ("x" if p.token[-1] != "x" else "y"),
        "/p/x",
        "/p/AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA/questionnaire/1",
    ):
        r = httpx.get(server.base_url + path)
        assert r.status_code == 404, path
        assert r.text.startswith("Not found") and "http-known" not in r.text  # nothing about any participant
        # A browser gets the participant pages' style and a sentence to act on.
        page = httpx.get(server.base_url + path, headers={"accept": "text/html"})
        assert page.status_code == 404 and "This link does not work" in page.text and "participant_pages.css" in page.text
        assert "http-known" not in page.text
    r = httpx.post(server.base_url + "/p/AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA/questionnaire/1", data={"safety": "3"})
    assert r.status_code == 404 and r.text.startswith("Not found")
    ok = httpx.get(server.base_url + p.path)
    assert ok.status_code == 200 and ok.headers["cache-control"] == "no-store"
    assert "/static/client/participant.js" in ok.text and "<title>Experiment</title>" in ok.text
    # The page's configuration is inert JSON: the scene and kinematics the server integrates with.
    config = json.loads(re.search(r'<script type="application/json" id="hai-config">(.*?)</script>', ok.text, re.S).group(1))
    assert config["scene"]["kinematics"]["walk_speed"] == FieldConfig().walk_speed
    assert set(config["texts"]) == {"en", "ja"} and 4005 in config["closeFinal"]
    for asset in ("/static/client/participant.js", "/static/vendor/three/three.module.js", "/static/vendor/three/three.core.js"):
        r = httpx.get(server.base_url + asset)
        assert r.status_code == 200 and "javascript" in r.headers["content-type"], asset


def test_the_bare_address_and_unknown_pages_are_pages_with_an_icon(server: ServerProcess) -> None:
    html = {"accept": "text/html"}
    home = httpx.get(server.base_url + "/", headers=html)
    assert home.status_code == 200 and "personal link" in home.text and 'href="/admin"' in home.text
    other = httpx.get(server.base_url + "/nothing-here", headers=html)
    assert other.status_code == 404 and "Page not found" in other.text and "participant_pages.css" in other.text
    assert httpx.get(server.base_url + "/nothing-here").json() == {"detail": "Not Found"}  # an API client keeps JSON
    icon = httpx.get(server.base_url + "/favicon.ico")
    assert icon.status_code == 200 and icon.headers["content-type"].startswith("image/svg+xml")


def test_websockets_without_a_valid_token_are_refused(server: ServerProcess) -> None:
    bad = "AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA"
    with pytest.raises(InvalidStatus) as e:
        connect(f"{server.ws_url}/p/{bad}/ws", open_timeout=5)
    assert e.value.response.status_code == 403
    # The participant's viser websocket and the experimenter's viser proxy are gone.
    p = server.add_participant("ws-ok")
    for url in (f"{server.ws_url}{p.path}/viser", f"{server.ws_url}/viser?token={server.admin_token}"):
        with pytest.raises(InvalidStatus) as e:
            connect(url, open_timeout=5)
        assert e.value.response.status_code in (403, 404), url
    with connect(f"{server.ws_url}{p.path}/ws", open_timeout=5) as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "screen"


def test_new_participants_work_without_a_restart_and_list_shows_them(server: ServerProcess) -> None:
    p = server.add_participant("late-1", "--conditions", "psi=0.005,RW", "--seed", "7")
    assert httpx.get(p.link).status_code == 200
    out = server.cli("participant", "list", "--data", str(server.data_dir)).stdout
    line = next(x for x in out.splitlines() if x.startswith("late-1 "))
    assert "psi=0.005, RW" in line and p.link in line
    bad = server.cli("participant", "add", "late-1", "--data", str(server.data_dir), check=False)
    assert bad.returncode == 2 and "already exists" in bad.stderr
    bad = server.cli("participant", "add", "bad id!", "--data", str(server.data_dir), check=False)
    assert bad.returncode == 2 and "error: ID: contains characters that are not allowed" in bad.stderr
    bad = server.cli("participant", "add", "x2", "--conditions", "psi=abc", "--data", str(server.data_dir), check=False)
    assert bad.returncode == 2 and "bad condition" in bad.stderr


def test_malformed_messages_are_ignored_counted_and_ticks_go_on(server: ServerProcess) -> None:
    p = server.add_participant("malformed", "--no-practice")
    with KeyClient(server.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="instructions")
        c.start()
        c.wait_for(type="screen", screen="running")
        n0 = _wait_rows(server, p.id, 5)
        bad: list[str | bytes] = [
            "not json",
            '{"type": "keys", "keys": "XYZ", "t": 1, "now": 1}',
            '{"type": "face", "yaw": 99}',
            '{"type": "nope"}',
            b"\x00\x01binary",
            '{"type": "keys", "keys": "W", "t": 1, "now": 1, "extra": 1}',
            "x" * 5000,
        ]
        for m in bad:
            c.send(m)
        time.sleep(0.3)
        c.send("still not json")
        err = c.wait_for(type="error", malformed=len(bad) + 1)
        assert "malformed" in err["reason"]
        # The connection is still open and the loop keeps ticking (its rate: the tick check below).
        c.keys("")
        _wait_rows(server, p.id, n0 + 25)
        c.send({"type": "ping", "now": 2.0})
        assert c.wait_for(type="pong")["now"] == 2.0
    rows = server.samples(p.id)
    ticks = np.array([r["tick"] for r in rows])
    assert_every_tick_logged(ticks, np.array([r["wall_time"] for r in rows]), server.live(p.id)["missed_ticks"])


def test_rate_limit_drops_a_burst_but_keeps_the_connection(server: ServerProcess) -> None:
    # A quarter second's budget over the burst at once. (A flood that stays over the budget
    # for a second is closed: tests/live/test_flood.py.)
    from app.settings import Settings

    burst, rate = Settings().ws_burst, Settings().ws_rate_per_s
    p = server.add_participant("flood")
    with KeyClient(server.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="instructions")
        for i in range(burst + int(rate / 4)):
            c.send({"type": "face", "yaw": 0.0001 * (i % 100)})
        err = c.wait_for(type="error", timeout=10)
        assert err["reason"] == "rate limit exceeded"
        time.sleep(1.0)
        c.send({"type": "ping", "now": 1.0})
        assert c.wait_for(type="pong")["now"] == 1.0


def test_second_tab_takes_over_and_the_pause_is_logged(server: ServerProcess) -> None:
    p = server.add_participant("two-tabs", "--no-familiarization", "--no-practice", "--conditions", "psi=0.01")
    a = KeyClient(server.ws_url, p.path)
    a.wait_for(type="screen", screen="instructions")
    a.start()
    a.wait_for(type="screen", screen="running")
    a.keys("W")
    _wait_rows(server, p.id, 20)
    b = KeyClient(server.ws_url, p.path)
    gone = a.wait_for(type="screen", screen="takeover")
    assert "another tab" in " ".join(gone["lines"])
    with pytest.raises(ConnectionClosed) as closed:
        a.recv(timeout=5)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 4001
    b.wait_for(type="screen", screen="paused", timeout=5)
    with Bystander(server) as other:
        other.ticks_pass(2)  # the rows up to the pause are committed
        n_paused = _count(server, p.id)
        assert "paused" in server.samples(p.id)[-1]["event"]
        other.ticks_pass(16)  # 0.8 s of ticks, committed: a paused session would have logged meanwhile
        assert _count(server, p.id) == n_paused, "rows were logged while paused"
        b.start()
        b.wait_for(type="screen", screen="running")
        _wait_rows(server, p.id, n_paused + 10)
        b.close()  # closing tab b pauses at the next tick; that row is the last one logged
        deadline = time.monotonic() + 10
        while sum("paused" in r["event"] for r in server.samples(p.id)) < 2:
            assert time.monotonic() < deadline, "closing the tab did not pause the trial"
            time.sleep(0.05)
        other.ticks_pass(16)  # and nothing came after it
    rows = server.samples(p.id)
    events = [(r["tick"], r["event"]) for r in rows if r["event"]]
    paused = [t for t, e in events if "paused" in e]
    resumed = [t for t, e in events if "resumed" in e]
    assert len(paused) == 2 and len(resumed) == 1  # the takeover, then closing tab b
    assert resumed[0] == paused[0] + 1  # tick does not advance while paused
    at = {r["tick"]: r for r in rows}
    gap = at[resumed[0]]["wall_time"] - at[paused[0]]["wall_time"]
    assert gap >= 0.6, (
        paused,
        resumed,
        [(r["tick"], r["wall_time"], r["event"]) for r in rows if abs(r["tick"] - paused[0]) < 3],
    )  # wall_time shows the pause
    # The robot restarts from home: the resumed row shows it one tick's step (<= 0.8 m/s) from there.
    r = at[resumed[0]]
    assert (r["rx"] ** 2 + r["ry"] ** 2) ** 0.5 <= 0.8 * 0.05 + 1e-9
    # The participant went on from where they were.
    assert abs(r["px"] - at[paused[0]]["px"]) < 1e-9


def test_questionnaire_once_only_and_the_flow_to_the_end(server: ServerProcess) -> None:
    p = server.add_participant("quest", "--no-familiarization", "--no-practice", "--conditions", "RW")
    auth = {"Authorization": f"Bearer {server.admin_token}"}
    with KeyClient(server.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="instructions")
        c.start()
        c.wait_for(type="screen", screen="running")
        _wait_rows(server, p.id, 10)
        r = httpx.post(f"{server.base_url}/admin/api/participants/{p.id}/abort-trial", headers=auth)
        assert r.status_code == 200 and r.json()["aborted"] is True
        q = c.wait_for(type="screen", screen="questionnaire")
    assert q["url"] == f"{p.path}/questionnaire/1"
    # The page now redirects to the questionnaire.
    r = httpx.get(p.link, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == q["url"]
    form = httpx.get(server.base_url + q["url"])
    assert form.status_code == 200 and "The robot got in my way." in form.text
    # Incomplete: refused with a message, nothing stored.
    r = httpx.post(server.base_url + q["url"], data={"safety": "5"})
    assert r.status_code == 400 and "please answer" in r.text
    assert server.query("SELECT count(*) FROM questionnaire_answers WHERE participant_id = ?", (p.id,))[0][0] == 0
    answers = {"safety": "5", "likeability": "6", "in_my_way": "2", "understood_me": "4", "comments": "calm robot"}
    r = httpx.post(server.base_url + q["url"], data=answers, follow_redirects=False)
    assert r.status_code == 303
    # A repeated (late) submission changes nothing.
    r = httpx.post(server.base_url + q["url"], data={**answers, "safety": "1"})
    assert r.status_code == 409
    rows = server.query("SELECT item, answer, condition FROM questionnaire_answers WHERE participant_id = ? ORDER BY item", (p.id,))
    assert {r["item"]: r["answer"] for r in rows}["safety"] == "5"
    assert {r["condition"] for r in rows} == {"RW"}
    end = httpx.get(p.link)
    assert end.status_code == 200 and "Thank you" in end.text
    status = server.query("SELECT status FROM phases WHERE participant_id = ? AND phase = 'trial'", (p.id,))[0][0]
    assert status == "aborted"


def test_export_while_serving_has_the_spec_columns(server: ServerProcess, tmp_path) -> None:
    from experiments.data.export import read_export
    from experiments.data.schema import FILE_COLUMNS

    p = server.add_participant("exp-1", "--no-familiarization", "--no-practice", "--conditions", "psi=0.001")
    with KeyClient(server.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="instructions")
        c.start()
        c.keys("W")
        _wait_rows(server, p.id, 30)
    out = tmp_path / "export"
    server.cli("export", "--out", str(out), "--data", str(server.data_dir))
    for name, cols in FILE_COLUMNS.items():
        header = (out / name).read_text().splitlines()[0].split(",")
        assert header[: len(cols)] == list(cols), name
    ex = read_export(out, require_trials=False)
    mine = ex.samples[ex.samples["participant_id"] == p.id]
    assert (mine["condition"] == "psi=0.001").all() and (mine["psi"] == 0.001).all()
    tr = ex.trials[ex.trials["participant_id"] == p.id].iloc[0]
    assert tr["status"] == "running" and tr["condition"] == "psi=0.001" and tr["robot_c0"] == 0.5
    assert ex.meta.config["field"]["poles"]["4"] == [7.0, 0.0]
    assert ex.meta.hash_matches()
    again = server.cli("export", "--out", str(out), "--data", str(server.data_dir), check=False)
    assert again.returncode == 2 and "not empty" in again.stderr


def test_face_yaw_is_logged_in_the_world_frame(server: ServerProcess) -> None:
    import math

    p = server.add_participant("face", "--no-practice")
    with KeyClient(server.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="instructions")
        c.start()
        c.wait_for(type="screen", screen="running")
        # The "running" screen can reach us before tick 0 is logged; the first row must
        # show the face still straight ahead, so look aside only once it is committed.
        _wait_rows(server, p.id, 1)
        c.send({"type": "face", "yaw": 1.2})
        c.keys("A")
        time.sleep(0.5)
        c.keys("")
        time.sleep(0.4)
    time.sleep(0.6)
    rows = server.samples(p.id)
    last = rows[-1]
    assert last["p_yaw"] > 0.5
    assert last["p_face_yaw"] == pytest.approx(math.remainder(last["p_yaw"] + 1.2, 2 * math.pi))
    assert rows[0]["p_face_yaw"] == pytest.approx(rows[0]["p_yaw"])


def test_the_server_listens_on_its_one_port_only(server: ServerProcess) -> None:
    # No viser server any more: the process opens the HTTP port and nothing else.
    pid = server.proc.pid
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    listening = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # LISTEN, this process's
                listening.add(int(cols[1].rsplit(":", 1)[1], 16))
    assert listening == {server.port}, listening


def test_second_tab_can_be_refused_instead(start_server) -> None:
    srv = start_server(env={"HAI_SECOND_TAB": "refuse"})
    p = srv.add_participant("refuse-1", "--no-practice")
    with KeyClient(srv.ws_url, p.path) as a:
        a.wait_for(type="screen", screen="instructions")
        a.start()
        a.wait_for(type="screen", screen="running")
        b = KeyClient(srv.ws_url, p.path)
        m = b.wait_for(type="screen", screen="refused")
        assert "already open" in " ".join(m["lines"])
        with pytest.raises(ConnectionClosed) as closed:
            b.recv(timeout=5)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 4002
        # The first tab is untouched: still running, no pause logged.
        n0 = _wait_rows(srv, p.id, 10)
        _wait_rows(srv, p.id, n0 + 10)
        assert not any("paused" in r["event"] for r in srv.samples(p.id))


def test_withdrawal_mid_trial_stops_the_session_and_leaves_no_row(server: ServerProcess) -> None:
    p = server.add_participant("withdraw-1", "--no-familiarization", "--no-practice", "--conditions", "psi=0.01")
    auth = {"Authorization": f"Bearer {server.admin_token}"}
    with KeyClient(server.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="instructions")
        c.start()
        c.keys("W")
        _wait_rows(server, p.id, 20)
        r = httpx.delete(f"{server.base_url}/admin/api/participants/{p.id}", params={"confirm": p.id}, headers=auth)
        assert r.status_code == 200, r.text
        with Bystander(server) as other:
            c.wait_for(type="screen", screen="end")
            with pytest.raises(ConnectionClosed):
                c.recv(timeout=5)
            other.ticks_pass(10)  # the loop ran and the writer committed: no straggler row came back
    for table in ("samples", "participants", "phases", "progress", "questionnaire_answers"):
        col = "id" if table == "participants" else "participant_id"
        assert server.query(f"SELECT count(*) FROM {table} WHERE {col} = ?", (p.id,))[0][0] == 0, table
    assert httpx.get(p.link).status_code == 404
