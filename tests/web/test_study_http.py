"""Online studies over HTTP against a real `hai serve`: concurrent arrivals, quotas, the
study link's parameters, the CLI's interfaces, the study form, the pseudonymised export."""

from __future__ import annotations

import csv
import io
import json
import re
import threading
import zipfile
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import pytest

from admin_helpers import login, post_form
from app.web.admin_studies import new_study_values
from hai_server import ServerProcess


def add_study(srv: ServerProcess, name: str, *args: str) -> str:
    r = srv.cli("study", "add", name, "--data", str(srv.data_dir), *args)
    link = r.stdout.strip().splitlines()[-1]
    assert link.startswith(srv.base_url + "/s/"), r.stdout
    return link


def participants(srv: ServerProcess) -> list[dict[str, Any]]:
    return json.loads(srv.cli("participant", "list", "--json", "--data", str(srv.data_dir)).stdout)


def test_twenty_concurrent_arrivals_get_distinct_participants_and_balanced_rows(server: ServerProcess) -> None:
    # 4 rows with a quota of 5: the 20 arrivals fill every row exactly, the 21st finds the study full
    # (without a consent page an arrival claims its row at once).
    link = add_study(server, "crowd", "--quota", "5", "--conditions", "RW;psi=0.001;psi=0.005;psi=0.01", "--no-consent")

    # 20 threads released at once (not asyncio.run: a browser test's Playwright may own this thread's loop).
    gate = threading.Barrier(20)

    browsers = [httpx.Client(timeout=60) for _ in range(20)]  # each its own cookies

    def arrive(i: int) -> httpx.Response:
        gate.wait()
        return browsers[i].get(f"{link}?PROLIFIC_PID=crowd-{i}&STUDY_ID=s&SESSION_ID=x{i}")

    with ThreadPoolExecutor(20) as pool:
        answers = list(pool.map(arrive, range(20)))
    assert [r.status_code for r in answers] == [303] * 20
    tokens = {r.headers["location"] for r in answers}
    assert len(tokens) == 20  # 20 own pages
    mine = [p for p in participants(server) if p["study"] == "crowd"]
    assert len(mine) == 20 and len({p["id"] for p in mine}) == 20
    assert sorted(p["external_ids"]["PROLIFIC_PID"] for p in mine) == sorted(f"crowd-{i}" for i in range(20))
    assert Counter(p["conditions"][0] for p in mine) == {"RW": 5, "psi=0.001": 5, "psi=0.005": 5, "psi=0.01": 5}
    full = httpx.get(f"{link}?PROLIFIC_PID=crowd-late")
    assert full.status_code == 200 and "The study is full" in full.text
    # A repeat arrival of one of them in their browser is not refused: it is their own page ...
    again = browsers[3].get(f"{link}?PROLIFIC_PID=crowd-3", follow_redirects=False)
    assert again.status_code == 303 and again.headers["location"] == answers[3].headers["location"]
    # ... and every one of them keeps the study's STUDY_ID.
    assert [p["external_ids"]["STUDY_ID"] for p in mine] == ["s"] * 20
    for b in browsers:
        b.close()


def test_the_study_link_refuses_bad_ids_and_unknown_tokens(server: ServerProcess) -> None:
    link = add_study(server, "strict")
    assert httpx.get(link + "?PROLIFIC_PID=<script>").status_code == 400
    assert httpx.get(server.base_url + "/s/not-a-study-token").status_code == 404
    r = httpx.get(link + "?PROLIFIC_PID=pp-strict-1&lang=ja", follow_redirects=True)
    assert r.status_code == 200 and 'lang="ja"' in r.text and "同意して参加する" in r.text
    # The same platform ID without the parameter: the study's own language from now on... unless asked.
    me = next(p for p in participants(server) if p["external_ids"].get("PROLIFIC_PID") == "pp-strict-1")
    assert me["status"] == "invited" and me["pilot"] is False


def test_study_cli_prints_the_link_last_and_lists_studies(server: ServerProcess) -> None:
    r = server.cli("study", "add", "cli-1", "--data", str(server.data_dir), "--base-url", "https://lab.example.org",
                   "--completion-code", "C0DE", "--redirect-url", "https://app.prolific.com/submissions/complete?cc={code}",
                   "--pilot", "--lang", "ja")  # fmt: skip
    assert r.stdout.strip().splitlines()[-1].startswith("https://lab.example.org/s/")
    bad = server.cli("study", "add", "cli-2", "--data", str(server.data_dir), "--redirect-url", "javascript:alert(1)", check=False)
    assert bad.returncode == 2 and "redirect" in bad.stderr
    bad = server.cli("study", "add", "cli-1", "--data", str(server.data_dir), check=False)
    assert bad.returncode == 2 and "already exists" in bad.stderr
    bad = server.cli("study", "add", "cli-3", "--data", str(server.data_dir), "--questionnaire", "nope", check=False)
    assert bad.returncode == 2 and "unknown instrument" in bad.stderr
    listed = server.cli("study", "list", "--data", str(server.data_dir)).stdout
    assert any(line.startswith("cli-1 ") and "pilot" in line and "/s/" in line for line in listed.splitlines())


def test_study_form_creates_a_study(server: ServerProcess) -> None:
    admin = login(server.base_url, server.admin_token)
    page = admin.get("/admin/studies/new")
    assert page.status_code == 200 and "New study" in page.text
    shown = new_study_values()  # the model's defaults (tests/web/test_study_defaults.py), as the page must render them
    assert f'name="questionnaire" value="{shown["questionnaire"]}"' in page.text and shown["questionnaire"] == "paper"
    assert 'name="consent" checked' in page.text and 'name="preflight" checked' in page.text
    assert f'name="time_limit_min" type="text" value="{shown["time_limit_min"]}"' in page.text
    r = post_form(admin, "/admin/studies", {"name": "form-1", "rotation": "RW;psi=0.01", "questionnaire": "godspeed",
                                              "lang": "en", "consent": "on", "preflight": "on", "min_fps": "20",
                                              "min_width": "800", "min_height": "450", "time_limit_min": "30",
                                              "redirect_url": "https://example.org/done?cc={code}"})  # fmt: skip
    assert r.status_code == 303, r.text
    listed = admin.get("/admin/studies").text
    assert "form-1" in listed and "/s/" in listed
    bad = post_form(
        admin,
        "/admin/studies",
        {"name": "form 2!", "rotation": "psi=abc", "min_fps": "x", "min_width": "800", "min_height": "450", "lang": "en"},
    )
    assert bad.status_code == 422 and "not created" in bad.text
    named = set(re.findall(r'<a href="#([a-z_]+)">', bad.text))
    assert named == {"name", "rotation", "min_fps"}, named  # every problem at once, not the first only


def test_pseudonymised_export_drops_platform_ids_and_free_text(server: ServerProcess, tmp_path: Path) -> None:
    link = add_study(server, "share")
    httpx.get(link + "?PROLIFIC_PID=pp-share-1")
    server.add_participant("share-note", "--note", "met at the open day", "--gender", "f", "--external-id", "ext-9")
    full = tmp_path / "full"
    server.cli("export", "--out", str(full), "--data", str(server.data_dir))
    rows = {r["participant_id"]: r for r in csv.DictReader(open(full / "participants.csv", encoding="utf-8"))}
    me = next(r for r in rows.values() if "pp-share-1" in r["external_ids"])
    assert me["study"] == "share" and me["lifecycle"] == "invited" and me["pilot"] == "0"
    assert rows["share-note"]["note"] == "met at the open day" and rows["share-note"]["external_id"] == "ext-9"
    shared = tmp_path / "shared"
    server.cli("export", "--out", str(shared), "--pseudonymise", "--data", str(server.data_dir))
    text = (shared / "participants.csv").read_text(encoding="utf-8")
    assert "pp-share-1" not in text and "open day" not in text and "ext-9" not in text
    assert json.loads((shared / "meta.json").read_text())["pseudonymised"] is True
    codebook = {(r["file"], r["variable"]) for r in csv.DictReader(open(shared / "codebook.csv", encoding="utf-8"))}
    assert ("participants.csv", "lifecycle") in codebook and ("trials.csv", "fps_p5") in codebook
    # The experimenter page's checkbox gives the same.
    # An export is built in a fresh worker process at nice +10 (seconds on a busy machine): httpx's 5 s default is not the behaviour here.
    auth = {"Authorization": f"Bearer {server.admin_token}"}
    r = httpx.get(server.base_url + "/admin/export.zip?pseudonymise=1", headers=auth, timeout=60)
    zf = zipfile.ZipFile(io.BytesIO(r.content))
    parts = zf.read(next(n for n in zf.namelist() if n.endswith("/participants.csv"))).decode()
    assert "pp-share-1" not in parts and "open day" not in parts


@pytest.mark.parametrize("pilot", [False, True])
def test_a_pilot_participant_takes_the_next_row_without_using_it_up(server: ServerProcess, pilot: bool) -> None:
    before = server.query("SELECT value FROM counters WHERE name = 'rotation'")[0][0]
    args = ("--pilot",) if pilot else ()
    server.add_participant(f"rot-pilot-{int(pilot)}", *args)
    after = server.query("SELECT value FROM counters WHERE name = 'rotation'")[0][0]
    assert after == before + (0 if pilot else 1)
