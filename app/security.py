"""Access control and browser hardening for the whole server.

* The experimenter proves themself with the admin token: once, on the login form (which
  sets a signed, http-only, SameSite=Strict session cookie) or on every request as
  ``Authorization: Bearer <token>`` (scripts, curl). Tokens are compared with
  ``hmac.compare_digest`` so the comparison time says nothing about the token.
* State-changing requests that rely on the cookie must carry the session's CSRF token
  (a hidden form field, or the X-CSRF-Token header) and must not come from a foreign
  Origin. SameSite=Strict already keeps other sites' forms from carrying the cookie; the
  token covers browsers that get SameSite wrong. (An Origin check alone does not work
  here: with Referrer-Policy no-referrer, browsers send ``Origin: null`` and no Referer
  on form posts, even to the same origin.)
* Every HTTP response gets the security headers; the Content-Security-Policy is strict
  everywhere except on the participant page, whose viser client needs a few more
  sources (see ``viser_page_csp``).
* ``check_bind`` refuses to expose the server beyond loopback without a token the
  experimenter chose.
"""

from __future__ import annotations

import base64
import functools
import hashlib
import hmac
import html
import ipaddress
import re
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from fastapi import FastAPI, HTTPException, Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.settings import Settings, resolve_admin_token

SESSION_COOKIE = "hai_admin"
SESSION_MAX_AGE = 12 * 3600  # one lab day; the experimenter logs in again the next morning
MIN_EXPOSED_TOKEN_LENGTH = 16
ADMIN_PREFIX = "/admin"
LOGIN_PATH = "/admin/login"
# The participant page /p/{token} serves viser's client; only it gets the looser policy
# (its questionnaire and end pages under /p/{token}/... are ours and stay strict).
VISER_PAGE_RE = re.compile(r"^/p/[^/]+/?$")

_UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


class UnsafeBindError(RuntimeError):
    """The settings would expose the server without a token the experimenter set."""


# --- the token -------------------------------------------------------------------------


# Per data folder: the token file is written once and does not change while we run.
_FILE_TOKENS: dict[Path, str] = {}


def admin_token_value(settings: Settings) -> str:
    """The token in force: HAI_ADMIN_TOKEN (or config), else the one kept in the data folder."""
    if settings.admin_token is not None and settings.admin_token.get_secret_value():
        return settings.admin_token.get_secret_value()
    key = settings.data.resolve()
    if key not in _FILE_TOKENS:
        _FILE_TOKENS[key] = resolve_admin_token(settings).value
    return _FILE_TOKENS[key]


def is_admin_token(settings: Settings, token: str | None) -> bool:
    """True iff `token` is the experimenter token (constant-time comparison)."""
    if not token or not isinstance(token, str):
        return False
    expected = admin_token_value(settings)
    # compare_digest needs equal types; encode so that non-ASCII input cannot raise.
    return hmac.compare_digest(token.encode("utf-8", "surrogatepass"), expected.encode("utf-8"))


def _session_key(settings: Settings) -> bytes:
    # Derived from the token: changing the token logs every browser out.
    return hashlib.sha256(b"hai-admin-session\0" + admin_token_value(settings).encode()).digest()


def make_session(settings: Settings, now: float | None = None) -> str:
    """The cookie value: issue time and its HMAC. It carries no secret itself."""
    issued = str(int(time.time() if now is None else now))
    mac = hmac.new(_session_key(settings), issued.encode(), hashlib.sha256).hexdigest()
    return f"{issued}.{mac}"


def is_valid_session(settings: Settings, value: str | None, now: float | None = None) -> bool:
    if not value or len(value) > 200:
        return False
    issued, _, mac = value.partition(".")
    if not issued.isdigit() or not mac:
        return False
    age = (time.time() if now is None else now) - int(issued)
    if not -60 <= age <= SESSION_MAX_AGE:  # a minute of clock skew is fine
        return False
    expected = hmac.new(_session_key(settings), issued.encode(), hashlib.sha256).hexdigest()
    return hmac.compare_digest(mac.encode("ascii", "replace"), expected.encode("ascii"))


def csrf_token(settings: Settings, session: str) -> str:
    """The CSRF token of one session cookie: only our own pages can read it (same-origin)."""
    return hmac.new(_session_key(settings), b"csrf\0" + session.encode(), hashlib.sha256).hexdigest()


def request_csrf_token(request: Request) -> str:
    """For templates: the token of this request's session ('' without one)."""
    session = request.cookies.get(SESSION_COOKIE)
    if not session or not is_valid_session(request.app.state.settings, session):
        return ""
    return csrf_token(request.app.state.settings, session)


def _bearer(request: Request) -> str | None:
    auth = request.headers.get("authorization", "")
    scheme, _, value = auth.partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


def request_is_admin(request: Request) -> bool:
    settings: Settings = request.app.state.settings
    bearer = _bearer(request)
    if bearer is not None:
        return is_admin_token(settings, bearer)
    return is_valid_session(settings, request.cookies.get(SESSION_COOKIE))


def is_https(request: Request) -> bool:
    """Served over HTTPS, directly or behind a proxy that says so.

    uvicorn rewrites the scheme from X-Forwarded-Proto for trusted proxies
    (--forwarded-allow-ips, loopback by default); the header is also honoured from a
    loopback peer in case the server runs without uvicorn's proxy support.
    """
    if request.url.scheme == "https":
        return True
    peer = request.client.host if request.client else ""
    return _is_loopback_host(peer) and request.headers.get("x-forwarded-proto", "").lower() == "https"


def same_origin(request: Request) -> bool:
    """Origin (or, without one, Referer) names this server: the Host it was sent to, the
    host a loopback reverse proxy forwarded (X-Forwarded-Host), or the configured base_url."""
    settings: Settings = request.app.state.settings
    hosts = {(request.headers.get("host") or "").strip().lower()}
    if _is_loopback_host(_peer(request)):
        hosts |= {h.strip().lower() for h in request.headers.get("x-forwarded-host", "").split(",")}
    if settings.base_url:
        hosts.add(urlsplit(settings.base_url).netloc.lower())
    hosts.discard("")
    source = request.headers.get("origin")
    if source is None or source == "null":
        source = request.headers.get("referer")
    if not source:
        return False
    try:
        netloc = urlsplit(source).netloc.lower()
    except ValueError:
        return False
    return netloc in hosts


def _peer(request: Request) -> str:
    return request.client.host if request.client else ""


class NotAdmin(Exception):
    """Raised by `require_admin`; turned into a redirect to the login page or a 401."""

    def __init__(self, wants_html: bool) -> None:
        self.wants_html = wants_html


def wants_html(request: Request) -> bool:
    return "text/html" in request.headers.get("accept", "") and not request.url.path.startswith("/admin/api/")


def foreign_origin(request: Request) -> bool:
    """An Origin header names another site ('null' and a missing one do not count)."""
    origin = request.headers.get("origin")
    return origin not in (None, "null") and not same_origin(request)


async def require_admin(request: Request) -> None:
    """FastAPI dependency for every experimenter page, API and download."""
    if not request_is_admin(request):
        raise NotAdmin(wants_html(request))
    if request.method in _UNSAFE_METHODS and _bearer(request) is None:
        await _check_csrf(request)


async def _check_csrf(request: Request) -> None:
    # Cookie-authenticated writes must come from our own pages.
    if foreign_origin(request):
        raise HTTPException(403, "cross-site request refused: the form must be sent from this server's own page")
    sent = request.headers.get("x-csrf-token")
    if sent is None and request.headers.get("content-type", "").startswith("application/x-www-form-urlencoded"):
        from app.forms import FormBodyError, read_form

        try:
            sent = (await read_form(request)).get("csrf")
        except FormBodyError as e:
            raise HTTPException(e.status, e.message) from None
    expected = request_csrf_token(request)
    if not sent or not expected or not hmac.compare_digest(sent.encode("utf-8", "replace"), expected.encode()):
        raise HTTPException(
            403,
            "the form was not sent from this server's page, or your log-in has expired: "
            "reload the page and send the form again",
        )


# --- binding ---------------------------------------------------------------------------


def _is_loopback_host(host: str) -> bool:
    h = host.strip().strip("[]").lower()
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def check_bind(settings: Settings) -> None:
    """Refuse to listen beyond loopback unless the experimenter set a real token.

    A token generated into the data folder is fine on 127.0.0.1 (only this machine can
    reach the server), but on a network the experimenter must have chosen it and know it.
    """
    if _is_loopback_host(settings.host):
        return
    token = settings.admin_token.get_secret_value() if settings.admin_token is not None else ""
    where = settings.host or "all interfaces"
    if not token:
        raise UnsafeBindError(
            f"refusing to listen on {where}: other machines could reach the experimenter pages, "
            "but no admin token was set. Set HAI_ADMIN_TOKEN (e.g. `export HAI_ADMIN_TOKEN=$(python -c "
            "'import secrets; print(secrets.token_urlsafe(32))')`), or bind to 127.0.0.1 and put an "
            "HTTPS reverse proxy in front (docs/RELIABILITY.md, Access)."
        )
    if len(token) < MIN_EXPOSED_TOKEN_LENGTH:
        raise UnsafeBindError(
            f"refusing to listen on {where}: HAI_ADMIN_TOKEN has {len(token)} characters, "
            f"at least {MIN_EXPOSED_TOKEN_LENGTH} are needed on a network (use a random one)."
        )


# --- Content-Security-Policy -----------------------------------------------------------

_COMMON = {
    "base-uri": "'none'",
    "object-src": "'none'",
    "frame-ancestors": "'none'",
    "form-action": "'self'",
}

# Our own pages (experimenter pages, login, questionnaire, ...): no inline script at all.
STRICT_CSP = "; ".join(
    f"{k} {v}"
    for k, v in {
        "default-src": "'none'",
        "script-src": "'self'",
        "style-src": "'self'",
        "img-src": "'self' data:",
        "connect-src": "'self'",
        "font-src": "'self'",
        "manifest-src": "'self'",
        **_COMMON,
    }.items()
)


def _sha256(data: bytes) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(data).digest()).decode() + "'"


def _viser_index() -> Path:
    import viser

    return Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"


@functools.lru_cache(maxsize=1)
def viser_script_hashes() -> tuple[str, ...]:
    """Hashes of the two inline scripts the viser client runs.

    viser ships one HTML file whose inline loader decompresses (zstd) the app and
    inserts it as an inline <script type=module>. Allowing exactly these two by hash
    keeps 'unsafe-inline' out of the policy. An unexpected layout (a new viser version)
    raises, so the problem shows at start-up rather than as a blank participant page.
    """
    import zstandard  # a dependency of viser

    text = _viser_index().read_text(encoding="utf-8")
    m = re.search(r'<script data-p="([^"]*)" data-ss="(\d+)" data-cs="(\d+)">(.*?)</script>', text, re.S)
    if m is None:
        raise RuntimeError(f"{_viser_index()}: viser's loader script not found; update app/security.py")
    payload, ss, cs, loader = html.unescape(m.group(1)), int(m.group(2)), int(m.group(3)), m.group(4)
    raw = zstandard.ZstdDecompressor().decompress(_base88(payload), max_output_size=ss + cs)
    return _sha256(loader.encode("utf-8")), _sha256(raw[ss : ss + cs])


_B88 = "!#$%()*+,-./0123456789:;=?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[\\]^_abcdefghijklmnopqrstuvwxyz{|}~"
_B88_INDEX = {c: i for i, c in enumerate(_B88)}


def _base88(text: str) -> bytes:
    # The inverse of viser's build step, mirroring `de` in its loader: 5 chars -> 4 bytes.
    out = bytearray()
    full = len(text) - len(text) % 5
    for i in range(0, full, 5):
        v = 0
        for ch in text[i : i + 5]:
            v = v * 88 + _B88_INDEX[ch]
        out += v.to_bytes(4, "big")
    rest = text[full:]
    if rest:
        v = 0
        for ch in rest:
            v = v * 88 + _B88_INDEX[ch]
        out += v.to_bytes(len(rest) - 1, "big")
    return bytes(out)


@functools.lru_cache(maxsize=1)
def viser_page_csp() -> str:
    """The participant page's policy: as strict as viser 1.x's client allows.

    Measured in Chromium (docs/RELIABILITY.md, Access): the client needs
    - its two inline scripts (allowed by hash, no 'unsafe-inline' for scripts);
    - 'wasm-unsafe-eval' for its zstd and splat-sorter WebAssembly;
    - 'unsafe-eval': the Emscripten glue of the splat sorter, instantiated at start-up,
      builds functions with Function(), and so does viser's run_javascript;
    - inline styles (the app inserts its CSS as a <style> element, React sets style=);
    - data: for fetch (the WebAssembly and its HDR environment come as data: URLs),
      blob:/data: for its workers (the websocket runs in one) and images;
    - websockets to its own origin only ('self' covers ws:/wss: of the same host).
    """
    scripts = " ".join(("'self'", *viser_script_hashes(), "'wasm-unsafe-eval'", "'unsafe-eval'"))
    return "; ".join(
        f"{k} {v}"
        for k, v in {
            "default-src": "'self'",
            "script-src": scripts,
            "style-src": "'self' 'unsafe-inline'",
            "img-src": "'self' data: blob:",
            "font-src": "'self' data:",
            "connect-src": "'self' data: blob:",
            "worker-src": "'self' blob: data:",
            "media-src": "'self' data: blob:",
            **_COMMON,
        }.items()
    )


def csp_for_path(path: str, status: int = 200, content_type: bytes = b"text/html") -> str:
    """The looser policy only for what can be the viser page: a 200 HTML answer on /p/{token}."""
    if status == 200 and content_type.startswith(b"text/html") and VISER_PAGE_RE.match(path):
        return viser_page_csp()
    return STRICT_CSP


# --- headers middleware ----------------------------------------------------------------

_STATIC_HEADERS: tuple[tuple[bytes, bytes], ...] = (
    (b"x-frame-options", b"DENY"),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=(), payment=(), usb=()"),
)


class SecurityHeadersMiddleware:
    """Pure ASGI (no buffering): adds the headers to every HTTP response start.

    A header the route set itself wins, so a route can tighten its own policy.
    Experimenter pages are never cached: they show personal data.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path: str = scope.get("path", "")
        https = scope.get("scheme") == "https"

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {k.lower() for k, _ in headers}
                ctype = next((v for k, v in headers if k.lower() == b"content-type"), b"")
                csp = csp_for_path(path, message.get("status", 200), ctype)
                extra = [(b"content-security-policy", csp.encode()), *_STATIC_HEADERS]
                if path.startswith(ADMIN_PREFIX):
                    extra.append((b"cache-control", b"no-store"))
                if https:
                    extra.append((b"strict-transport-security", b"max-age=31536000"))
                headers += [(k, v) for k, v in extra if k not in present]
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)


def install_security(app: FastAPI, settings: Settings) -> None:
    """Add the header middleware and the handler that sends non-experimenters to the login page.

    Also computes the viser hashes now: a viser whose page we cannot parse fails at start-up.
    """
    from fastapi.exception_handlers import http_exception_handler
    from fastapi.responses import JSONResponse, RedirectResponse
    from starlette.exceptions import HTTPException as StarletteHTTPException

    viser_page_csp()
    app.add_middleware(SecurityHeadersMiddleware)

    @app.exception_handler(NotAdmin)
    async def _not_admin(request: Request, exc: NotAdmin) -> Any:
        if exc.wants_html:
            from urllib.parse import quote

            target = request.url.path if request.method == "GET" else ADMIN_PREFIX
            return RedirectResponse(f"{LOGIN_PATH}?next={quote(target)}", status_code=303)
        return JSONResponse(
            {"detail": "experimenter token required: log in at /admin/login or send 'Authorization: Bearer <token>'"},
            status_code=401,
            headers={"WWW-Authenticate": "Bearer"},
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> Any:
        # Experimenter pages show errors as a page with a way back; APIs keep JSON.
        if request.url.path.startswith(ADMIN_PREFIX) and wants_html(request) and exc.status_code >= 400:
            from app.routers.admin import error_page

            titles = {403: "Refused", 404: "Not found", 405: "Not allowed", 413: "Too large", 422: "Invalid request"}
            detail = exc.detail if isinstance(exc.detail, str) else "The request was refused."
            return error_page(request, exc.status_code, titles.get(exc.status_code, "Error"), detail)
        return await http_exception_handler(request, exc)


def safe_next(target: str | None) -> str:
    """Where to go after login: only our own admin pages (no open redirect)."""
    if (
        target
        and len(target) <= 512
        and target.startswith(ADMIN_PREFIX)
        and not target.startswith("//")
        and "\\" not in target
        and all(32 <= ord(ch) != 127 for ch in target)
    ):
        parts = urlsplit(target)
        if not parts.scheme and not parts.netloc:
            return target
    return ADMIN_PREFIX
