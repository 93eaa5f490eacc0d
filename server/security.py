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


class GuardMiddleware:
    """Pure ASGI (not BaseHTTPMiddleware) so WebSockets pass through it too and nothing buffers."""

    def __init__(self, app: ASGIApp, token: str | None, origins: set[str]):
        self.app, self.token, self.origins = app, token, origins

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        origin = headers.get("origin")
        is_ws = scope["type"] == "websocket"
        mutating = is_ws or scope.get("method") in MUTATING
        if origin is not None and mutating and origin not in self.origins:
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
