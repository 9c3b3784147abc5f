"""The experimenter pages and API against the real server (session cookie + CSRF, as a browser)."""

from __future__ import annotations

import io
import json
import time
import zipfile
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest

from admin_helpers import (
    bearer,
    consistency_problems,
    csrf,
    field_errors,
    login,
    participant_ids,
    post_form,
    rows_of,
    stored,
)
from app.flow import ROTATION
from app.schemas import PAPER_CONDITIONS
from evidence import Bystander
from experiments.data.schema import FILE_COLUMNS
from hai_server import ServerProcess
from hai_wsclient import KeyClient


@pytest.fixture(scope="module")
def admin(server: ServerProcess) -> Iterator[httpx.Client]:
    c = login(server.base_url, server.admin_token)
    yield c
    c.close()


def _rotation_counter(server: ServerProcess) -> int:
    return int(server.query("SELECT value FROM counters WHERE name = 'rotation'")[0][0])


def _rotation_row(k: int) -> list[str]:
    return [PAPER_CONDITIONS[i].label for i in ROTATION[k % len(ROTATION)][:3]]


def _wait(pred: Callable[[], Any], timeout: float = 10.0, what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def test_create_by_form_with_conditions_set_by_hand(server: ServerProcess, admin: httpx.Client) -> None:
    counter = _rotation_counter(server)
    fields = {
        "id": "P-form-1",
        "external_id": "prolific:5f3a",
        "age": "34",
        "gender": "female",
        "note": "left-handed;\nwore glasses",
        "assignment": "manual",
        "cond1_kind": "model",
        "cond1_psi": "0.02",
        "cond1_c0": "-0.25",
        "cond1_a0": "0.75",
        "cond2_kind": "RW",
        "cond3_kind": "",
        "skip_familiarization": "on",
        "skip_practice": "on",
        "seed": "12345",
    }
    r = post_form(admin, "/admin/participants", fields)
    assert r.status_code == 303 and r.headers["location"] == "/admin/participants/P-form-1?done=created"
    page = admin.get(r.headers["location"])
    assert "Participant created" in page.text
    row = stored(server.data_dir, "P-form-1")
    assert row is not None
    assert (row["external_id"], row["age"], row["gender"], row["note"], row["seed"]) == (
        "prolific:5f3a",
        34,
        "female",
        "left-handed;\nwore glasses",
        12345,
    )
    conds = json.loads(row["conditions"])
    assert conds == [{"kind": "model", "psi": 0.02, "c0": -0.25, "a0": 0.75}, {"kind": "rw", "psi": None, "c0": 0.5, "a0": 0.5}]
    assert row["skip_familiarization"] == 1 and row["skip_practice"] == 1 and row["rotation_index"] is None
    assert _rotation_counter(server) == counter  # set by hand: the rotation is not used up
    # Listed with its link and status; the link opens the participant page.
    with bearer(server.base_url, server.admin_token) as api:
        rec = api.get("/admin/api/participants/P-form-1").json()
    assert rec["conditions"] == ["psi=0.02", "RW"] and rec["status"] == "trial 1 not started"
    assert "token" not in rec
    listing = admin.get("/admin").text
    assert "P-form-1" in listing and rec["link"] in listing and "trial 1 not started" in listing
    assert httpx.get(rec["link"]).status_code == 200


def test_balanced_rotation_counter_lives_in_the_database(server: ServerProcess, admin: httpx.Client) -> None:
    k = _rotation_counter(server)
    assert f"{' → '.join(_rotation_row(k))}" in admin.get("/admin/participants/new").text
    r = post_form(admin, "/admin/participants", {"id": "P-rot-1", "assignment": "rotation"})
    assert r.status_code == 303
    server.add_participant("P-rot-2")  # the CLI, a separate process, takes the next row
    with bearer(server.base_url, server.admin_token) as api:
        assert api.post("/admin/api/participants", json={"id": "P-rot-3"}).status_code == 201
        got = [api.get(f"/admin/api/participants/P-rot-{i}").json() for i in (1, 2, 3)]
    assert [g["conditions"] for g in got] == [_rotation_row(k), _rotation_row(k + 1), _rotation_row(k + 2)]
    assert [g["rotation_index"] for g in got] == [k, k + 1, k + 2]
    assert _rotation_counter(server) == k + 3


# (form fields, field that must carry the message, words of the message)
BAD_FORMS = [
    ({"id": ""}, "id", "required"),
    ({"id": "P 1"}, "id", "not allowed"),
    ({"id": "P/../1"}, "id", "not allowed"),
    ({"id": "x" * 65}, "id", "too long"),
    ({"id": "P-ok", "age": "abc"}, "age", "not a whole number"),
    ({"id": "P-ok", "age": "-1"}, "age", "too small"),
    ({"id": "P-ok", "age": "121"}, "age", "too large"),
    ({"id": "P-ok", "age": "4_2"}, "age", "not a whole number"),
    ({"id": "P-ok", "age": "٤٢"}, "age", "not a whole number"),
    ({"id": "P-ok", "age": "99999999999999999999999"}, "age", "too large"),
    ({"id": "P-ok", "gender": "g" * 65}, "gender", "too long"),
    ({"id": "P-ok", "note": "n" * 2001}, "note", "too long"),
    ({"id": "P-ok", "note": "bell\x07"}, "note", "control characters"),
    ({"id": "P-ok", "external_id": "has space"}, "external_id", "not allowed"),
    ({"id": "P-ok", "seed": "-5"}, "seed", "too small"),
    ({"id": "P-ok", "seed": str(2**63)}, "seed", "too large"),
    ({"id": "P-ok", "assignment": "lottery"}, "assignment", "unknown choice"),
    ({"id": "P-ok", "assignment": "manual"}, "cond1_kind", "at least one robot"),
    ({"id": "P-ok", "assignment": "manual", "cond1_kind": "robot"}, "cond1_kind", "unknown robot"),
    ({"id": "P-ok", "assignment": "manual", "cond1_kind": "model"}, "cond1_psi", "required"),
    ({"id": "P-ok", "assignment": "manual", "cond1_kind": "model", "cond1_psi": "NaN"}, "cond1_psi", "not a finite number"),
    ({"id": "P-ok", "assignment": "manual", "cond1_kind": "model", "cond1_psi": "-inf"}, "cond1_psi", "not a finite number"),
    ({"id": "P-ok", "assignment": "manual", "cond1_kind": "model", "cond1_psi": "1e999"}, "cond1_psi", "not a finite number"),
    ({"id": "P-ok", "assignment": "manual", "cond1_kind": "model", "cond1_psi": "1"}, "cond1_psi", "too large"),
    ({"id": "P-ok", "assignment": "manual", "cond1_kind": "model", "cond1_psi": "0x1"}, "cond1_psi", "not a number"),
    ({"id": "P-ok", "assignment": "manual", "cond2_kind": "model", "cond2_psi": "0.1", "cond2_c0": "1.5"}, "cond2_c0", "too large"),
    ({"id": "P-ok", "assignment": "manual", "cond3_kind": "model", "cond3_psi": "0.1", "cond3_a0": "-2"}, "cond3_a0", "too small"),
    ({"id": "P-ok", "skip_practice": "maybe"}, "skip_practice", "not a checkbox"),
]


@pytest.mark.parametrize(("fields", "name", "words"), BAD_FORMS, ids=[f"{n}:{w}" for _, n, w in BAD_FORMS])
def test_a_wrong_field_is_shown_next_to_it_with_what_is_allowed(
    server: ServerProcess, admin: httpx.Client, fields: dict[str, str], name: str, words: str
) -> None:
    before, counter = participant_ids(server.data_dir), _rotation_counter(server)
    r = post_form(admin, "/admin/participants", fields)
    assert r.status_code == 422
    errors = field_errors(r.text)
    assert name in errors, errors
    assert words in errors[name] and "Allowed:" in errors[name], errors[name]
    assert "The participant was not created" in r.text
    assert participant_ids(server.data_dir) == before and _rotation_counter(server) == counter


def test_all_wrong_fields_are_reported_at_once_and_the_values_kept(admin: httpx.Client) -> None:
    fields = {"id": "P 2", "age": "x", "note": "keep <this> & that", "assignment": "manual",
              "cond1_kind": "model", "cond1_psi": "2", "cond2_kind": "RW"}  # fmt: skip
    r = post_form(admin, "/admin/participants", fields)
    assert r.status_code == 422
    assert set(field_errors(r.text)) == {"id", "age", "cond1_psi"}
    # What was typed is still there (escaped), so only the wrong fields need retyping.
    assert "keep &lt;this&gt; &amp; that</textarea>" in r.text
    assert 'value="P 2"' in r.text and '<option value="RW" selected>' in r.text


def test_duplicate_id_is_refused_and_the_first_one_kept(server: ServerProcess, admin: httpx.Client) -> None:
    assert post_form(admin, "/admin/participants", {"id": "P-dup", "note": "first"}).status_code == 303
    r = post_form(admin, "/admin/participants", {"id": "P-dup", "note": "second"})
    assert r.status_code == 409 and "already exists" in field_errors(r.text)["id"]
    assert stored(server.data_dir, "P-dup")["note"] == "first"


def test_user_text_is_escaped_on_every_page(server: ServerProcess, admin: httpx.Client) -> None:
    evil = '<script>alert(1)</script>"><img src=x onerror=alert(2)>'
    assert post_form(admin, "/admin/participants", {"id": "P-xss", "note": evil, "gender": "<b>g</b>"}).status_code == 303
    for path in ("/admin/participants/P-xss", "/admin", "/admin/export"):
        html = admin.get(path).text
        assert "<script>alert" not in html and "<img src=x" not in html and "<b>g</b>" not in html, path
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in admin.get("/admin/participants/P-xss").text


def test_unknown_or_malformed_ids_get_a_404_page(admin: httpx.Client) -> None:
    for path in ("/admin/participants/nobody", "/admin/monitor/nobody", "/admin/participants/%3Cscript%3E"):
        r = admin.get(path)
        assert r.status_code == 404 and "Not found" in r.text and "<script>" not in r.text, path
    r = admin.get("/admin/api/live/nobody", headers={"accept": "application/json"})
    assert r.status_code == 404 and "no participant" in r.json()["detail"]


def test_monitor_feed_skip_abort_and_questionnaire(server: ServerProcess, admin: httpx.Client) -> None:
    p = server.add_participant("P-live", "--no-familiarization", "--no-practice", "--conditions", "psi=0.01,RW")
    token = csrf(admin)
    live = admin.get("/admin/api/live/P-live").json()
    assert live["status"] == "offline" and live["connected"] is False
    # Nothing running yet: skip says so and changes nothing.
    r = admin.post("/admin/participants/P-live/skip-task", data={"csrf": token}, headers={"origin": "null"})
    assert r.status_code == 303 and r.headers["location"].endswith("done=not-skipped")
    with KeyClient(server.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="instructions")
        c.start()
        c.wait_for(type="screen", screen="running")
        c.keys("W")
        snap = _wait(
            lambda: (s := admin.get("/admin/api/live/P-live").json())["state_history"] and len(s["participant_trail"]) > 20 and s,
            what="a live snapshot with history",
        )
        assert snap["phase"] == "trial" and snap["trial"] == 1 and snap["status"] == "running" and snap["connected"]
        assert snap["task"] == 1 and snap["n_tasks"] == 10 and snap["target"]
        assert snap["robot"] is not None and snap["participant"]["x"] > -6.4  # walked forward from the start
        last = snap["state_history"][-1]
        assert all(-1 <= last[k] <= 1 for k in ("c", "a", "est_c", "est_a"))
        # Skip from the monitor page's form: back on the monitor, and the task ends as skipped.
        r = admin.post("/admin/participants/P-live/skip-task", data={"csrf": token, "back": "monitor"}, headers={"origin": "null"})
        assert r.status_code == 303 and r.headers["location"] == "/admin/monitor/P-live?done=skipped"
        _wait(
            lambda: server.query("SELECT count(*) FROM samples WHERE participant_id = 'P-live' AND event LIKE '%skipped%'")[0][0],
            what="a skipped row",
        )
        assert "The current task was skipped" in admin.get(r.headers["location"]).text
        assert snap["condition"] == "psi=0.01" and snap["psi"] == 0.01 and (snap["c0"], snap["a0"]) == (0.5, 0.5)
        # Abort asks first: without the confirmation it only shows what would end.
        r = admin.post("/admin/participants/P-live/abort-trial", data={"csrf": token}, headers={"origin": "null"})
        assert r.status_code == 303 and r.headers["location"] == "/admin/participants/P-live/abort-trial"
        confirm = admin.get(r.headers["location"]).text
        assert "Abort trial 1 of P-live?" in confirm and "Yes, abort trial 1" in confirm
        assert admin.get("/admin/api/live/P-live").json()["status"] == "running"
        r = admin.post("/admin/participants/P-live/abort-trial", data={"csrf": token, "confirm": "yes"}, headers={"origin": "null"})
        assert r.status_code == 303 and r.headers["location"] == "/admin/participants/P-live?done=aborted"
        q = c.wait_for(type="screen", screen="questionnaire")
    # On the questionnaire page the 3D page is closed, but the participant is not offline.
    live = admin.get("/admin/api/live/P-live").json()
    assert live["status"] == "questionnaire" and live["condition"] == "psi=0.01"
    assert _wait(lambda: server.query("SELECT status FROM phases WHERE participant_id = 'P-live' AND trial = 1")[0][0] == "aborted")
    answers = {"safety": "6", "likeability": "5", "in_my_way": "3", "understood_me": "2", "comments": "it waited <politely>"}
    assert httpx.post(server.base_url + q["url"], data=answers, follow_redirects=False).status_code == 303
    page = admin.get("/admin/questionnaire").text
    assert "P-live" in page and "it waited &lt;politely&gt;" in page and "psi=0.01" in page
    detail = admin.get("/admin/participants/P-live").text
    assert "aborted" in detail and "it waited &lt;politely&gt;" in detail
    # The answers in the questionnaire's order (safety first), also for this participant alone.
    one = admin.get("/admin/questionnaire", params={"participant": "P-live"}).text
    order = [one.index(f"<td>{item}</td>") for item in ("safety", "likeability", "in_my_way", "understood_me", "comments")]
    assert order == sorted(order)
    monitor = admin.get("/admin/monitor/P-live")
    assert monitor.status_code == 200 and 'data-live-url="/admin/api/live/P-live"' in monitor.text


def test_withdraw_deletes_all_data_only_after_confirmation(server: ServerProcess, admin: httpx.Client) -> None:
    p = server.add_participant("P-gone", "--no-familiarization")
    with KeyClient(server.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="instructions")
        c.start()
        c.keys("W")
        _wait(lambda: rows_of(server.data_dir, "P-gone")["samples"] > 10, what="samples")
    assert "Withdraw participant P-gone" in admin.get("/admin/participants/P-gone/withdraw").text
    before = rows_of(server.data_dir, "P-gone")
    for wrong in ("", "p-gone", "P-gone2", "P-go"):
        r = post_form(admin, "/admin/participants/P-gone/withdraw", {"confirm": wrong})
        assert r.status_code == 422 and "nothing was deleted" in r.text, wrong
    assert rows_of(server.data_dir, "P-gone")["participants"] == 1
    assert rows_of(server.data_dir, "P-gone")["samples"] >= before["samples"]
    with bearer(server.base_url, server.admin_token) as api:
        assert api.delete("/admin/api/participants/P-gone").status_code == 422
    r = post_form(admin, "/admin/participants/P-gone/withdraw", {"confirm": "P-gone"})
    assert r.status_code == 303 and r.headers["location"] == "/admin?done=withdrawn"
    assert "withdrawn and all their data deleted" in admin.get(r.headers["location"]).text
    with Bystander(server) as other:
        other.ticks_pass(10)  # the loop ran and the writer committed: a late tick of the stopped session brought no row back
    assert rows_of(server.data_dir, "P-gone") == dict.fromkeys(rows_of(server.data_dir, "P-gone"), 0)
    assert httpx.get(p.link).status_code == 404
    assert admin.get("/admin/participants/P-gone").status_code == 404
    assert consistency_problems(server.data_dir) == []


def test_export_zip_has_the_spec_files(server: ServerProcess, admin: httpx.Client) -> None:
    assert post_form(admin, "/admin/participants", {"id": "P-exp", "age": "50"}).status_code == 303
    page = admin.get("/admin/export")
    assert page.status_code == 200 and "Database check</dt><dd>ok" in page.text
    r = admin.get("/admin/export.zip")
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    assert r.headers["content-disposition"].startswith('attachment; filename="hai-export-')
    zf = zipfile.ZipFile(io.BytesIO(r.content))
    names = {n.rsplit("/", 1)[1] for n in zf.namelist()}
    assert names >= {*FILE_COLUMNS, "meta.json"}
    for name, cols in FILE_COLUMNS.items():
        member = next(n for n in zf.namelist() if n.endswith("/" + name))
        header = zf.read(member).decode().splitlines()[0].split(",")
        assert header[: len(cols)] == list(cols), name
    participants = zf.read(next(n for n in zf.namelist() if n.endswith("/participants.csv"))).decode()
    assert "\nP-exp," in participants
    meta = json.loads(zf.read(next(n for n in zf.namelist() if n.endswith("/meta.json"))))
    assert meta["config"]["field"]["width"] == 16.0
