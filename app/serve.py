"""``observa serve``'s HTTP protocol: uvicorn's h11 protocol with a deadline for a request's
headers. uvicorn times out idle keep-alive connections but not a connection that sends its
headers slowly (any data cancels the keep-alive timer): 900 half-sent requests held 900
connections indefinitely. :func:`header_timeout_protocol` closes a connection whose request
headers are not complete ``timeout_s`` seconds after it opened or after its last answer.
"""

from __future__ import annotations

import asyncio
from typing import Any

from uvicorn.protocols.http.h11_impl import H11Protocol


def header_timeout_protocol(timeout_s: float) -> type[H11Protocol]:
    """An :class:`H11Protocol` subclass closing connections whose headers are late."""

    class HeaderTimeoutH11Protocol(H11Protocol):
        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._arm_header_timer()

        def _arm_header_timer(self) -> None:
            self._header_timer = self.loop.call_later(timeout_s, self._headers_late)

        def _headers_late(self) -> None:
            waiting = self.cycle is None or self.cycle.response_complete
            if waiting and not self.transport.is_closing():
                self.transport.close()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            self._header_timer.cancel()
            self._arm_header_timer()

        def connection_lost(self, exc: Any) -> None:
            self._header_timer.cancel()
            super().connection_lost(exc)

    return HeaderTimeoutH11Protocol
