"""A learning job: the optimizer, the roll-outs and the checkpoints, run update by update.

``LearningJob.create(config, store)`` checks everything before any roll-out (unknown or
unbounded parameters, K < 2, a bad fixed parameter, an unreachable executor: one
:class:`LearningInputError` each) and records the job; ``LearningJob.resume(store, job_id)``
rebuilds it from its last checkpoint. ``run(progress_callback, should_stop)`` is what a CLI or
a server thread calls: progress after every roll-out and update, and a cooperative stop checked
between roll-out batches (the update in flight finishes, is checkpointed, then the job stops as
``cancelled``; it can be resumed later).

Which cost: A.1 eq. 11 for skill parameters; when ``E_tank0`` (core.learning.space.TANK_PARAM)
is among the learned parameters the roll-outs run inside the task-energy tank and the cost is
the energy left (D3.3 §3, core.learning.cost).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from core.learning.cmaes import CMAES
from core.learning.cost import FAILURE_DISTANCES, energy_cost, eq11_cost
from core.learning.executors import make_executor
from core.learning.pibb import PIBB
from core.learning.rollout import RolloutSpec
from core.learning.schedule import longest_first
from core.learning.space import TANK_PARAM, LearningInputError, ParamSpace, make_space, start_point
from core.learning.store import LearningStore
from core.skills.registry import SkillInputError, parse_params

ALGORITHMS = ("pibb", "cmaes")
EXECUTORS = ("pool", "ray")
PAST_UPDATES = 2  # updates whose roll-out durations predict the next one's (schedule.py)


@dataclass
class JobConfig:
    skill: str
    params: list[str]  # learned parameter names
    algorithm: str = "pibb"
    updates: int = 10
    rollouts: int = 10  # K per update
    seed: int = 0
    #: values of the other parameters (and start values of learned ones), as for ``reconcell run``
    fixed: dict = field(default_factory=dict)
    #: initial exploration σ per learned parameter, as a fraction of its box width
    sd0_frac: float = 0.1
    #: PI^BB: floor of σ as a fraction of the box width (0: eq. 16 as printed)
    min_sd_frac: float = 0.0
    tank_eps: float = 0.05  # J, ε of the task-energy tank
    offset_half_range: float = 0.0  # m, random fixture offset per roll-out (0: nominal scene)
    #: eq. 11's d on failure: the run's mean distance to the goal, or where it ended (core.learning.cost)
    failure_distance: str = "mean"
    executor: str = "pool"
    workers: int = 2
    address: str | None = None

    def validate(self) -> ParamSpace:
        if self.algorithm not in ALGORITHMS:
            raise LearningInputError(f"algorithm: {self.algorithm!r} is not one of {', '.join(ALGORITHMS)}")
        if self.executor not in EXECUTORS:
            raise LearningInputError(f"executor: {self.executor!r} is not one of {', '.join(EXECUTORS)}")
        if not (isinstance(self.rollouts, int) and self.rollouts >= 2):
            raise LearningInputError(f"rollouts: K must be an integer ≥ 2 (eq. 12 needs two costs), got {self.rollouts!r}")
        if not (isinstance(self.updates, int) and 1 <= self.updates <= 10000):
            raise LearningInputError(f"updates: must be an integer in [1, 10000], got {self.updates!r}")
        if not (isinstance(self.workers, int) and 1 <= self.workers <= 256):
            raise LearningInputError(f"workers: must be an integer in [1, 256], got {self.workers!r}")
        if not (0.0 < self.sd0_frac <= 1.0):
            raise LearningInputError(f"sd0_frac: must be in (0, 1], got {self.sd0_frac!r}")
        if not (0.0 <= self.tank_eps <= 1.0):
            raise LearningInputError(f"tank_eps: must be in [0, 1] J, got {self.tank_eps!r}")
        if self.failure_distance not in FAILURE_DISTANCES:
            raise LearningInputError(f"failure_distance: {self.failure_distance!r} is not one of "
                                     f"{', '.join(FAILURE_DISTANCES)}")
        if not (0.0 <= self.offset_half_range <= 0.005):
            raise LearningInputError(f"offset_half_range: must be in [0, 0.005] m, got {self.offset_half_range!r}")
        space = make_space(self.skill, self.params, allow_tank=True)
        try:
            parse_params(self.skill, {k: v for k, v in self.fixed.items() if k != TANK_PARAM})
        except SkillInputError as e:
            raise LearningInputError(f"fixed: {e}") from None
        return space

    @property
    def energy_task(self) -> bool:
        return TANK_PARAM in self.params


@dataclass
class Progress:
    """What a progress bar or a REST poll shows. Costs as the job's cost function (no unit for
    eq. 11; J for the task energy)."""

    job_id: str
    update: int  # updates finished
    updates: int
    rollouts_done: int  # in the current update
    rollouts: int  # K
    best_cost: float | None
    last_cost_mean: float | None  # mean cost of the last finished update
    rollouts_per_min: float | None  # over this run() call
    status: str


class LearningJob:
    def __init__(self, store: LearningStore, job_id: str, config: JobConfig, space: ParamSpace):
        self.store, self.id, self.config, self.space = store, job_id, config, space
        self.opt = self._optimizer()
        self.best_cost: float | None = None
        self.best_params: dict | None = None
        self.history: list[dict] = []  # per update: costs, mean, sd
        #: the last updates' samples and simulated roll-out durations, s: the start order (schedule.py)
        self._past: list[tuple[list, list[float]]] = []
        self.longest_first = True  # False: start in sample order (bench learn's control)
        self.last_order: list[int] = []  # the start order of the last update's roll-outs
        last = store.last_update(job_id)
        if last is not None:
            self.opt.restore(last.optimizer_state)
            for u in store.updates(job_id):
                self._note_update(u.update, u.samples, u.costs, u.mean, u.sd)
                self._note_durations(u.samples, u.rollouts)

    # ---- construction ------------------------------------------------------------------------
    @classmethod
    def create(cls, config: JobConfig, store: LearningStore, check_executor: bool = True) -> "LearningJob":
        space = config.validate()
        if check_executor:
            ex = make_executor(config.executor, config.workers, config.address)
            try:
                ex.check()
            finally:
                ex.close()
        jid = store.create_job(config.skill, config.algorithm, asdict(config))
        return cls(store, jid, config, space)

    @classmethod
    def resume(cls, store: LearningStore, job_id: str, **overrides) -> "LearningJob":
        """The job ``job_id`` from its last checkpoint; ``overrides`` may change where it runs
        (executor, workers, address), nothing that would change its results."""
        row = store.job(job_id)
        if row is None:
            raise LearningInputError(f"resume: no learning job {job_id!r} in this database")
        bad = set(overrides) - {"executor", "workers", "address"}
        if bad:
            raise LearningInputError(f"resume: only executor, workers, address can change, not {', '.join(sorted(bad))}")
        cfg = JobConfig(**{**row.config, **{k: v for k, v in overrides.items() if v is not None}})
        return cls(store, job_id, cfg, cfg.validate())

    def _optimizer(self):
        c = self.config
        x0 = start_point(self.space, c.fixed)
        sd0 = c.sd0_frac * self.space.span()
        if c.algorithm == "pibb":
            return PIBB.create(self.space, x0, sd0, c.rollouts, c.seed, min_sd_frac=c.min_sd_frac)
        return CMAES.create(self.space, x0, sd0, c.rollouts, c.seed)

    # ---- bookkeeping -------------------------------------------------------------------------
    def _note_update(self, u, samples, costs, mean, sd) -> None:
        costs = [float(x) for x in costs]
        k = int(np.argmin(costs))
        if self.best_cost is None or costs[k] < self.best_cost:
            self.best_cost = costs[k]
            self.best_params = self.space.as_dict(samples[k])
        self.history.append({"update": u, "costs": costs, "mean": list(mean), "sd": list(sd),
                             "cost_mean": float(np.mean(costs)), "cost_sd": float(np.std(costs)),
                             "cost_min": float(np.min(costs))})

    def _note_durations(self, samples, results) -> None:
        self._past = (self._past + [(list(samples), [float(r.get("sim_time") or 0.0) for r in results])])[-PAST_UPDATES:]

    def start_order(self, samples: np.ndarray) -> list[int]:
        """Which roll-out to start first: the longest predicted from the last updates (schedule.py)."""
        if not self._past or not self.longest_first:
            return list(range(len(samples)))
        px = np.array([x for xs, _ in self._past for x in xs], dtype=float)
        pt = np.array([t for _, ts in self._past for t in ts])
        return longest_first(samples, px, pt, self.space.span())

    @property
    def updates_done(self) -> int:
        return self.opt.update

    def t_max(self) -> float:
        return float(parse_params(self.config.skill, {k: v for k, v in self.config.fixed.items()
                                                      if k != TANK_PARAM}).t_max)

    def specs(self, samples: np.ndarray) -> list[RolloutSpec]:
        c, u = self.config, self.opt.update
        out = []
        for k, x in enumerate(samples):
            vals = self.space.as_dict(x)
            e0 = vals.pop(TANK_PARAM, None)
            params = {**{kk: v for kk, v in c.fixed.items() if kk != TANK_PARAM}, **vals}
            seed = int(np.random.SeedSequence([c.seed, u, k]).generate_state(1)[0])
            out.append(RolloutSpec(c.skill, params, seed=seed, update=u, k=k, tank_e0=e0, tank_eps=c.tank_eps,
                                   offset_half_range=c.offset_half_range))
        return out

    def cost(self, result: dict, sample: np.ndarray) -> float:
        if self.config.energy_task:
            e0 = float(self.space.as_dict(sample)[TANK_PARAM])
            return energy_cost(result, e0, self.space.upper[self.space.names.index(TANK_PARAM)])
        return eq11_cost(result, self.t_max(), self.config.failure_distance)

    # ---- running -----------------------------------------------------------------------------
    def step(self, ex, on_result: Callable[[int, dict], None] | None = None) -> tuple[list[dict], float]:
        """One update: K samples, their roll-outs on ``ex`` (the longest predicted first), the
        optimizer's update, the checkpoint. Returns the results (in sample order) and the wall
        time of the roll-outs alone, s."""
        u = self.opt.update
        samples = self.opt.ask()
        tu = time.perf_counter()
        self.last_order = self.start_order(samples)
        results = ex.map(self.specs(samples), on_result, order=self.last_order)
        wall = time.perf_counter() - tu
        costs = np.array([self.cost(r, x) for r, x in zip(results, samples)])
        self.opt.tell(samples, costs)
        mean, sd = self.opt.mean.tolist(), self.opt.sd.tolist()
        self._note_update(u, samples.tolist(), costs.tolist(), mean, sd)
        self._note_durations(samples.tolist(), results)
        self.store.checkpoint(self.id, u, samples.tolist(), costs.tolist(), results, mean, sd,
                              self.opt.state(), wall, self.best_cost, self.best_params)
        return results, wall

    def run(self, progress_callback: Callable[[Progress], None] | None = None,
            should_stop: Callable[[], bool] | None = None, executor=None) -> dict:
        """Run the remaining updates; returns :meth:`summary`. Exceptions other than a stop
        mark the job ``failed`` with the message and propagate."""
        c = self.config
        own = executor is None
        ex = executor or make_executor(c.executor, c.workers, c.address)
        t0, n_done = time.perf_counter(), 0
        status = "running"

        def report(k_done: int, st: str) -> None:
            if progress_callback is None:
                return
            el = time.perf_counter() - t0
            rate = (n_done + k_done) / el * 60 if el > 0 and n_done + k_done > 0 else None
            last = self.history[-1]["cost_mean"] if self.history else None
            progress_callback(Progress(self.id, self.opt.update, c.updates, k_done, c.rollouts, self.best_cost,
                                       last, rate, st))

        try:
            ex.check()
            self.store.set_status(self.id, "running")
            report(0, status)
            while self.opt.update < c.updates:
                if should_stop is not None and should_stop():
                    status = "cancelled"
                    break
                done = [0]

                def on_result(_i, _r):
                    done[0] += 1
                    report(done[0], status)

                results, _wall = self.step(ex, on_result)
                n_done += len(results)
                report(0, status)
            else:
                status = "done"
            self.store.set_status(self.id, status)
        except BaseException as e:
            self.store.set_status(self.id, "failed" if not isinstance(e, KeyboardInterrupt) else "cancelled",
                                  error=f"{type(e).__name__}: {e}")
            raise
        finally:
            if own:
                ex.close()
        report(0, status)
        return self.summary()

    def summary(self) -> dict:
        row = self.store.job(self.id)
        return {"job_id": self.id, "status": row.status if row else None, "config": asdict(self.config),
                "updates_done": self.opt.update, "best_cost": self.best_cost, "best_params": self.best_params,
                "mean": self.space.as_dict(self.opt.mean), "history": self.history}

