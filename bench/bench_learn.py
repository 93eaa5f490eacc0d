"""``reconcell bench learn``: roll-outs per minute of a learning job with 1 and 2 local pool
workers and with Ray (a local Ray, 2 CPUs), measured side by side, what one update of K = 10
costs, and where the time of an update goes.

Every executor runs the same PI^BB job (insertion on object A around Table I with a_rz = 0.5 N·m,
the sim's working point; a_x, a_y, a_z, a_rz sampled with σ = 10 % of their box; seed 1), update
after update in turn, so all see the same load on this shared machine and, the roll-outs being
deterministic, the same samples and results. From the second update on the roll-outs start
longest-predicted first (core.learning.schedule); ``pool_2_fifo`` is the same 2 workers starting
them in sample order, the control for that. Ray's start-up (``ray.init`` and one import of the
simulator per worker) is timed apart and not in its rate; the pool's workers import it before the
clock starts as well. Goals (issue 11): 2 workers ≥ 1.8× one; Ray within 15 % of the pool with
the same number of workers. The last line is one JSON object.

Phases of an update (s, summed over the updates), from the roll-outs' own timings and the times
their results reached the driver: ``build`` (scene, Simulator, program), ``step`` (stepping the
cell), ``gaps`` (a worker between two roll-outs or before its first: dispatch, pickling, the
result's way back), ``tail`` (a worker idle at the end of an update, waiting for the slowest
roll-out: imbalance), ``driver`` (costs, optimizer and checkpoint between two updates).
``ceiling_2_workers``: 2 × a roll-out's wall time alone over its wall time when two run at once
(the same roll-outs in pool_1 and pool_2), the most 2 workers can gain on this machine at its load.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import time
from collections import defaultdict

from core.learning.executors import PoolExecutor, RayExecutor
from core.learning.job import JobConfig, LearningJob
from core.learning.ray_cluster import LocalRayCluster
from core.learning.store import LearningStore


def _job(k: int, updates: int, seed: int) -> LearningJob:
    cfg = JobConfig("insertion", ["a_x", "a_y", "a_z", "a_rz"], rollouts=k, updates=updates, seed=seed,
                    fixed={"object": "A", "a_rz": 0.5, "t_max": 15.0})
    return LearningJob.create(cfg, LearningStore("sqlite:///:memory:"), check_executor=False)


def _phases(t_start: float, t_end: float, ends: dict[int, float], res: list[dict], workers: int) -> dict:
    """Where the wall time of one update went, s, summed over the workers."""
    by_pid: dict[int, list[tuple[float, float]]] = defaultdict(list)
    for i, r in enumerate(res):
        by_pid[r.get("pid", 0)].append((ends[i] - r["wall_time"], ends[i]))
    gaps = tail = 0.0
    for spans in by_pid.values():
        spans.sort()
        prev = t_start
        for a, b in spans:
            gaps += max(0.0, a - prev)
            prev = b
        tail += t_end - prev
    tail += (workers - len(by_pid)) * (t_end - t_start)  # a worker that got no roll-out at all
    return {"build": sum(r.get("build_s", 0.0) for r in res), "step": sum(r.get("step_s", 0.0) for r in res),
            "gaps": gaps, "tail": tail, "cpu": sum(r.get("cpu_time", 0.0) for r in res),
            "busy": sum(r["wall_time"] for r in res)}


def _list_schedule(durations: list[float], order: list[int], workers: int) -> float:
    """Makespan, s, of roll-outs of these durations started in ``order`` on ``workers`` workers,
    each taking the next one when it is free (what the pool and Ray do)."""
    free = [0.0] * workers
    for i in order:
        w = free.index(min(free))
        free[w] += durations[i]
    return max(free)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="reconcell bench learn", description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3, help="updates of K roll-outs per executor (default 3)")
    ap.add_argument("--rollouts", type=int, default=10, help="K (default 10)")
    ap.add_argument("--no-ray", action="store_true", help="pool only")
    ap.add_argument("--no-cluster", action="store_true",
                    help="without the two-node Ray cluster (core.learning.ray_cluster: `ray start --head` + a second node)")
    ap.add_argument("--no-fifo", action="store_true", help="without the sample-order control pool_2_fifo")
    a = ap.parse_args(argv)
    if a.rounds < 1 or a.rollouts < 2:
        ap.error("--rounds must be ≥ 1 and --rollouts ≥ 2")
    load0 = os.getloadavg()[0]
    # Ray's token authentication caches the driver's token at its first ray.init: one token for
    # the local Ray and the cluster, set before either
    token = os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))
    exs = {"pool_1": PoolExecutor(1), "pool_2": PoolExecutor(2)}
    if not a.no_fifo:
        exs["pool_2_fifo"] = PoolExecutor(2)
    for ex in exs.values():
        ex.check()  # imports MuJoCo & co. and forks the workers before Ray's threads and before the clock
    ray_init = None
    if not a.no_ray:
        t = time.perf_counter()
        exs["ray_2"] = RayExecutor(2)
        exs["ray_2"].check()
        ray_init = time.perf_counter() - t
    walls: dict[str, list[float]] = {}
    ph: dict[str, dict[str, float]] = {}
    sim: dict[str, float] = {}
    outcomes: dict[str, list] = {}
    proj: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])  # Σ CPU s, Σ 2-worker makespan s
    proj_sim: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])  # the same in simulated s
    t0 = time.perf_counter()
    cluster_init = None
    try:
        _measure(exs, a, walls, ph, sim, outcomes, proj, proj_sim)
        if not a.no_ray and not a.no_cluster:
            # one Ray per driver process: the local Ray ends before the driver joins the cluster;
            # a second 2-worker pool runs in turn with it, the same-load reference for the cluster
            exs["ray_2"].close()
            t = time.perf_counter()
            cluster = LocalRayCluster(cpus_per_node=1, token=token).start()
            two = {"pool_2_b": PoolExecutor(2), "ray_cluster_2": RayExecutor(2, cluster.address)}
            try:
                for ex in two.values():
                    ex.check()
                cluster_init = time.perf_counter() - t
                exs.update(two)
                _measure(two, a, walls, ph, sim, outcomes, proj, proj_sim)
            finally:
                for ex in two.values():
                    ex.close()
                cluster.stop()
    finally:
        for ex in exs.values():
            ex.close()
    _report(a, exs, walls, ph, outcomes, proj, proj_sim, load0, ray_init, cluster_init, t0)
    return 0


def _measure(exs, a, walls, ph, sim, outcomes, proj, proj_sim) -> None:
    """``a.rounds`` updates of one PI^BB job per executor, the executors in turn each round."""
    jobs = {name: _job(a.rollouts, a.rounds, seed=1) for name in exs}
    if "pool_2_fifo" in jobs:
        jobs["pool_2_fifo"].longest_first = False
    for name in exs:
        walls[name], ph[name], sim[name], outcomes[name] = [], defaultdict(float), 0.0, []
    for _ in range(a.rounds):
        for name, ex in exs.items():
            ends: dict[int, float] = {}
            ts = time.perf_counter()
            res, w = jobs[name].step(ex, lambda i, _r: ends.__setitem__(i, time.perf_counter()))
            te = time.perf_counter()
            walls[name].append(w)
            for key, v in _phases(ts, ts + w, ends, res, ex.workers).items():
                ph[name][key] += v
            ph[name]["driver"] += te - ts - w
            sim[name] += sum(r["sim_time"] for r in res)
            outcomes[name].append([(r["outcome"], r["t_exe"]) for r in res])
            if name in ("pool_1", "pool_2", "pool_2_fifo"):
                # the load-free view: the same roll-outs at their CPU times, on 2 idle cores …
                cpu = [r["cpu_time"] for r in res]
                proj[name][0] += sum(cpu)
                proj[name][1] += _list_schedule(cpu, jobs[name].last_order, 2)
                # … and at their simulated times (deterministic: the order's effect alone)
                st = [r["sim_time"] for r in res]
                proj_sim[name][0] += sum(st)
                proj_sim[name][1] += _list_schedule(st, jobs[name].last_order, 2)
            if name == "ray_cluster_2":
                nodes = {r.get("node_id") for r in res}
                ph[name]["nodes"] = max(ph[name].get("nodes", 0), len(nodes))


def _report(a, exs, walls, ph, outcomes, proj, proj_sim, load0, ray_init, cluster_init, t0) -> None:
    same = len({json.dumps(v) for v in outcomes.values()}) == 1
    out: dict = {}
    print(f"K = {a.rollouts} roll-outs of insertion A per update, {a.rounds} update(s) of one PI^BB job per executor, "
          f"in turn")
    print(f"load average at the start: {load0:.2f}, at the end: {os.getloadavg()[0]:.2f} (2 cores shared)")
    print(f"{'executor':12s} {'update s':>9s} {'roll-outs/min':>14s} {'in flight':>10s} | phases, s per update: "
          f"{'build':>6s} {'step':>7s} {'gaps':>6s} {'tail':>6s} {'driver':>6s} | CPU share")
    for name, w in walls.items():
        if name == "pool_2_b":
            print("-- then, one Ray per driver: the two-node cluster, in turn with a second pool of 2 --")
        tot = sum(w)
        rpm = a.rollouts * len(w) / tot * 60
        # per update, but "nodes" (the most nodes an update used) is a count, not a sum
        p = {k: v if k == "nodes" else v / len(w) for k, v in ph[name].items()}
        # Σ roll-out wall / update wall: how many roll-outs ran at once on average
        print(f"{name:12s} {tot / len(w):9.2f} {rpm:14.1f} {p['busy'] * len(w) / tot:10.2f} | {'':21s} "
              f"{p['build']:6.2f} {p['step']:7.2f} {p['gaps']:6.2f} {p['tail']:6.2f} {p['driver']:6.2f} | "
              f"{p['cpu'] / p['busy']:.2f}")
        out[f"rollouts_per_min_{name}"] = round(rpm, 1)
        out[f"update_K{a.rollouts}_s_{name}"] = round(tot / len(w), 2)
        out[f"update_walls_{name}"] = [round(x, 2) for x in w]
        out[f"in_flight_{name}"] = round(p["busy"] * len(w) / tot, 2)
        out[f"phases_s_per_update_{name}"] = {k: round(v, 3) for k, v in p.items()}
    out["speedup_2_workers"] = round(out["rollouts_per_min_pool_2"] / out["rollouts_per_min_pool_1"], 3)
    # the same roll-outs (same results) take longer each when two run at once: shared caches and
    # memory bandwidth of the two cores, and whatever else runs. 2 × (busy alone / busy two at
    # once) is the most any schedule of 2 workers could reach on this machine at this load
    out["rollout_slowdown_2_at_once"] = round(ph["pool_2"]["busy"] / ph["pool_1"]["busy"], 3)
    out["ceiling_2_workers"] = round(2 / out["rollout_slowdown_2_at_once"], 3)
    if "pool_2_fifo" in exs:
        out["speedup_2_workers_fifo"] = round(out["rollouts_per_min_pool_2_fifo"] / out["rollouts_per_min_pool_1"], 3)
    if "ray_2" in exs:
        out["ray_vs_pool_2"] = round(out["rollouts_per_min_ray_2"] / out["rollouts_per_min_pool_2"], 3)
        out["ray_init_s"] = round(ray_init, 1)
    if "ray_cluster_2" in exs:
        out["ray_cluster_vs_pool_2_b"] = round(out["rollouts_per_min_ray_cluster_2"] / out["rollouts_per_min_pool_2_b"], 3)
        out["ray_cluster_init_s"] = round(cluster_init, 1)
        out["ray_cluster_nodes_used"] = int(ph["ray_cluster_2"].get("nodes", 0))
    for name in ("pool_2", "pool_2_fifo"):
        if name in proj:
            out[f"projected_speedup_{name}"] = round(proj[name][0] / proj[name][1], 3)
            out[f"projected_speedup_sim_{name}"] = round(proj_sim[name][0] / proj_sim[name][1], 3)
    if proj:
        print("projected on 2 idle cores, each roll-out taking its CPU time | its simulated time, started in the "
              "executor's order: " + ", ".join(f"{n} {out[f'projected_speedup_{n}']:.2f}× | "
                                             f"{out[f'projected_speedup_sim_{n}']:.2f}×"
                                             for n in ("pool_2", "pool_2_fifo") if f"projected_speedup_{n}" in out))
    ok = sum(o == "succeeded" for u in outcomes["pool_1"] for o, _ in u)
    n = a.rollouts * a.rounds
    print(f"{ok}/{n} roll-outs succeeded; results identical on every executor: {same}")
    print("CPU share: CPU s a roll-out got per wall s (below 1: it waited for a core, the machine is loaded)")
    print(f"a roll-out runs {out['rollout_slowdown_2_at_once']:.2f}× as long with two at once as alone: 2 workers "
          f"can reach {out['ceiling_2_workers']:.2f}× at most here")
    print(f"goals: 2 workers ≥ 1.8× one (measured {out['speedup_2_workers']:.2f}×)"
          + (f"; Ray within 15 % of the pool (measured {out['ray_vs_pool_2']:.2f}×)" if "ray_2" in exs else "")
          + (f"; two-node cluster (1 CPU per node, {out['ray_cluster_nodes_used']} nodes ran roll-outs) vs a pool of 2 "
             f"in turn with it: {out['ray_cluster_vs_pool_2_b']:.2f}×" if "ray_cluster_2" in exs else ""))
    out.update(same_results=same, succeeded=ok, rollouts=n, rounds=a.rounds, load_start=round(load0, 2),
               wall_s=round(time.perf_counter() - t0, 1))
    print(json.dumps(out))


if __name__ == "__main__":
    raise SystemExit(main())
