"""Pure ASGI middleware: trusted hosts, bearer-token auth, the request body limits (size, time) and ``HEAD``;
the first two answer before the body is read."""

from __future__ import annotations

import asyncio
import hmac
import re
from typing import Any
from urllib.parse import urlsplit

import anyio
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .errors import error_response

__all__ = ["AuthMiddleware", "BodyLimitMiddleware", "HeadMiddleware", "NoSniffMiddleware", "ShutdownMiddleware",
           "TrustedHostMiddleware", "host_allowed"]

OPEN_PATHS = frozenset({"/healthz"})


class AuthMiddleware:
    """``Authorization: Bearer <token>`` on every path but ``open_paths`` (``/healthz``); 401 otherwise."""

    def __init__(self, app: ASGIApp, token: str, open_paths: frozenset[str] = OPEN_PATHS) -> None:
        self.app, self.token, self.open_paths = app, token.encode(), open_paths

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("path") in self.open_paths:
            await self.app(scope, receive, send)
            return
        scheme, _, given = Headers(scope=scope).get("authorization", "").partition(" ")
        if scheme.lower() == "bearer" and hmac.compare_digest(given.strip().encode(), self.token):
            await self.app(scope, receive, send)
            return
        response = error_response(401, "unauthorized", "missing or wrong bearer token (Authorization: Bearer ...)",
                                  headers={"WWW-Authenticate": "Bearer"})
        await response(scope, receive, send)


class BodyTooLarge(HTTPException):
    """Raised from ``receive`` once a streamed body passes the limit (FastAPI re-raises HTTPExceptions)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body over {limit} bytes (CANONNAV_MAX_UPLOAD_BYTES)")


class BodyTimeout(HTTPException):
    """Raised from ``receive`` when the body has not arrived ``seconds`` after its first read (a trickle)."""

    def __init__(self, seconds: float) -> None:
        super().__init__(408, f"request body not complete within {seconds:g} s (CANONNAV_BODY_TIMEOUT_S)")


class BodyLimitMiddleware:
    """Refuse bodies over ``max_bytes``: from Content-Length before reading anything, else while streaming;
    and bodies that have not arrived in full ``timeout_s`` after the app first reads (408)."""

    def __init__(self, app: ASGIApp, max_bytes: int, timeout_s: float | None = None) -> None:
        self.app, self.max_bytes, self.timeout_s = app, max_bytes, timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = Headers(scope=scope).get("content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.max_bytes):
            status, code = (413, "payload_too_large") if declared.isdigit() else (400, "bad_request")
            response = error_response(status, code, f"Content-Length {declared[:20]!r}: over the limit of "
                                      f"{self.max_bytes} bytes (CANONNAV_MAX_UPLOAD_BYTES)"
                                      if status == 413 else f"invalid Content-Length {declared[:20]!r}")
            await response(scope, receive, send)
            return
        received, deadline, complete = 0, None, False

        async def limited_receive() -> Message:
            nonlocal received, deadline, complete
            if complete or self.timeout_s is None:
                message = await receive()
            else:
                deadline = deadline if deadline is not None else anyio.current_time() + self.timeout_s
                try:
                    with anyio.fail_after(max(deadline - anyio.current_time(), 0.0)):
                        message = await receive()
                except TimeoutError:
                    raise BodyTimeout(self.timeout_s) from None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                complete = not message.get("more_body", False)
                if received > self.max_bytes:
                    raise BodyTooLarge(self.max_bytes)
            return message

        await self.app(scope, limited_receive, send)


def host_allowed(host: str, allowed: list[str]) -> bool:
    """Whether a host name (no port; IPv6 without brackets) matches the allow-list ('*', '*.suffix', exact)."""
    host = host.lower().rstrip(".")
    for pattern in allowed:
        if pattern == "*" or host == pattern or (pattern.startswith("*.") and host.endswith(pattern[1:])):
            return True
    return False


_AUTHORITY = re.compile(r"(?:\[(?P<ip6>[0-9A-Fa-f:.]+)\]|(?P<name>[A-Za-z0-9._~-]+))(?::[0-9]{1,5})?")
"""RFC 9110's Host: a name, an IPv4 or a bracketed IPv6 address, and an optional port; nothing else."""


def _hostname(authority: str) -> str:
    """'example.com:8000' -> 'example.com', '[::1]:8000' -> '::1'; empty unless the whole value is one host and
    port (userinfo 'evil.example@127.0.0.1' and lists '127.0.0.1:80, evil.example' are not hosts)."""
    match = _AUTHORITY.fullmatch(authority)
    return "" if match is None else (match.group("ip6") or match.group("name")).lower()


def _origin_host(origin: str) -> str:
    """'https://example.com:8443' -> 'example.com'; '' for 'null' or what does not parse."""
    try:
        return _hostname(urlsplit(origin).netloc) if origin != "null" else ""
    except ValueError:
        return ""


class TrustedHostMiddleware:
    """DNS rebinding and cross-site requests: the ``Host`` header must name an allowed host (400), and so must
    a browser's ``Origin`` when it sends one (403; ``Origin: null`` too). Starlette's TrustedHostMiddleware
    checks the Host only and answers in plain text; this one checks both, in the service's JSON error format."""

    def __init__(self, app: ASGIApp, allowed: list[str]) -> None:
        self.app, self.allowed = app, [a.lower() for a in allowed]

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or "*" in self.allowed:
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        host = _hostname(headers.get("host", ""))
        if not host_allowed(host, self.allowed):
            response = error_response(400, "untrusted_host", f"Host {headers.get('host', '')[:100]!r} is not one "
                                      "of the trusted hosts (CANONNAV_TRUSTED_HOSTS)")
            await response(scope, receive, send)
            return
        origin = headers.get("origin")
        if origin is not None and not host_allowed(_origin_host(origin), self.allowed):
            response = error_response(403, "untrusted_origin", f"Origin {origin[:100]!r}: cross-site requests are "
                                      "refused (add the page's host to CANONNAV_TRUSTED_HOSTS)")
            await response(scope, receive, send)
            return
        await self.app(scope, receive, send)


class ShutdownMiddleware:
    """The end of a graceful shutdown: uvicorn cancels the requests still running after
    ``CANONNAV_SHUTDOWN_TIMEOUT_S`` (typically one still receiving its body), which it would answer with a 500
    and log with a traceback. Here such a request gets a 503 ``shutting_down`` (when nothing was sent yet) and its
    task ends quietly. A cancellation outside a shutdown propagates as usual."""

    def __init__(self, app: ASGIApp, state: Any) -> None:
        self.app, self.state = app, state

    def _shutting_down(self) -> bool:
        server = getattr(self.state, "uvicorn_server", None)
        return bool(server is not None and server.should_exit)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracking_send(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except asyncio.CancelledError:
            if not self._shutting_down():
                raise
            task = asyncio.current_task()
            if task is not None:
                task.uncancel()  # uvicorn cancels once; the 503 below must still be sent
            if not started:
                response = error_response(503, "shutting_down", "the service is shutting down; retry elsewhere or "
                                          "later", headers={"Connection": "close", "Retry-After": "1"})
                await response(scope, receive, send)


class NoSniffMiddleware:
    """``X-Content-Type-Options: nosniff`` on every response (the page's files already carry it): a browser never
    reads an API answer as another type than it says."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        async def send_nosniff(message: Message) -> None:  # any scope: only an HTTP response start is touched
            if message["type"] == "http.response.start":
                headers = [(k, v) for k, v in message.get("headers", []) if k.lower() != b"x-content-type-options"]
                message = {**message, "headers": [*headers, (b"x-content-type-options", b"nosniff")]}
            await send(message)

        await self.app(scope, receive, send_nosniff)


class HeadMiddleware:
    """``HEAD`` wherever ``GET`` answers (RFC 9110 9.3.2): the request is handled as a ``GET`` and sent with the
    same status and headers (``Content-Length`` included) and no body. FastAPI's routes answer ``GET`` only, so
    without this a ``HEAD /healthz`` (a load balancer's probe, ``curl -I``) is a 405. Like OPTIONS, HEAD is the
    framework's and not in the OpenAPI schema. A 405 lists ``HEAD`` in its ``Allow`` wherever it lists ``GET``."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        head = scope["method"] == "HEAD"

        async def send_head(message: Message) -> None:
            if message["type"] == "http.response.start" and message["status"] == 405:
                message = {**message, "headers": with_head_allowed(message.get("headers", []))}
            elif head and message["type"] in ("http.response.body", "http.response.pathsend"):
                message = {"type": "http.response.body", "body": b"", "more_body": message.get("more_body", False)}
            await send(message)

        if head:
            scope["method"] = "GET"  # in place, so the router matches the GET; restored for the metrics outside
        try:
            await self.app(scope, receive, send_head)
        finally:
            if head:
                scope["method"] = "HEAD"


def with_head_allowed(headers: list[tuple[bytes, bytes]]) -> list[tuple[bytes, bytes]]:
    """A 405's raw headers with ``HEAD`` added to an ``Allow`` that names ``GET`` and not ``HEAD``."""
    out = []
    for name, value in headers:
        methods = [m.strip() for m in value.decode("latin-1").split(",")]
        if name.lower() == b"allow" and "GET" in methods and "HEAD" not in methods:
            value = ", ".join([*methods, "HEAD"]).encode("latin-1")
        out.append((name, value))
    return out
