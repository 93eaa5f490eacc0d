"""bench/results/NAME.json: a benchmark's figures with the machine, date and load they were taken
at, written by ``reconcell bench NAME --save``, and the README's benchmark table generated from them.

Every benchmark prints, as its last line, one JSON object (its figures). ``--save`` runs it as
usual, takes that line and stores it beside what a reader needs to judge it: the UTC date, the
git commit, the CPU, the core count, and the 1-minute load average before and after the run
(``os.getloadavg``; this is a shared 2-core machine, so the load is part of the figure).

The README quotes only the figures listed in :data:`QUOTES`; a results file without an entry
there is still listed (its name and date), never an error.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import subprocess
import sys
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

RESULTS_DIR = Path(__file__).resolve().parent / "results"


class _Tee(io.TextIOBase):
    """Writes to the real stdout and keeps a copy (the benchmark's table stays on screen)."""

    def __init__(self, out):
        self.out, self.buf = out, io.StringIO()

    def write(self, s: str) -> int:
        self.out.write(s)
        self.buf.write(s)
        return len(s)

    def flush(self) -> None:
        self.out.flush()


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _git_commit() -> str | None:
    try:
        r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).parent,
                           capture_output=True, text=True, timeout=10)
        return r.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def machine() -> dict:
    """What the figures were measured on: CPU model, logical cores, OS, Python."""
    return {"cpu": _cpu_model(), "cores": os.cpu_count(), "system": f"{platform.system()} {platform.release()}",
            "python": platform.python_version()}


def last_json_line(text: str) -> dict:
    """The benchmark's figures: the last line of its output that parses as a JSON object."""
    for line in reversed(text.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                v = json.loads(line)
            except ValueError:
                continue
            if isinstance(v, dict):
                return v
    raise ValueError("the benchmark printed no JSON object as its last line; nothing to save")


def run_and_save(name: str, argv: list[str], main: Callable[[list[str]], int | None],
                 out_dir: Path = RESULTS_DIR) -> tuple[int, Path]:
    """Run ``main(argv)`` with its output shown and captured; write out_dir/NAME.json.

    Returns (exit code, path). A benchmark that fails (non-zero exit) is not saved: a results file
    always holds a finished run's figures."""
    load_before = os.getloadavg()
    started = datetime.now(timezone.utc)
    tee = _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee):
        rc = main(argv) or 0
    path = out_dir / f"{name}.json"
    if rc != 0:
        return rc, path
    figures = last_json_line(tee.buf.getvalue())
    finished = datetime.now(timezone.utc)
    doc = {"bench": name, "command": " ".join(["reconcell", "bench", name, *argv]),
           "date": started.strftime("%Y-%m-%dT%H:%M:%SZ"),
           "wall_s": round((finished - started).total_seconds(), 1), "commit": _git_commit(),
           "machine": machine(),
           "load_1min": {"before": round(load_before[0], 2), "after": round(os.getloadavg()[0], 2)},
           "figures": figures}
    out_dir.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1, ensure_ascii=False) + "\n")
    return 0, path


@dataclass(frozen=True)
class Quote:
    """One README row: which results file, what it measures, the goal, and the figure's text."""
    bench: str
    what: str
    goal: str
    text: Callable[[dict], str]


def _f(v, spec: str = ".2f") -> str:
    return "–" if v is None else format(v, spec)


QUOTES: list[Quote] = [
    Quote("loop", "the 1 kHz loop's cost per tick beside a bare `mj_step` (peg A pressed, no camera stream; "
                  "the two alternating every 50 ticks, CPU time)", "≤ 1.0",
          lambda f: f"{_f(f.get('press_overhead_ratio_camera_off_interleaved'))} × "
                    f"(loop {_f(f.get('press_loop_us_camera_off'), '.1f')} µs a tick)"),
    Quote("loop", "late ticks (> 1 ms behind the wall clock), the loop in its own process; an empty "
                  "sleep-paced loop on the same machine beside it", "< 0.001",
          lambda f: f"{_f(f.get('late_fraction_process'), '.4f')} (empty loop "
                    f"{_f(f.get('late_fraction_timer_baseline'), '.4f')})"),
    Quote("skill", "one insertion of peg A, headless: real-time factor (median over the rounds), BT and FSM",
          "≥ 10×", lambda f: f"BT {_f(f.get('insertion_bt_rtf'), '.1f')}×, FSM {_f(f.get('insertion_fsm_rtf'), '.1f')}×"),
    Quote("tree", "the insertion tree's own tick: py_trees' nodes and core.skills.nodes'", "–",
          lambda f: f"{_f(f.get('tree_tick_us_py_trees'), '.1f')} µs → {_f(f.get('tree_tick_us_nodes'), '.1f')} µs"),
    Quote("learn", "learning roll-outs per minute: 1 and 2 pool workers, Ray beside the pool (updates of K = 10)",
          "≥ 1.8×", lambda f: f"1 worker {_f(f.get('rollouts_per_min_pool_1'), '.1f')}/min, 2 workers "
                         f"{_f(f.get('rollouts_per_min_pool_2'), '.1f')}/min ({_f(f.get('speedup_2_workers'))}×; at most "
                         f"{_f(f.get('ceiling_2_workers', f.get('projected_speedup_pool_2')))}× here: a roll-out is "
                         f"{_f(f.get('rollout_slowdown_2_at_once'))}× slower two at once), Ray "
                         f"{_f(f.get('ray_vs_pool_2'))}× the pool; identical results: {f.get('same_results')}"),
    Quote("strategy", "exception → strategy (knowledge base read + LWR over 20 corrections)", "< 200 ms",
          lambda f: f"{_f(f.get('strategy_ms'), '.1f')} ms ({f.get('db', '?')})"),
]


def load(results_dir: Path = RESULTS_DIR) -> dict[str, dict]:
    """bench/results/*.json by benchmark name (files that do not parse are skipped by name)."""
    out = {}
    for p in sorted(results_dir.glob("*.json")):
        try:
            out[p.stem] = json.loads(p.read_text())
        except ValueError:
            out[p.stem] = {"unreadable": True}
    return out


def _when(doc: dict) -> str:
    load_ = doc.get("load_1min") or {}
    return (f"{str(doc.get('date', '?'))[:10]}, load {load_.get('before', '?')}→{load_.get('after', '?')}, "
            f"{(doc.get('machine') or {}).get('cores', '?')} cores")


def table(results_dir: Path = RESULTS_DIR) -> list[str]:
    """The README's benchmark table, one row per :data:`QUOTES` entry whose file exists, then one
    row per results file no entry quotes (listed, so a new benchmark's file is seen)."""
    docs = load(results_dir)
    lines = ["| benchmark | what | goal | measured | when |", "|---|---|---|---|---|"]
    quoted = set()
    for q in QUOTES:
        doc = docs.get(q.bench)
        if doc is None or "figures" not in doc:
            continue
        quoted.add(q.bench)
        try:
            text = q.text(doc["figures"])
        except (TypeError, ValueError, KeyError) as e:
            text = f"(unreadable: {e!r})"
        lines.append(f"| `{doc.get('command', q.bench)}` | {q.what} | {q.goal} | {text} | {_when(doc)} |")
    for name, doc in docs.items():
        if name not in quoted:
            lines.append(f"| `reconcell bench {name}` | (no README entry: see bench/results/{name}.json) | – | – | "
                         f"{_when(doc)} |")
    if len(lines) == 2:
        lines.append("| – | no saved results yet (`reconcell bench NAME --save`) | | | |")
    return lines
