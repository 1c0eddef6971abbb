"""Every error the service sends is JSON ``{error, detail, field, fields}``; client mistakes are 4xx, never 500.

``error`` is a stable machine-readable code, ``detail`` a human sentence quoting the bad value,
``field`` the request field at fault (``null`` when it is the request as a whole), ``fields`` every request
field at fault: a request missing several fields names them all (``field`` is the first, as before ``fields``
was added); ``[field]`` for one, ``[]`` for none.
"""

from __future__ import annotations

import email.message
import logging
from collections.abc import Callable, Coroutine, Mapping
from typing import Any

from fastapi import FastAPI, Request, Response, params
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

__all__ = ["ERROR_RESPONSES", "ApiError", "ErrorResponse", "MediaTypeRoute", "error_response",
           "install_error_handlers"]

log = logging.getLogger(__name__)

STATUS_CODES = {400: "bad_request", 401: "unauthorized", 404: "not_found", 405: "method_not_allowed",
                408: "request_timeout", 409: "conflict", 413: "payload_too_large", 415: "unsupported_media_type",
                422: "invalid_field", 503: "unavailable"}
"""Default ``error`` code per HTTP status (routes raise more specific ones)."""


class ErrorResponse(BaseModel):
    """The body of every 4xx/5xx response."""

    error: str = Field(description="machine-readable code, e.g. invalid_field, payload_too_large, overloaded")
    detail: str = Field(description="what was wrong, quoting the offending value")
    field: str | None = Field(None, description="the request field at fault (the first, when several are), or null")
    fields: list[str] = Field(default_factory=list, description="every request field at fault, in the request "
                              "model's order, e.g. all the missing ones; [field] for one, [] when field is null")


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorResponse, "description": text} for code, text in (
        (400, "malformed request body"), (401, "missing or wrong bearer token (when CANONNAV_API_TOKEN is set)"),
        (413, "request body or image over the configured limit"), (415, "wrong content type or image format"),
        (422, "a field is missing, not a number, not finite or out of range"),
        (503, "overloaded: the plan queue is full (see Retry-After)"))
}
"""OpenAPI ``responses=`` for every route that takes a body."""


class ApiError(Exception):
    """A request the service refuses; rendered as ``{error, detail, field, fields}`` with ``status``."""

    def __init__(self, status: int, error: str, detail: str, field: str | None = None,
                 headers: Mapping[str, str] | None = None) -> None:
        super().__init__(detail)
        self.status, self.error, self.detail, self.field = status, error, detail, field
        self.headers = dict(headers or {})


def error_response(status: int, error: str, detail: str, field: str | None = None,
                   headers: Mapping[str, str] | None = None, fields: list[str] | None = None) -> JSONResponse:
    """The JSON response for one error; ``fields`` defaults to ``[field]`` (``[]`` without one)."""
    if fields is None:
        fields = [] if field is None else [field]
    body = ErrorResponse(error=error, detail=detail, field=field, fields=fields).model_dump()
    return JSONResponse(body, status_code=status, headers=dict(headers or {}))


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


MAX_LISTED_ERRORS = 10
"""Validation errors quoted in one ``detail`` (the missing fields count as one); the rest are counted."""


def _field_and_where(error: Mapping[str, Any]) -> tuple[str | None, str]:
    """The request field of one pydantic error (its first named location) and its dotted location."""
    loc = [part for part in error.get("loc", ()) if part not in ("body", "query", "path", "header")]
    field = next((str(p) for p in loc if isinstance(p, str)), None)
    return field, ".".join(str(p) for p in loc) or "request"


def _problem(error: Mapping[str, Any], where: str) -> str:
    """One invalid value: ``where: message (got value)``."""
    text = f"{where}: {error.get('msg', 'invalid')}"
    value = error.get("input")
    if isinstance(value, str | int | float | bool | list | type(None)):
        text += f" (got {_short(value)})"
    return text


def _validation_error(exc: RequestValidationError) -> JSONResponse:
    """FastAPI/pydantic validation errors -> 422 whose detail lists every problem (all the missing fields in
    one ``a, b: Field required``) and whose ``fields`` names every field at fault; ``error`` and ``field``
    come from the first (400 for an unparsable JSON body)."""
    errors = list(exc.errors()) or [{"loc": (), "msg": "invalid request", "type": "invalid"}]
    first = errors[0]
    if first.get("type") == "json_invalid":
        return error_response(400, "malformed_json", f"request body is not valid JSON: "
                              f"{first.get('ctx', {}).get('error', first.get('msg'))}")
    located = [(error, *_field_and_where(error)) for error in errors]
    missing = [where for error, _, where in located if error.get("type") == "missing"]
    parts: list[str] = []
    for error, _, where in located:
        if error.get("type") != "missing":
            parts.append(_problem(error, where))
        elif where == missing[0]:  # the missing fields, together, where the first of them is
            parts.append(f"{', '.join(missing)}: {error.get('msg', 'Field required')}")
    detail = "; ".join(parts[:MAX_LISTED_ERRORS])
    if len(parts) > MAX_LISTED_ERRORS:
        detail += f"; and {len(parts) - MAX_LISTED_ERRORS} more error(s)"
    fields = list(dict.fromkeys(field for _, field, _ in located if field is not None))
    code = "missing_field" if first.get("type") == "missing" else "invalid_field"
    return error_response(422, code, detail, located[0][1], fields=fields)


def install_error_handlers(app: FastAPI) -> None:
    """Route ApiError, validation errors, HTTP errors and anything unexpected through the error body."""

    @app.exception_handler(ApiError)
    async def _api_error(_: Request, exc: ApiError) -> JSONResponse:
        return error_response(exc.status, exc.error, exc.detail, exc.field, exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _request_validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        return _validation_error(exc)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = STATUS_CODES.get(exc.status_code, "error" if exc.status_code >= 500 else "bad_request")
        return error_response(exc.status_code, code, str(exc.detail), None, exc.headers)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:  # a server fault, not client input
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return error_response(500, "internal", f"internal server error ({type(exc).__name__})")


def _media_type(request: Request) -> str:
    """``type/subtype`` of the request's Content-Type, lower case, parameters dropped ('' when absent)."""
    header = request.headers.get("content-type")
    if not header:
        return ""
    message = email.message.Message()
    message["content-type"] = header
    return message.get_content_type()


class MediaTypeRoute(APIRoute):
    """An APIRoute that answers 415 before parsing a body of the wrong content type.

    Routes with form/file parameters take ``multipart/form-data``, routes with a JSON model take
    ``application/json`` (FastAPI would otherwise report a wrong type as missing fields).
    """

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()
        if self.body_field is None:
            return handler
        expected = "multipart/form-data" if isinstance(self.body_field.field_info, params.Form) \
            else "application/json"

        async def checked(request: Request) -> Response:
            got = _media_type(request)
            if got != expected:
                raise ApiError(415, "unsupported_media_type",
                               f"expected Content-Type {expected}, got {got or 'none'!r}")
            return await handler(request)

        return checked
