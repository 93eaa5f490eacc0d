"""Token and origin checks.

* Bound to localhost without a token, anyone on this machine may operate the cell (as with any
  local dev server). With a token, every mutating request needs ``Authorization: Bearer <token>``
  and every WebSocket ``?token=<token>`` (browsers cannot set headers on a WebSocket).
* Browsers may call or connect only from the dashboard's own origin, so a page elsewhere cannot
  drive the robot through the operator's browser (CSRF, cross-site WebSocket hijacking). Clients
  that send no Origin (curl, httpx, the benchmark) are not browsers and only meet the token rule.
"""

from __future__ import annotations

import hmac

from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.responses import JSONResponse

MUTATING = {"POST", "PUT", "PATCH", "DELETE"}


def token_ok(expected: str | None, given: str | None) -> bool:
    if not expected:
        return True
    return given is not None and hmac.compare_digest(expected.encode(), given.encode())


def bearer(headers: dict[str, str]) -> str | None:
    auth = headers.get("authorization", "")
    scheme, _, value = auth.partition(" ")
    return value.strip() if scheme.lower() == "bearer" else None


LOOPBACK_HOSTS = {"127.0.0.1", "localhost", "[::1]", "::1"}


class GuardMiddleware:
    """Pure ASGI (not BaseHTTPMiddleware) so WebSockets pass through it too and nothing buffers.

    Bound to localhost, the Host header must name localhost too: a page on another site whose
    name is made to resolve to 127.0.0.1 (DNS rebinding) would otherwise be "same-origin" with
    the dashboard. Bound to an interface, the dashboard may be reached under any name, so a
    browser's Origin must match the Host it talks to (or be listed); the token does the rest.
    """

    def __init__(self, app: ASGIApp, token: str | None, origins: set[str], loopback_only: bool = True):
        self.app, self.token, self.origins, self.loopback_only = app, token, origins, loopback_only

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        origin = headers.get("origin")
        host = headers.get("host", "")
        is_ws = scope["type"] == "websocket"
        mutating = is_ws or scope.get("method") in MUTATING
        if self.loopback_only and host and host.rsplit(":", 1)[0] not in LOOPBACK_HOSTS:
            return await self._deny(scope, receive, send, 403, f"host {host} is not allowed (the server is bound to localhost)")
        own = origin in self.origins or (not self.loopback_only and origin in (f"http://{host}", f"https://{host}"))
        if origin is not None and mutating and not own:
            return await self._deny(scope, receive, send, 403, f"origin {origin} is not allowed")
        if mutating and self.token:
            given = bearer(headers)
            if is_ws and given is None:
                from urllib.parse import parse_qs
                given = (parse_qs(scope.get("query_string", b"").decode()).get("token") or [None])[0]
            if not token_ok(self.token, given):
                return await self._deny(scope, receive, send, 401,
                                        "a valid token is required (Authorization: Bearer <token>"
                                        + (", or ?token=<token> on a WebSocket)" if is_ws else ")"))
        return await self.app(scope, receive, send)

    async def _deny(self, scope, receive, send, status: int, message: str) -> None:
        if scope["type"] == "websocket":
            # reject the handshake with an HTTP response (ASGI websocket.http.response extension
            # when the server supports it; otherwise a close before accept, which clients see as 403)
            if "websocket.http.response" in scope.get("extensions", {}):
                resp = JSONResponse({"message": message, "detail": None}, status)
                await send({"type": "websocket.http.response.start", "status": status,
                            "headers": resp.raw_headers})
                await send({"type": "websocket.http.response.body", "body": resp.body})
            else:
                await send({"type": "websocket.close", "code": 1008, "reason": message[:120]})
            return
        headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
        await JSONResponse({"message": message, "detail": None}, status, headers=headers)(scope, receive, send)
