"""The tasks resource's contract: tasks and their steps, task runs and their steps' attempts."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, field_validator, model_validator

TaskRunStatus = Literal["queued", "running", "awaiting_operator", "succeeded", "failed", "aborted"]
TASK_ACTIVE = ("queued", "running", "awaiting_operator")


class StepOut(BaseModel):
    name: str
    skill: str = Field(description="the skill each attempt runs (an ordinary skill run)")
    tool: str = Field(description="the tool the step needs on the flange")
    description: str
    contexts: list[str] = Field(description="the kinds of failure the step's context tells apart")
    faults: list[str] = Field(description="device faults (POST /api/faults, kind device_fault) aimed at this step")


class VariantOut(BaseModel):
    name: str
    description: str


class TaskOut(BaseModel):
    name: str
    description: str
    variants: list[VariantOut]
    steps: list[StepOut]
    rack: list[str] = Field(description="the tools on the rack")
    tool_change_s: float = Field(description="cycle time a tool change costs (not simulated), s")
    randomisation: dict[str, float] = Field(description="per-device randomisation bounds: xy m, yaw rad, latch fraction")


class TaskRunCreate(BaseModel):
    """Everything optional: no body runs variant A, seed 0, randomised, the task's tools and parameters."""

    model_config = ConfigDict(extra="forbid")
    variant: Literal["A", "B"] = Field("A", description="the device variant")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="the device's randomisation (placement, latch force)")
    randomise: StrictBool = Field(True, description="place the device at random within the stated bounds (seeded)")
    params: dict[str, dict[str, Any]] = Field(default_factory=dict,
                                              description="per step name, the step skill's parameter values")
    tools: dict[str, str] = Field(default_factory=dict, description="per step name, a tool from the rack instead of the step's own")


class CorrectionIn(BaseModel):
    """An operator's correction for the step awaiting one: the step skill's parameter values, or
    a guided demonstration (``from_tool``: the operator guided the tool onto the step's target by
    hand, a ``guidance`` run; where it is now gives the aim), or both."""

    model_config = ConfigDict(extra="forbid")
    params: dict[str, Any] = Field(default_factory=dict,
                                   description="the step skill's parameters to change (e.g. aim_dx m, f_d N, t_hold s)")
    from_tool: StrictBool = Field(False, description="aim where the operator guided the tool: aim_dx, aim_dy (m) are "
                                  "the TCP's offset from the step's nominal target in base x, y; an active guidance "
                                  "run is ended first")
    operator: str = Field("", max_length=64)

    @model_validator(mode="after")
    def _params_or_from_tool(self):
        if not self.params and not self.from_tool:
            raise ValueError("a correction needs params (the step skill's parameter values) or from_tool: true "
                             "(aim where the tool was guided)")
        if self.from_tool and {"aim_dx", "aim_dy"} & set(self.params):
            raise ValueError("from_tool sets aim_dx and aim_dy from the tool's place: leave them out of params")
        return self


class AttemptOut(BaseModel):
    run_id: int | None = Field(description="the skill run of this attempt (GET /api/runs/{id})")
    params: dict[str, Any]
    outcome: str
    failure_reason: str | None
    context: str | None = Field(description="the failure's context (kind), for a failed attempt")
    resolution: str | None = Field(description="how this attempt came about: retry / strategy / operator / none (first)")
    operator_time_s: float
    sim_time: float | None


class TaskStepOut(BaseModel):
    name: str
    skill: str
    tool: str
    status: str
    attempts: list[AttemptOut]
    exceptions: list[str] = Field(description="the contexts of the step's failed attempts, in order")
    resolution: str | None = Field(description="how the step finally succeeded (first try, strategy, operator), or None")


def _utc(v):
    if isinstance(v, datetime) and v.tzinfo is None:
        return v.replace(tzinfo=timezone.utc)
    return v


class TaskRunOut(BaseModel):
    _tz = field_validator("created_at", "finished_at", mode="after")(_utc)
    id: int
    task: str
    variant: str
    seed: int
    status: TaskRunStatus
    current_step: str | None
    steps: list[TaskStepOut]
    device: dict[str, Any] = Field(description="the device as configured: variant, placement (m, rad), faults")
    device_state: dict[str, Any] = Field(description="the device's state as last seen (at the end: as it was left)")
    reason: str | None
    cycle_time: float = Field(description="simulated time of the attempts + tool changes, s")
    created_at: datetime
    finished_at: datetime | None


class TaskRunPage(BaseModel):
    items: list[TaskRunOut]
    total: int
