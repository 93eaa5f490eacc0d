"""``reconcell bench skill``: how much faster than real time one insertion trial runs headless,
and what the wiping skill's surface estimate costs per depth image.

The issue's goal: one insertion of object A runs ≥ 10× faster than real time in fast mode on one
core. Each round runs the same trial with the behaviour tree and with the FSM baseline, back to
back (``core.skills.runner.simulate``: the loop unpaced, as ``reconcell run`` does), so both see
the same load; the figures are medians over the rounds because this machine is shared and its
speed varies by ±10 % from one second to the next. The tick's cost split (Simulator.timing) is
printed beside each.

The surface estimate (A.2 eq. 14–16 after region growing, core.estimation.surface) runs at the
camera's rate in the loop's thread, so its cost per image matters; it is timed on frames the
flange camera took during a wiping run, beside the fixed-patch estimate on the same frames. The
last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from core.estimation.surface import estimate_surface, estimate_surface_patch
from core.skills.runner import simulate

#: a_rz = 0.5 N·m: with Table I's 3.228 N·m the simulated peg A jams (reports/bt-vs-fsm-table1.md)
PARAMS = {"object": "A", "a_rz": 0.5}


def _trial(method: str) -> tuple[float, dict[str, float], str]:
    box = {}

    def keep(sim, prog):
        box["sim"] = sim

    _, r = simulate("insertion", dict(PARAMS, method=method), on_tick=keep)
    return r["real_time_factor"], box["sim"].timing.per_tick_us(), r["outcome"]


def _wiping_frames(n: int = 20, t_run: float = 10.0) -> list[tuple[object, object]]:
    """The last ``n`` (depth frame, contact point at its capture time) pairs of a wiping run on
    which the estimate finds the surface (frames from the approach see none and cost little).
    The contact point is the skill's own (the TCP less the pad's compression, WipingSkill.
    contact_point): seeded at the uncompressed pad's tip instead, the region growing found the
    surface in 1 frame of 30 where the skill found it in every frame after contact."""
    tcp: dict[int, object] = {}
    frames: list = []

    def keep(sim, prog):
        tcp[round(sim.t * 1000)] = prog.contact_point()
        f = sim.depth
        if f is not None and (not frames or frames[-1] is not f):
            frames.append(f)

    simulate("wiping", {}, on_tick=keep, max_time=t_run)
    pairs = [(f, tcp[round(f.t * 1000)]) for f in frames if round(f.t * 1000) in tcp]
    return [(f, c) for f, c in pairs if estimate_surface(f, contact_base=c) is not None][-n:]


def _surface_cost_ms(pairs, repeat: int = 5) -> tuple[float, float]:
    """Median ms per image of region growing + PCA and of the fixed patch, on the same frames."""
    grown, patch = [], []
    for _ in range(repeat):
        for f, c in pairs:
            t = time.perf_counter()
            estimate_surface(f, contact_base=c)
            grown.append(time.perf_counter() - t)
            t = time.perf_counter()
            estimate_surface_patch(f)
            patch.append(time.perf_counter() - t)
    return statistics.median(grown) * 1e3, statistics.median(patch) * 1e3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="reconcell bench skill", description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="trials per method (default 5)")
    a = ap.parse_args(argv)
    if a.rounds < 1:
        ap.error("--rounds must be at least 1")
    rtf: dict[str, list[float]] = {"bt": [], "fsm": []}
    split: dict[str, list[dict[str, float]]] = {"bt": [], "fsm": []}
    t0 = time.perf_counter()
    for _ in range(a.rounds):
        for method in ("bt", "fsm"):
            f, s, outcome = _trial(method)
            if outcome != "succeeded":
                print(f"warning: {method} trial {outcome}")
            rtf[method].append(f)
            split[method].append(s)
    out = {}
    for method in ("bt", "fsm"):
        med = {k: statistics.median(s[k] for s in split[method]) for k in split[method][0]}
        print(f"{method:4s} real-time factor median {statistics.median(rtf[method]):5.2f} "
              f"(min {min(rtf[method]):5.2f}, max {max(rtf[method]):5.2f});  µs per tick: "
              + ", ".join(f"{k} {v:.1f}" for k, v in med.items()))
        out[f"insertion_{method}_rtf"] = round(statistics.median(rtf[method]), 2)
        out[f"insertion_{method}_rtf_min"] = round(min(rtf[method]), 2)
    pairs = _wiping_frames()
    if pairs:
        grown_ms, patch_ms = _surface_cost_ms(pairs)
        print(f"surface estimate per 64×48 image ({len(pairs)} frames of a wiping run): region growing + "
              f"PCA {grown_ms:.2f} ms, fixed patch {patch_ms:.2f} ms (budget 2 ms)")
        out["surface_region_growing_ms"] = round(grown_ms, 3)
        out["surface_fixed_patch_ms"] = round(patch_ms, 3)
    out["rounds"] = a.rounds
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
