"""``disassembly-hca`` (issue 22): devices in sequence, battery out, with the full exception loop
and with the real cell's retry-twice baseline, on the same devices.

Devices: variant A or B (uniform), placed at random in the vise (±2 mm, ±3°) with the latch force
±30 % (models/devices/hca.py), each with a fault at ``FAULT_RATE``: one of misplaced (the device
``MISPLACE`` m off along a random direction), pin jammed, latch stuck, battery glued, uniform.

Arms (the same devices, in the same order):

* ``loop``: core.tasks.hca's exception loop; the knowledge base starts empty and grows; a failed
  step with no stored strategy goes to the person-like operator (core.tasks.operator, profile
  ``expert``: a stand-in with a stated reaction time, eye error and tremor), whose correction is
  stored once it works.
* ``retry``: the same step again up to twice with the same parameters, no context, no operator
  (D3.3's real cell); a device it cannot finish is left to a person: counted as an intervention
  with ``MANUAL_TAKEOVER_S`` of operator time (an assumption, stated in the report).

Judged with the device's true state: battery out (off its clips, on the cup, lifted) and no part
loaded above its damage force (models/devices/hca.py DAMAGE_FORCE). Both arms run in parallel
worker processes, each arm's devices in order.
"""

from __future__ import annotations

import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from core.experiments import REPORTS_DIR
from core.experiments.report import git_commit, stats, wilson, write
from core.json_safe import json_safe
from core.tasks import context
from core.tasks.hca import STEP_NAMES, STEP_TANK_E0, TOOL_CHANGE_S, run_device
from core.tasks.knowledge import TaskKnowledge
from core.tasks.operator import PROFILES, PUSH_CAP, PersonOperator
from models.devices.hca import FAULTS, randomise

NAME = "disassembly-hca"
SEED = 22
DEVICES = 50
FAULT_RATE = 0.4
MISPLACE = 0.007  # m
MANUAL_TAKEOVER_S = 120.0  # s a person needs to finish a device the retry baseline gave up on (assumed)
LAST = 20


def devices(n: int, seed: int = SEED):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        d = randomise(str(rng.choice(["A", "B"])), rng)
        if rng.random() < FAULT_RATE:
            f = str(rng.choice(FAULTS))
            if f == "misplaced":
                phi = rng.uniform(0, 2 * math.pi)
                d = d.with_(misplaced=(MISPLACE * math.cos(phi), MISPLACE * math.sin(phi)))
            else:
                d = d.with_(**{f: True})
        out.append(d)
    return out


def _arm(args) -> list[dict]:
    mode, n, log_path = args
    kb = TaskKnowledge() if mode == "loop" else None
    op = PersonOperator("expert", seed=SEED) if mode == "loop" else None
    model = context.load() if mode == "loop" else None  # the per-step trees where they beat the rule
    rows = []
    with open(log_path, "w") as log:
        for i, dev in enumerate(devices(n)):
            r = run_device(dev, kb, op, mode=mode, seed=SEED + i, context_model=model)
            r["index"] = i
            if mode == "retry" and not r["success"]:
                r["manual_takeover"] = True
                r["interventions"] += 1
                r["operator_time_s"] += MANUAL_TAKEOVER_S
            rows.append(r)
            log.write(json.dumps(json_safe(r)) + "\n")
            log.flush()
            print(f"{NAME} {mode} {i + 1}/{n}: {'ok' if r['success'] else 'FAILED'} {r['faults']} "
                  f"{r['cycle_time']:.1f} s, {r['interventions']} interventions", file=sys.stderr, flush=True)
    if kb is not None:
        rows[-1]["kb"] = [{"step": c.step, "context": c.context, "params": c.params} for c in kb.corrections()]
    return rows


def summarise(rows: list[dict], last: int = LAST) -> dict:
    tail = rows[-last:]
    k = sum(r["success"] for r in tail)
    return {"devices": len(rows), "success_all": sum(r["success"] for r in rows) / len(rows),
            f"success_last{last}": k / len(tail), f"success_last{last}_wilson95": wilson(k, len(tail)),
            f"interventions_per10_last{last}": 10 * sum(r["interventions"] for r in tail) / len(tail),
            "interventions_total": sum(r["interventions"] for r in rows),
            "operator_time_total_s": sum(r["operator_time_s"] for r in rows),
            f"operator_time_last{last}_s": sum(r["operator_time_s"] for r in tail),
            "damaged": sum(r["damaged"] for r in rows),
            "cycle_time_s": stats(r["cycle_time"] for r in rows),
            "cycle_time_over_90s": sum(r["cycle_time"] > 90 for r in rows),
            "time_by_step_s": {s: stats(next(x["sim_time"] for x in r["steps"] if x["step"] == s) for r in rows)
                               for s in STEP_NAMES},
            "tool_changes_s": stats(r["tool_changes"] * TOOL_CHANGE_S for r in rows),
            "peak_force_N": stats(r["peak_force"] for r in rows),
            "energy_J": stats(r["energy"] for r in rows),
            # the task-energy tank of every step attempt (core.tasks.hca.STEP_TANK_E0): the least any
            # step had left (J) and the attempts it emptied (``tanks_empty``)
            "tank_min_J": stats(x["tank_min"] for r in rows for x in r["steps"] if x.get("tank_min") is not None),
            "tank_drawn_J": stats(sum(x.get("tank_drawn") or 0.0 for x in r["steps"]) for r in rows),
            "tanks_emptied": sum(x.get("tanks_emptied", 0) for r in rows for x in r["steps"])}


def _plot(arms: dict[str, list[dict]], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    for mode, rows in arms.items():
        i = [r["index"] + 1 for r in rows]
        ax[0].plot(i, np.cumsum([r["interventions"] for r in rows]), label=mode)
        ax[1].plot(i, [r["cycle_time"] for r in rows], ".-", label=mode)
    ax[0].set(xlabel="device", ylabel="interventions (cumulative)", title="operator interventions")
    ax[1].axhline(90, color="grey", ls="--", lw=0.8)
    ax[1].set(xlabel="device", ylabel="cycle time, s simulated", title="cycle time per device")
    rows = arms["loop"]
    means = [np.mean([next(x["sim_time"] for x in r["steps"] if x["step"] == s) for r in rows]) for s in STEP_NAMES]
    means.append(np.mean([r["tool_changes"] * TOOL_CHANGE_S for r in rows]))
    ax[2].bar(list(STEP_NAMES) + ["tool changes"], means)
    ax[2].set(ylabel="s simulated, mean per device", title="where the time goes (loop)")
    for a in ax[:2]:
        a.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run(trials: int | None = None, workers: int = 2, out_dir=REPORTS_DIR) -> dict:
    n = trials or DEVICES
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    jobs = [("loop", n, str(out / f"{NAME}-loop.jsonl")), ("retry", n, str(out / f"{NAME}-retry.jsonl"))]
    if workers > 1:
        with ProcessPoolExecutor(2) as pool:
            loop_rows, retry_rows = pool.map(_arm, jobs)
    else:
        loop_rows, retry_rows = [_arm(j) for j in jobs]
    wall = time.perf_counter() - t0
    return report({"loop": loop_rows, "retry": retry_rows}, out, n, wall, workers)


def report(arms: dict[str, list[dict]], out: Path, n: int, wall: float, workers: int, commit: str | None = None,
           note: str = "") -> dict:
    last = min(LAST, max(n // 2, 1))  # the last 20 of 50; the last half of a smaller run
    summary = {m: summarise(rows, last) for m, rows in arms.items()}
    _plot(arms, out / f"{NAME}.png")
    lp, rt = summary["loop"], summary["retry"]
    kb = arms["loop"][-1].get("kb", [])
    commit = commit or git_commit()
    data = {"experiment": NAME, "seed": SEED, "devices": n, "fault_rate": FAULT_RATE, "misplace_m": MISPLACE,
            "operator": {"profile": "expert", **PROFILES["expert"].__dict__},
            "manual_takeover_s": MANUAL_TAKEOVER_S, "tool_change_s": TOOL_CHANGE_S, "summary": summary,
            "knowledge_base": kb, "commit": commit, "wall_time_s": wall, "note": note,
            "rows": {m: [{k: v for k, v in r.items() if k != "kb"} for r in rows] for m, rows in arms.items()}}
    md = [f"# {NAME}: the battery out of {n} heat-cost allocators (issue 22, D3.3 §2)", "",
          f"Command: `reconcell experiment {NAME} --trials {n} --workers {workers}` (seed {SEED}, code at commit "
          f"{commit}); {wall:.0f} s wall." + (f" {note}" if note else ""), "",
          f"{n} devices in sequence, variant A or B, randomised in the vise (±2 mm, ±3°, latch ±30 %), a fault on "
          f"{FAULT_RATE:.0%} of them (misplaced {MISPLACE * 1e3:.0f} mm in a random direction, pin jammed ×3.5, "
          "latch stuck ×2, battery glued), the same devices for both arms. Judged on the device's true state: "
          "battery out and no part above its damage force.", "",
          "| | full loop | retry twice |", "|---|---|---|",
          f"| battery out, no damage, all devices | {lp['success_all']:.0%} | {rt['success_all']:.0%} |",
          f"| the same, last {last} | **{lp[f'success_last{last}']:.0%}** | {rt[f'success_last{last}']:.0%} |",
          f"| interventions per 10 devices, last {last} | **{lp[f'interventions_per10_last{last}']:.1f}** | "
          f"{rt[f'interventions_per10_last{last}']:.1f} |",
          f"| operator time, all devices | {lp['operator_time_total_s']:.0f} s | {rt['operator_time_total_s']:.0f} s |",
          f"| parts damaged | {lp['damaged']} | {rt['damaged']} |",
          f"| cycle time mean / max, s simulated | {lp['cycle_time_s']['mean']:.1f} / {lp['cycle_time_s']['max']:.1f} | "
          f"{rt['cycle_time_s']['mean']:.1f} / {rt['cycle_time_s']['max']:.1f} |",
          f"| devices over 90 s | {lp['cycle_time_over_90s']} | {rt['cycle_time_over_90s']} |",
          f"| peak contact force (filtered F/T) mean / max, N | {lp['peak_force_N']['mean']:.1f} / {lp['peak_force_N']['max']:.1f} | "
          f"{rt['peak_force_N']['mean']:.1f} / {rt['peak_force_N']['max']:.1f} |",
          f"| control energy mean, J | {lp['energy_J']['mean']:.2f} | {rt['energy_J']['mean']:.2f} |",
          *([f"| task-energy tank ({STEP_TANK_E0:g} J per step attempt): least left / drawn per device, J; attempts that emptied it | "
             f"{lp['tank_min_J']['min']:.2f} / {lp['tank_drawn_J']['mean']:.2f}; {lp['tanks_emptied']} | "
             f"{rt['tank_min_J']['min']:.2f} / {rt['tank_drawn_J']['mean']:.2f}; {rt['tanks_emptied']} |"] if lp['tank_min_J']['n'] and rt['tank_min_J']['n'] else []), "",
          "Time by step (full loop, mean s simulated per device): " +
          ", ".join(f"{s} {lp['time_by_step_s'][s]['mean']:.1f}" for s in STEP_NAMES) +
          f", tool changes {lp['tool_changes_s']['mean']:.1f} (2 × {TOOL_CHANGE_S:g} s, not simulated).", "",
          f"![interventions and cycle time against devices]({NAME}.png)", "",
          "## Per device", "", "| # | variant | faults | loop | loop s | loop interventions | retry | retry s |",
          "|---|---|---|---|---|---|---|---|"]
    for a, b in zip(arms["loop"], arms["retry"]):
        md.append(f"| {a['index'] + 1} | {a['device']['variant']} | {', '.join(a['faults']) or '–'} | "
                  f"{'ok' if a['success'] else 'failed'} | {a['cycle_time']:.1f} | {a['interventions']} | "
                  f"{'ok' if b['success'] else 'failed'} | {b['cycle_time']:.1f} |")
    md += ["", "## Per step (full loop)", "", "| step | attempts > 1 | contexts met | resolutions |", "|---|---|---|---|"]
    for s in STEP_NAMES:
        st = [next(x for x in r["steps"] if x["step"] == s) for r in arms["loop"]]
        ctx = sorted({c for x in st for c in x["contexts"]})
        res = [c for x in st for c in x["resolutions"]]
        md.append(f"| {s} | {sum(x['attempts'] > 1 for x in st)} | {', '.join(ctx) or '–'} | "
                  f"{', '.join(f'{k} ×{res.count(k)}' for k in sorted(set(res))) or '–'} |")
    md += ["", "## What this rests on (stated)", "",
           "- The operator is core/tasks/operator.py's person-like stand-in (profile expert: lognormal reaction, "
           "median 3 s; re-aims at the failed step's own target, the pin, the lid's tail or the battery, where the "
           "device's placement and yaw put it, with eye error σ 0.8 mm and tremor σ 0.2 mm; pushes 1.7–2.1× harder "
           f"than the push that failed, never above {PUSH_CAP['lever']:g} N on the lever and {PUSH_CAP['pin']:g} N "
           "on the pin; holds a stuck battery 5–8 s; 15–25 s of demonstration), not the `reconcell operator` "
           "client. Its corrections are stored with the device variant; a strategy is built from the same "
           "variant's corrections when there are any.",
           "- The pin step counts a push only when a touch afterwards finds the pin down (core/tasks/hca_steps.py: "
           "a push on the pin's edge moves the tool, not the pin); past the pin's detent it pushes on at 4 N.",
           f"- The retry baseline's failed devices are counted as one intervention with {MANUAL_TAKEOVER_S:g} s of "
           "operator time each (a person finishes them by hand: assumed).",
           f"- Tool changes are not simulated: the scene is rebuilt with the next tool and {TOOL_CHANGE_S:g} s is added "
           "(core/tasks/hca.py); the lid with the PCB, once levered open, is taken off between scenes.",
           "- Contexts: the per-step decision trees of core/tasks/context.py where their cross-validated accuracy "
           "beats the rule's (the battery step), else the step skills' own sensed failure reasons "
           "(core.tasks.hca.context_of).",
           f"- Every step attempt runs inside D3.3 §3's task-energy tank ({STEP_TANK_E0:g} J, A.2 Table I's constant "
           "energy; core.control.task_energy): the tank row says how close a step came to emptying it. The energy "
           "row is ∫|(τ−c−g)ᵀq̇|dt."]
    write(out, NAME, md, data)
    return data


def from_logs(out_dir=REPORTS_DIR, workers: int = 2, commit: str | None = None, note: str = "") -> dict:
    """The report from the per-device logs of a run (e.g. one stopped early: both arms cut to the
    devices both finished)."""
    out = Path(out_dir)
    arms = {m: [json.loads(ln) for ln in (out / f"{NAME}-{m}.jsonl").read_text().splitlines() if ln.strip()]
            for m in ("loop", "retry")}
    n = min(len(v) for v in arms.values())
    arms = {m: v[:n] for m, v in arms.items()}
    return report(arms, out, n, float("nan"), workers, commit, note)
