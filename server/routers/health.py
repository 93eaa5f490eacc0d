from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends

from server.routers import service
from server.schemas import CellOut, CellUpdate, HealthOut
from server.service import CellService

router = APIRouter(prefix="/api", tags=["cell"])


@router.get("/health", response_model=HealthOut)
def health(svc: CellService = Depends(service)):
    snap = svc.snapshot()
    alive = bool(getattr(svc.cell, "running", True))
    viewer = svc.viewer_port
    return HealthOut(status="ok" if alive else "degraded", cell_running=alive,
                     mode=str(snap.get("mode", getattr(svc.cell, "mode", "?"))), t=float(snap.get("t", 0.0)),
                     auth_required=svc.settings.auth_required, viewer_port=viewer, active_run=svc.active_run)


@router.get("/state", response_model=dict[str, Any],
            summary="The latest snapshot of the cell (robot state, program, fault, loop statistics)")
def state(svc: CellService = Depends(service)):
    return svc.snapshot()


@router.get("/cell", response_model=CellOut)
def cell(svc: CellService = Depends(service)):
    snap = svc.snapshot()
    return CellOut(mode=str(snap.get("mode", getattr(svc.cell, "mode", "?"))), loop=snap.get("loop") or {})


@router.put("/cell", response_model=CellOut, summary="Switch the loop: realtime (paced 1 kHz), fast, paused")
def set_cell(body: CellUpdate, svc: CellService = Depends(service)):
    svc.set_mode(body.mode)
    svc.invalidate_snapshot()
    return cell(svc)
