"""BT vs FSM insertion (A.1 §III-A): object A, n trials with parameters sampled around Table I,
both methods on the same samples, in parallel processes. Writes reports/bt-vs-fsm.{md,json,png}.

The paper: success 30 % (BT) vs 21 % (FSM), −8.9 % execution time on completed trials.
"""

from __future__ import annotations

import json
import os
import time
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from core.experiments.sampling import TABLE_I, sample_table_i


def _trial(job: tuple[int, str, dict, float]) -> dict:
    i, method, params, t_max = job
    from core.skills.runner import simulate
    _, r = simulate("insertion", {**params, "method": method, "object": "A", "t_max": t_max})
    return {"trial": i, "method": method, "outcome": r["outcome"], "failure_reason": r["failure_reason"],
            "t_exe": r["t_exe"], "depth": r["depth"], "max_force_filtered": r["max_force_filtered"],
            "d_mean": r["d_mean"], "energy": r["energy"], "rtf": r["real_time_factor"],
            "sim_time": r["sim_time"], "wall_time": r["wall_time"]}


def summarise(rows: list[dict], n: int) -> dict:
    by = {m: {r["trial"]: r for r in rows if r["method"] == m} for m in ("bt", "fsm")}
    out: dict = {}
    for m, d in by.items():
        ok = [r for r in d.values() if r["outcome"] == "succeeded"]
        reasons: dict[str, int] = {}
        for r in d.values():
            if r["outcome"] != "succeeded":
                reasons[r["failure_reason"]] = reasons.get(r["failure_reason"], 0) + 1
        out[m] = {"trials": len(d), "succeeded": len(ok), "success_rate": len(ok) / max(len(d), 1),
                  "t_exe_mean_completed": float(np.mean([r["t_exe"] for r in ok])) if ok else None,
                  "failure_reasons": reasons}
    both = [i for i in range(n) if by["bt"].get(i, {}).get("outcome") == "succeeded"
            and by["fsm"].get(i, {}).get("outcome") == "succeeded"]
    if both:
        tb = np.array([by["bt"][i]["t_exe"] for i in both])
        tf = np.array([by["fsm"][i]["t_exe"] for i in both])
        out["paired"] = {"trials_completed_by_both": len(both), "t_exe_bt_mean": float(tb.mean()),
                         "t_exe_fsm_mean": float(tf.mean()),
                         "time_change_bt_vs_fsm": float(tb.mean() / tf.mean() - 1.0)}
    a, b = out["bt"]["t_exe_mean_completed"], out["fsm"]["t_exe_mean_completed"]
    if a and b:
        out["time_change_completed"] = a / b - 1.0
    return out


def _figure(rows: list[dict], summary: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    rates = [100 * summary[m]["success_rate"] for m in ("bt", "fsm")]
    ax[0].bar(["BT (ours, sim)", "FSM (sim)", "BT paper", "FSM paper"], rates + [30, 21],
              color=["C0", "C1", "lightsteelblue", "navajowhite"])
    ax[0].set_ylabel("success rate [%]")
    by = {m: {r["trial"]: r for r in rows if r["method"] == m} for m in ("bt", "fsm")}
    for m, c in (("bt", "C0"), ("fsm", "C1")):
        ok = [r["t_exe"] for r in by[m].values() if r["outcome"] == "succeeded"]
        if ok:
            ax[1].hist(ok, bins=15, alpha=0.6, color=c, label=f"{m.upper()} completed (n={len(ok)})")
    ax[1].set_xlabel("execution time of completed trials [s]")
    ax[1].set_ylabel("trials")
    if ax[1].get_legend_handles_labels()[0]:
        ax[1].legend()
    fig.suptitle("Object A, parameters sampled around A.1 Table I, same samples for both methods")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(n_trials: int = 100, processes: int = 2, seed: int = 0, t_max: float = 20.0,
        out_dir: str | os.PathLike = "reports", rel_sigma: float = 0.3, phase_sigma: float = 0.5,
        name: str = "bt-vs-fsm") -> dict:
    samples = sample_table_i(n_trials, seed, rel_sigma, phase_sigma)
    jobs = [(i, m, s, t_max) for i, s in enumerate(samples) for m in ("bt", "fsm")]
    t0 = time.perf_counter()
    if processes > 1:
        with get_context("spawn").Pool(processes) as pool:
            rows = pool.map(_trial, jobs, chunksize=1)
    else:
        rows = [_trial(j) for j in jobs]
    wall = time.perf_counter() - t0
    summary = summarise(rows, n_trials)
    settings = {"object": "A", "n_trials": n_trials, "seed": seed, "t_max_s": t_max,
                "sampling": f"N(Table I, ({rel_sigma}·|v|)²), phases N(φ, {phase_sigma}² rad²), clipped to bounds",
                "sampled": list(TABLE_I), "processes": processes, "wall_time_s": wall,
                "clearance_mm": 0.1, "force_limit_N": 40.0, "search_stop_N": 10.0,
                "force_limit_filter": "Blackman N=50 (eq. 6) on |F|"}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = {"settings": settings, "summary": summary, "samples": samples, "trials": rows}
    (out / f"{name}.json").write_text(json.dumps(report, indent=1))
    _figure(rows, summary, out / f"{name}.png")
    (out / f"{name}.md").write_text(_markdown(settings, summary, name))
    return report


def _pct(x):
    return "–" if x is None else f"{100 * x:+.1f} %"


def _markdown(settings: dict, s: dict, name: str) -> str:
    bt, fsm = s["bt"], s["fsm"]
    lines = [
        "# BT vs FSM insertion, object A (A.1 §III-A), in simulation", "",
        f"{settings['n_trials']} parameter samples (seed {settings['seed']}), "
        f"{settings['sampling']}; both methods run on every sample. Timeout {settings['t_max_s']} s; "
        f"clearance {settings['clearance_mm']} mm per side (not scaled); force limit "
        f"{settings['force_limit_N']} N on the eq. 6-filtered |F|; stop at {settings['search_stop_N']} N "
        "axial while searching (A.4 §3.2). Wall time "
        f"{settings['wall_time_s']:.0f} s on {settings['processes']} processes.", "",
        "| | BT (sim) | FSM (sim) | paper BT | paper FSM |", "|---|---|---|---|---|",
        f"| success rate | {100 * bt['success_rate']:.0f} % ({bt['succeeded']}/{bt['trials']}) | "
        f"{100 * fsm['success_rate']:.0f} % ({fsm['succeeded']}/{fsm['trials']}) | 30 % | 21 % |",
        f"| mean t_exe, completed trials | {bt['t_exe_mean_completed'] or float('nan'):.2f} s | "
        f"{fsm['t_exe_mean_completed'] or float('nan'):.2f} s | | |",
        f"| time change BT vs FSM, completed trials | {_pct(s.get('time_change_completed'))} | | −8.9 % | |",
    ]
    if "paired" in s:
        p = s["paired"]
        lines.append(f"| time change on trials both completed (n={p['trials_completed_by_both']}) | "
                     f"{_pct(p['time_change_bt_vs_fsm'])} | | | |")
    lines += ["", f"Failure reasons: BT {bt['failure_reasons']}, FSM {fsm['failure_reasons']}.", "",
              f"![success and times]({name}.png)", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--t-max", type=float, default=20.0)
    ap.add_argument("--out", default="reports")
    a = ap.parse_args()
    rep = run(a.trials, a.processes, a.seed, a.t_max, a.out)
    print(json.dumps(rep["summary"], indent=1))
