"""uvicorn's h11 HTTP protocol with a deadline on request headers (issue 12: half-open connections).

uvicorn times out idle keep-alive connections but not a client that connects and never finishes its request
line and headers: each such connection is held until the client goes. Here every connection must deliver a
complete request head within ``header_timeout_s`` of connecting (or of the previous response), else it is
closed. Bodies get their own deadline in ``middleware.BodyLimitMiddleware``.

Connections are counted in two kinds (issue 33: 64 slow-header connections from one client filled uvicorn's
``limit_concurrency`` and every other request got a 503 for as long as they went on): uvicorn's limit counts only
*working* connections, those past their request head (``WorkingConnections``), so a client that holds
connections open without sending a request takes no request's place; and every open connection, working or
waiting for a head (a slow client, an idle keep-alive), counts toward ``max_open``, beyond which a new
connection is closed at once. What one client can hold is then max_open connections for header_timeout_s each;
on a network you do not trust, a buffering proxy in front (nginx, Caddy) takes the rest (docs/server.md).
"""

from __future__ import annotations

import asyncio
import logging

from uvicorn.protocols.http.h11_impl import H11Protocol

__all__ = ["header_deadline_protocol"]

log = logging.getLogger(__name__)


class WorkingConnections:
    """The protocol's view of the server's connection set: add and discard go to the real set (the server's
    shutdown waits on it), but its length, what uvicorn's ``limit_concurrency`` check reads, counts only the
    connections past their request head."""

    def __init__(self, real: set) -> None:
        self.real = real

    def add(self, connection: object) -> None:
        self.real.add(connection)

    def discard(self, connection: object) -> None:
        self.real.discard(connection)

    def __iter__(self):  # noqa: ANN204
        return iter(self.real)

    def __contains__(self, connection: object) -> bool:
        return connection in self.real

    def __len__(self) -> int:
        return sum(1 for c in self.real if not getattr(c, "awaiting_head", False))


class _HeaderDeadlineProtocol(H11Protocol):
    header_timeout_s: float = 10.0
    max_open: int = 256
    awaiting_head: bool = True

    def __init__(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003
        super().__init__(*args, **kwargs)
        self.all_connections = self.connections
        self.connections = WorkingConnections(self.all_connections)  # type: ignore[assignment]

    def _arm(self) -> None:
        self._disarm()
        self.awaiting_head = True
        self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_late)

    def _disarm(self) -> None:
        timer = getattr(self, "_head_timer", None)
        if timer is not None:
            timer.cancel()
            self._head_timer = None

    def _head_late(self) -> None:
        self._head_timer = None
        if not self.transport.is_closing():
            who = f"{self.client[0]}:{self.client[1]}" if self.client else "client"
            log.info("%s: no complete request head within %g s; connection closed", who, self.header_timeout_s)
            self.transport.close()

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        full = len(self.all_connections) >= self.max_open
        super().connection_made(transport)
        if full:
            who = f"{self.client[0]}:{self.client[1]}" if self.client else "client"
            log.warning("%s: %d connections open (CANONNAV_MAX_OPEN_CONNECTIONS); connection closed", who,
                        self.max_open)
            transport.close()
            return
        self._arm()

    def handle_events(self) -> None:
        before = self.cycle
        super().handle_events()
        if self.cycle is not before:  # a request head was parsed: its body and the app take over
            self._disarm()
            self.awaiting_head = False

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing() and self.cycle is not None and self.cycle.response_complete:
            self._arm()  # the next request on this keep-alive connection gets the same deadline

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)


def header_deadline_protocol(header_timeout_s: float, max_open: int = 256) -> type[H11Protocol]:
    """The protocol class for ``uvicorn.Config(http=...)`` with this header deadline (seconds) and this bound on
    open connections of every kind."""
    if not header_timeout_s > 0:
        raise ValueError(f"header_timeout_s must be > 0, got {header_timeout_s!r}")
    if not max_open >= 1:
        raise ValueError(f"max_open must be >= 1, got {max_open!r}")
    return type("HeaderDeadlineProtocol", (_HeaderDeadlineProtocol,),
                {"header_timeout_s": float(header_timeout_s), "max_open": int(max_open)})
