"""Access and hardening against the real server (`server` fixture: `hai serve` on loopback)."""

from __future__ import annotations

import hmac
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect as ws_connect

from admin_helpers import bearer, csrf, login, participant_ids, post_form
from app.settings import Settings, UnsafeBindError, check_bind
from app.web import admin, admin_api
from app.web.csp import STRICT_CSP, viser_page_csp
from app.web.security import (
    SESSION_MAX_AGE,
    is_admin_token,
    is_valid_session,
    make_session,
    revoke_session,
    safe_next,
)

PUBLIC_ADMIN_PATHS = {"/admin/login", "/admin/logout"}


def _admin_routes() -> list[tuple[str, str]]:
    """Every (method, path) the experimenter routers serve (pages and API), with a real-looking ID."""
    out = []
    for route in [*admin.router.routes, *admin_api.router.routes]:
        path = route.path.replace("{pid}", "P-sec")  # type: ignore[attr-defined]
        if path in PUBLIC_ADMIN_PATHS:
            continue
        for method in sorted(route.methods - {"HEAD"}):  # type: ignore[attr-defined]
            out.append((method, path))
    return out


def test_the_router_has_the_pages_we_check() -> None:
    # Guards the enumeration below: if routes move, this list must not silently go empty.
    paths = {p for _, p in _admin_routes()}
    assert {"/admin", "/admin/participants/new", "/admin/export.zip", "/admin/api/participants", "/admin/monitor/P-sec"} <= paths


def test_every_admin_route_needs_the_experimenter_token(server) -> None:
    routes = _admin_routes() + [("GET", "/api/runtime/stats"), ("POST", "/api/runtime/stats/reset")]
    with httpx.Client(base_url=server.base_url, timeout=30) as anon:
        for method, path in routes:
            r = anon.request(method, path)
            assert r.status_code == 401, (method, path, r.status_code)
            assert "experimenter token required" in r.json()["detail"]
            # A browser asking for a page is sent to the log-in form instead.
            r = anon.request(method, path, headers={"accept": "text/html"})
            if not path.startswith("/admin/api/") and path.startswith("/admin"):
                assert r.status_code == 303 and r.headers["location"].startswith("/admin/login?next="), (method, path)
            for wrong in (
                b"Bearer wrong",
                f"Bearer {server.admin_token}x".encode(),
                f"Bearer {server.admin_token[:-1]}".encode(),
                b"Bearer",
                "Bearer ä€".encode(),
                f"Basic {server.admin_token}".encode(),
            ):
                r = anon.request(method, path, headers={"authorization": wrong})
                assert r.status_code == 401, (method, path, wrong)
    with bearer(server.base_url, server.admin_token) as c:
        assert c.get("/admin/api/participants").status_code == 200
        assert c.get("/admin/export.zip").status_code == 200


def test_a_participant_token_opens_only_its_own_things(server) -> None:
    with bearer(server.base_url, server.admin_token) as api:
        a = api.post("/admin/api/participants", json={"id": "P-tok-a"}).json()
        b = api.post("/admin/api/participants", json={"id": "P-tok-b"}).json()
    tok_a = a["link"].rsplit("/", 1)[1]
    tok_b = b["link"].rsplit("/", 1)[1]
    assert tok_a != tok_b and len(tok_a) >= 32
    with httpx.Client(base_url=server.base_url, timeout=30) as anon:
        assert anon.get(f"/p/{tok_a}").status_code == 200
        assert anon.get(f"/p/{tok_a}x").status_code == 404
        assert anon.get(f"/p/{tok_a[:-2]}").status_code == 404
        # A participant token is no experimenter credential, as header or cookie.
        assert anon.get("/admin/api/participants", headers={"authorization": f"Bearer {tok_a}"}).status_code == 401
    with httpx.Client(base_url=server.base_url, timeout=30, cookies={"hai_admin": tok_a}) as forged:
        assert forged.get("/admin/api/participants").status_code == 401
    with httpx.Client(base_url=server.base_url, timeout=30) as anon:
        assert anon.get("/api/runtime/stats", headers={"authorization": f"Bearer {tok_a}"}).status_code == 401
    ws_base = server.base_url.replace("http://", "ws://")
    # Nor does it open the experimenter's viser view, or a websocket under a near-miss token.
    for path in (f"/viser?token={tok_a}", f"/p/{tok_a[:-1]}/ws", f"/p/{tok_a}x/viser"):
        with pytest.raises(InvalidStatus) as e:
            ws_connect(ws_base + path, open_timeout=10)
        assert e.value.response.status_code == 403, path
    # Its own key websocket opens.
    with ws_connect(ws_base + f"/p/{tok_b}/ws", open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=10))["type"] in ("screen", "view")


def test_login_sets_a_strict_http_only_cookie_and_secure_behind_https(server) -> None:
    with httpx.Client(base_url=server.base_url, timeout=30) as c:
        r = c.post("/admin/login", data={"token": server.admin_token, "next": "/admin"}, headers={"origin": "null"})
        assert r.status_code == 303 and r.headers["location"] == "/admin"
        cookie = r.headers["set-cookie"]
        assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "Path=/admin" in cookie
        assert "Secure" not in cookie  # plain http on loopback: a Secure cookie would never come back
        assert server.admin_token not in cookie  # the cookie carries a MAC, not the token
        r = c.post(
            "/admin/login",
            data={"token": server.admin_token},
            headers={"origin": "null", "x-forwarded-proto": "https"},
        )
        assert r.status_code == 303 and "Secure" in r.headers["set-cookie"]


def test_login_refuses_wrong_tokens_foreign_origins_and_open_redirects(server) -> None:
    with httpx.Client(base_url=server.base_url, timeout=30) as c:
        r = c.post("/admin/login", data={"token": "nope"}, headers={"origin": "null"})
        assert r.status_code == 401 and "wrong token" in r.text and "hai_admin" not in r.headers.get("set-cookie", "")
        r = c.post("/admin/login", data={"token": server.admin_token}, headers={"origin": "https://evil.example"})
        assert r.status_code == 403 and "hai_admin" not in r.headers.get("set-cookie", "")
        r = c.post("/admin/login", data={"token": server.admin_token, "next": "//evil.example/x"}, headers={"origin": "null"})
        assert r.status_code == 303 and r.headers["location"] == "/admin"
    assert safe_next("/admin/monitor/P1") == "/admin/monitor/P1"
    for bad in ("https://evil.example/admin", "//evil.example", "/admin\\@evil", "/p/x", "", None):
        assert safe_next(bad) == "/admin"


def test_forms_need_the_csrf_token_and_refuse_foreign_origins(server) -> None:
    c = login(server.base_url, server.admin_token)
    token = csrf(c)
    before = participant_ids(server.data_dir)
    # No token (what a forged cross-site form would send even if the cookie came along).
    r = c.post("/admin/participants", data={"id": "P-csrf-1"}, headers={"origin": "null"})
    assert r.status_code == 403 and "reload the page" in r.text
    # A token from another session does not count.
    r = c.post("/admin/participants", data={"id": "P-csrf-1", "csrf": "0" * 64}, headers={"origin": "null"})
    assert r.status_code == 403
    # The right token from a foreign origin.
    r = c.post("/admin/participants", data={"id": "P-csrf-1", "csrf": token}, headers={"origin": "https://evil.example"})
    assert r.status_code == 403 and "cross-site" in r.text
    r = c.post("/admin/participants/P-csrf-1/withdraw", data={"confirm": "P-csrf-1"}, headers={"origin": "null"})
    assert r.status_code in (403, 404)
    assert participant_ids(server.data_dir) == before
    # Our own page's form: Origin null (Referrer-Policy no-referrer) plus the token.
    r = post_form(c, "/admin/participants", {"id": "P-csrf-1"}, token)
    assert r.status_code == 303 and r.headers["location"].startswith("/admin/participants/P-csrf-1")
    assert "P-csrf-1" in participant_ids(server.data_dir)
    # After logging out, the old token is worthless.
    assert post_form(c, "/admin/logout", {}, token).status_code == 303
    r = c.post("/admin/participants", data={"id": "P-csrf-2", "csrf": token}, headers={"origin": "null"})
    assert r.status_code in (303, 401) and "P-csrf-2" not in participant_ids(server.data_dir)
    c.close()


HEADERS = {
    "x-frame-options": "DENY",
    "x-content-type-options": "nosniff",
    "referrer-policy": "no-referrer",
}


def test_security_headers_on_every_kind_of_response(server) -> None:
    with bearer(server.base_url, server.admin_token) as api:
        rec = api.post("/admin/api/participants", json={"id": "P-hdr"}).json()
    ppath = "/p/" + rec["link"].rsplit("/", 1)[1]
    c = login(server.base_url, server.admin_token)
    anon = httpx.Client(base_url=server.base_url, timeout=30)
    responses = {
        "login": anon.get("/admin/login"),
        "401": anon.get("/admin/api/participants"),
        "404": anon.get("/p/unknown-token"),
        "static": anon.get("/static/admin.css"),
        "health": anon.get("/healthz"),
        "admin page": c.get("/admin"),
        "monitor": c.get("/admin/monitor/P-hdr"),
        "export": c.get("/admin/export.zip"),
        "participant page": anon.get(ppath),
    }
    for name, r in responses.items():
        for k, v in HEADERS.items():
            assert r.headers.get(k) == v, (name, k, r.headers.get(k))
        csp = r.headers.get("content-security-policy", "")
        assert "frame-ancestors 'none'" in csp and "object-src 'none'" in csp and "base-uri 'none'" in csp, name
        # The participant's 3D page is ours: as strict as every other page, no inline script.
        assert csp == STRICT_CSP, name
        assert "unsafe" not in csp
    for name in ("admin page", "monitor", "export", "401"):
        assert responses[name].headers.get("cache-control") == "no-store", name
    assert responses["admin page"].status_code == 200, (
        responses["admin page"].status_code,
        responses["admin page"].headers.get("location"),
    )
    c.close()
    anon.close()


def test_the_replay_player_alone_allows_what_viser_needs() -> None:
    csp = viser_page_csp("'self'")
    script_src = re.search(r"script-src ([^;]*)", csp).group(1)
    assert "'unsafe-inline'" not in script_src and script_src.count("'sha256-") == 2
    assert "unsafe" not in STRICT_CSP and "frame-ancestors 'self'" in csp


def test_token_comparison_is_exact_and_constant_time(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    s = Settings(data=tmp_path, admin_token="correct-horse-battery-staple")
    calls = []
    real = hmac.compare_digest

    def spy(a: bytes, b: bytes) -> bool:
        calls.append((type(a), type(b)))
        return real(a, b)

    monkeypatch.setattr(hmac, "compare_digest", spy)
    assert is_admin_token(s, "correct-horse-battery-staple")
    assert not is_admin_token(s, "correct-horse-battery-stapl")
    assert not is_admin_token(s, "correct-horse-battery-staple ")
    assert not is_admin_token(s, "ÇÖRRECT\udcff")  # non-ASCII and a lone surrogate must not raise
    assert not is_admin_token(s, "")
    assert not is_admin_token(s, None)
    assert len(calls) == 4 and all(t == (bytes, bytes) for t in calls)


def test_generated_token_is_used_when_none_is_set(tmp_path: Path) -> None:
    s = Settings(data=tmp_path)
    token = (tmp_path / "admin_token").read_text().strip() if (tmp_path / "admin_token").exists() else None
    assert token is None
    assert not is_admin_token(s, "guess")
    token = (tmp_path / "admin_token").read_text().strip()
    assert len(token) >= 22 and is_admin_token(s, token)


def test_session_cookie_expires_and_cannot_be_forged(tmp_path: Path) -> None:
    s = Settings(data=tmp_path, admin_token="a-long-enough-token-123")
    other = Settings(data=tmp_path, admin_token="another-long-token-456")
    now = time.time()
    v = make_session(s, now)
    assert is_valid_session(s, v, now + 10)
    assert not is_valid_session(s, v, now + SESSION_MAX_AGE + 1)
    assert not is_valid_session(other, v, now)  # changing the token logs everybody out
    issued, nonce, mac = v.split(".")
    assert not is_valid_session(s, f"{int(issued) + 1}.{nonce}.{mac}", now)
    assert not is_valid_session(s, f"{issued}.{nonce[::-1]}.{mac}", now)
    assert not is_valid_session(s, f"{issued}.{nonce}.{mac[:-1]}0" if mac[-1] != "0" else f"{issued}.{nonce}.{mac[:-1]}1", now)
    # Two logins in the same second are two sessions: logging one out leaves the other.
    w = make_session(s, now)
    assert w != v
    revoke_session(v)
    assert not is_valid_session(s, v, now) and is_valid_session(s, w, now)
    for junk in ("", ".", "abc", "1.", ".abc", "x" * 500, "１２.ab"):
        assert not is_valid_session(s, junk, now)


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.2", "localhost", "::1", "[::1]"])
def test_check_bind_allows_loopback_without_a_token(host: str, tmp_path: Path) -> None:
    check_bind(Settings(data=tmp_path, host=host))


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "", "192.168.1.20", "lab.example.org"])
def test_check_bind_refuses_other_addresses_without_a_set_token(host: str, tmp_path: Path) -> None:
    with pytest.raises(UnsafeBindError, match="no admin token was set. Set HAI_ADMIN_TOKEN"):
        check_bind(Settings(data=tmp_path, host=host))
    # A token file generated on an earlier loopback run does not count as set.
    (tmp_path / "admin_token").write_text("x" * 43)
    with pytest.raises(UnsafeBindError):
        check_bind(Settings(data=tmp_path, host=host))
    with pytest.raises(UnsafeBindError, match="at least 16"):
        check_bind(Settings(data=tmp_path, host=host, admin_token="short"))
    check_bind(Settings(data=tmp_path, host=host, admin_token="a" * 16))


def test_hai_serve_refuses_to_listen_on_all_interfaces_without_a_token(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAI_")}
    hai = Path(sys.executable).parent / "hai"
    p = subprocess.run(
        [str(hai), "serve", "--host", "0.0.0.0", "--port", "0", "--data", str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode != 0
    assert "refusing to listen on 0.0.0.0" in p.stderr and "HAI_ADMIN_TOKEN" in p.stderr
    assert not (tmp_path / "hai.sqlite3").exists()  # refused before touching the data
