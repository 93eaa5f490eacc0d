"""Controllers as Programs on the simulator: re-orientation to a surface normal (A.2 eq. 22–29),
operator target input, and a controller that cannot produce a finite command."""

import numpy as np

from core.control.impedance import CartesianImpedance
from core.control.pose import CartesianTarget
from core.control.program import ControllerProgram
from core.control.ufic import UFIC, UFICParams
from test_control_support import make_sim


def test_ufic_turns_the_tool_to_a_surface_normal():
    sim = make_sim(fixtures=())
    obs = sim.observe()
    R0 = obs.dyn.R_tcp.copy()
    ctl = UFIC(UFICParams(rho_align_0=0.5, reorientation_time=1.0))
    sim.set_program(ControllerProgram(ctl, CartesianTarget(p=obs.dyn.p_tcp.copy(), R=R0)))
    tilt = np.radians(15.0)
    normal = np.array([np.sin(tilt), 0.0, -np.cos(tilt)])  # into the surface, 15° off vertical
    ctl.set_surface(normal, theta=tilt, curvature=0.0)
    angles = []
    for _ in range(1800):
        o = sim.tick()
        angles.append(np.degrees(np.arccos(np.clip(o.dyn.R_tcp[:, 2] @ normal, -1, 1))))
    assert sim.fault is None
    assert angles[0] > 14.0  # started 15° off
    assert angles[500] < 11.0  # turning over T = 1 s (eq. 28: ζ = t/T)
    assert angles[-1] < 1.0, f"tool z still {angles[-1]:.2f}° off the normal"
    assert ctl.info()["reorienting"] == 1.0


def test_program_takes_operator_targets():
    sim = make_sim(fixtures=())
    prog = ControllerProgram(CartesianImpedance())
    sim.set_program(prog)
    sim.run(10)
    p0 = sim.last_obs.dyn.p_tcp.copy()
    prog.on_input({"target": {"p": (p0 + [0.0, 0.03, 0.0]).tolist()}})
    obs = sim.run(1500)
    assert np.linalg.norm(obs.dyn.p_tcp - (p0 + [0.0, 0.03, 0.0])) < 2e-3


def test_non_finite_command_makes_the_loop_hold():
    sim = make_sim(fixtures=())
    obs = sim.observe()
    bad = CartesianTarget(p=np.array([np.nan, 0.0, 0.3]), R=obs.dyn.R_tcp.copy())  # unchecked
    sim.set_program(ControllerProgram(UFIC(), lambda t: bad))
    sim.run(200)
    assert sim.fault is not None and "ufic" in sim.fault.reason and "non-finite" in sim.fault.reason
    assert np.linalg.norm(sim.last_obs.dyn.v_tcp[:3]) < 0.01  # held
