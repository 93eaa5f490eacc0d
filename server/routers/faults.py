from __future__ import annotations

from fastapi import APIRouter, Depends

from server.routers import service
from server.schemas import ErrorOut, FaultCreate, FaultOut, FaultsOut, SceneOut
from server.service import CellService

router = APIRouter(prefix="/api/faults", tags=["faults"])


@router.get("", response_model=FaultsOut, summary="The current scene and the faults injected, newest first")
def list_faults(svc: CellService = Depends(service)):
    return FaultsOut(scene=SceneOut(**svc.scene_info()),
                     items=[FaultOut.model_validate(r, from_attributes=True) for r in svc.list_faults()])


@router.post("", status_code=201, response_model=FaultOut,
             responses={409: {"model": ErrorOut}, 422: {"model": ErrorOut}},
             summary="Move a fixture by (dx, dy), or reset the scene (optionally to another task)")
def inject(fault: FaultCreate, svc: CellService = Depends(service)):
    return FaultOut.model_validate(svc.inject(fault), from_attributes=True)
