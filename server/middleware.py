"""Pure ASGI middleware: bearer-token auth and the request body size limit (both answer before the body)."""

from __future__ import annotations

import hmac

from starlette.datastructures import Headers
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .errors import error_response

__all__ = ["AuthMiddleware", "BodyLimitMiddleware"]

OPEN_PATHS = frozenset({"/healthz"})


class AuthMiddleware:
    """``Authorization: Bearer <token>`` on every path but ``/healthz``; 401 otherwise."""

    def __init__(self, app: ASGIApp, token: str) -> None:
        self.app, self.token = app, token.encode()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("path") in OPEN_PATHS:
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


class BodyLimitMiddleware:
    """Refuse bodies over ``max_bytes``: from Content-Length before reading anything, else while streaming."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app, self.max_bytes = app, max_bytes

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
        received = 0

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise BodyTooLarge(self.max_bytes)
            return message

        await self.app(scope, limited_receive, send)
