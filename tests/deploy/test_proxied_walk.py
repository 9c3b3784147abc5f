"""A participant walks through `hai serve` behind the real nginx and Caddy on loopback,
with deploy/'s configuration: the page, the key websocket (wss), a running trial, the
questionnaire and the end page all through the proxy's TLS. During the trial the
server's /metrics is scraped (directly: the proxy refuses it), and afterwards the
export's datapackage.json passes `frictionless validate`."""

from __future__ import annotations

import os
import re
import ssl
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from proxies import Proxy, caddyfile, nginx_main, nginx_site, self_signed, tool

from hai_server import Participant, ServerProcess, free_port
from hai_wsclient import KeyClient

pytestmark = pytest.mark.slow
FRICTIONLESS = str(Path(sys.executable).with_name("frictionless"))
ANSWERS = {"safety": "5", "likeability": "6", "in_my_way": "2", "understood_me": "4", "comments": "through the proxy"}


def _nginx(tmp_path: Path, upstreams: list[int]) -> tuple[Proxy, str]:
    cert, key = self_signed(tmp_path)
    https, http = free_port(), free_port()
    main = nginx_main(tmp_path / "nginx", nginx_site(upstreams, cert=cert, key=key, https_port=https, http_port=http))
    log = tmp_path / "nginx" / "error.log"
    proc = subprocess.Popen(
        [tool("nginx", "nginx"), "-p", str(tmp_path / "nginx"), "-c", str(main), "-g", "daemon off;"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    return Proxy(proc, f"https://127.0.0.1:{https}", log), str(cert)


def _caddy(tmp_path: Path, upstreams: list[int]) -> tuple[Proxy, str]:
    https, http = free_port(), free_port()
    folder = tmp_path / "caddy"
    folder.mkdir()
    (folder / "Caddyfile").write_text(caddyfile(upstreams, https_port=https, http_port=http), encoding="utf-8")
    log = folder / "caddy.log"
    env = {"HOME": str(folder), "XDG_DATA_HOME": str(folder / "data"), "XDG_CONFIG_HOME": str(folder / "config"), "PATH": "/usr/bin:/bin"}
    proc = subprocess.Popen([tool("caddy", "caddy"), "run", "--config", str(folder / "Caddyfile"), "--adapter", "caddyfile"],
                            stdout=open(log, "wb"), stderr=subprocess.STDOUT, env=env, cwd=folder, start_new_session=True)  # fmt: skip
    root = folder / "data" / "caddy" / "pki" / "authorities" / "local" / "root.crt"
    deadline = time.monotonic() + 20
    while not root.is_file() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)  # Caddy makes its local certificate authority as it starts
    return Proxy(proc, f"https://127.0.0.1:{https}", log), str(root)


@pytest.fixture(params=["nginx", "caddy"])
def proxied(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[ServerProcess, Proxy, str]]:
    srv = ServerProcess(tmp_path / "data")
    # Links start with the proxy's address, as HAI_BASE_URL=https://lab.example.org does in deploy/.
    start = _nginx if request.param == "nginx" else _caddy
    proxy, ca = start(tmp_path, [srv.port])
    srv.env["HAI_BASE_URL"] = proxy.url
    srv.start()
    try:
        yield srv, proxy.wait_up(ca), ca
    finally:
        proxy.stop()
        srv.stop()


def _metric(text: str, name: str) -> float:
    m = re.search(rf"^{re.escape(name)} (\S+)$", text, re.M)
    assert m, f"{name} not in /metrics"
    return float(m.group(1))


def test_a_participant_walks_through_the_proxy_and_metrics_show_the_trial(
    proxied: tuple[ServerProcess, Proxy, str], tmp_path: Path
) -> None:
    srv, proxy, ca = proxied
    r = srv.cli(
        "participant", "add", "via-proxy", "--data", str(srv.data_dir), "--no-familiarization", "--no-practice", "--conditions", "psi=0.5"
    )
    p = Participant("via-proxy", r.stdout.strip().splitlines()[0])
    assert p.link.startswith(proxy.url + "/p/")
    auth = {"Authorization": f"Bearer {srv.admin_token}"}
    tls = ssl.create_default_context(cafile=ca)
    with httpx.Client(base_url=proxy.url, verify=tls, timeout=10) as web:
        page = web.get(p.path)
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        assert page.headers.get("strict-transport-security")  # the server saw HTTPS (X-Forwarded-Proto)
        assert web.get("/metrics").status_code == 404  # never through the public address
        with KeyClient(proxy.url.replace("https://", "wss://"), p.path, ssl=tls) as c:
            c.wait_for(type="screen", screen="instructions")
            c.start()
            c.wait_for(type="screen", screen="running")
            c.keys("W")
            deadline = time.monotonic() + 20
            while srv.query("SELECT count(*) FROM samples WHERE participant_id = ?", (p.id,))[0][0] < 40:
                assert time.monotonic() < deadline, "no rows logged through the proxy"
                time.sleep(0.2)
            # Scraped during the trial, on the server's own loopback port: no token needed there...
            scrape = httpx.get(srv.base_url + "/metrics", timeout=10)
            assert scrape.status_code == 200 and scrape.headers["content-type"].startswith("text/plain")
            text = scrape.text
            assert _metric(text, 'hai_participants{state="running"}') == 1.0
            assert _metric(text, "hai_ticks_total") >= 40 and _metric(text, "hai_tick_lateness_seconds_count") >= 40
            assert _metric(text, 'hai_tick_lateness_seconds_bucket{le="+Inf"}') == _metric(text, "hai_tick_lateness_seconds_count")
            assert _metric(text, "hai_rows_written_total") >= 1 and _metric(text, "hai_missed_ticks_total") >= 0
            assert _metric(text, 'hai_storage_state{state="ok"}') == 1.0 and _metric(text, "hai_leases_valid") == 1.0
            # ...but a forwarded request needs the experimenter's token.
            assert httpx.get(srv.base_url + "/metrics", headers={"X-Forwarded-For": "203.0.113.9"}).status_code == 401
            assert httpx.get(srv.base_url + "/metrics", headers={"X-Forwarded-For": "203.0.113.9", **auth}).status_code == 200
            r = web.post(f"/admin/api/participants/{p.id}/abort-trial", headers=auth)
            assert r.status_code == 200 and r.json()["aborted"] is True
            q = c.wait_for(type="screen", screen="questionnaire")
        form = web.get(q["url"])
        assert form.status_code == 200 and "The robot got in my way." in form.text
        assert web.post(q["url"], data=ANSWERS, follow_redirects=False).status_code == 303
        end = web.get(p.path)
        assert end.status_code == 200 and "Thank you" in end.text
    after = httpx.get(srv.base_url + "/metrics").text
    assert _metric(after, 'hai_participants{state="running"}') == 0.0
    out = tmp_path / "export"
    srv.cli("export", "--out", str(out), "--data", str(srv.data_dir))
    v = subprocess.run(
        [FRICTIONLESS, "validate", str(out / "datapackage.json")],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "COLUMNS": "200"},
    )
    assert v.returncode == 0, v.stdout + v.stderr
    assert (
        srv.query("SELECT answer FROM questionnaire_answers WHERE participant_id = ? AND item = 'comments'", (p.id,))[0][0]
        == ANSWERS["comments"]
    )


def _key_socket(proxy: Proxy, servers: list[ServerProcess], p: Participant, tls: ssl.SSLContext, hung: list[str]) -> KeyClient:
    """The participant's key websocket through the proxy, reconnecting once as the page does.

    In full runs of the suite, after `hai bench load`'s test (never alone), one handshake of
    the 36 here through nginx to the two servers has hung unanswered for 30 s; the cause is
    not found. The page reconnects after a timeout, and so does this; a second hang in one
    test fails it, with the proxy's and both servers' logs. With two suites side by side
    (load 12 on two cores), four handshakes in one test took over 15 s with no error in
    either server's log: a starved machine is slow, so the first attempt waits 30 s."""
    url = proxy.url.replace("https://", "wss://")
    try:
        return KeyClient(url, p.path, ssl=tls, open_timeout=30)
    except TimeoutError:
        hung.append(f"{p.id}: the proxy's log {proxy.log.read_text()[-1500:]!r}; servers " + " | ".join(s.log()[-1500:] for s in servers))
        return KeyClient(url, p.path, ssl=tls, open_timeout=60)


@pytest.mark.postgres
@pytest.mark.parametrize("kind", ["nginx", "caddy"])
def test_with_two_servers_each_participant_stays_on_one(kind: str, pg_url: str, tmp_path: Path) -> None:
    """deploy/'s routing: a participant's page and every reconnection of their key websocket
    reach the one server that holds their lease (no take-over between servers), and the
    participants are spread over both."""
    servers = [ServerProcess(tmp_path / name / "data", database_url=pg_url) for name in ("a", "b")]
    proxy, ca = (_nginx if kind == "nginx" else _caddy)(tmp_path, [s.port for s in servers])
    try:
        for srv in servers:
            srv.env["HAI_BASE_URL"] = proxy.url
            srv.start()
        proxy.wait_up(ca)
        if kind == "caddy":  # its active health checks (every 5 s) must have seen both servers up
            deadline = time.monotonic() + 30
            while not all(f'"host is up","host":"127.0.0.1:{s.port}"' in proxy.log.read_text() for s in servers):
                assert time.monotonic() < deadline, proxy.log.read_text()[-2000:]
                time.sleep(0.2)
        tls = ssl.create_default_context(cafile=ca)
        hung: list[str] = []
        ids = [f"route-{i}" for i in range(12)]
        for pid in ids:
            # Through the proxy's experimenter API (a CLI start per participant is slow on a busy machine).
            made = httpx.post(
                proxy.url + "/admin/api/participants",
                json={"id": pid},
                verify=tls,
                timeout=30,
                headers={"Authorization": f"Bearer {servers[0].admin_token}"},
            )
            assert made.status_code == 201, made.text
            link = made.json()["link"]
            p = Participant(pid, link)
            assert httpx.get(link, verify=tls, timeout=10).status_code == 200
            for _ in range(3):  # a reloaded page: a new key websocket each time
                with _key_socket(proxy, servers, p, tls, hung) as c:
                    c.wait_for(type="screen", screen="instructions")
        owners = {r[0]: r[1] for r in servers[0].query("SELECT participant_id, owner FROM leases")}
        assert set(owners) == set(ids)
        takeovers = [_metric(httpx.get(s.base_url + "/metrics").text, "hai_lease_takeovers_total") for s in servers]
        assert takeovers == [0.0, 0.0]  # no participant moved between the servers
        assert len(set(owners.values())) == 2  # both servers serve some (2 in 4,096 token draws put all on one)
        assert len(hung) <= 1, hung
    finally:
        proxy.stop()
        for srv in servers:
            srv.stop()
