"""Cartesian impedance (A.1 eq. 2) on the simulated Panda: free-space circle tracking."""

import numpy as np

from core.control.impedance import CartesianImpedance
from core.control.pose import CartesianTarget
from core.control.program import ControllerProgram
from test_control_support import make_sim


def circle(p0, R0, r=0.05, f=0.5, t_ramp=1.0):
    """Horizontal circle through p0 (m), ``f`` Hz; the angular speed ramps up smoothly over
    ``t_ramp`` s so the reference starts at rest. Returns t -> CartesianTarget with twist/accel."""
    w = 2 * np.pi * f
    c = p0 - np.array([r, 0.0, 0.0])

    def phase(t):
        if t < t_ramp:
            s = t / t_ramp
            return (w * t_ramp * (2.5 * s**4 - 3 * s**5 + s**6), w * (10 * s**3 - 15 * s**4 + 6 * s**5),
                    w / t_ramp * (30 * s**2 - 60 * s**3 + 30 * s**4))
        return w * t_ramp * 0.5 + w * (t - t_ramp), w, 0.0

    def target(t):
        ph, om, al = phase(t)
        cs, sn = np.cos(ph), np.sin(ph)
        tang, rad = np.array([-sn, cs, 0.0]), np.array([cs, sn, 0.0])
        return CartesianTarget(p=c + r * rad, R=R0, twist=np.r_[r * om * tang, 0, 0, 0],
                               accel=np.r_[r * al * tang - r * om * om * rad, 0, 0, 0])
    return target


def test_free_space_circle_rms_below_5mm():
    sim = make_sim(fixtures=())
    obs = sim.observe()
    target = circle(obs.dyn.p_tcp.copy(), obs.dyn.R_tcp.copy())
    sim.set_program(ControllerProgram(CartesianImpedance(), target))
    errs = []
    for _ in range(5000):  # 1 s ramp + two full periods
        o = sim.tick()
        if o.t >= 1.0:
            errs.append(np.linalg.norm(o.dyn.p_tcp - target(o.t).p))
    rms = float(np.sqrt(np.mean(np.square(errs))))
    assert sim.fault is None
    assert rms < 0.005, f"RMS tracking error {rms * 1e3:.2f} mm"
    # and it is really moving on the circle: the path spans the 10 cm diameter
    assert max(errs) < 0.01
