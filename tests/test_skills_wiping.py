"""Wiping skill (A.2 Alg. 1) in the simulator: contact, camera-based surface estimates, tanks."""

import numpy as np

from core.skills.runner import simulate
from models.fixtures import surface_normal


def test_short_wipe_makes_contact_sees_the_surface_and_keeps_tanks_in_bounds():
    prog, r = simulate("wiping", {"duration": 6.0}, record=True)
    assert r["outcome"] == "succeeded", r
    assert r["camera_frames_used"] >= 10  # 3 Hz over ≥ 6 s of contact
    est = prog.last_surface
    n_true = -surface_normal(est.centroid_base[0], est.centroid_base[1])  # into the surface
    angle = np.degrees(np.arccos(np.clip(est.normal_base @ n_true, -1, 1)))
    assert angle < 3.0, angle
    assert 0.0 <= est.curvature < 0.05  # a gently curved patch, not a corner
    a = prog.trace.array()
    cols = prog.trace.columns
    ti, tf = a[:, cols.index("tank_imp")], a[:, cols.index("tank_frc")]
    assert (ti >= 1.0 - 1e-9).all() and (ti <= 32.0 + 1e-9).all()  # A.2 Table I limits
    assert (tf >= 1.0 - 1e-9).all() and (tf <= 2.0 + 1e-9).all()
    wiping = a[:, cols.index("wiping")] > 0
    t = a[:, 0]
    settled = wiping & (t >= t[wiping][0] + 3.0)  # after the contact transient (≈ 20 N at first)
    f = a[settled, cols.index("f_filt")]
    assert settled.sum() > 2000
    assert abs(np.median(f) - 15.0) < 3.0  # force tracking, eq. 6-filtered
    assert r["contact_lost_fraction"] < 0.1
