"""One router per resource; each takes the CellService from ``app.state``."""

from fastapi import Request

from server.service import CellService


def service(request: Request) -> CellService:
    return request.app.state.service
