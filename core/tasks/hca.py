"""Take the battery out of a heat-cost allocator (D3.3 §2) as a py_trees tree of skill steps.

    HCA (Sequence, memory)
      ├─ gap      [tool: pusher]  hca_gap      the pusher into the gap onto the latch pin
      ├─ pin      [tool: pusher]  hca_pin      push the pin (releases the lid's hook)
      ├─ lever    [tool: lever]   hca_lever    lever the lid with the PCB open
      └─ battery  [tool: suction] hca_battery  pull the battery out of its clips

Each step leaf (:class:`StepLeaf`) makes sure its tool is mounted (a tool change otherwise), runs
its skill through an *executor* (headless: :class:`HeadlessExecutor`; the server's task service
runs each attempt as an ordinary skill run), and judges the skill's sensed post-condition. A failed
attempt goes through the exception loop (:class:`StepLoop`): an exception record (the result's
sensed fields), the step's context (:func:`context_of`), a stored strategy from the knowledge base
for (step, context) or else the operator, whose correction is stored; then the step runs again and
the task goes on from there. ``mode="retry"`` is the real cell's baseline: the same step again, at
most twice, no context.

Tool change (stated simplification): the tool is swapped by rebuilding the scene with the next
tool on the flange and the device in the state the last scene left it (pin released, lid levered
open → taken off with its PCB), so the controllers' tool model (core.robot_model, built from the
scene) changes with it; the rack is drawn, the trip to it is not simulated and costs
``TOOL_CHANGE_S`` of cycle time. Every step starts from the robot's home pose.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np
import py_trees
from py_trees.common import Status

from core.cell.sensors import SensorConfig
from core.cell.sim import SimOptions, Simulator
from core.control.task_energy import CONSTANT_E0, TANK_PARAM, TankedProgram, split_task_energy
from core.skills.registry import get_skill, parse_params
from core.tasks.knowledge import TaskKnowledge
from core.tasks.operator import PersonOperator
from models.devices.hca import (DAMAGE_FORCE, LID_OPEN_ANGLE, VARIANTS, DeviceConfig, battery_pose, lever_pose,
                                pin_pose)
from models.workcell import SceneConfig

TASK = "hca"
TOOL_CHANGE_S = 8.0  # s per tool change: to the rack, swap, back (an assumed automatic changer's cycle)


@dataclass(frozen=True)
class Step:
    name: str
    skill: str
    tool: str
    description: str
    contexts: tuple[str, ...]


STEPS: tuple[Step, ...] = (
    Step("gap", "hca_gap", "pusher", "(i) the pusher into the gap, in contact with the latch pin",
         ("gap_missed", "pin_missed", "no_contact")),
    Step("pin", "hca_pin", "pusher", "(ii) push the pin through its detent", ("pin_stuck", "pin_slipped")),
    Step("lever", "hca_lever", "lever", "(iii) lever the lid with the PCB open", ("latch_stuck", "slipped_off")),
    Step("battery", "hca_battery", "suction", "(iv) separate the battery: suction, pull out of the clips",
         ("battery_stuck", "battery_dropped")),
)
STEP_NAMES = tuple(s.name for s in STEPS)
#: which step each device fault (models.devices.hca.FAULTS) is aimed at: the step it makes fail
FAULT_STEP = {"misplaced": "gap", "pin_jammed": "pin", "latch_stuck": "lever", "battery_glued": "battery"}
TOOLS = ("pusher", "lever", "suction")
#: per-variant defaults of the steps' parameters (the variant's geometry and latch: f_d above
#: its largest randomised latch force, A: 0.195 N·m / 20.5 mm ≈ 9.5 N, B: 0.286 / 24.5 mm ≈ 11.7 N)
VARIANT_PARAMS = {"A": {"lever": {"f_d": 11.0}}, "B": {"lever": {"f_d": 14.0}}}
STEP_DEFAULTS = {"pin": {"h_above": 0.003}}
#: J: every step attempt runs inside the task-energy tank of D3.3 §3 (core.control.task_energy)
#: with A.2 Table I's constant energy; an attempt that empties it fails with ``tanks_empty``
STEP_TANK_E0 = CONSTANT_E0
MAX_ATTEMPTS = 4  # per step in the full loop: the first, a strategy's, the operator's, one more
#: a pin push that slipped (on the pin's edge: its centre 3.5–5 mm off the aim, the Ø4 mm pusher
#: on the Ø6 mm pin) is probed on a ring of this radius (m) around the aim, in this many directions
SLIP_PROBE_R = 0.0025
SLIP_PROBE_N = 6
RETRY_ATTEMPTS = 3  # the baseline: the first and two retries
#: m, the longest pin travel of the variants: a push that stopped deeper went beside the pin
PIN_TRAVEL_MAX = max(v.pin_travel for v in VARIANTS.values())


def step_of(name: str) -> Step:
    for s in STEPS:
        if s.name == name:
            return s
    raise KeyError(f"unknown step {name!r}; steps of {TASK}: {', '.join(STEP_NAMES)}")


def base_params(step: str, variant: str, overrides: dict | None = None) -> dict:
    """The step skill's parameters for ``variant``: defaults, the variant's, then ``overrides``;
    with the run's task energy ``E_tank0`` (STEP_TANK_E0 J unless overridden)."""
    p = {"variant": variant, TANK_PARAM: STEP_TANK_E0, **STEP_DEFAULTS.get(step, {}),
         **VARIANT_PARAMS[variant].get(step, {})}
    p.update(overrides or {})
    return p


#: the point on the device each step's tool is aimed at (its TCP goes there): models.devices.hca
TARGET_POSE = {"gap": pin_pose, "pin": pin_pose, "lever": lever_pose, "battery": battery_pose}
#: what that point is, in words (for the operator)
TARGET_WORDS = {"gap": "the latch pin in its gap", "pin": "the latch pin in its gap", "lever": "the lid's tail",
                "battery": "the battery's top"}


def target_point(step: str, variant: str, device: DeviceConfig | None = None) -> np.ndarray:
    """Base-frame position (m) of ``step``'s target: nominal for ``variant`` (``device`` None), or
    where ``device`` truly puts it. The step skill's ``aim_dx``/``aim_dy`` shift from the nominal."""
    return TARGET_POSE[step_of(step).name](variant, device)[0]


def target_offset(step: str, device: DeviceConfig) -> tuple[float, float]:
    """Where ``step``'s target on ``device`` sits off its nominal place, base x and y, m (truth:
    for the simulated operator's eye and for judging)."""
    d = target_point(step, device.variant, device) - target_point(step, device.variant)
    return (float(d[0]), float(d[1]))


# ---- sensed post-conditions and contexts -----------------------------------------------------------


def post_condition(step: str, result: dict) -> bool:
    """Did the step do its job, by what the robot sensed (the skill's own judgement)?"""
    return result.get("outcome") == "succeeded"


def features(result: dict) -> dict[str, float]:
    """The exception record's sensed numbers (no ground truth)."""
    keys = ("contact_residual", "pin_travel_sensed", "lid_angle_sensed", "weight_sensed", "max_force_filtered",
            "t_exe", "energy")
    out = {k: float(result[k]) for k in keys if isinstance(result.get(k), (int, float)) and math.isfinite(result[k])}
    out["phase"] = float((result.get("phases") or []).index(result["phase_reached"])) if result.get("phase_reached") in (result.get("phases") or []) else -1.0
    return out


def context_of(step: str, result: dict) -> str:
    """The context of a failed step: which kind of failure, from the skill's sensed reason and the
    phase it stopped in (a force limit while pushing is a stuck pin or latch; no contact before the
    task primitive is a missed gap)."""
    reason = result.get("failure_reason") or "unknown"
    s = step_of(step)
    if reason in s.contexts:
        return reason
    if step == "pin" and (result.get("pin_travel_sensed") or 0.0) > PIN_TRAVEL_MAX + 0.002:
        return "pin_slipped"  # stopped (a force limit) deeper than the pin goes: the tool went beside it
    phase = result.get("phase_reached")
    if reason == "no_contact" or phase in ("approach", "contact"):
        return {"gap": "gap_missed", "pin": "pin_slipped", "lever": "slipped_off", "battery": "battery_dropped"}[step]
    return {"gap": "gap_missed", "pin": "pin_stuck", "lever": "latch_stuck", "battery": "battery_stuck"}[step]


# ---- executors -----------------------------------------------------------------------------------


class Executor(Protocol):
    """Runs a step skill's attempt in the cell with a tool mounted; results are skill results."""

    def mount(self, tool: str) -> None: ...

    def begin(self, skill: str, params: dict) -> Any: ...

    def poll(self, handle: Any) -> dict | None: ...

    def seen_offset(self, step: str) -> tuple[float, float]: ...


class HeadlessExecutor:
    """The task in a Simulator of its own (single-threaded, no pacing), for experiments and tests."""

    def __init__(self, device: DeviceConfig, sensors: SensorConfig | None = None, seed: int = 0):
        self.device = device
        self.sensors = sensors or SensorConfig(seed=seed)
        self.tool: str | None = None
        self.sim: Simulator | None = None
        self.sim_time = 0.0  # s of cycle: every attempt's simulated time + tool changes
        self.tool_changes = 0
        self.peak = {}

    def _carry_state(self) -> None:
        """The device as the last scene left it (physics carries over; the lid, once open, is
        taken off with the PCB)."""
        if self.sim is None:
            return
        st = self.sim.fixture_state()
        self._note_peaks(st)
        dev = self.device
        if st.get("pin_released"):
            dev = dev.with_(pin_released=True)
        if st.get("lid_angle", 0.0) > LID_OPEN_ANGLE:
            dev = dev.with_(lid_off=True)
        self.device = dev

    def _note_peaks(self, st: dict) -> None:
        for k, v in st.items():
            if k.startswith("peak_force_"):
                self.peak[k] = max(self.peak.get(k, 0.0), float(v))

    def mount(self, tool: str) -> None:
        if tool == self.tool:
            return
        self._carry_state()
        scene = SceneConfig(tool=tool, fixtures=("hca",), device=self.device)
        self.sim = Simulator(scene, SimOptions(record_telemetry=False, sensors=self.sensors))
        if self.tool is not None:
            self.sim_time += TOOL_CHANGE_S
            self.tool_changes += 1
        self.tool = tool

    def begin(self, skill: str, params: dict):
        sim = self.sim
        rest, e0 = split_task_energy(params)
        prog = get_skill(skill).make_program(parse_params(skill, rest))
        if e0 is not None:  # as the server runs it (server.services.catalog.run_program)
            prog = TankedProgram(prog, e0)
        sim.set_program(prog)
        t0 = sim.t
        n_max = int((prog.t_max + 2.0) / sim.dt)
        for _ in range(n_max):
            sim.tick()
            if prog.status() != "running" or sim.fault is not None:
                break
        r = prog.result()
        if sim.fault is not None:
            r["outcome"], r["failure_reason"] = "failed", f"instability: {sim.fault.reason}"
            tool, self.tool = self.tool, None  # a stopped robot: the cell is reset (same tool, same device)
            self.mount(tool)
            self.tool_changes -= 1
            self.sim_time -= TOOL_CHANGE_S
        elif r["outcome"] == "running":
            r["outcome"], r["failure_reason"] = "failed", "timeout"
        r["sim_time"] = sim.t - t0
        self.sim_time += r["sim_time"]
        if self.sim is sim:
            sim.hold()
        return r

    def poll(self, handle):
        return handle

    def truth(self) -> dict:
        st = self.sim.fixture_state() if self.sim is not None else {}
        self._note_peaks(st)
        return st

    def seen_offset(self, step: str) -> tuple[float, float]:
        """Where ``step``'s target on the device (the pin in its gap, the lid's tail, the battery)
        truly is off its nominal place in base x, y, m: what a person looking at it sees, before
        their eye's error. The device's yaw in the vise moves each target by its own amount."""
        return target_offset(step, self.device)


# ---- the exception loop of one step --------------------------------------------------------------


@dataclass
class Attempt:
    params: dict
    result: dict
    ok: bool
    context: str | None = None
    resolution: str | None = None  # "strategy" / "operator" / "retry" / None (the first attempt)
    operator_time_s: float = 0.0


@dataclass
class StepRecord:
    name: str
    status: str = "pending"  # pending / running / succeeded / failed
    attempts: list[Attempt] = field(default_factory=list)

    @property
    def interventions(self) -> int:
        return sum(a.resolution == "operator" for a in self.attempts)

    @property
    def operator_time_s(self) -> float:
        return sum(a.operator_time_s for a in self.attempts)


class StepLoop:
    """What the task does with one step: attempts until the post-condition holds or it gives up.
    ``mode``: "loop" (context → strategy or operator) or "retry" (same parameters, twice)."""

    def __init__(self, step: Step, variant: str, executor, kb: TaskKnowledge | None, operator: PersonOperator | None,
                 mode: str = "loop", overrides: dict | None = None, on_change: Callable[[], None] | None = None,
                 context_model=None):
        if mode not in ("loop", "retry"):
            raise ValueError(f"mode must be 'loop' or 'retry', got {mode!r}")
        self.step, self.variant, self.ex, self.kb, self.op, self.mode = step, variant, executor, kb, operator, mode
        self.record = StepRecord(step.name)
        self.params = base_params(step.name, variant, overrides)
        self.next: tuple[dict, str | None, float] | None = (dict(self.params), None, 0.0)
        self.handle = None
        self.probes: list[tuple[float, float]] = []
        self.on_change = on_change or (lambda: None)
        self.tried_strategy: set[str] = set()
        self.n_probes = 0
        #: core.tasks.context.ContextModel (trained per step) or None: the rule alone
        self.context_model = context_model
        #: what earlier steps of this task found (shared by the task's loops): the aim that worked
        self.belief: dict[str, float] = {}

    def tick(self) -> Status:
        if self.handle is None:
            if self.next is None:
                return Status.FAILURE
            params, resolution, op_t = self.next
            if not self.record.attempts and self.belief:  # the first attempt aims where the device was found
                self.params.update(self.belief)
                params = {**params, **self.belief}
            self.ex.mount(self.step.tool)
            self.record.status = "running"
            self._pending = (params, resolution, op_t)
            self.handle = self.ex.begin(self.step.skill, params)
            self.on_change()
        r = self.ex.poll(self.handle)
        if r is None:
            return Status.RUNNING
        self.handle = None
        params, resolution, op_t = self._pending
        ok = post_condition(self.step.name, r)
        a = Attempt(params, r, ok, resolution=resolution, operator_time_s=op_t)
        self.record.attempts.append(a)
        if resolution == "strategy" and self.kb is not None:
            self.kb.record_use(self.step.name, self._strategy_ctx, params, ok)
        if ok:
            if "aim_dx" in params or "aim_dy" in params:  # where the device was found: the later steps aim there
                self.belief["aim_dx"], self.belief["aim_dy"] = params.get("aim_dx", 0.0), params.get("aim_dy", 0.0)
            if resolution == "operator" and self.kb is not None:  # the correction worked: store it
                self.kb.add_correction(TASK, self.step.name, self._op_ctx, self._op_params,
                                       operator=self._op_who, operator_time_s=op_t, variant=self.variant)
            self.record.status = "succeeded"
            self.on_change()
            return Status.SUCCESS
        a.context = (self.context_model.predict(self.step.name, r) if self.mode == "loop" and self.context_model
                     else None) or context_of(self.step.name, r)
        self.on_change()  # the exception is on record before the loop decides (an operator may take a while)
        self.next = self._decide(a)
        if self.next is None:
            self.record.status = "failed"
            self.on_change()
            return Status.FAILURE
        self.on_change()
        return Status.RUNNING

    def _decide(self, a: Attempt):
        n = len(self.record.attempts)
        if self.mode == "retry":
            return (dict(self.params), "retry", 0.0) if n < RETRY_ATTEMPTS else None
        if n - self.n_probes >= MAX_ATTEMPTS:  # a strategy's probes have a budget of their own
            return None
        ctx = a.context
        if self.kb is not None and ctx not in self.tried_strategy:
            if ctx in ("gap_missed", "pin_missed") and not self.probes:
                self.probes = self.kb.probe_aims(self.step.name, ctx)
            elif ctx == "pin_slipped" and not self.probes:  # pushed on the pin's edge: it is near, off-centre
                self.probes = local_ring(a.params, SLIP_PROBE_R, SLIP_PROBE_N)
            s = None if self.probes else self.kb.strategy_for(self.step.name, ctx, self.variant)
            if self.probes or s is not None:
                base = self.params
                if self.probes:
                    dx, dy = self.probes.pop(0)
                    self.n_probes += 1
                    change = {"aim_dx": dx, "aim_dy": dy}
                    if ctx == "pin_slipped":  # the push that slipped, moved: its force stays
                        base = a.params
                    if not self.probes:
                        self.tried_strategy.add(ctx)
                else:
                    change = {k: v for k, v in s.params.items() if k in self.params or k in ("f_d", "t_hold", "aim_dx", "aim_dy")}
                    self.tried_strategy.add(ctx)
                self._strategy_ctx = ctx
                return ({**base, **change}, "strategy", 0.0)
        if self.op is None:
            return None
        # the person corrects what they saw fail: the last attempt's parameters (a push that was not
        # enough is pushed harder again; a re-aimed push keeps the force it had)
        ans = self.op.answer(self.step.name, ctx, a.params, self.ex.seen_offset(self.step.name))
        self._op_ctx, self._op_params = ctx, ans.params
        self._op_who = ans.operator or getattr(self.op, "name", "")
        self.probes = []
        return ({**a.params, **ans.params}, "operator", ans.time_s)


def local_ring(params: dict, radius: float, n: int) -> list[tuple[float, float]]:
    """``n`` aims (m, base) on a ring of ``radius`` around ``params``' aim."""
    x0, y0 = params.get("aim_dx", 0.0), params.get("aim_dy", 0.0)
    return [(x0 + radius * math.cos(2 * math.pi * k / n), y0 + radius * math.sin(2 * math.pi * k / n)) for k in range(n)]


class StepLeaf(py_trees.behaviour.Behaviour):
    """A task step in the tree: its exception loop ticked until it succeeds or gives up."""

    def __init__(self, loop: StepLoop):
        super().__init__(loop.step.name)
        self.loop = loop

    def update(self) -> Status:
        return self.loop.tick()


def build_tree(variant: str, executor, kb: TaskKnowledge | None, operator: PersonOperator | None,
               mode: str = "loop", overrides: dict[str, dict] | None = None,
               on_change: Callable[[], None] | None = None,
               context_model=None) -> tuple[py_trees.composites.Sequence, list[StepLoop]]:
    """The HCA task tree and its step loops (in order); ``overrides``: per step, parameter values."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown HCA variant {variant!r}; known: {', '.join(sorted(VARIANTS))}")
    loops = [StepLoop(s, variant, executor, kb, operator, mode, (overrides or {}).get(s.name), on_change, context_model)
             for s in STEPS]
    belief: dict[str, float] = {}
    for lp in loops:
        lp.belief = belief if mode == "loop" else {}
    root = py_trees.composites.Sequence("HCA", memory=True, children=[StepLeaf(lp) for lp in loops])
    return root, loops


# ---- one device, headless --------------------------------------------------------------------------


def run_device(device: DeviceConfig, kb: TaskKnowledge | None, operator: PersonOperator | None,
               mode: str = "loop", seed: int = 0, context_model=None) -> dict:
    """Take the battery out of ``device`` headless; the report judges with the device's true state."""
    ex = HeadlessExecutor(device, seed=seed)
    root, loops = build_tree(device.variant, ex, kb, operator, mode, context_model=context_model)
    root.setup_with_descendants()
    wall = time.perf_counter()
    for _ in range(100):
        root.tick_once()
        if root.status != Status.RUNNING:
            break
    truth = ex.truth()
    steps = []
    for lp in loops:
        rec = lp.record
        steps.append({"step": rec.name, "status": rec.status, "attempts": len(rec.attempts),
                      "interventions": rec.interventions, "operator_time_s": rec.operator_time_s,
                      "sim_time": sum(a.result.get("sim_time", 0.0) for a in rec.attempts),
                      "peak_force": max([a.result.get("max_force_filtered") or 0.0 for a in rec.attempts], default=0.0),
                      "energy": sum(a.result.get("energy") or 0.0 for a in rec.attempts),
                      # the task-energy tank (J): the least any attempt had left, and what they drew
                      "tank_min": min([a.result["tank_min"] for a in rec.attempts if "tank_min" in a.result],
                                      default=None),
                      "tank_drawn": sum(a.result.get("tank_drawn") or 0.0 for a in rec.attempts),
                      "tanks_emptied": sum(a.result.get("failure_reason") == "tanks_empty" for a in rec.attempts),
                      "contexts": [a.context for a in rec.attempts if a.context],
                      "resolutions": [a.resolution for a in rec.attempts if a.resolution]})
    damaged = any(ex.peak.get(f"peak_force_{p}", 0.0) > lim for p, lim in _damage_limits().items())
    return {"device": device.to_dict(), "faults": device.faults(), "mode": mode,
            "success_sensed": root.status == Status.SUCCESS,
            "battery_out": bool(truth.get("battery_out", 0.0)), "damaged": damaged,
            "success": bool(truth.get("battery_out", 0.0)) and not damaged,
            "cycle_time": ex.sim_time, "tool_changes": ex.tool_changes,
            "interventions": sum(s["interventions"] for s in steps),
            "operator_time_s": sum(s["operator_time_s"] for s in steps),
            "peak_force": max(s["peak_force"] for s in steps), "energy": sum(s["energy"] for s in steps),
            "peak_part_forces": ex.peak, "steps": steps, "wall_time": time.perf_counter() - wall}


def _damage_limits() -> dict[str, float]:
    return DAMAGE_FORCE
