"""Request and response bodies of /api/learning (issue 11). Requests forbid unknown fields.

Ranges that core.learning checks (K ≥ 2, known and bounded parameters, algorithm, executor) are
left to it, so the 422 carries core.learning's own LearningInputError message.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

PRESET_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"


class JobCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    skill: str = Field(description="a skill of GET /api/skills, e.g. insertion")
    params: list[str] = Field(description="the parameters to learn, e.g. [\"a_x\", \"a_rz\"]; "
                                          "E_tank0 (J) learns the task energy (D3.3 §3)")
    algorithm: str = Field("pibb", description="pibb (A.1 eq. 10–16) or cmaes (D3.3 Alg. 1)")
    updates: int = Field(10, description="number of updates, 1–10000")
    rollouts: int = Field(10, description="K, roll-outs per update, ≥ 2")
    executor: str = Field("pool", description="pool (worker processes of this server) or ray")
    workers: int = Field(1, description="worker processes (pool) or Ray CPUs; at most this machine's cores")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="the job's seed: samples derive from (seed, update, k)")
    preset: str | None = Field(None, description="start from this preset of the skill (its values, then `fixed` over them)")
    fixed: dict[str, Any] = Field(default_factory=dict,
                                  description="values of the other parameters and start values of the learned ones")
    address: str | None = Field(None, description="Ray only: HOST:PORT of a cluster's head (`ray start --head` prints it), "
                                                 "ray://HOST:PORT (Ray Client) or auto; none: a local Ray")
    sd0_frac: float = Field(0.1, description="initial exploration σ as a fraction of each box width, (0, 1]")
    offset_half_range: float = Field(0.0, description="random fixture offset per roll-out, ±this, m, [0, 0.005]")
    failure_distance: str = Field("mean", description="eq. 11's d for a failed roll-out: mean (the run's mean distance "
                                                      "to the goal, A.1) or final (where it ended)")


class PresetCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=PRESET_NAME, description="1–64 letters, digits, _ . - (starting with a letter or digit)")


class CurvePoint(BaseModel):
    update: int  # 0-based
    cost_mean: float
    cost_min: float
    cost_sd: float
    wall_time: float = Field(description="s, this update's roll-outs")


class JobProgress(BaseModel):
    update: int = Field(description="updates finished")
    updates: int
    rollouts_done: int = Field(description="roll-outs finished in the update in flight")
    rollouts: int = Field(description="K")
    rollouts_per_min: float | None = None


class JobOut(BaseModel):
    id: str
    skill: str
    algorithm: str
    status: str = Field(description="pending | running | done | cancelled | interrupted | failed")
    cancel_requested: bool = False
    params: list[str]
    config: dict
    progress: JobProgress
    best_cost: float | None = Field(None, description="eq. 11 (no unit) or, with E_tank0, energy left, J")
    best_params: dict | None = None
    curve: list[CurvePoint] = Field(description="cost per update: mean, best, spread")
    error: str | None = None
    created_at: datetime
    updated_at: datetime


class LearnableParam(BaseModel):
    name: str
    lower: float
    upper: float
    description: str = ""


class LearnableSkill(BaseModel):
    skill: str
    params: list[LearnableParam]


class LearnedPresetOut(BaseModel):
    skill: str
    name: str
    params: dict
    job_id: str
    cost: float
    extra: dict | None = None
    created_at: datetime
