from __future__ import annotations

from fastapi import APIRouter, Depends, Response

from server.routers import service
from server.schemas import ErrorOut, RunCreate, RunOut, SkillOut
from server.service import CellService

router = APIRouter(prefix="/api/skills", tags=["skills"])


@router.get("", response_model=list[SkillOut])
def list_skills(svc: CellService = Depends(service)):
    return [SkillOut(name=name, description=spec.description, scene_task=getattr(spec, "scene_task", None),
                     parameters=spec.params_model.model_json_schema())
            for name, spec in sorted(svc.skills().items())]


@router.post("/{name}/runs", status_code=202, response_model=RunOut,
             responses={404: {"model": ErrorOut}, 409: {"model": ErrorOut}, 422: {"model": ErrorOut}},
             summary="Start a run of a skill; 409 while another run is active")
def start_run(name: str, body: RunCreate, response: Response, svc: CellService = Depends(service)):
    row = svc.start_run(name, body.params)
    response.headers["Location"] = f"/api/runs/{row.id}"
    return RunOut.model_validate(row, from_attributes=True)
