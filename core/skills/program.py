"""A skill as a :class:`core.control.base.Program`: a py_trees tree ticked once per 1 ms tick,
plus the guards every skill shares (timeout, force limit, instability) and its result record.

Behaviours never compute torques: they write the context's command, and the skill's
``control`` turns that into joint torques after the tree has been ticked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import py_trees

from core.estimation.filters import BlackmanFilter
from core.observation import Observation
from core.skills.nodes import FAILURE, INVALID, RUNNING, SUCCESS


@dataclass
class Metrics:
    """Accumulated over a run. Forces N (norm of the environment's force on the tool), energy J."""

    max_force: float = 0.0  # raw F/T, includes 1-tick impact spikes of the stiff contacts
    max_force_filtered: float = 0.0  # after the eq. 6 Blackman filter: what the limit checks
    energy: float = 0.0  # ∫ |(τ − c − g)ᵀ q̇| dt: mechanical work of the controller, J
    d_sum: float = 0.0
    n: int = 0
    d_last: float = float("nan")


@dataclass
class Trace:
    """Per-tick samples for plots, one list per column; filled only when recording."""

    columns: tuple[str, ...]
    rows: list[tuple[float, ...]] = field(default_factory=list)

    def array(self) -> np.ndarray:
        return np.array(self.rows, dtype=float).reshape(-1, len(self.columns))


class FtRing:
    """The last ``n`` ticks of the wrist F/T: rows [t (s), f (N), m (Nm)], the environment's wrench
    on the tool at the TCP in base axes (``Observation.wrench_ext``). Written every tick, read
    once when a skill fails (core.exceptions.record). It keeps each tick's own wrench array (the
    observation's, never written again) and time in Python lists: two list stores a tick, where a
    row copy into one array was three numpy calls (2.7 µs a tick beside mj_step, measured)."""

    def __init__(self, n: int = 1000):
        self.n = n
        self._t: list[float] = [0.0] * n
        self._w: list[np.ndarray | None] = [None] * n
        self.i = 0  # ticks written so far

    def push(self, t: float, wrench: np.ndarray) -> None:
        j = self.i % self.n
        self._t[j] = t
        self._w[j] = wrench
        self.i += 1

    def array(self) -> np.ndarray:
        """(k, 7) rows in time order, k = min(ticks written, n)."""
        n, i = self.n, self.i
        order = range(i) if i <= n else [*range(i % n, n), *range(i % n)]
        out = np.zeros((len(order), 7))
        for r, j in enumerate(order):
            out[r, 0] = self._t[j]
            out[r, 1:] = self._w[j]
        return out


class SkillProgram:
    """Base of every skill. Subclasses set ``root`` and implement ``control`` (torque from the
    context's command), ``distance_to_goal`` (m) and optionally ``before_tree`` / ``guard`` /
    ``live`` / ``trace_row`` / ``tanks``.

    ``t_max`` s is the timeout; ``force_limit`` N the largest admissible contact force, checked
    on the force norm after the A.1 eq. 6 Blackman filter (N = 50, 1 ms samples): the stiff
    tight-fit contacts (models/contact.py) turn every touch at a few mm/s into a one-tick spike
    of m·v/dt, tens of N, that a real F/T sensor's bandwidth would not show; ``v_limit`` m/s the
    TCP speed above which the run counts as unstable.
    """

    name = "skill"
    trace_columns: tuple[str, ...] = ()
    #: the root's children (every skill's root is a memory Sequence: Approach, Contact, the task)
    #: in the skill's own words, for ``phase_reached``; empty: the nodes' names
    phase_words: tuple[str, ...] = ()

    def __init__(self, root: py_trees.behaviour.Behaviour, t_max: float, force_limit: float,
                 v_limit: float = 0.5, record: bool = False):
        self.root = root
        self.t_max = t_max
        self.force_limit = force_limit
        self.v_limit = v_limit
        self.metrics = Metrics()
        self._f_filter = BlackmanFilter(50)
        self.f_filtered = 0.0
        self.trace = Trace(self.trace_columns) if record else None
        self._status = "running"
        self.failure_reason: str | None = None
        self.t0 = 0.0
        self.t = 0.0  # s since start
        self.t_exe: float | None = None
        self.obs: Observation | None = None
        self._paths: dict[int, str] = {}
        self._tip = "-"
        self._phase_node = None  # the root's running child at the last tick
        self.phase_index = -1  # the furthest of the root's children reached (a memory Sequence only goes on)
        self._node_at_end: str | None = None  # the tree's tip when the run ended (its path)
        #: the last 1 s of the wrist F/T, for the exception record of a failed run
        self.ft_history = FtRing(1000)

    # ---- hooks --------------------------------------------------------------------------------
    def before_tree(self, obs: Observation) -> None:
        """Update estimators before the tree reads them."""

    def guard(self, obs: Observation) -> str | None:
        """A skill-specific failure reason, or None."""
        return None

    def control(self, obs: Observation) -> np.ndarray:
        raise NotImplementedError

    def distance_to_goal(self, obs: Observation) -> float:
        raise NotImplementedError

    def live(self) -> dict[str, float | str]:
        return {}

    def tanks(self) -> dict[str, float]:
        return {}

    def goal_position(self) -> np.ndarray | None:
        """Where the skill is headed, base frame, m (shown as the goal frame in the 3D view)."""
        return None

    def trace_row(self, obs: Observation) -> tuple[float, ...]:
        return ()

    def task_frame(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The skill's nominal target as (p (3,) m, R (3, 3)) in the base frame: where it believes
        the work is (for insertion the hole entry, tool axes at fit). The exception record
        expresses the F/T and the TCP pose in it. None: the skill has none."""
        p_hole = getattr(self, "p_hole", None)
        pose = getattr(self, "approach_pose", None)
        if p_hole is not None and pose is not None:  # the insertion skill's nominal hole frame
            return np.asarray(p_hole, float), np.asarray(pose[1], float)
        goal = self.goal_position()
        return None if goal is None else (np.asarray(goal, float), np.eye(3))

    # ---- Program protocol ---------------------------------------------------------------------
    def start(self, obs: Observation) -> None:
        self.obs = obs
        self.t0 = obs.t
        self.root.setup_with_descendants()

    def _finish(self, status: str, reason: str | None) -> None:
        self._status = status
        self.failure_reason = reason
        self.t_exe = self.t
        # before the stop below clears it: the leaf that was running (a timeout or guard) or that
        # failed (the Sequence keeps its failed child), i.e. where in the tree the run ended
        tip = self.root.tip()
        self._node_at_end = self._path(tip) if tip is not None else None
        if self.root.status == RUNNING:
            self.root.stop(INVALID)

    def _check(self, obs: Observation) -> str | None:
        fx, fy, fz, _, _, _ = obs.wrench_ext.tolist()  # one numpy call: a slice and a dot were two
        f = math.sqrt(fx * fx + fy * fy + fz * fz)
        ff = self.f_filtered = self._f_filter.update(f)
        m = self.metrics
        if f > m.max_force:
            m.max_force = f
        if ff > m.max_force_filtered:
            m.max_force_filtered = ff
        if self.t > self.t_max:
            return "timeout"
        if ff > self.force_limit:
            return "force_limit"
        vx, vy, vz, _, _, _ = obs.dyn.v_tcp.tolist()
        sp = vx * vx + vy * vy + vz * vz
        if not sp <= self.v_limit * self.v_limit:  # also catches NaN
            return "instability"
        return self.guard(obs)

    def tick(self, obs: Observation) -> np.ndarray:
        self.obs = obs
        self.t = obs.t - self.t0
        if self._status == "running":
            self.ft_history.push(obs.t, obs.wrench_ext)
            self.before_tree(obs)
            self.root.tick_once()
            child = getattr(self.root, "current_child", None)
            if child is not self._phase_node:  # a phase change: once or twice a run
                self._phase_node = child
                kids = getattr(self.root, "children", ())
                if child in kids:
                    self.phase_index = max(self.phase_index, kids.index(child))
            if self.root.status == SUCCESS:
                self._finish("succeeded", None)
            elif self.root.status == FAILURE:
                self._finish("failed", getattr(self, "tree_failure", None) or "tree_failure")
            else:
                reason = self._check(obs)
                if reason is not None:
                    self._finish("failed", reason)
        tau = self.control(obs)
        if self._status == "running":
            m = self.metrics
            m.energy += abs(tau.dot(obs.dq) - obs.dyn.nle.dot(obs.dq)) * 1e-3
            d = self.distance_to_goal(obs)
            m.d_sum += d
            m.n += 1
            m.d_last = d
            if self.trace is not None:
                self.trace.rows.append(self.trace_row(obs))
        return tau

    def _path(self, node: py_trees.behaviour.Behaviour) -> str:
        key = id(node)
        p = self._paths.get(key)
        if p is None:
            names = []
            while node is not None:
                names.append(node.name)
                node = node.parent
            p = self._paths[key] = "/".join(reversed(names))
        return p

    def status(self) -> str:
        return self._status

    def info(self) -> dict[str, float | str]:
        if self._status == "running":  # here, not in tick: headless runs never ask (3 calls a tick)
            tip = self.root.tip()
            self._tip = self._path(tip) if tip is not None else "-"
        out: dict[str, float | str] = {"bt_node": self._tip, "skill_t": self.t}
        p_d = getattr(self, "p_d", None)  # the impedance set-point the behaviours wrote: the target
        if p_d is not None:
            out["target_x"], out["target_y"], out["target_z"] = p_d.tolist()
        goal = self.goal_position()
        if goal is not None:
            out["goal_x"], out["goal_y"], out["goal_z"] = goal.tolist()
        out.update(self.live())
        for k, v in self.tanks().items():
            out[k] = v
        return out

    def phase_reached(self) -> str | None:
        """The furthest phase (child of the root) the run got to, in the skill's words."""
        kids = getattr(self.root, "children", ())
        if self.phase_index < 0 or self.phase_index >= len(kids):
            return None
        words = self.phase_words
        return words[self.phase_index] if self.phase_index < len(words) else kids[self.phase_index].name

    def node_at_end(self) -> str | None:
        """The tree node the run ended in, as its path ("Insertion/Repeat/Loop/Fallback/Wiggle";
        for an FSM skill its state, "InsertionFSM/Wiggle"); while running (an abort's partial
        result) the node it is in now."""
        if self._status == "running":
            tip = self.root.tip()
            return self._path(tip) if tip is not None else None
        return self._node_at_end

    def result(self) -> dict[str, Any]:
        m = self.metrics
        return {
            "skill": self.name,
            "outcome": self._status,
            "failure_reason": self.failure_reason,
            "phase_reached": self.phase_reached(),
            "node_at_end": self.node_at_end(),
            "phases": list(self.phase_words) or [c.name for c in getattr(self.root, "children", ())],
            "t_exe": self.t_exe if self.t_exe is not None else self.t,
            "max_force": m.max_force,
            "max_force_filtered": m.max_force_filtered,
            "d_final": m.d_last,
            "d_mean": m.d_sum / m.n if m.n else float("nan"),
            "energy": m.energy,
            "tanks": self.tanks(),
        }

    def on_input(self, payload: dict[str, Any]) -> None:
        pass
