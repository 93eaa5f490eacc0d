"""The API's contract: every request and response body is one of these pydantic models.

Request models forbid unknown fields, so a typo is a 422 naming the field instead of a value
silently ignored.
"""

from __future__ import annotations

import math
from datetime import datetime, timezone
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, field_validator, model_validator

RunStatus = Literal["queued", "running", "resolving", "awaiting_operator", "correcting", "succeeded", "failed",
                    "aborted"]
#: a run in any of these occupies the cell; resolving / awaiting_operator / correcting: it met an
#: exception and a strategy, the operator's wait or a correction is under way (issue 10)
ACTIVE_STATUSES = ("queued", "running", "resolving", "awaiting_operator", "correcting")
CellMode = Literal["realtime", "fast", "paused"]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ErrorOut(BaseModel):
    """Every 4xx: ``message`` is one sentence for the operator; ``detail`` is machine-readable."""

    message: str
    detail: Any = None


class HealthOut(BaseModel):
    status: Literal["ok", "degraded"]
    cell_running: bool
    mode: str
    t: float = Field(description="simulated time, s")
    auth_required: bool
    viewer_port: int | None
    viewer_update_ms: float | None = Field(
        None, description="wall-clock cost of the 3D view's last scene update, ms (none without a view)")
    active_run: int | None


class PresetOut(BaseModel):
    name: str
    description: str
    params: dict[str, Any] = Field(description="the parameters it sets (the rest keep their defaults)")
    learned: bool = Field(False, description="a learned preset (stored in the database, can be deleted: "
                                             "`DELETE /api/skills/{name}/presets/{preset}`); false: built-in")
    by_object: dict[str, dict[str, Any]] | None = Field(
        None, description="`learned` (insertion): its parameters per object, A–D (`params` is object A's); a run "
                          "with this preset gets its object's")


class SkillOut(BaseModel):
    name: str
    description: str
    scene_task: str | None
    parameters: dict[str, Any] = Field(description="JSON schema of the parameters")
    presets: list[PresetOut] = Field(description="named parameter sets; `default` is the skill's defaults")


class RunCreate(Strict):
    params: dict[str, Any] = Field(default_factory=dict,
                                   description="the skill's parameters, on top of the preset's; see GET /api/skills "
                                               "for each skill's schema (components/schemas/<Skill>Params). Also "
                                               "`E_tank0` (J, (0, 32]): run inside the task-energy tank with this "
                                               "initial energy (D3.3 §3; a learned preset may carry it)")
    preset: str | None = Field(None, max_length=64,
                               description="a preset of the skill (GET /api/skills); default: `default`")
    reset: StrictBool = Field(True, description="reset scene before run: the scene is rebuilt (robot home, parts in "
                                          "place) with the active fixture offsets kept. Skills without a scene "
                                          "of their own (guidance) never reset")


def _utc(v):
    """SQLite drops the zone of stored datetimes; they are all UTC."""
    if isinstance(v, datetime) and v.tzinfo is None:
        return v.replace(tzinfo=timezone.utc)
    return v


class RunScene(BaseModel):
    """The scene a run started from."""
    task: str
    tool: str
    fixture_offsets: dict[str, tuple[float, float]] = Field(
        description="fixture → (dx, dy), m, absolute from its nominal pose")
    reset: bool = Field(description="whether the scene was rebuilt before the run")


class RunOut(BaseModel):
    _tz = field_validator("created_at", "started_at", "finished_at", mode="after")(_utc)
    id: int
    skill: str
    params: dict[str, Any]
    scene_task: str | None
    status: RunStatus
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    result: dict[str, Any] | None
    reason: str | None
    exception_id: int | None = Field(None, description="the latest exception the run met")
    exception_ids: list[int] | None = Field(None, description="every exception the run met, in order")
    t_start: float | None
    t_end: float | None
    preset: str | None = None
    scene: RunScene | None = None
    resolved_by: list[str] | None = Field(
        None, description="in the run history (GET /api/runs): per exception the run met, in order, how it was "
                          "resolved — strategy, operator, retry, none (left unresolved) or its open status")


class StopOut(BaseModel):
    """What the stop button did: the run it ended (``aborted``, reason "stopped by the operator"),
    or none, and the cell's fault while the robot is braked (cleared by a scene reset)."""
    stopped: bool = Field(description="the robot is braked and holds where it is")
    run: RunOut | None = Field(None, description="the run the stop ended, if one was active")
    fault: dict[str, Any] | None = Field(None, description="the cell's fault: {reason, t (sim s), frozen}")


class ViewRequest(Strict):
    frame: Literal["tool", "task"] = Field(description="tool: close to the tool (zoom to tool); task: the robot "
                                                       "and the task's fixtures together")


class ViewOut(BaseModel):
    frame: Literal["tool", "task"]
    position: list[float] = Field(description="camera position, base frame, m")
    look_at: list[float] = Field(description="the point it looks at, base frame, m")


class RunPage(BaseModel):
    items: list[RunOut]
    total: int
    offset: int
    limit: int


class TelemetryOut(BaseModel):
    run_id: int
    status: RunStatus
    fields: list[str]
    rate_hz: float = Field(description="rate of the returned samples")
    source_rate_hz: float = Field(description="rate the cell recorded at")
    t: list[float]
    series: dict[str, list[Any]] = Field(description="per field: a list of numbers, or of vectors")


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be a finite number")
    return v


class PerturbFixture(Strict):
    kind: Literal["perturb_fixture"]
    fixture: str = Field(description="a fixture of the current scene")
    dx: float = Field(0.0, ge=-0.05, le=0.05, json_schema_extra={"unit": "m"},
                      description="offset along x from the nominal pose (absolute, not added to earlier ones), m")
    dy: float = Field(0.0, ge=-0.05, le=0.05, json_schema_extra={"unit": "m"},
                      description="offset along y from the nominal pose (absolute, not added to earlier ones), m")

    _fin = field_validator("dx", "dy")(_finite)


class ResetScene(Strict):
    kind: Literal["reset"]
    task: str | None = Field(None, description="a TASK_SCENES key; default: keep the current task")


class ToolFaultCreate(Strict):
    """The grasped part sits wrong (A.4 Fig. 4b: shifted/turned in the tool) or is deformed or
    the wrong part, peg tools only (models.tools.ToolFault). The robot does not know: its TCP stays
    where the nominal part's tip would be. Replaces any earlier tool fault; undo clears it."""

    kind: Literal["tool_fault"]
    dx: float = Field(0.0, ge=-0.010, le=0.010, json_schema_extra={"unit": "m"},
                      description="part shifted along tool x where it is held, m")
    dy: float = Field(0.0, ge=-0.010, le=0.010, json_schema_extra={"unit": "m"},
                      description="part shifted along tool y, m")
    rx: float = Field(0.0, ge=-0.2, le=0.2, json_schema_extra={"unit": "rad"}, description="part turned about tool x, rad")
    ry: float = Field(0.0, ge=-0.2, le=0.2, json_schema_extra={"unit": "rad"}, description="part turned about tool y, rad")
    rz: float = Field(0.0, ge=-0.2, le=0.2, json_schema_extra={"unit": "rad"}, description="part turned about tool z, rad")
    part: Literal["nominal", "deformed", "wrong"] = Field("nominal", description="the part itself")
    bend: float = Field(0.0, ge=-0.3, le=0.3, json_schema_extra={"unit": "rad"},
                        description="a deformed part's lower half bent about tool y, rad (0.01..0.3 in magnitude)")
    wrong_object: Literal["", "A", "B", "C", "D"] = Field("", description="part='wrong': the object grasped instead")

    _fin = field_validator("dx", "dy", "rx", "ry", "rz", "bend")(_finite)


class DeviceFaultCreate(Strict):
    """A fault of the device in the vise, aimed at one step of the ``hca`` task (issue 22): the
    device misplaced in the vise (gap), the pin jammed (pin: its detent × 3.5), the latch stuck (lever:
    its hold × 2), the battery glued (battery: 30 N retention that creeps under load). The scene
    is reset to the hca scene with the fault; later task runs' devices carry it until undone."""

    kind: Literal["device_fault"]
    step: str = Field(description="the task step the fault is for: gap, pin, lever or battery")
    fault: Literal["misplaced", "pin_jammed", "latch_stuck", "battery_glued"] = Field(description="the fault")
    dx: float = Field(0.0, ge=-0.012, le=0.012, json_schema_extra={"unit": "m"},
                      description="misplaced: the device's extra offset along base x in the vise, m")
    dy: float = Field(0.0, ge=-0.012, le=0.012, json_schema_extra={"unit": "m"},
                      description="misplaced: the device's extra offset along base y in the vise, m")

    _fin = field_validator("dx", "dy")(_finite)


FaultCreate = Annotated[PerturbFixture | ResetScene | ToolFaultCreate | DeviceFaultCreate, Field(discriminator="kind")]


class FaultOut(BaseModel):
    _tz = field_validator("created_at", "undone_at", mode="after")(_utc)
    id: int
    kind: str
    fixture: str | None
    dx: float | None = Field(description="offset along x from the nominal pose, m (absolute)")
    dy: float | None = Field(description="offset along y from the nominal pose, m (absolute)")
    task: str | None
    created_at: datetime
    undone_at: datetime | None = None
    detail: dict[str, Any] | None = Field(None, description="a tool fault's values (ToolFaultCreate's fields), a device fault's (step, fault, dx, dy)")
    active: bool = Field(False, description="this offset is in the current scene (not undone, replaced by a "
                                            "later offset of the same fixture, or cleared by a reset)")


class SceneOut(BaseModel):
    task: str
    tool: str
    fixtures: list[str]
    fixture_offsets: dict[str, tuple[float, float]] = Field(
        description="fixture → (dx, dy), m, absolute from its nominal pose; moved fixtures only")
    tasks: list[str] = Field(description="tasks a reset may switch to")
    device: str | None = Field(None, description="the device in the vise and its faults (hca scene), e.g. 'HCA A [latch_stuck]'")


class FaultsOut(BaseModel):
    scene: SceneOut
    items: list[FaultOut]


class CellOut(BaseModel):
    mode: str
    loop: dict[str, Any]


class CellUpdate(Strict):
    mode: CellMode


class GuidancePose(Strict):
    position: tuple[float, float, float] = Field(description="TCP target position in the base frame, m")
    wxyz: tuple[float, float, float, float] = Field((0.0, 1.0, 0.0, 0.0), description="unit quaternion")

    @field_validator("position")
    @classmethod
    def _pos(cls, v):
        if not all(math.isfinite(x) for x in v):
            raise ValueError("position must be finite")
        if not (-1.2 <= v[0] <= 1.2 and -1.2 <= v[1] <= 1.2 and -0.1 <= v[2] <= 1.5):
            raise ValueError("position out of the workspace: x, y within ±1.2 m, z within [-0.1, 1.5] m")
        return v

    @field_validator("wxyz")
    @classmethod
    def _quat(cls, v):
        n = math.sqrt(sum(x * x for x in v)) if all(math.isfinite(x) for x in v) else float("nan")
        if not (abs(n - 1.0) < 1e-3):
            raise ValueError(f"wxyz must be a unit quaternion (norm 1 ± 0.001), norm is {n:.4g}")
        return v


class GuidanceInput(Strict):
    """One operator input: a target pose for the hand, a wrench to apply, ``release`` (drop
    the target: free gravity-compensated guidance) or ``done`` (end the guidance run as
    succeeded; the robot holds where it was left) — exactly one."""

    pose: GuidancePose | None = None
    release: Literal[True] | None = None
    done: Literal[True] | None = None
    wrench: tuple[float, float, float, float, float, float] | None = Field(
        None, description="[fx, fy, fz (N, within ±50); mx, my, mz (Nm, within ±10)], base axes")

    @field_validator("wrench")
    @classmethod
    def _wrench(cls, v):
        if v is None:
            return v
        if not all(math.isfinite(x) for x in v):
            raise ValueError("wrench must be finite")
        if max(abs(x) for x in v[:3]) > 50 or max(abs(x) for x in v[3:]) > 10:
            raise ValueError("wrench out of range: forces within ±50 N, moments within ±10 Nm")
        return v

    @model_validator(mode="after")
    def _one_of(self):
        if sum(v is not None for v in (self.pose, self.wrench, self.release, self.done)) != 1:
            raise ValueError("send exactly one of 'pose', 'wrench', 'release' or 'done'")
        return self


ExceptionStatus = Literal["unresolved", "awaiting_operator", "resolving", "correcting", "resolved"]


class ExceptionOut(BaseModel):
    """An exception a skill met: why it stopped and what kind of exception the cell thinks it is
    (A.4: the label path ``x / x- / x-6``, a confidence per level, the magnitude, novelty)."""

    _tz = field_validator("created_at", mode="after")(_utc)
    id: int
    run_id: int | None
    skill: str
    reason: str = Field(description="the skill's failure reason, e.g. search_force_limit")
    status: ExceptionStatus
    t: float = Field(description="simulated time of the stop, s (the cell's clock)")
    t_skill: float | None = Field(None, description="the stop's time into the attempt that met it (its program's "
                                                    "start to the stop, sim s); null for records without it")
    label_path: str | None = Field(None, description="e.g. 'x / x- / x-6'; null when not classified")
    novel: bool | None = Field(None, description="outside what the context model was trained on")
    magnitude_m: float | None = Field(None, description="continuous magnitude estimate, m (signed)")
    context: dict[str, Any] | None = Field(None, description="levels, confidence per level, probabilities, why novel, across_m (the goal across the axis of level 1 from the target, base, m)")
    context_error: str | None = Field(None, description="why there is no context (e.g. no model file)")
    classify_ms: float | None = Field(None, description="wall time of feature extraction + classification, ms")
    created_at: datetime
    stopped_wall: float | None = Field(None, description="wall clock (Unix s) of the tick the skill stopped in; "
                                                         "the exception's way to the dashboard is timed from it")
    params: dict[str, Any]
    faults: dict[str, Any] = Field(description="faults known to be active (ground truth, for judging)")
    has_frame: bool
    resolution: dict[str, Any] | None = Field(
        None, description="how it was handled: by 'strategy' (use_id) or 'operator' (correction_id), the "
                          "target shift (m, base) the skill resumed with, timings")


class ExceptionDetail(ExceptionOut):
    features: dict[str, float | None] | None = Field(None, description="F/T and image features by name (SI, pixels)")
    ft_history: dict[str, list[Any]] = Field(
        description="the last second of the wrist F/T at the TCP, base axes, 100 Hz: t (s), force (N), moment (Nm)")
    wrench_task: list[float] | None = Field(None, description="[f N; m Nm] at the stop, task axes")
    dp_tcp_task: list[float] | None = Field(None, description="TCP − nominal target, task axes, m")
    drot_tcp_task: list[float] | None = Field(None, description="rotation vector TCP vs task frame, rad")
    p_tcp_base: list[float] | None = None
    p_task_base: list[float] | None = None
    q: list[float] | None = None


class ExceptionPage(BaseModel):
    items: list[ExceptionOut]
    total: int
    offset: int
    limit: int


# ---- the exception loop (issue 10) --------------------------------------------------------------
class ExceptionReport(Strict):
    """An operator's report that the running skill looks wrong."""
    note: str = Field("", max_length=500, description="what looks wrong, in words")


class CorrectionStart(Strict):
    operator: str = Field("", max_length=64, description="who corrects (free text)")
    note: str = Field("", max_length=256)


class CorrectionTakeover(Strict):
    operator: str = Field(min_length=1, max_length=64, description="who takes the correction over (free text, "
                                                                   "e.g. the name typed in the dashboard's top bar)")


class PhaseSwitch(Strict):
    phase: Literal["retrace", "free"] = Field(description="retrace: back along the executed path; free: "
                                                          "leave it for free guidance")


class CorrectionOut(BaseModel):
    """A correction in the knowledge base; ``samples`` (with ``?samples=true``) rows of ``columns``:
    t (s from the start), TCP position and rotation vector relative to the exception pose (m, rad,
    base), q (rad), wrench (N, Nm, base), phase (0 retrace, 1 free), s (arc length on the path, m)."""
    _tz = field_validator("started_at", "finished_at", mode="after")(_utc)
    id: int
    context_id: int
    exception_id: int | None
    label: str
    level2: str
    cell: str
    operator: str
    owner: str | None = Field(None, description="who guides it now: the operator who started it, or who took it "
                                                "over (POST /api/corrections/{id}/takeover)")
    status: Literal["recording", "finished", "incomplete", "discarded", "deleted", "retired"]
    started_at: datetime
    finished_at: datetime | None
    n_samples: int
    duration_s: float | None
    rate_hz: float | None
    resume_s: float | None = Field(None, description="arc length on the skill's path where it resumes, m")
    displacement_base: list[float] | None = Field(None, description="what the free part moved the tool by, m, base")
    note: str
    notices: list[str] | None = Field(None, description="what the operator was told (e.g. a clamped target)")
    columns: list[str] | None = None
    samples: list[list[float]] | None = None


class GuideOut(BaseModel):
    ok: bool
    notice: str | None = Field(None, description="e.g. the target was clamped to the correction's reach")


class StrategyCorrection(BaseModel):
    id: int
    label: str
    exception_id: int | None
    cell: str
    duration_s: float | None
    displacement_base: list[float] | None


class StrategyOut(BaseModel):
    level2: str = Field(description="the class corrections are shared within, e.g. 'x-'")
    n_corrections: int
    uses: int
    succeeded: int
    failed: int
    success_rate: float | None
    consecutive_failures: int = Field(0, description="the latest uses that failed in a row (on the current corrections)")
    flagged: bool = Field(False, description="failed FLAG_AFTER_FAILURES (3) times in a row: retire it, or delete a bad correction")
    corrections: list[StrategyCorrection]


class RetiredOut(BaseModel):
    level2: str
    retired_correction_ids: list[int] = Field(description="now `retired`: kept, but no strategy draws on them")


class StrategyPage(BaseModel):
    items: list[StrategyOut]
    autonomous: bool = Field(description="false: teach mode, every exception goes to the operator")


class LoopPolicy(Strict):
    policy: Literal["full", "no_probes", "context", "search", "retry"] = Field(
        description="how known exceptions are answered: full (the knowledge base's strategy + probes) or a "
                    "baseline: no_probes, context (classifier magnitude only), search (same target + probes), "
                    "retry (same target, up to 2 retries)")


class Autonomy(Strict):
    #: strict: JSON true/false only (0 and 1 were taken as booleans, though the schema says boolean)
    autonomous: StrictBool = Field(description="true: known exceptions are resolved by strategies; false: teach mode")
