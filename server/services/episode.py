"""The exception loop's state of one run (issue 10), shared by the strategy and correction
services the way the door is shared: neither calls the other.

A run whose skill meets an exception keeps the cell: the cell holds the robot (a JointHold
program under the run's id, so Abort works as in any other state) while the server classifies,
then a strategy replays (``resolving``) or the run waits for a person (``awaiting_operator``),
who records a correction (``correcting``). Either way the skill then *resumes*: a fresh program of
the same skill and parameters, its target shifted by what the strategy or correction moved the
tool across the approach axis, so it goes through Approach and Contact again (pushing straight
down after a correction does not enter the hole). The run's telemetry capture goes on across
all of these programs; its record spans them all.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from core.control.joint_hold import JointHold, STOP_HOLD
from server.db import ExceptionRow, RunRow
from server.schemas import RunOut
from server.services import catalog

log = logging.getLogger("reconcell.server")


def resumable(spec) -> bool:
    """Can the skill resume with a shifted target (its params take target_dx / target_dy, m)?"""
    fields = getattr(getattr(spec, "params_model", None), "model_fields", {})
    return "target_dx" in fields and "target_dy" in fields


#: exceptions one run may meet before it simply fails (a loop that never converges must end)
MAX_EXCEPTIONS = 6
#: largest total target shift a resumed skill accepts, m (InsertionParams.target_dx/dy bounds)
MAX_SHIFT = 0.02


@dataclass
class Episode:
    """A run inside the loop. Times are sim time, s; positions base frame, m."""

    run_id: int
    skill: str
    params: dict
    t_run_start: float  # the run's first program started (its telemetry record starts here)
    t_skill_start: float  # the current skill program started (its executed path starts here)
    shift: np.ndarray = field(default_factory=lambda: np.zeros(2))  # the resumed target's (dx, dy)
    state: str = "running"  # running | resolving | awaiting_operator | correcting
    exception_id: int | None = None
    exceptions: int = 0
    context_id: int | None = None  # knowledge-base context of the current exception
    use_id: int | None = None  # the strategy use whose outcome the resumed skill decides
    strategy_shift: np.ndarray | None = None
    strategy_end: np.ndarray | None = None  # (3,) m, base: where the strategy's replay aims the tool
    probes: list = field(default_factory=list)  # the strategy's search still to try: (dx, dy) m from its end, base
    next_aim: np.ndarray | None = None  # (3,) m, base: where the skill resumes once the replay ends
    #: the exception the running replay answers: a probe's own stop (its resumed shift is filed
    #: there); None: the run's current exception (the strategy's replay)
    replay_for: int | None = None
    correction_id: int | None = None
    t_exception_wall: float = 0.0  # time.perf_counter() when the loop took the exception
    p_task_base: np.ndarray = field(default_factory=lambda: np.zeros(3))  # the failed attempt's target
    p_nominal_base: np.ndarray | None = None  # the run's unshifted target (its first attempt's, less its shift)
    #: the run's first exception and its attempt's target (base, m): a correction of a later
    #: exception (after a strategy failed) is filed under the first one's context, measured
    #: against that target (server.services.corrections.CorrectionService.start)
    first_exception_id: int | None = None
    p_first_target_base: np.ndarray | None = None
    jam_depths: list = field(default_factory=list)  # m: how far down the hole each jam of this run stopped


class Episodes:
    """run id → Episode, behind one lock (the monitor thread and request threads share it)."""

    def __init__(self):
        self.lock = threading.RLock()
        self._by_run: dict[int, Episode] = {}

    def get(self, run_id: int | None) -> Episode | None:
        return None if run_id is None else self._by_run.get(run_id)

    def put(self, ep: Episode) -> None:
        self._by_run[ep.run_id] = ep

    def drop(self, run_id: int) -> Episode | None:
        return self._by_run.pop(run_id, None)

    def by_exception(self, exc_id: int) -> Episode | None:
        return next((e for e in self._by_run.values() if e.exception_id == exc_id), None)

    def by_correction(self, corr_id: int) -> Episode | None:
        return next((e for e in self._by_run.values() if e.correction_id == corr_id), None)

    def with_operator(self) -> tuple[int, str] | None:
        """(exception id, state) of the run that awaits or has an operator, if one does."""
        with self.lock:
            e = next((e for e in self._by_run.values() if e.state in ("awaiting_operator", "correcting")), None)
            return None if e is None or e.exception_id is None else (e.exception_id, e.state)


def set_states(door, db, ep: Episode, run_status: str | None, exc_status: str | None,
               resolution: dict | None = None, exception_id: int | None = None) -> None:
    """Store and publish the run's and the current exception's (or ``exception_id``'s) new state
    (one transaction)."""
    exception_id = ep.exception_id if exception_id is None else exception_id
    with db.begin() as s:
        run = s.get(RunRow, ep.run_id)
        if run is not None and run_status is not None:
            run.status = run_status
        exc = s.get(ExceptionRow, exception_id) if exception_id is not None else None
        if exc is not None:
            if exc_status is not None:
                exc.status = exc_status
            if resolution is not None:
                exc.resolution = {**(exc.resolution or {}), **resolution}
    if run is not None and run_status is not None:
        door.bus.publish({"type": "run", "run": RunOut.model_validate(run, from_attributes=True).model_dump(mode="json")})
    if exc is not None and exc_status is not None:
        door.bus.publish({"type": "exception", "exception": {
            "id": exc.id, "run_id": exc.run_id, "status": exc.status, "label_path": exc.label_path,
            "novel": exc.novel, "magnitude_m": exc.magnitude_m, "resolution": exc.resolution}})


def hold(door, ep: Episode) -> None:
    """Hold the robot where it is, as the run's program (Abort ends it like any program)."""
    # the gains the cell stopped the skill with (it may still be settling when this arrives)
    door.submit(door.commands.StartProgram(program=functools.partial(JointHold, params=STOP_HOLD), run_id=ep.run_id),
                "the hold")


def resume(door, ep: Episode, p_aim: np.ndarray | None = None) -> None:
    """Start the skill again, aiming where the tool was left: its target shifted across by the
    tool's lateral offset (x, y, m, base) from the target the failed attempt aimed at. After a
    correction or a replay that is the correction's net lateral displacement, measured against the
    skill's own target rather than against the resume point on the path (the path's end wanders
    ~1 mm while the skill searches, and the peg's 0.1 mm clearance does not forgive that).
    ``p_aim`` (base, m): aim there instead — after a replay, the end it aimed at: the replay
    counts as arrived within 0.5 mm (core.control.replay), the skill's search needs better.

    The shift is the total from the nominal target: the failed attempt's target (its record's
    task frame) already holds the shift it ran with, so a second exception adds its correction
    once (tests/test_exception_loop_shift.py)."""
    p_now = np.asarray(door.snapshot()["p_tcp"], float) if p_aim is None else np.asarray(p_aim, float)
    extra = p_now[:2] - ep.p_task_base[:2]
    shift = np.clip(ep.shift + extra, -MAX_SHIFT, MAX_SHIFT)
    spec = catalog.get_skill(ep.skill)
    search = spec.resume_search(ep.params) if hasattr(spec, "resume_search") else None
    params = {**ep.params, **(search.params if search is not None else {}),
              "target_dx": float(shift[0]), "target_dy": float(shift[1])}
    parsed, e0 = catalog.resolve_run(spec, None, params)  # a run's task energy: each attempt its own tank
    ep.shift = shift
    ep.state = "running"
    ep.t_skill_start = door.sim_time()
    door.submit(door.commands.StartProgram(program=catalog.run_program(spec, parsed, e0),
                                           run_id=ep.run_id), f"to resume {ep.skill}")


class PathTracker:
    """The active run's TCP path (base, m), every PERIOD s of sim time, harvested from the
    telemetry ring each monitor period: the ring keeps ~10 s, a skill may run for 30."""

    PERIOD = 0.005

    def __init__(self):
        self.run_id: int | None = None
        self._t: list[float] = []
        self._p: list[np.ndarray] = []
        self._t_last = -1.0

    def update(self, run_id: int | None, telemetry) -> None:
        if run_id != self.run_id:
            self.run_id, self._t, self._p, self._t_last = run_id, [], [], -1.0
        if run_id is None:
            return
        tel = telemetry.since(self._t_last + self.PERIOD, ["p_tcp"])
        if len(tel["t"]) and tel["t"][0] < self._t_last:  # a new scene restarted sim time
            self._t, self._p, self._t_last = [], [], -1.0
        for t, p in zip(tel["t"], tel["p_tcp"]):
            if t >= self._t_last + self.PERIOD - 1e-9:
                self._t.append(float(t))
                self._p.append(np.asarray(p, float))
                self._t_last = float(t)

    def covers(self, run_id: int, t: float) -> bool:
        """Has the path been tracked up to sim time ``t`` (s) of run ``run_id``?"""
        return run_id == self.run_id and self._t_last >= t - self.PERIOD - 1e-9

    def path(self, run_id: int, t_from: float, t_to: float) -> np.ndarray:
        """The path (k, 3) between the sim times ``t_from`` and ``t_to``, s."""
        if run_id != self.run_id or not self._t:
            return np.zeros((0, 3))
        # the monitor thread appends while a request reads: take the pairs both lists already hold
        n = min(len(self._t), len(self._p))
        t = np.asarray(self._t[:n])
        keep = (t >= t_from - 1e-9) & (t <= t_to + 1e-9)
        return np.asarray(self._p[:n])[keep].reshape(-1, 3)


def wall_ms_since(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
