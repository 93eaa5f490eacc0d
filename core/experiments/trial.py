"""One trial: a fresh headless Simulator, one skill program, stepped until the skill ends.

:func:`run_trial` takes a picklable :class:`TrialSpec` (so it can run in a worker process) and
returns a plain dict: the skill's result record (outcome, failure_reason, t_exe, max_force, d,
energy, tanks, skill-specific keys), timing (simulated s, wall s, real-time factor) and, when
asked, a decimated trace for the figures (the program's own trace columns plus the TCP's linear
and angular speed, base frame; signals that the figures smooth are smoothed before decimation
with the A.1 eq. 6 Blackman window, N = 50 samples of 1 ms).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: skills whose program reads the flange camera
CAMERA_SKILLS = {"wiping"}


@dataclass(frozen=True)
class TrialSpec:
    skill: str
    params: dict
    index: int = 0
    label: str = ""
    #: fixture name → (dx, dy) m: the fixture is moved, the skill still aims at the nominal pose
    offsets: dict = field(default_factory=dict)
    #: keep every n-th tick of the trace (0: no trace)
    trace_every: int = 0
    #: trace columns to smooth (eq. 6) before decimating
    smooth: tuple[str, ...] = ()
    #: also save the skill's own paper-style figure (core.skills.plots) to this path
    plot_path: str | None = None
    #: an external push on the tool the skill does not know about: (delay s after the skill's
    #: contact, fx, fy, fz N in base axes, duration s), or None
    push: tuple[float, float, float, float, float] | None = None


def _clean(x: Any) -> Any:
    """JSON-safe copy: NaN/inf → None, numpy → Python."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def smooth(x: np.ndarray, n: int = 50) -> np.ndarray:
    """Causal A.1 eq. 6 filter of a whole series; the first n−1 samples are left as they are."""
    from core.estimation.filters import blackman_window
    if len(x) < n:
        return x
    y = np.convolve(x, blackman_window(n))[: len(x)]
    y[: n - 1] = x[: n - 1]
    return y


def run_trial(spec: TrialSpec) -> dict:
    from core.cell.camera import CameraConfig
    from core.cell.sim import SimOptions, Simulator
    from core.skills.registry import get_skill, parse_params
    from models.workcell import SceneConfig

    skill = get_skill(spec.skill)
    p = parse_params(spec.skill, spec.params)
    scene = SceneConfig.for_task(skill.scene_for(p))
    for fx, (dx, dy) in spec.offsets.items():
        scene = scene.with_offset(fx, float(dx), float(dy))
    cam = CameraConfig() if spec.skill in CAMERA_SKILLS else CameraConfig(rate_hz=0)
    sim = Simulator(scene, SimOptions(camera=cam))
    record = spec.trace_every > 0 or spec.plot_path is not None
    prog = skill.make_program(p, record=record)
    sim.set_program(prog)
    n_max = int((prog.t_max + 5.0) / sim.dt)
    speeds: list[tuple[float, float]] = []
    t_push = None
    wall0 = time.perf_counter()
    n = 0
    while n < n_max:
        obs = sim.tick()
        n += 1
        if spec.push is not None and t_push is None and getattr(prog, "t_contact", None) is not None \
                and prog.t >= prog.t_contact + spec.push[0]:
            t_push = prog.t
            sim.push("tool", np.array([*spec.push[1:4], 0.0, 0.0, 0.0]), spec.push[4])
        if record and prog.status() == "running":  # the program records a trace row only then
            v = obs.dyn.v_tcp
            speeds.append((math.sqrt(float(v[:3] @ v[:3])), math.sqrt(float(v[3:] @ v[3:]))))
        if prog.status() != "running" or sim.fault is not None:
            break
    wall = time.perf_counter() - wall0
    r = prog.result()
    if sim.fault is not None and r["outcome"] == "running":
        r["outcome"], r["failure_reason"] = "failed", f"instability: {sim.fault.reason}"
    elif r["outcome"] == "running":
        r["outcome"], r["failure_reason"] = "failed", "timeout"
    r.update(index=spec.index, label=spec.label, params=p.model_dump(), offsets=dict(spec.offsets),
             push=list(spec.push) if spec.push else None, t_push=t_push,
             sim_time=n * sim.dt, wall_time=wall, real_time_factor=n * sim.dt / wall if wall > 0 else None,
             fixture_state=sim.fixture_state(), t0=prog.t0)
    if spec.plot_path is not None and prog.trace is not None and prog.trace.rows:
        from core.skills.plots import PLOTTERS
        PLOTTERS[spec.skill](prog, _clean(r), spec.plot_path)
        r["plot"] = spec.plot_path
    if spec.trace_every > 0 and prog.trace is not None and prog.trace.rows:
        a = prog.trace.array()
        cols = list(prog.trace.columns)
        sp = np.array(speeds, dtype=float).reshape(-1, 2)
        if len(sp) == len(a):
            a = np.hstack((a, sp))
            cols += ["v_lin_norm", "w_norm_tcp"]
        if "f_meas" in cols:  # one-tick force jumps, before any smoothing (contact impulses)
            jump = np.abs(np.diff(a[:, cols.index("f_meas")]))
            r["f_jump_max"] = float(jump.max()) if len(jump) else 0.0
            r["f_jumps_over_20N"] = int((jump > 20.0).sum())
        for c in spec.smooth:
            if c in cols:
                a[:, cols.index(c)] = smooth(a[:, cols.index(c)])
        k = spec.trace_every
        r["trace"] = {"columns": cols, "every": k, "rows": a[::k].tolist()}
    return _clean(r)
