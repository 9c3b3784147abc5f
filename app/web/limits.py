"""Caps on what a client may send: request bodies, and login attempts.

`BodyLimit` is pure ASGI, in front of everything: a request whose declared length is over
its cap gets 413 before a byte of the body is read, and one sent without a length
(chunked) is cut off with 413 as soon as it passes the cap, so no route ever buffers or
spools (multipart's temporary files) more than the cap. The routes have tighter caps of
their own (experimenter forms 64 KiB, the questionnaire `QUESTIONNAIRE_MAX_BYTES`).

`LoginLimiter` spaces out wrong experimenter tokens per client address, for the log-in
form and Bearer tokens alike (docs/RELIABILITY.md, Access).
"""

from __future__ import annotations

import time
from collections import OrderedDict

from starlette.requests import ClientDisconnect
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.web.netguard import address_key

#: Every request body. Nothing of ours takes more (the largest is an experimenter form).
MAX_BODY_BYTES = 256 * 1024
#: The participant's questionnaire: a few likert answers and free text (5000 characters).
QUESTIONNAIRE_MAX_BYTES = 32 * 1024


class _TooLarge(Exception):
    pass


class BodyLimit:
    def __init__(self, app: ASGIApp, limit: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.limit
        declared = None
        for k, v in scope.get("headers", ()):
            if k == b"content-length":
                declared = v
                break
        if declared is not None and (not declared.isdigit() or int(declared) > limit):
            await _refuse(send, 413 if declared.isdigit() else 400, limit)
            return
        seen = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > limit:
                    raise _TooLarge
            return msg

        async def tracking_send(msg: Message) -> None:
            nonlocal started
            if msg["type"] == "http.response.start":
                started = True
            await send(msg)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except _TooLarge:
            if not started:
                await _refuse(send, 413, limit)
        except ClientDisconnect:
            pass  # the body never came (the client left, or the body time-out closed it): no one to answer


async def _refuse(send: Send, status: int, limit: int) -> None:
    text = (f"request too large: at most {limit} bytes" if status == 413 else "invalid Content-Length").encode()
    await send({"type": "http.response.start", "status": status, "headers": [
        (b"content-type", b"text/plain; charset=utf-8"), (b"content-length", str(len(text)).encode()),
        (b"connection", b"close")]})  # fmt: skip
    await send({"type": "http.response.body", "body": text})


class LoginLimiter:
    """Wrong experimenter tokens, per source: each client address (an IPv6 /64 counts as
    one) may try `per_client` times a minute, 5 at once. Over it, that address's requests
    are refused (429) without the token being compared at all, so the address cannot test
    guesses past its limit (a 429/200 difference would tell it a right one).

    There is no limit over all addresses together: with one, wrong tokens from rotating
    addresses locked the right token out everywhere for as long as the attack lasted (13 of
    15 refused). The guesses an army of addresses can make are bounded by the token instead:
    a generated one is 256 random bits, and off loopback `check_bind` requires a chosen one
    of at least 16 characters. Behind a reverse proxy the address is the one its
    `X-Forwarded-For` names, and only when the request came from a trusted proxy
    (`trusted_proxies`); anyone else's header is ignored."""

    def __init__(self, per_client: float = 10.0, burst: int = 5) -> None:
        self.per_client = per_client / 60.0
        self.burst = float(burst)
        self._clients: OrderedDict[str, list[float]] = OrderedDict()

    def _level(self, bucket: list[float], now: float) -> float:
        bucket[0] = min(self.burst, bucket[0] + (now - bucket[1]) * self.per_client)
        bucket[1] = now
        return bucket[0]

    def allowed(self, client: str) -> bool:
        """May this client try a token now? (Does not spend: only a wrong token does.)"""
        b = self._clients.get(address_key(client))
        return b is None or self._level(b, time.monotonic()) >= 1.0

    def failed(self, client: str) -> None:
        now = time.monotonic()
        key = address_key(client)
        b = self._clients.pop(key, None) or [self.burst, now]
        self._clients[key] = b
        while len(self._clients) > 10_000:  # bounded memory under a spray of addresses
            self._clients.popitem(last=False)
        self._level(b, now)
        b[0] -= 1.0
