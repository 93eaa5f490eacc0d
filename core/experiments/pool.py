"""Run trials in worker processes (``--workers``) and print progress and the real-time factor."""

from __future__ import annotations

import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context

from core.experiments.trial import TrialSpec, run_trial


@dataclass
class Batch:
    results: list[dict]  # in the order of the specs
    wall_time: float  # s, whole batch
    sim_time: float  # s, summed over trials
    trial_wall_time: float  # s, summed over trials (inside the workers)
    workers: int

    @property
    def rtf_per_process(self) -> float:
        """Simulated s per wall s inside one worker (the single-threaded simulator's speed)."""
        return self.sim_time / self.trial_wall_time if self.trial_wall_time > 0 else float("nan")

    @property
    def rtf_total(self) -> float:
        """Simulated s per wall s of the whole batch, all workers together."""
        return self.sim_time / self.wall_time if self.wall_time > 0 else float("nan")

    def timing(self) -> dict:
        return {"trials": len(self.results), "workers": self.workers, "wall_time_s": self.wall_time,
                "sim_time_s": self.sim_time, "real_time_factor_per_process": self.rtf_per_process,
                "real_time_factor_total": self.rtf_total}


def run_trials(specs: list[TrialSpec], workers: int = 2, quiet: bool = False) -> Batch:
    """Run every spec (fresh Simulator each), ``workers`` at a time; results keep spec order."""
    t0 = time.perf_counter()
    results: list[dict | None] = [None] * len(specs)

    def note(i: int, r: dict) -> None:
        results[i] = r
        if not quiet:
            done = sum(x is not None for x in results)
            print(f"  [{done}/{len(specs)}] {r.get('label') or r.get('skill')} #{r.get('index')}: "
                  f"{r['outcome']}{' (' + str(r['failure_reason']) + ')' if r.get('failure_reason') else ''}"
                  f" t_exe {r['t_exe']:.2f} s, rtf {r['real_time_factor'] or 0:.1f}", file=sys.stderr,
                  flush=True)

    if workers <= 1 or len(specs) <= 1:
        for i, s in enumerate(specs):
            note(i, run_trial(s))
    else:
        # fork: workers inherit the imported modules (mujoco, pinocchio), which starts them fast
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("fork")) as ex:
            futs = {ex.submit(run_trial, s): i for i, s in enumerate(specs)}
            from concurrent.futures import as_completed
            for f in as_completed(futs):
                note(futs[f], f.result())
    wall = time.perf_counter() - t0
    sim = sum(r["sim_time"] for r in results)
    tw = sum(r["wall_time"] for r in results)
    b = Batch(results, wall, sim, tw, workers)
    if not quiet:
        print(f"  {len(specs)} trials: {sim:.1f} s simulated in {wall:.1f} s wall on {workers} worker(s): "
              f"real-time factor {b.rtf_per_process:.1f} per process, {b.rtf_total:.1f} overall",
              file=sys.stderr, flush=True)
    return b
