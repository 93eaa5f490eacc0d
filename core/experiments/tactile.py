"""Repeated runs of the A.2/A.3 skills (wiping, levering, unscrewing) under uncertainty the skill
does not know: the fixture moved by a random (dx, dy) offset, and on every second trial an
external push on the tool while the task runs. Writes reports/<skill>.{md,json,png}.

Paper (A.2 §V, A.3 §IV): wiping motion MAE 9/8/4 mm (x/y/z), RMSE 10/10/6 mm, force MAE ≈ 2 N,
RMSE ≈ 3 N, S_t,i < 32 J, S_t,f stays at 2 J; levering/unscrewing keep contact (EE angular
velocity ≈ 0), continuous task phase plot, screw out by 25 mm.
"""

from __future__ import annotations

import json
import os
import time
from multiprocessing import get_context
from pathlib import Path

import numpy as np

FIXTURE = {"wiping": "wiping_surface", "levering": "lid", "unscrewing": "screw"}
TASK_NODE = {"wiping": "Explore", "levering": "Lever", "unscrewing": "Unscrew"}


def _trial(job: tuple) -> dict:
    skill, i, offset, push, params = job
    from core.skills.registry import SKILLS
    from core.skills.runner import simulate
    from models.workcell import SceneConfig

    spec = SKILLS[skill]
    scene = SceneConfig.for_task(spec.scene_task).with_offset(FIXTURE[skill], *offset)
    state = {"t_task": None, "pushed": False}

    def disturb(sim, prog):  # push the tool 1 s after the task primitive started
        if push is None or state["pushed"]:
            return
        if state["t_task"] is None and TASK_NODE[skill] in sim.last_info.get("bt_node", ""):
            state["t_task"] = sim.t
        if state["t_task"] is not None and sim.t > state["t_task"] + 1.0:
            sim.push("tool", np.array([*push, 0.0, 0.0, 0.0, 0.0]), 0.3)
            state["pushed"] = True

    prog, r = simulate(skill, params, record=True, scene=scene, on_tick=disturb)
    a = prog.trace.array()
    keep = {k: a[::20, prog.trace.columns.index(k)].tolist() for k in prog.trace.columns}
    r.update(trial=i, offset=list(offset), push=list(push) if push is not None else None,
             pushed=state["pushed"], trace=keep)
    return r


def _figure(skill: str, rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for r in rows:
        tr = r["trace"]
        if skill == "wiping":
            w = np.array(tr["wiping"]) > 0
            ax.plot(np.array(tr["t"])[w], np.array(tr["f_filt"])[w], lw=0.6)
        else:
            on = np.array(tr["f_d"]) > 0
            ax.plot(1e3 * np.array(tr["v_axis"])[on], np.array(tr["f_meas"])[on], lw=0.6)
    if skill == "wiping":
        ax.set_xlabel("t [s]")
        ax.set_ylabel("contact force, eq. 6-filtered [N]")
    else:
        ax.set_xlabel("velocity along the force axis [mm/s]")
        ax.set_ylabel("force on the environment [N]")
    ok = sum(r["outcome"] == "succeeded" for r in rows)
    ax.set_title(f"{skill}: {len(rows)} trials, {ok} succeeded", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(skill: str, n_trials: int = 20, processes: int = 2, seed: int = 0, offset_max: float = 0.003,
        push_force: float = 10.0, params: dict | None = None, out_dir: str | os.PathLike = "reports") -> dict:
    if skill not in FIXTURE:
        raise ValueError(f"unknown tactile experiment {skill!r}; known: {', '.join(sorted(FIXTURE))}")
    rng = np.random.default_rng(seed)
    jobs = []
    for i in range(n_trials):
        off = tuple(float(v) for v in rng.uniform(-offset_max, offset_max, 2))
        ang = rng.uniform(0, 2 * np.pi)
        push = (push_force * float(np.cos(ang)), push_force * float(np.sin(ang))) if i % 2 else None
        jobs.append((skill, i, off, push, params or {}))
    t0 = time.perf_counter()
    if processes > 1:
        with get_context("spawn").Pool(processes) as pool:
            rows = pool.map(_trial, jobs, chunksize=1)
    else:
        rows = [_trial(j) for j in jobs]
    wall = time.perf_counter() - t0
    ok = [r for r in rows if r["outcome"] == "succeeded"]
    summary = {"trials": n_trials, "succeeded": len(ok), "success_rate": len(ok) / n_trials,
               "t_exe_mean_completed": float(np.mean([r["t_exe"] for r in ok])) if ok else None,
               "max_force_filtered_max": float(max(r["max_force_filtered"] for r in rows)),
               "failure_reasons": {}}
    for r in rows:
        if r["outcome"] != "succeeded":
            summary["failure_reasons"][r["failure_reason"]] = summary["failure_reasons"].get(r["failure_reason"], 0) + 1
    if skill == "wiping":
        for k in ("motion_mae", "motion_rmse"):
            vals = [r[k] for r in rows if r.get(k)]
            summary[k + "_mm"] = (1e3 * np.nanmean(np.array(vals, dtype=float), axis=0)).tolist() if vals else None
        for k in ("force_mae", "force_rmse", "force_mae_filtered", "force_rmse_filtered"):
            vals = [r[k] for r in rows if r.get(k) is not None]
            summary[k] = float(np.mean(vals)) if vals else None
        summary["tank_imp_max"] = float(max(max(r["trace"]["tank_imp"]) for r in rows))
        summary["tank_frc_min"] = float(min(min(r["trace"]["tank_frc"]) for r in rows))
    else:
        w = [r["ee_angular_speed_mean"] for r in rows if r.get("ee_angular_speed_mean") is not None]
        summary["ee_angular_speed_mean"] = float(np.mean(w)) if w else None
        key = "lid_angle" if skill == "levering" else "screw_rise"
        summary[key + "_min"] = float(min(r[key] for r in rows))
    settings = {"skill": skill, "n_trials": n_trials, "seed": seed, "fixture": FIXTURE[skill],
                "offset_max_m": offset_max, "push": f"{push_force} N lateral for 0.3 s, 1 s into the task, "
                "every second trial", "params": params or "defaults", "processes": processes,
                "wall_time_s": wall}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _figure(skill, rows, out / f"{skill}.png")
    for r in rows:
        r.pop("trace")
    report = {"settings": settings, "summary": summary, "trials": rows}
    (out / f"{skill}.json").write_text(json.dumps(report, indent=1))
    lines = [f"# {skill} in simulation: {n_trials} trials", "",
             f"Fixture `{FIXTURE[skill]}` moved by a uniform random offset within ±{offset_max * 1e3:.0f} mm "
             f"in x and y (the skill aims at the nominal pose); {settings['push']}. Parameters: "
             f"{settings['params']}. Wall time {wall:.0f} s on {processes} processes.", "",
             "| metric | value |", "|---|---|"]
    for k, v in summary.items():
        lines.append(f"| {k} | {v if not isinstance(v, float) else f'{v:.4g}'} |")
    lines += ["", f"![trials]({skill}.png)", ""]
    (out / f"{skill}.md").write_text("\n".join(lines))
    return report


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("skill", choices=sorted(FIXTURE))
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="reports")
    a = ap.parse_args()
    print(json.dumps(run(a.skill, a.trials, a.processes, a.seed, out_dir=a.out)["summary"], indent=1))
