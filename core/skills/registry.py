"""The skills the cell can run, by name, with their parameter models.

``SKILLS[name].make_program(params)`` builds a :class:`core.control.base.Program`; ``parse_params``
validates a plain dict (e.g. from the CLI's ``--param NAME=VALUE``) and explains bad input with
the parameter's name and range.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from pydantic import BaseModel, ValidationError

from core.skills.insertion import InsertionSkill
from core.skills.insertion_params import RESUME_PROBES, RESUME_SEARCH_RADIUS, InsertionParams
from core.skills.levering import LeveringSkill
from core.skills.levering_params import LeveringParams
from core.skills.ring_insertion import RingInsertionSkill
from core.skills.ring_insertion_params import RingInsertionParams
from core.skills.unscrewing import UnscrewingSkill
from core.skills.unscrewing_params import UnscrewingParams
from core.skills.wiping import WipingSkill
from core.skills.wiping_params import WipingParams
from core.tasks.hca_steps import STEP_DESCRIPTIONS, STEP_SCENES, STEP_SKILLS


@dataclass(frozen=True)
class SkillSpec:
    """Module-level functions only (no lambdas): a spec must pickle, so that a factory
    ``functools.partial(spec.make_program, params)`` can cross into the cell's process."""

    name: str
    description: str
    params_model: type[BaseModel]
    #: the key of models.workcell.TASK_SCENES the skill runs in (for insertion: object A's)
    scene_task: str
    factory: Callable[[BaseModel, bool], Any]
    #: params → scene key, when the scene depends on them (insertion: the object)
    scene_of: Callable[[BaseModel], str] | None = None
    #: parameter values this entry presets (e.g. insertion_fsm: method=fsm)
    preset: tuple[tuple[str, Any], ...] = ()
    #: params → how a resumed attempt searches around a strategy's estimate of the goal (issue 10)
    resume_search_of: Callable[[BaseModel], "ResumeSearch"] | None = None

    def make_program(self, params: BaseModel | dict | None = None, record: bool = False):
        if not isinstance(params, BaseModel):
            params = parse_params(self.name, params or {})
        return self.factory(params, record)

    def scene_for(self, params: BaseModel) -> str:
        return self.scene_of(params) if self.scene_of else self.scene_task

    def resume_search(self, params: BaseModel | dict | None) -> "ResumeSearch":
        if self.resume_search_of is None:
            return ResumeSearch()
        if not isinstance(params, BaseModel):
            params = parse_params(self.name, {**dict(self.preset), **(params or {})})
        return self.resume_search_of(params)


@dataclass(frozen=True)
class ResumeSearch:
    """How a skill resumed after an exception searches (base, m): it aims at the goal's estimate
    plus ``aim`` (dx, dy), with ``params`` over the run's own (e.g. insertion's spiral search
    radius); each time a strategy's resumed attempt stops on its search again, the next of
    ``probes[axis]`` (offsets along the fault's axis, "x" or "y", from the aim) — the strategy's
    own search, which fails (operator) once they are used up. Defaults: at the estimate, the
    run's params, no probes."""

    aim: tuple[float, float] = (0.0, 0.0)
    probes: dict[str, tuple[float, ...]] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)


class SkillInputError(ValueError):
    """Bad skill name or parameters; the message says what is allowed."""


def _insertion(params, record):
    return InsertionSkill(params, record=record)


def _ring_insertion(params, record):
    return RingInsertionSkill(params, record=record)


def _levering(params, record):
    return LeveringSkill(params, record=record)


def _unscrewing(params, record):
    return UnscrewingSkill(params, record=record)


def _wiping(params, record):
    return WipingSkill(params, record=record)


def _hca_step(params, record):
    return STEP_SKILLS[type(params).step_name][1](params, record=record)


def _insertion_scene(params) -> str:
    return f"insertion_{params.object}"


def _insertion_resume_search(params) -> ResumeSearch:
    return ResumeSearch(probes=dict(RESUME_PROBES.get(params.object, {})),
                        params={"search_radius": RESUME_SEARCH_RADIUS})


def _specs() -> dict[str, SkillSpec]:
    out = {
        "insertion": SkillSpec(
            "insertion", "peg-in-hole for objects A-D (A.1): behavior tree of Fig. 2, or the FSM "
            "baseline with method=fsm", InsertionParams, "insertion_A", _insertion,
            scene_of=_insertion_scene, resume_search_of=_insertion_resume_search),
        "insertion_fsm": SkillSpec(
            "insertion_fsm", "peg-in-hole with the FSM baseline of A.1 Fig. 2 (upper): wiggles "
            "until done", InsertionParams, "insertion_A", _insertion,
            scene_of=_insertion_scene, preset=(("method", "fsm"),), resume_search_of=_insertion_resume_search),
    }
    out["ring_insertion"] = SkillSpec(
        "ring_insertion", "copper sliding ring into its pallet (A.4 §3.3): base into its seat, both "
        "lugs into their holes; target_dx/dy: the robot's target error", RingInsertionParams, "ring",
        _ring_insertion)
    out["levering"] = SkillSpec("levering", "lever a lid open with constraint-based UFIC (A.3 §III-A)",
                                LeveringParams, "levering", _levering)
    out["unscrewing"] = SkillSpec("unscrewing", "push-to-start unscrewing, screw out 25 mm "
                                  "(A.3 §III-B)", UnscrewingParams, "unscrewing", _unscrewing)
    out["wiping"] = SkillSpec("wiping", "visuo-tactile exploration / wiping of the curved surface "
                              "(A.2 Alg. 1)", WipingParams, "wiping", _wiping)
    for name, (model, _cls) in STEP_SKILLS.items():  # the HCA disassembly's steps (core/tasks)
        out[name] = SkillSpec(name, STEP_DESCRIPTIONS[name], model, STEP_SCENES[name], _hca_step)
    return out


SKILLS: dict[str, SkillSpec] = _specs()


def get_skill(name: str) -> SkillSpec:
    if name not in SKILLS:
        raise SkillInputError(f"unknown skill {name!r}; known skills: {', '.join(sorted(SKILLS))}")
    return SKILLS[name]


def _range_of(model: type[BaseModel], field: str) -> str:
    info = model.model_fields.get(field)
    if info is None:
        return f"known parameters: {', '.join(model.model_fields)}"
    lo = hi = None
    for m in info.metadata:
        lo = getattr(m, "ge", lo) if getattr(m, "ge", None) is not None else lo
        hi = getattr(m, "le", hi) if getattr(m, "le", None) is not None else hi
    parts = []
    if lo is not None or hi is not None:
        parts.append(f"allowed range [{lo}, {hi}]")
    ann = getattr(info.annotation, "__args__", None)
    if ann and all(isinstance(a, str) for a in ann):
        parts.append(f"allowed values: {', '.join(ann)}")
    if info.description:
        parts.append(info.description)
    return "; ".join(parts)


def parse_params(skill: str, values: dict[str, Any]) -> BaseModel:
    """Validate ``values`` for ``skill`` (presets of the entry applied first)."""
    spec = get_skill(skill)
    merged = dict(spec.preset)
    merged.update(values)
    try:
        return spec.params_model(**merged)
    except ValidationError as e:
        lines = []
        for err in e.errors():
            field = ".".join(str(x) for x in err["loc"]) or "?"
            got = f" (got {err['input']!r})" if "input" in err and not isinstance(err["input"], dict) else ""
            lines.append(f"{field}: {err['msg']}{got}; {_range_of(spec.params_model, field)}")
        raise SkillInputError(f"invalid parameters for skill {skill!r}:\n  " + "\n  ".join(lines)) from None
