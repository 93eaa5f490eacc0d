"""Energy tanks of UFIC (A.2 §III-C) under random stiffness profiles and contact sequences.

Property (hypothesis): the tanks never go below zero (nor below their lower limit once above
it) nor above their upper limit, and the storage function of A.2 eq. 64/69

    S_overall = ½ x̃ᵀ K_const x̃ + S_t,i + S_t,f + ½ q̇ᵀ M q̇

never grows by more than the energy put in from outside the controller: the environment's
work on the arm (MuJoCo's constraint forces, qfrc_constraint · Δq) and the work of the loop's
output limiter (the torque-rate limit delays a command, e.g. at an impact, and that difference
τ_applied − τ_controller does work the controller never asked for). Work is integrated with the
midpoint velocity of each step; "integration tolerance" is 5 mJ + 0.5 % of the energy exchanged
with the environment. The null-space posture term is off here: projected joint damping is not
passive in general, and it is not part of A.2's law. CTL_EXAMPLES=150 runs a deeper search
(12 examples by default, to keep the suite fast).
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.control.energy_tank import TankParams
from core.control.pose import CartesianTarget
from core.control.program import ControllerProgram
from core.control.task_space import NullSpaceParams
from core.control.ufic import UFIC, UFICParams
from test_control_support import PLATE_CENTRE, make_sim, place_tcp, remove_geom, restore_geom

N_TICKS = 1200


def run_episode(start, h, f_d, k_const, profile, toggles, x0_imp, x0_frc, use_tanks=True):
    sim = make_sim()
    R0 = place_tcp(sim, PLATE_CENTRE + np.asarray(start))
    params = UFICParams(K_const_trans=(k_const,) * 3, use_tanks=use_tanks,
                        impedance_tank=TankParams(x0=x0_imp, upper=32.0, lower=1.0),
                        force_tank=TankParams(x0=x0_frc, upper=2.0, lower=1.0),
                        null_space=NullSpaceParams(stiffness=0.0, damping=0.0))
    ctl = UFIC(params)
    target = CartesianTarget(p=PLATE_CENTRE + [0, 0, h], R=R0, f_d=np.array([0, 0, f_d, 0, 0, 0]))
    program = ControllerProgram(ctl, target)
    raw = {}
    inner_tick = program.tick

    def tick(obs):  # keep the controller's own command, before the loop's limits
        raw["tau"] = inner_tick(obs)
        return raw["tau"]
    program.tick = tick
    sim.set_program(program)

    seg = max(1, N_TICKS // len(profile))
    plate_on = True
    tanks_before = ctl.tank_imp.energy + ctl.tank_frc.energy
    S0 = None
    E_in = E_abs = 0.0
    worst = 0.0
    levels = []
    for k in range(N_TICKS):
        if k in toggles:
            (remove_geom if plate_on else restore_geom)(sim)
            plate_on = not plate_on
        ctl.pin_rho_align(profile[min(k // seg, len(profile) - 1)])
        v0 = sim.data.qvel[:7].copy()
        sim.tick()
        obs = sim.last_obs
        # storage at the start of this tick: tank levels as they were before this compute
        S = ctl.storage(obs) - ctl.tank_imp.energy - ctl.tank_frc.energy + tanks_before
        tanks_before = ctl.tank_imp.energy + ctl.tank_frc.energy
        levels.append((ctl.tank_imp.energy, ctl.tank_frc.energy))
        if S0 is None:
            S0 = S
        worst = max(worst, S - S0 - E_in - (5e-3 + 5e-3 * E_abs))
        v_mid_dt = (v0 + sim.data.qvel[:7]) * (0.5 * sim.dt)
        W_env = float(sim.data.qfrc_constraint[:7] @ v_mid_dt)
        W_lim = float((sim.tau_cmd - raw["tau"]) @ v_mid_dt)
        E_in += W_env + W_lim
        E_abs += abs(W_env)
    return worst, np.array(levels), params, sim


@settings(max_examples=int(__import__("os").environ.get("CTL_EXAMPLES", 12)), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    start=st.tuples(st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.floats(0.0, 0.03)),
    h=st.floats(-0.005, 0.02),
    f_d=st.floats(0.0, 25.0),
    k_const=st.floats(0.0, 300.0),
    profile=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=6),
    toggles=st.sets(st.integers(0, N_TICKS - 1), max_size=3),
    x0_imp=st.floats(1.5, 7.9),
    x0_frc=st.floats(1.5, 2.0),
)
def test_tank_invariants_and_passivity(start, h, f_d, k_const, profile, toggles, x0_imp, x0_frc):
    excess, levels, p, sim = run_episode(start, h, f_d, k_const, profile, toggles, x0_imp, x0_frc)
    assert sim.fault is None, sim.fault
    for j, tp in enumerate((p.impedance_tank, p.force_tank)):
        lv = levels[:, j]
        assert lv.min() >= 0.0
        assert lv.max() <= tp.upper + 1e-12
        assert lv.min() >= min(tp.S0, tp.lower) - 1e-9
    assert excess <= 0.0, f"storage grew {excess * 1e3:.1f} mJ beyond the energy put in"


def test_without_tanks_the_same_check_fails():
    """The property has teeth: switching stiffness and pushing into free space without tanks
    creates energy (A.2 eq. 36 and 53)."""
    args = dict(start=(0.02, -0.02, 0.02), h=0.0, f_d=20.0, k_const=0.0, profile=[0.0, 1.0, 0.2, 1.0],
                toggles={300}, x0_imp=7.0, x0_frc=2.0)
    excess, *_ = run_episode(**args, use_tanks=False)
    assert excess > 0.05
    excess_t, *_ = run_episode(**args, use_tanks=True)
    assert excess_t <= 0.0
