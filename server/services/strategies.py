"""The exception loop's decisions (issue 10, D3.3 §4, A.4 §4.3): what a run does once its skill
met an exception, and what follows each step. A monitor handler, next after the exception
service (which has filed and classified the exception and put its id on the event).

    exception ─ known context (KnowledgeBase.strategy_for) → resolving: StrategyReplay
              └ novel / no related correction / unclassified → awaiting_operator (holding)
    replay succeeded → resume the skill, aiming where the replay aimed (the strategy's estimate of
                       the goal in the target's frame + the skill's resume aim)
    replay failed    → awaiting_operator (the use's outcome: failed)
    resumed skill succeeded → the run ends succeeded (the use's outcome: succeeded)
    resumed skill met another exception → the loop again; after a strategy, always the operator

Corrections (the operator's side) are server/services/corrections.py; both share the run's
:class:`~server.services.episode.Episode`.
"""

from __future__ import annotations

import math

import functools
import logging
import time

import numpy as np

from core.control.replay import StrategyReplay  # imported here: not on the exception's clock
from core.exceptions.features import FT_NAMES
from core.exceptions.knowledge import NotFound
from core.exceptions.strategy import ExceptionContext, anchored_trajectory, classifier_offset_base, direct_strategy
from server.db import ExceptionRow, RunRow, unpack_arrays
from server.errors import ApiError, conflict, not_found
from server.services import catalog
from server.services.episode import (MAX_EXCEPTIONS, Episode, Episodes, hold, resumable, resume, set_states,
                                     wall_ms_since)

log = logging.getLogger("reconcell.server")

REPLACED = "replaced by a new program"  # the cell's reason when the loop starts its next program
#: failures the loop takes over: A.4's exception (the peg stopped on the board by the 10 N search
#: limit) and an operator's report. A timeout, the force limit or an unstable simulation still
#: end the run failed (their exception filed): resuming those needs more than a shifted target.
LOOP_REASONS = ("search_force_limit", "operator")
#: and, in a resumed attempt (after a strategy or a correction): its spiral search passed its
#: radius without finding the hole (core/skills/spiral_search.py), or the contact force limit —
#: the robot stopped safely on the board near the hole (measured once in 11 resumed attempts of
#: A, 0.1 mm off; in the first 50-fault campaign twice). The strategy's search goes on, or the
#: loop takes it as another exception, rather than the run failing.
RESUMED_REASONS = ("search_exhausted", "force_limit")
#: a resumed attempt that stops on the force limit this far (m) down the hole (the stop's pose_dz
#: feature, task frame) has found it: the insertion jammed, its exception is not one of context.
#: The loop retries the skill from there alone. Peg A's wiggle puts 30–39 N (filtered, limit 40 N)
#: on the walls at 18–35 mm depth (30 resumed attempts simulated, core/skills/README.md).
JAM_DEPTH = 0.005
#: m: a second jam within this depth of an earlier one in the same run stopped where the first did:
#: the run's force limit, not the aim, stops the peg there (peg A needs ≈ 30 N to reach its 40 mm
#: goal; at a 20 N limit it stops 15-17 mm down in every measured attempt, with or without the
#: wiggle), so a further retry cannot help and the operator is asked
JAM_REPEAT_TOL = 0.002
PROBE_LIFT = 0.012  # m: a probe's replay ends this far above the stop at least
PROBE_MOVE_S = 1.5  # s: a probe's replay (lift ≈ 10 mm, ≈ 2 mm across, down onto the approach)
#: m: where the knowledge base's strategy and the classifier's own aim (sign · magnitude along the
#: class's axis, 0 across) end farther apart than this, a resumed attempt that misses at the
#: strategy's end tries the classifier's aim next, before the probes along the axis. Half the
#: resumed spiral's 1.2 mm: nearer, that spiral already covered it. Why both: the corrections'
#: mean residual is the class's systematic error plus the people's and the classifier's noise,
#: and whether there is a systematic error is not known in advance. Measured on synthetic
#: corrections (the odds test's model: expert judgement σ 0.5 mm, magnitude σ 0.45 mm; 400 draws
#: each, 2026-12-24), the end within the spiral from 1 / 2 / 4 / 8 demonstrations — no systematic
#: error: classifier 0.995, LWR 0.760 / 0.902 / 0.963 / 0.983, LWR then the classifier's aim
#: 0.985 / 0.980 / 0.980 / 0.983; the classifier 1.5 mm off along the axis: classifier 0.25,
#: LWR 0.760 / 0.902 / 0.963 / 0.983, LWR then classifier 0.823 / 0.955 / 0.975 / 0.988. (A gate
#: that applies the residual only where it exceeds 2 σ/√n was measured too: 0.953 without and
#: 0.555 with the 1.5 mm error from one demonstration — it gives up what learning is for.) In the
#: 50-fault hard campaign (no systematic error; 28 strategy uses, the same queries): LWR's end
#: within 1.2 mm 79 %, the classifier's 82 %, the nearest single correction's 61 %.
CLASSIFIER_AIM_MIN = 0.0006
#: how the loop answers an exception it knows (PUT /api/strategies/policy): ``full`` the knowledge
#: base's LWR strategy and the probes; the baselines of the exception campaign (issue 20, the same
#: faults): ``no_probes`` the full loop without the probes; ``context`` the classifier's signed
#: magnitude along its axis, no stored correction, with the probes; ``search`` the same target
#: again with probes ±2 mm along x and y (no context); ``retry`` the same target again, up to
#: RETRIES more times (ReconCycle's own exception wrapper). Every other case goes to the operator.
POLICIES = ("full", "no_probes", "context", "search", "retry")
RETRIES = 2


def context_of(row: ExceptionRow):
    """The knowledge base's ExceptionContext of a filed exception: the label path, |magnitude| (m)
    and the F/T features (task frame) — the continuous context LWR is queried with. An
    unclassified exception gets the path ``("unclassified",)`` and is never matched (novel)."""
    ctx = row.context or {}
    feats = row.features or {}
    ft = np.array([feats.get(n) if feats.get(n) is not None else 0.0 for n in FT_NAMES if n.startswith("ft_")])
    levels = tuple(x for x in (ctx.get("levels") or ()) if x)
    if not levels:
        return ExceptionContext(("unclassified",), 0.0, ft, novel=True)
    conf = tuple(0.0 if c is None else float(c) for c in ctx.get("confidence") or ())
    mag = ctx.get("magnitude_m")
    across = ctx.get("across_m")
    return ExceptionContext(levels, abs(float(mag)) if mag is not None else 0.0, ft, confidences=conf,
                            novel=bool(ctx.get("novel")), across_m=math.nan if across is None else float(across))


def exception_pose(row: ExceptionRow, record: dict | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """TCP position (3,) m and rotation (3, 3), and the skill's target (3,) m, base, at the stop.
    ``record``: the cell's record of it (the event's), if at hand: no blob to unpack then."""
    arrays = record if record is not None else unpack_arrays(row.record, ("p_tcp_base", "R_tcp_base", "p_task_base"))
    p = np.asarray(arrays["p_tcp_base"], float).reshape(3)
    return (p, np.asarray(arrays.get("R_tcp_base", np.eye(3)), float).reshape(3, 3),
            np.asarray(arrays.get("p_task_base", p), float).reshape(3))


def _along(axis: int, offset: float) -> np.ndarray:
    """A probe's offset (base x, y, m) from the strategy's end: ``offset`` along ``axis``."""
    out = np.zeros(2)
    out[axis] = float(offset)
    return out


class StrategyService:
    def __init__(self, door, db, kb, episodes: Episodes):
        self.door, self.db, self.kb, self.eps = door, db, kb, episodes
        #: False: teach mode — every exception goes to the operator, even a known one (to give
        #: the knowledge base several demonstrations of a class, A.4 §4.3: −6 and −4 mm)
        self.autonomous = True
        self.policy = "full"  # POLICIES
        #: the full loop's search tries the classifier's own aim after the strategy's end
        #: (CLASSIFIER_AIM_MIN); False: the probes along the axis only
        self.classifier_aim = True
        self._retries: dict[int, int] = {}  # run id → retries used (policy "retry")

    # ---- the monitor's hooks ------------------------------------------------------------------
    def on_event(self, ev: dict) -> bool:
        run_id = ev.get("run_id")
        if run_id is None or "status" not in ev:
            return False
        with self.eps.lock:
            ep = self.eps.get(run_id)
            res = ev.get("result") if isinstance(ev.get("result"), dict) else {}
            if ep is not None and res.get("reason") == REPLACED:
                return True  # the loop's own hand-over from one program to the next
            if ev.get("exception_id") is not None:
                return self._exception(ev, ep)
            if ep is None:
                return False
            if ev.get("program") == "strategy_replay":
                self._replay_ended(ep, ev)
                return True
            self._run_ends(ep, ev)
            return False  # the run service closes the run

    def on_tick(self, now: float) -> None:
        pass

    def on_cell_error(self, err) -> None:
        with self.eps.lock:
            for rid in [r for r in list(self.eps._by_run)]:
                self.eps.drop(rid)

    # ---- steps --------------------------------------------------------------------------------
    def _exception(self, ev: dict, ep: Episode | None) -> bool:
        run_id, exc_id = ev["run_id"], ev["exception_id"]
        t0 = time.perf_counter()
        with self.db.read() as s:
            run = s.get(RunRow, run_id)
            exc = s.get(ExceptionRow, exc_id)
        if run is None or exc is None or self.door.active_run != run_id:
            return False
        try:
            spec = catalog.get_skill(run.skill)
        except Exception:
            return False
        if not resumable(spec) or not str(exc.reason).startswith(LOOP_REASONS + (RESUMED_REASONS if ep is not None else ())):
            if ep is not None:
                if ep.use_id is not None:
                    self._outcome(ep, False, f"the resumed skill failed: {exc.reason}")
                self.eps.drop(run_id)
            return False  # the run ends failed, its exception attached (issue 9 behaviour)
        if ep is not None and str(exc.reason).startswith("force_limit") and \
                float((exc.features or {}).get("pose_dz") or 0.0) > JAM_DEPTH:
            return self._retry(ep, exc, ev)
        after_strategy = False
        if ep is None:
            ep = Episode(run_id, run.skill, dict(run.params), t_run_start=float(ev.get("t_start") or 0.0),
                         t_skill_start=float(ev.get("t_start") or 0.0))
            self.eps.put(ep)
        else:
            if ep.use_id is not None and ep.probes:  # the strategy's own search goes on
                self._probe(ep, exc)
                return True
            if ep.use_id is not None:  # the strategy's resumed skill failed: hand over to the operator
                self._outcome(ep, False, f"the resumed skill met exception {exc_id}")
                after_strategy = True
                if self.policy == "retry" and self._retries.get(run_id, 0) < RETRIES:
                    self._retries[run_id] = self._retries.get(run_id, 0) + 1
                    after_strategy = False  # the wrapper's retry: the same target again
            set_states(self.door, self.db, ep, None, "unresolved", {"outcome": f"the resumed skill met exception {exc_id}"})
        ep.exceptions += 1
        ep.exception_id, ep.context_id, ep.correction_id, ep.strategy_shift = exc_id, None, None, None
        ep.strategy_end, ep.probes, ep.replay_for = None, [], None
        ep.t_exception_wall = t0
        p_exc, _, ep.p_task_base = exception_pose(exc, ev.get("exception") or None)
        if ep.p_nominal_base is None:
            params = run.params or {}
            ep.p_nominal_base = ep.p_task_base - [params.get("target_dx", 0.0), params.get("target_dy", 0.0), 0.0]
        if ep.first_exception_id is None:
            ep.first_exception_id, ep.p_first_target_base = exc_id, ep.p_task_base.copy()
        ev["t_start"] = ep.t_run_start  # if the run ends here, its record spans every program
        if ep.exceptions > MAX_EXCEPTIONS:
            return self._give_up(ep, exc, ev)
        ctx = context_of(exc)
        st = None
        lookup_ms = 0.0
        blind = self.policy in ("retry", "search")  # these ignore the context
        # a novel context: the knowledge base's corrections of novel ones (core.exceptions.strategy);
        # the classifier's own magnitude (policy "context") is not to be trusted there
        learns = self.policy in ("full", "no_probes")
        if not after_strategy and (blind or learns or not ctx.novel) and self.autonomous:
            t1 = time.perf_counter()
            try:
                st = self._strategy(ctx)
            except Exception:  # a knowledge base that cannot answer sends the case to a person
                log.exception("strategy lookup for exception %s", exc_id)
            lookup_ms = wall_ms_since(t1)
        if st is None:
            hold(self.door, ep)  # the cell holds since the failing tick; now as the run's program
            ep.state = "awaiting_operator"
            why = ("the strategy just failed" if after_strategy else "teach mode" if not self.autonomous else "unclassified" if ctx.label_path == ("unclassified",)
                   else f"novel context, no correction of a novel {ctx.level2} context yet" if ctx.novel and learns
                   else "novel context" if ctx.novel else f"no related correction for {ctx.level2}")
            set_states(self.door, self.db, ep, "awaiting_operator", "awaiting_operator",
                       {"waiting_because": why, "lookup_ms": round(lookup_ms, 2)})
            return True
        ep.strategy_shift = np.asarray(st.lateral_displacement_base, float)[:2]
        ep.state = "resolving"
        search = spec.resume_search(run.params) if hasattr(spec, "resume_search") else None
        aim = search.aim if search is not None else (0.0, 0.0)
        axis = {"x": 0, "y": 1}.get(ctx.label_path[0])
        ep.probes = [_along(axis, o) for o in (search.probes.get(ctx.label_path[0], ()) if search else ())] \
            if axis is not None else []
        if self.policy in ("no_probes", "retry"):
            ep.probes = []
        elif self.policy == "search" and search is not None:
            ep.probes = [_along(k, o) for k, a in enumerate("xy") for o in search.probes.get(a, ())]
        try:
            traj = anchored_trajectory(st, p_exc, ep.p_task_base, aim)
            ep.strategy_end = ep.next_aim = p_exc + traj[-1]
            if self.policy == "full" and self.classifier_aim and st.correction_ids:
                second = self._classifier_aim(ctx, ep, aim)
                if second is not None and np.linalg.norm(second - ep.strategy_end[:2]) > CLASSIFIER_AIM_MIN:
                    ep.probes.insert(0, second - ep.strategy_end[:2])
            prog = functools.partial(StrategyReplay, st.u, traj, st.duration, p_exc)
            prog()  # built once here (≈ 0.1 ms) so that a strategy the replay refuses is caught here
            self.door.submit(self.door.commands.StartProgram(program=prog, run_id=run_id), "the strategy")
        except (ValueError, ApiError) as e:  # never a silent failure: the operator takes over, told why
            return self._unplayable(ep, ctx, st, run.skill, str(getattr(e, "message", None) or e))
        start_ms = wall_ms_since(t0)
        # from the classification's start to the strategy submitted, storing the exception between
        # included (the issue's < 200 ms); and from the failing tick (the cell's wall clock)
        cls_ms = wall_ms_since(ev["classify_t0"]) if "classify_t0" in ev else (exc.classify_ms or 0.0) + start_ms
        stop_ms = (time.time() - ev["wall"]) * 1e3 if ev.get("wall") else None
        # stored once the robot moves: the use's outcome follows when the resumed skill ends
        ep.context_id = self.kb.add_context(ctx, exception_id=exc_id, skill=run.skill)
        ep.use_id = self.kb.record_use(ep.context_id, st)
        set_states(self.door, self.db, ep, "resolving", "resolving", {
            "by": "strategy", "use_id": ep.use_id, "correction_ids": list(st.correction_ids),
            "weights": [round(w, 4) for w in st.weights], "shift_base": ep.strategy_shift.tolist(),
            "end_rel_target_base": None if st.end_rel_target_base is None else st.end_rel_target_base.tolist(),
            "aim_base": list(aim),
            "lookup_ms": round(lookup_ms, 2), "strategy_start_ms": round(start_ms, 2),
            "classification_to_strategy_ms": round(cls_ms, 2),
            "stop_to_strategy_ms": round(stop_ms, 2) if stop_ms is not None else None})
        return True

    def _strategy(self, ctx):
        """The policy's strategy for a known exception (POLICIES), or None (the operator)."""
        if self.policy in ("full", "no_probes"):
            return self.kb.strategy_for(ctx, stop_offset=self._stop_offset)
        end = np.zeros(3)
        if self.policy == "context":
            off = classifier_offset_base(ctx.level2, ctx.magnitude_m, ctx.across_m)
            if off is None:
                return None
            end[:2] = off
        return direct_strategy(ctx.level2, end)

    @staticmethod
    def _classifier_aim(ctx, ep: Episode, aim) -> np.ndarray | None:
        """Where the classifier alone would aim (base x, y, m): sign · magnitude along the class's
        axis from this attempt's target, plus the resumed search's ``aim``; None for a class that
        is not axis + sign."""
        off = classifier_offset_base(ctx.level2, ctx.magnitude_m, ctx.across_m)
        if off is None:
            return None
        return np.asarray(ep.p_task_base, float)[:2] + np.asarray(aim, float).reshape(2) + off

    def _unplayable(self, ep: Episode, ctx, st, skill: str, why: str) -> bool:
        """The strategy could not be built or started: counted as a failed use of its class (so a
        poisoned demonstration gets flagged), and the run waits for the operator with the reason
        on the exception (the inbox shows ``waiting_because``)."""
        log.warning("run %s: the strategy for %s could not be played: %s", ep.run_id, ctx.level2, why)
        try:
            ep.context_id = self.kb.add_context(ctx, exception_id=ep.exception_id, skill=skill)
            ep.use_id = self.kb.record_use(ep.context_id, st)
            self._outcome(ep, False, f"could not be played: {why}")
        except Exception:
            log.exception("recording the unplayable strategy of run %s", ep.run_id)
        ep.strategy_shift, ep.strategy_end, ep.next_aim, ep.probes = None, None, None, []
        ep.state = "awaiting_operator"
        hold(self.door, ep)
        set_states(self.door, self.db, ep, "awaiting_operator", "awaiting_operator",
                   {"waiting_because": f"the strategy for {ctx.level2} could not be played: {why}",
                    "strategy_error": why, "correction_ids": list(st.correction_ids)})
        return True

    def _stop_offset(self, exc_id: int | None) -> np.ndarray | None:
        """Where exception ``exc_id`` stopped the tool relative to its attempt's target (base, m),
        from this server's exception record; None if it has none (a correction from another
        cell's exception: its strategy end is then not anchored on the target)."""
        if exc_id is None:
            return None
        with self.db.read() as s:
            row = s.get(ExceptionRow, exc_id)
        if row is None:
            return None
        p_d, _, t_d = exception_pose(row)
        return p_d - t_d

    def _probe(self, ep: Episode, exc: ExceptionRow) -> None:
        """The resumed attempt stopped on its search again: the next point of the strategy's
        search — the classifier's own aim (CLASSIFIER_AIM_MIN), then the probes along the fault's
        axis (core.skills.registry.ResumeSearch) — offset from where the first replay aimed. A short replay lifts the tool to that replay's end height and moves it
        across (so the peg does not drag over the board, and the resumed attempt's executed path
        starts above the board, where an operator's retrace can take it back to), then the skill
        resumes aiming there. The stop stays filed with the run, marked as the strategy's probe."""
        off = np.asarray(ep.probes.pop(0), float)
        p_exc, _, ep.p_task_base = exception_pose(exc)  # this attempt's target: resume() shifts from it
        aim = np.asarray(ep.strategy_end, float).copy()
        aim[:2] += off
        # at least PROBE_LIFT above this stop: the resumed attempt's path starts there, and the
        # operator's retrace (10 mm up the path) must find that much path if the probes run out
        aim[2] = max(aim[2], p_exc[2] + PROBE_LIFT)
        ep.next_aim = aim
        lift = np.array([0.0, 0.0, max(aim[2] - p_exc[2], 0.0)])
        rel = np.array([np.zeros(3), lift, aim - p_exc])
        ep.state = "resolving"
        ep.replay_for = exc.id
        self.door.submit(self.door.commands.StartProgram(
            program=functools.partial(StrategyReplay, np.array([0.0, 0.4, 1.0]), rel, PROBE_MOVE_S, p_exc),
            run_id=ep.run_id), "the strategy's probe")
        set_states(self.door, self.db, ep, "resolving", "resolved",
                   {"by": "strategy", "use_id": ep.use_id, "search_probe_of": ep.exception_id,
                    "probe_offset_m": off.tolist(),
                    "probe_aim_base": aim.tolist()}, exception_id=exc.id)

    def _retry(self, ep: Episode, exc: ExceptionRow, ev: dict) -> bool:
        """A resumed attempt found the hole and jammed in it (JAM_DEPTH): the exception it was
        resumed for is resolved; the skill starts again aiming where the peg went in — the jammed
        attempt's target, which its spiral search re-centred on the hole (the record's task frame),
        the shift taken from the run's unshifted target.
        Filed with the run as the loop's own retry; the strategy use, if any, is decided by how
        the retry ends."""
        ep.exceptions += 1
        ev["t_start"] = ep.t_run_start  # if the run ends here, its record spans every program
        if ep.exceptions > MAX_EXCEPTIONS:
            return self._give_up(ep, exc, ev)
        depth = float(exc.features["pose_dz"])
        if any(abs(depth - d) <= JAM_REPEAT_TOL for d in ep.jam_depths):
            return self._jammed_again(ep, exc, depth)
        ep.jam_depths.append(depth)
        set_states(self.door, self.db, ep, None, "resolved",
                   {"outcome": f"the resumed skill reached the hole ({depth * 1e3:.1f} mm down) and stopped on "
                               f"the force limit there (exception {exc.id}); retried"})
        ep.exception_id = exc.id
        _, _, p_found = exception_pose(exc)
        # resume() shifts by p_aim − p_task_base from ep.shift: the reference is the jammed
        # attempt's target before its spiral re-centred it (p_nominal_base: set at the first exception)
        ep.p_task_base = ep.p_nominal_base + [ep.shift[0], ep.shift[1], 0.0]
        resume(self.door, ep, p_aim=p_found)
        set_states(self.door, self.db, ep, "running", "resolving",
                   {"by": "retry", "jam_depth_m": depth, "resumed_shift_base": ep.shift.tolist()})
        return True

    def _jammed_again(self, ep: Episode, exc: ExceptionRow, depth: float) -> bool:
        """The retry stopped on the force limit as deep as an earlier attempt of this run: the
        limit holds the peg there, so the cell holds and asks the operator, saying what stops it.
        The hole was found (the jam is down it): a strategy use still open counts as succeeded."""
        if ep.use_id is not None:
            self._outcome(ep, True, f"found the hole; the run's force limit stopped the peg {depth * 1e3:.1f} mm down")
        first = min(ep.jam_depths, key=lambda d: abs(d - depth))
        limit = (ep.params or {}).get("force_limit")
        lim = f"{float(limit):g} N" if limit is not None else "the object's default"
        why = (f"jammed again: the peg stopped on the force limit ({lim}) {depth * 1e3:.1f} mm down the hole, "
               f"where the last retry stopped ({first * 1e3:.1f} mm); another retry at this limit stops there too. "
               f"Abort and run again with a higher force_limit, or correct it by hand")
        ep.exception_id, ep.state = exc.id, "awaiting_operator"
        ep.p_task_base = ep.p_nominal_base + [ep.shift[0], ep.shift[1], 0.0]  # this attempt's target
        hold(self.door, ep)
        set_states(self.door, self.db, ep, "awaiting_operator", "awaiting_operator",
                   {"waiting_because": why, "jam_depth_m": depth, "jam_depths_m": [*ep.jam_depths, depth]},
                   exception_id=exc.id)
        return True

    def _give_up(self, ep: Episode, exc: ExceptionRow, ev: dict) -> bool:
        """More than MAX_EXCEPTIONS in one run: the run ends failed (a loop that never converges
        must end), a strategy use still open counted as failed."""
        if ep.use_id is not None:
            self._outcome(ep, False, f"the run gave up after {MAX_EXCEPTIONS} exceptions")
        self.eps.drop(ep.run_id)
        ev["reason"] = f"{ev.get('reason') or exc.reason}; gave up after {MAX_EXCEPTIONS} exceptions in one run"
        return False

    def _replay_ended(self, ep: Episode, ev: dict) -> None:
        if ev.get("status") == "succeeded" and ep.strategy_shift is not None:
            res = ev.get("result") if isinstance(ev.get("result"), dict) else {}
            resume(self.door, ep, p_aim=ep.next_aim)
            # on the exception this replay answered: a probe's own stop, else the run's current one
            # (a probe after a jam retry once overwrote the retry's shift, −8 mm for a −6 mm fault)
            set_states(self.door, self.db, ep, "running", None, {"resumed_shift_base": ep.shift.tolist(),
                                                                "replay_end_error_m": res.get("end_error")},
                       exception_id=ep.replay_for)
            ep.replay_for = None
            return
        res = ev.get("result") if isinstance(ev.get("result"), dict) else {}
        why = f"replay {ev.get('status')}: {res.get('failure_reason') or res.get('reason') or 'no reason given'}"
        self._outcome(ep, False, why)
        ep.state = "awaiting_operator"
        hold(self.door, ep)
        set_states(self.door, self.db, ep, "awaiting_operator", "awaiting_operator",
                   {"waiting_because": f"the strategy failed ({why})", "strategy_error": why})

    def _run_ends(self, ep: Episode, ev: dict) -> None:
        """The run's last program ended (the resumed skill, or an abort in any state)."""
        ok = ev.get("status") == "succeeded"
        if ep.use_id is not None:
            self._outcome(ep, ok, "" if ok else f"run {ev.get('status')}")
        if ep.correction_id is not None:
            try:  # an abort during a recording drops it (discard), nothing half-written remains
                if self.kb.correction(ep.correction_id).status == "recording":
                    self.kb.discard(ep.correction_id)
            except Exception:
                log.exception("discarding correction %s at the run's end", ep.correction_id)
        set_states(self.door, self.db, ep, None, "resolved" if ok else "unresolved")
        ev["t_start"] = ep.t_run_start
        self._retries.pop(ep.run_id, None)
        self.eps.drop(ep.run_id)

    def _outcome(self, ep: Episode, ok: bool, note: str) -> None:
        try:
            self.kb.record_outcome(ep.use_id, ok, note)
        except Exception:
            log.exception("outcome of strategy use %s", ep.use_id)
        ep.use_id = None

    # ---- requests -----------------------------------------------------------------------------
    def raise_exception(self, run_id: int, note: str) -> None:
        """An operator's report on a running skill: the cell stops it like a failure of its own."""
        with self.eps.lock:
            ep = self.eps.get(run_id)
            snap = self.door.snapshot().get("program") or {}
            if self.door.active_run != run_id or snap.get("run_id") != run_id or (ep is not None and ep.state != "running"):
                state = ep.state if ep is not None else ("not active" if self.door.active_run != run_id else "starting")
                raise conflict(f"run {run_id} has no running skill to stop (it is {state})", state=state)
            self.door.submit(self.door.commands.RaiseException(note=note), "the exception")

    def retire(self, level2: str) -> dict:
        """Retire a class's strategy (its corrections stay, marked ``retired``): the next exception
        of the class goes to the operator. 404 if the class has no finished correction."""
        try:
            ids = self.kb.retire(level2, note="retired from the dashboard")
        except NotFound as e:
            raise not_found(str(e)) from None
        for cid in ids:
            self.door.bus.publish({"type": "correction", "correction": {"id": cid, "status": "retired"}})
        return {"level2": level2, "retired_correction_ids": ids}

    def stats(self) -> dict:
        """GET /api/strategies: per level-2 class, and every context with its corrections."""
        out = []
        for st in self.kb.strategy_stats():
            corr = self.kb.corrections(status="finished", level2=st.level2)
            out.append({"level2": st.level2, "n_corrections": st.n_corrections, "uses": st.uses,
                        "succeeded": st.succeeded, "failed": st.failed, "success_rate": st.success_rate,
                        "consecutive_failures": st.consecutive_failures, "flagged": st.flagged,
                        "corrections": [{"id": c.id, "label": c.label, "exception_id": c.exception_id,
                                         "cell": c.cell, "duration_s": c.duration_s,
                                         "displacement_base": c.displacement_base} for c in corr]})
        return {"items": out, "autonomous": self.autonomous}
