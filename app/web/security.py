"""Access control for the whole server: the experimenter's token, sessions, CSRF, and binding.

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
* Every HTTP response gets the security headers and a Content-Security-Policy
  (`app.web.csp`).
* Binding beyond loopback needs a token the experimenter chose: `app.settings.check_bind`,
  checked before the server is built.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import time
from pathlib import Path
from urllib.parse import urlsplit

from fastapi import HTTPException, Request

from app.settings import Settings, is_loopback_host, resolve_admin_token
from app.web.forms import FormBodyError, read_form

SESSION_COOKIE = "hai_admin"
SESSION_MAX_AGE = 12 * 3600  # one lab day; the experimenter logs in again the next morning
ADMIN_PREFIX = "/admin"
LOGIN_PATH = "/admin/login"

_UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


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


# A server restart logs every browser out (and forgets nothing it revoked).
_PROCESS_SECRET = secrets.token_bytes(32)
# Cookies logged out before they expired: value -> the time they would have expired.
_REVOKED: dict[str, float] = {}


def _session_key(settings: Settings) -> bytes:
    # Derived from the token: changing the token logs every browser out.
    return hashlib.sha256(b"hai-admin-session\0" + _PROCESS_SECRET + admin_token_value(settings).encode()).digest()


def revoke_session(value: str | None) -> None:
    """Log-out: this cookie is refused from now on, also if a copy of it is replayed."""
    if not value:
        return
    now = time.time()
    for v, until in list(_REVOKED.items()):
        if until < now:
            del _REVOKED[v]
    _REVOKED[value[:200]] = now + SESSION_MAX_AGE + 60


def make_session(settings: Settings, now: float | None = None) -> str:
    """The cookie value: issue time, a random nonce and their HMAC. It carries no secret itself.

    The nonce makes every login's cookie its own: without it, two logins in the same second
    got the same value, and logging one out (revocation is by value) logged out the other."""
    issued = str(int(time.time() if now is None else now))
    nonce = secrets.token_hex(8)
    mac = hmac.new(_session_key(settings), f"{issued}.{nonce}".encode(), hashlib.sha256).hexdigest()
    return f"{issued}.{nonce}.{mac}"


def is_valid_session(settings: Settings, value: str | None, now: float | None = None) -> bool:
    if not value or len(value) > 200 or value in _REVOKED:
        return False
    issued, _, rest = value.partition(".")
    nonce, _, mac = rest.partition(".")
    if not issued.isdigit() or not nonce or not mac:
        return False
    age = (time.time() if now is None else now) - int(issued)
    if not -60 <= age <= SESSION_MAX_AGE:  # a minute of clock skew is fine
        return False
    expected = hmac.new(_session_key(settings), f"{issued}.{nonce}".encode(), hashlib.sha256).hexdigest()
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
    return is_loopback_host(peer) and request.headers.get("x-forwarded-proto", "").lower() == "https"


def same_origin(request: Request) -> bool:
    """Origin (or, without one, Referer) names this server: the Host it was sent to, the
    host a loopback reverse proxy forwarded (X-Forwarded-Host), or the configured base_url."""
    settings: Settings = request.app.state.settings
    hosts = {(request.headers.get("host") or "").strip().lower()}
    if is_loopback_host(_peer(request)):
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


def check_token_attempt(request: Request, token: str) -> bool:
    """An experimenter token from a client (Bearer, log-in form, ?token=), under the login
    rate limit: 429 while this address has guessed wrong too often."""
    limiter = request.app.state.login_limiter
    client = _peer(request) or "unknown"
    if not limiter.allowed(client):
        raise HTTPException(429, "too many wrong experimenter tokens: wait a minute and try again", headers={"Retry-After": "60"})
    if is_admin_token(request.app.state.settings, token):
        return True
    limiter.failed(client)
    return False


async def require_admin(request: Request) -> None:
    """FastAPI dependency for every experimenter page, API and download."""
    bearer = _bearer(request)
    if bearer is not None:
        if not check_token_attempt(request, bearer):
            raise NotAdmin(wants_html(request))
    elif not is_valid_session(request.app.state.settings, request.cookies.get(SESSION_COOKIE)):
        raise NotAdmin(wants_html(request))
    if request.method in _UNSAFE_METHODS and _bearer(request) is None:
        await _check_csrf(request)


async def _check_csrf(request: Request) -> None:
    # Cookie-authenticated writes must come from our own pages.
    if foreign_origin(request):
        raise HTTPException(403, "cross-site request refused: the form must be sent from this server's own page")
    sent = request.headers.get("x-csrf-token")
    if sent is None and request.headers.get("content-type", "").startswith("application/x-www-form-urlencoded"):
        try:
            sent = (await read_form(request)).get("csrf")
        except FormBodyError as e:
            raise HTTPException(e.status, e.message) from None
    expected = request_csrf_token(request)
    if not sent or not expected or not hmac.compare_digest(sent.encode("utf-8", "replace"), expected.encode()):
        raise HTTPException(
            403,
            "the form was not sent from this server's page, or your log-in has expired: reload the page and send the form again",
        )


# --- binding ---------------------------------------------------------------------------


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
