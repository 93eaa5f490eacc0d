"""``reconcell learn SKILL --params a,b,… …``: run (or resume) a learning job from the shell,
with a progress bar (update, best cost, roll-outs per minute) and a learning-curve figure.

Everything is checked before the first roll-out: the skill, the parameters (they must exist and
have finite bounds in the skill's model), K ≥ 2, the fixed ``--param`` values, the database
URL, and the executor (a Ray that cannot be reached fails here, with its address).
"""

from __future__ import annotations

import argparse
import json
import sys

from core.control.task_energy import TANK_PARAM
from core.learning.cost import FAILURE_DISTANCES
from core.learning.plots import learning_curve


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "learn", help="learn a skill's parameters (PI^BB) or its task energy (CMA-ES) from roll-outs",
        description="Learn skill parameters from headless roll-outs (A.1 §II-D PI^BB, cost eq. 11) or the "
                    f"initial tank energy ({TANK_PARAM}, D3.3 §3, CMA-ES, cost = energy left). Checkpointed "
                    "after every update in the database; --resume JOB continues a killed job.")
    p.add_argument("skill", nargs="?", help="skill name (`reconcell run list`); not needed with --resume")
    p.add_argument("--params", help=f"comma-separated parameters to learn, e.g. a_x,a_y,a_rz; {TANK_PARAM} "
                                    "learns the task energy (J)")
    p.add_argument("--algorithm", choices=["pibb", "cmaes"], default="pibb")
    p.add_argument("--updates", type=int, default=10, help="number of updates (default 10)")
    p.add_argument("--rollouts", type=int, default=10, help="roll-outs per update K ≥ 2 (default 10)")
    p.add_argument("--executor", choices=["pool", "ray"], default=None,
                   help="where roll-outs run (default pool; with --resume: the job's own)")
    p.add_argument("--address", "--ray-address", dest="address",
                   help="Ray cluster: HOST:PORT of the head (`ray start --head` prints it), ray://HOST:10001 "
                        "(Ray Client) or auto; default: start a local Ray")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel roll-outs (default 2; with --resume: the job's own)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="fixed parameter value, or the start value of a learned one (repeatable)")
    p.add_argument("--sd0", type=float, default=0.1, help="initial σ as a fraction of each box width (default 0.1)")
    p.add_argument("--min-sd", type=float, default=0.0, help="PI^BB: floor of σ, fraction of the box width (default 0)")
    p.add_argument("--offset", type=float, default=0.0,
                   help="random fixture offset per roll-out, uniform in ±OFFSET m (default 0: nominal scene)")
    p.add_argument("--failure-distance", choices=FAILURE_DISTANCES, default="mean",
                   help="eq. 11's d for a failed roll-out: the run's mean distance to the goal (A.1, default) "
                        "or where it ended (core/learning/cost.py says when that matters)")
    p.add_argument("--db", default="sqlite:///reconcell.db", help="SQLAlchemy URL (default sqlite:///reconcell.db)")
    p.add_argument("--resume", metavar="JOB", help="continue the job JOB from its last checkpoint")
    p.add_argument("--plot", metavar="FILE.png", help="save the learning curve")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object at the end")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)
    return p


def _config(a):
    # the skills and the simulator (the registry, the job's roll-outs): 9–17 s at import (python -X
    # importtime, 2 cores at load 25); `reconcell --help` builds this module's parser, so only a
    # `learn` run pays it
    from core.learning.job import JobConfig
    from core.learning.space import LearningInputError
    from core.skills.runner import parse_assignments
    from core.skills.registry import SkillInputError

    if not a.skill:
        raise LearningInputError("skill: give the skill to learn (or --resume JOB)")
    if not a.params:
        raise LearningInputError("params: give the parameters to learn, e.g. --params a_x,a_y")
    try:
        fixed = parse_assignments(a.param)
    except SkillInputError as e:
        raise LearningInputError(str(e)) from None
    return JobConfig(skill=a.skill, params=[s.strip() for s in a.params.split(",") if s.strip()],
                     algorithm=a.algorithm, updates=a.updates, rollouts=a.rollouts, seed=a.seed, fixed=fixed,
                     sd0_frac=a.sd0, min_sd_frac=a.min_sd, offset_half_range=a.offset,
                     executor=a.executor or "pool", workers=2 if a.workers is None else a.workers, address=a.address,
                     failure_distance=a.failure_distance)


def main(a) -> int:
    # the simulator, SQLAlchemy, Ray's client: only a `learn` run needs them (see _config)
    from core.learning.job import LearningJob
    from core.learning.executors import make_executor
    from core.learning.store import LearningStore

    store = LearningStore(a.db)
    ex = None
    try:
        if a.resume:
            job = LearningJob.resume(store, a.resume, executor=a.executor, workers=a.workers, address=a.address)
        else:
            cfg = _config(a)
            cfg.validate()
        c = job.config if a.resume else cfg
        ex = make_executor(c.executor, c.workers, c.address)
        ex.check()  # one Ray start for the check and the job
        if not a.resume:
            job = LearningJob.create(cfg, store, check_executor=False)
        print(f"learning job {job.id}: {job.config.skill} {','.join(job.config.params)} by {job.config.algorithm}, "
              f"{job.config.updates} updates × K = {job.config.rollouts} on {job.config.executor} "
              f"({job.config.workers} workers); resume with --resume {job.id} --db {a.db}", file=sys.stderr, flush=True)
        bar = None
        if not a.no_progress:
            from tqdm import tqdm
            bar = tqdm(total=job.config.updates * job.config.rollouts, initial=job.updates_done * job.config.rollouts,
                       unit="roll-out", file=sys.stderr, dynamic_ncols=True)

        def progress(p):
            if bar is None:
                return
            bar.n = p.update * p.rollouts + p.rollouts_done
            best = "–" if p.best_cost is None else f"{p.best_cost:.4g}"
            rpm = "–" if p.rollouts_per_min is None else f"{p.rollouts_per_min:.1f}"
            bar.set_postfix_str(f"update {min(p.update + 1, p.updates)}/{p.updates}, best cost {best}, {rpm} roll-outs/min")
            bar.refresh()

        try:
            summary = job.run(progress, executor=ex)
        finally:
            if bar is not None:
                bar.close()
        if a.plot:
            learning_curve(job.history, a.plot, f"{job.config.skill}: {','.join(job.config.params)} "
                           f"({job.config.algorithm}, K = {job.config.rollouts}, job {job.id})",
                           energy_task=job.config.energy_task)
        print(f"job {job.id} {summary['status']}: {summary['updates_done']} updates, best cost "
              f"{summary['best_cost']:.4g} with {json.dumps(summary['best_params'])}; mean now "
              f"{json.dumps(summary['mean'])}" + (f"; curve in {a.plot}" if a.plot else ""), file=sys.stderr)
        if a.json:
            print(json.dumps({k: summary[k] for k in ("job_id", "status", "updates_done", "best_cost", "best_params", "mean")}))
        return 0
    finally:
        if ex is not None:
            ex.close()
        store.close()
