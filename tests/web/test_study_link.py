"""The study link as the internet meets it, against a real `hai serve`: bare links and
previews, quota rows held only from consent, the browser binding, arrival limits, paused
and closed studies, edits, completion codes only to completers, the CLI's links."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path
from typing import Any

import httpx

from admin_helpers import login, post_form
from hai_server import HAI, REPO, ServerProcess


def add_study(srv: ServerProcess, name: str, *args: str) -> str:
    r = srv.cli("study", "add", name, "--data", str(srv.data_dir), *args)
    return r.stdout.strip().splitlines()[-1]


def of_study(srv: ServerProcess, study: str) -> list[dict[str, Any]]:
    return json.loads(srv.cli("participant", "list", "--json", "--study", study, "--data", str(srv.data_dir)).stdout)


def consent(client: httpx.Client, arrival: httpx.Response, answer: str = "accept") -> httpx.Response:
    page = str(arrival.url.join(arrival.headers["location"]))
    return client.post(page + "/consent", data={"answer": answer}, follow_redirects=False)


def test_a_bare_link_creates_nobody_and_a_preview_is_a_pilot_outside_the_quota(server: ServerProcess) -> None:
    link = add_study(server, "bare", "--conditions", "RW", "--quota", "1", "--no-consent")
    for query in ("", "?PROLIFIC_PID=", "?PROLIFIC_PID=%20", "?prolific_pid=abc", "?STUDY_ID=s&SESSION_ID=x"):
        r = httpx.get(link + query, follow_redirects=False)
        assert r.status_code == 200 and "Please open this study from the recruitment platform" in r.text, query
        assert "?preview=1" in r.text and "PROLIFIC_PID=" in r.text
    assert "prolific_pid: the platform" in httpx.get(link + "?prolific_pid=abc").text  # the case named
    assert of_study(server, "bare") == []
    preview = httpx.get(link + "?preview=1", follow_redirects=False)
    assert preview.status_code == 303
    (p,) = of_study(server, "bare")
    assert p["pilot"] is True and p["external_ids"] == {}
    # The one row's quota is still free for the real participant.
    real = httpx.get(link + "?PROLIFIC_PID=real-1", follow_redirects=False)
    assert real.status_code == 303
    assert "The study is full" in httpx.get(link + "?PROLIFIC_PID=real-2").text


def test_a_row_is_held_only_from_consent(server: ServerProcess) -> None:
    link = add_study(server, "consent-q", "--conditions", "RW", "--quota", "1")
    a, b = httpx.Client(), httpx.Client()
    ra, rb = a.get(link + "?PROLIFIC_PID=cq-a", follow_redirects=False), b.get(link + "?PROLIFIC_PID=cq-b", follow_redirects=False)
    assert ra.status_code == rb.status_code == 303  # two visits, neither consented: nothing is full
    assert consent(a, ra).status_code == 303
    late = consent(b, rb)
    assert late.status_code == 200 and "The study is full" in late.text
    lives = {p["external_ids"]["PROLIFIC_PID"]: p["status"] for p in of_study(server, "consent-q")}
    assert lives == {"cq-a": "consented", "cq-b": "invited"}


def test_a_known_platform_id_from_another_browser_opens_and_withdraws_nobody(server: ServerProcess) -> None:
    link = add_study(server, "bound")
    mine = httpx.Client()
    first = mine.get(link + "?PROLIFIC_PID=bound-1&SESSION_ID=s1", follow_redirects=False)
    assert first.status_code == 303 and "hai_browser" in mine.cookies
    other = httpx.get(link + "?PROLIFIC_PID=bound-1&SESSION_ID=evil", follow_redirects=False)
    assert other.status_code == 409 and "another browser" in other.text and "/p/" not in other.text
    assert first.headers["location"] not in other.text
    back = mine.get(link + "?PROLIFIC_PID=bound-1&SESSION_ID=s2", follow_redirects=False)
    assert back.status_code == 303 and back.headers["location"] == first.headers["location"]
    (p,) = of_study(server, "bound")
    assert p["status"] == "invited" and p["external_id_history"] == {"SESSION_ID": ["s1", "s2"]}  # not "evil"


def test_arrivals_are_limited_per_address_and_the_study_page_warns(start_server: Any) -> None:
    srv = start_server({"HAI_ARRIVALS_PER_MINUTE": "6"})  # burst 10
    link = add_study(srv, "flood", "--no-consent")
    answers = [httpx.get(f"{link}?PROLIFIC_PID=bot-{i}", follow_redirects=False) for i in range(16)]
    codes = [r.status_code for r in answers]
    assert codes[:10] == [303] * 10 and 429 in codes[10:], codes
    refused = next(r for r in answers if r.status_code == 429)
    assert refused.headers["retry-after"] == "60" and "Too many visits" in refused.text
    assert len(of_study(srv, "flood")) == codes.count(303)
    page = login(srv.base_url, srv.admin_token).get("/admin/studies").text
    assert "arrivals refused for coming too fast" in page and "Arrivals look automated" in page


def test_previews_are_capped_per_study(start_server: Any) -> None:
    srv = start_server({"HAI_PREVIEW_CAP": "2"})
    link = add_study(srv, "previews")
    codes = [
        httpx.get(link + q, follow_redirects=False).status_code for q in ("?preview=1", "?preview=1&STUDY_ID=s", "?preview=1&STUDY_ID=s")
    ]
    assert codes == [303, 303, 429]  # a STUDY_ID names nobody: still a preview


def test_paused_and_closed_studies_take_nobody_new_and_every_edit_is_logged(server: ServerProcess) -> None:
    link = add_study(server, "edit-1", "--no-consent")
    me = httpx.Client()
    first = me.get(link + "?PROLIFIC_PID=e-1", follow_redirects=False)
    out = server.cli("study", "pause", "edit-1", "--data", str(server.data_dir)).stdout
    assert 'status "open" -> "paused"' in out
    assert "The study is paused" in httpx.get(link + "?PROLIFIC_PID=e-2").text
    assert me.get(link + "?PROLIFIC_PID=e-1", follow_redirects=False).headers["location"] == first.headers["location"]  # under way: goes on
    admin = login(server.base_url, server.admin_token)
    assert post_form(admin, "/admin/studies/edit-1/status", {"status": "closed"}).status_code == 303
    assert "The study is closed" in httpx.get(link + "?PROLIFIC_PID=e-3").text
    # The form: every problem at once, nothing changed; then a change, logged and shown.
    bad = post_form(admin, "/admin/studies/edit-1/edit", {"min_fps": "fast", "min_width": "800", "min_height": "450",
                                                           "preflight_attempts": "0", "completion_code": "X", "no_consent_code": "Y",
                                                           "screened_out_code": "Z", "lang": "en"})  # fmt: skip
    assert bad.status_code == 422 and "Nothing was changed" in bad.text and "a number, please" in bad.text
    page = admin.get("/admin/studies/edit-1/edit")
    values = dict(re.findall(r'name="([a-z_]+)"[^>]*value="([^"]*)"', page.text))
    form = {k: values.get(k, "") for k in ("quota_per_row", "time_limit_min", "min_width", "min_height", "preflight_attempts",
                                            "completion_code", "no_consent_code", "screened_out_code", "redirect_url")}  # fmt: skip
    form |= {"min_fps": "12", "lang": "en", "consent_text": ""}
    assert post_form(admin, "/admin/studies/edit-1/edit", form).status_code == 303
    listed = admin.get("/admin/studies").text
    assert "2 changes since creation" in listed or "changes since creation" in listed
    assert "<code>min_fps</code> 30.0 → 12.0" in listed and "(web)" in listed and "≥ 12 frames/s" in listed
    api = httpx.patch(
        server.base_url + "/admin/api/studies/edit-1", json={"rotation": "RW"}, headers={"Authorization": f"Bearer {server.admin_token}"}
    )
    assert api.status_code == 422 and "cannot change rotation" in api.text
    api = httpx.patch(
        server.base_url + "/admin/api/studies/edit-1",
        json={"status": "open", "quota_per_row": 3},
        headers={"Authorization": f"Bearer {server.admin_token}"},
    )
    assert api.status_code == 200 and api.json()["changed"] == {
        "status": {"old": "closed", "new": "open"},
        "quota_per_row": {"old": None, "new": 3},
    }
    shown = server.cli("study", "show", "edit-1", "--data", str(server.data_dir)).stdout
    assert shown.count("changed ") == 5 and "(api): quota_per_row null -> 3" in shown


def test_completion_codes_only_reach_completers(server: ServerProcess, tmp_path: Path) -> None:
    literal = server.cli("study", "add", "lit", "--completion-code", "C0MPL3TE", "--data", str(server.data_dir),
                         "--redirect-url", "https://app.prolific.com/submissions/complete?cc=C0MPL3TE", check=False)  # fmt: skip
    assert literal.returncode == 2 and "contains the completion code C0MPL3TE itself" in literal.stderr
    same = server.cli(
        "study", "add", "same", "--completion-code", "AA", "--no-consent-code", "AA", "--data", str(server.data_dir), check=False
    )
    assert same.returncode == 2 and "must differ" in same.stderr
    link = add_study(server, "codes", "--completion-code", "DONE1", "--no-consent-code", "NOPE1", "--screened-out-code", "SCR1",
                     "--redirect-url", "https://app.prolific.com/submissions/complete?cc={code}")  # fmt: skip
    c = httpx.Client()
    declined = consent(c, c.get(link + "?PROLIFIC_PID=decl-1", follow_redirects=False), "decline")
    end = c.get(server.base_url + declined.headers["location"]).text
    assert "NOPE1" in end and "DONE1" not in end and "cc=NOPE1" in end
    shared = tmp_path / "shared"
    server.cli("export", "--out", str(shared), "--pseudonymise", "--data", str(server.data_dir))
    everything = "".join(p.read_text(encoding="utf-8", errors="replace") for p in shared.rglob("*") if p.is_file())
    assert "DONE1" not in everything and "NOPE1" not in everything and "SCR1" not in everything


def test_an_unknown_study_token_gets_a_page_that_says_so(server: ServerProcess) -> None:
    r = httpx.get(server.base_url + "/s/not-a-study-token?lang=ja")
    assert r.status_code == 404 and "このリンクは見つかりません" in r.text


def test_cli_links_are_the_running_servers_address(start_server: Any, tmp_path: Path) -> None:
    srv = start_server()
    env = {k: v for k, v in srv.env.items() if k != "HAI_BASE_URL"}  # as a newcomer's shell: no base URL set

    def hai(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*HAI, *args, "--data", str(srv.data_dir)], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)

    made = hai("study", "add", "addr")
    assert made.returncode == 0 and made.stdout.strip().splitlines()[-1].startswith(srv.base_url + "/s/")
    assert hai("participant", "add", "ADDR1").stdout.startswith(srv.base_url + "/p/")
    listed = hai("participant", "list").stdout
    assert srv.base_url + "/p/" in listed
    srv.stop()
    after = hai("study", "list")
    assert "no server is running" in after.stderr and "--base-url" in after.stderr
    assert hai("study", "list", "--base-url", "https://lab.example.org").stdout.count("https://lab.example.org/s/") == 2


def test_commands_refuse_a_data_folder_without_a_database(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAI_")}

    def hai(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*HAI, *args], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)

    for cmd in (
        ("participant", "add", "P01"),
        ("participant", "list"),
        ("study", "add", "s1"),
        ("study", "list"),
        ("export", "--out", str(tmp_path / "out")),
    ):
        r = hai(*cmd, "--data", "typo")
        assert r.returncode == 2 and "the data folder typo does not exist" in r.stderr and "hai init" in r.stderr, cmd
    assert not (tmp_path / "typo").exists()
    (tmp_path / "empty").mkdir()
    r = hai("participant", "list", "--data", "empty")
    assert r.returncode == 2 and "holds no database" in r.stderr
    assert hai("participant", "add", "P01", "--data", "made", "--create").returncode == 0
    assert hai("init", "--data", "fresh").returncode == 0 and (tmp_path / "fresh" / "hai.sqlite3").is_file()
    assert hai("participant", "list", "--data", "fresh").returncode == 0
