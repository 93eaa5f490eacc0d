"""Paper-style figures of one skill run from its recorded trace (matplotlib, Agg backend).

insertion: A.1 Fig. 3 — axial forces (robot's F_r, environment's F_ext), depth, speed, with T1
(first Stuck→Unstuck), T2 (first Aligned) and T3 (completion); signals filtered with eq. 6.
wiping: A.2 Fig. 5 style — motion tracking x/y/z, force tracking, shaping ρ, tanks.
levering / unscrewing: A.3 Fig. 5 — task phase plot, force vs velocity along the force axis.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from core.estimation.filters import blackman_smooth as _smooth  # noqa: E402


def _col(prog, name):
    return prog.trace.array()[:, prog.trace.columns.index(name)]


def plot_insertion(prog, result: dict, path: str) -> None:
    a = prog.trace.array()
    c = prog.trace.columns
    t = a[:, c.index("t")]
    fig, ax = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
    ax[0].plot(t, _smooth(a[:, c.index("F_r")]), label="F_r,z robot on object")
    ax[0].plot(t, _smooth(a[:, c.index("F_ext")]), color="green", label="F_ext,z environment (against insertion)")
    ax[0].set_ylabel("axial force [N]")
    for k, lab in zip(("Frx", "Fry"), ("F_r,x", "F_r,y")):
        ax[1].plot(t, _smooth(a[:, c.index(k)]), label=lab)
    ax[1].set_ylabel("lateral force [N]")
    ax[2].plot(t, 1e3 * a[:, c.index("depth_f")], label="depth (filtered)")
    ax[2].set_ylabel("depth in hole [mm]")
    ax[3].plot(t, 1e3 * a[:, c.index("speed_f")], label="v_z (filtered)")
    ax[3].set_ylabel("speed [mm/s]")
    ax[3].set_xlabel("t [s]")
    marks = {}  # skill time (s since start); the trace's t is simulation time
    for tt, s in result.get("events", []):
        if s == "Unstuck" and "T1" not in marks:
            marks["T1"] = tt
        if s == "Aligned" and "T2" not in marks:
            marks["T2"] = tt
    if result.get("outcome") == "succeeded":
        marks["T3"] = result["t_exe"]
    for name, tt in marks.items():
        for x in ax:
            x.axvline(tt + prog.t0, color="k", ls="--", lw=0.8)
        ax[0].text(tt + prog.t0, ax[0].get_ylim()[1], name, va="bottom", ha="center", fontsize=8)
    for x in ax:
        x.legend(fontsize=7, loc="upper left")
        x.grid(alpha=0.3)
    fig.suptitle(f"{result['skill']} object {result.get('object')}: {result['outcome']}"
                 f" ({result.get('failure_reason') or 'ok'}), t_exe = {result['t_exe']:.2f} s", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_wiping(prog, result: dict, path: str) -> None:
    a = prog.trace.array()
    c = prog.trace.columns
    t = a[:, c.index("t")]
    w = a[:, c.index("wiping")] > 0
    fig, ax = plt.subplots(4, 1, figsize=(7, 9), sharex=True)
    if w.any():
        i0 = int(np.argmax(w))
        for k, col in zip("xy", ("C0", "C1")):
            x0 = a[i0, c.index(k)]
            ax[0].plot(t[w], 1e3 * (a[w, c.index(k)] - x0), color=col, label=f"{k} − {k}(start)")
            ax[0].plot(t[w], 1e3 * (a[w, c.index(f"{k}_d")] - x0), color=col, ls="--", label=f"{k}_d")
        ax[0].plot(t[w], 1e3 * (a[w, c.index("z")] - a[w, c.index("z_surf")]), color="C2",
                   label="z − surface height (contact: 0)")
    ax[0].set_ylabel("TCP position [mm]")
    ax[1].plot(t, a[:, c.index("f_meas")], lw=0.5, alpha=0.5, label="f_z measured")
    ax[1].plot(t, a[:, c.index("f_filt")], label="f_z filtered (eq. 6)")
    ax[1].plot(t, a[:, c.index("f_des")], "k--", label="f_d")
    ax[1].set_ylabel("force [N]")
    ax[2].plot(t, a[:, c.index("rho_align")], label="ρ_align")
    ax[2].plot(t, a[:, c.index("rho_frc")], label="ρ_frc")
    ax[2].set_ylabel("shaping [-]")
    ax[3].plot(t, a[:, c.index("tank_imp")], label="S_t,i")
    ax[3].plot(t, a[:, c.index("tank_frc")], label="S_t,f")
    ax[3].set_ylabel("tank energy [J]")
    ax[3].set_xlabel("t [s]")
    for x in ax:
        x.legend(fontsize=7, loc="upper left")
        x.grid(alpha=0.3)
    fig.suptitle(f"wiping: {result['outcome']} ({result.get('failure_reason') or 'ok'})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_phase(prog, result: dict, path: str) -> None:
    """Task phase plot: force on the environment vs velocity along the force axis (A.3 Fig. 5)."""
    on = _col(prog, "f_d") > 0  # the task phase: after contact, force control on
    f = _smooth(_col(prog, "f_meas"))[on]
    v = _smooth(_col(prog, "v_axis"))[on]
    fig, ax = plt.subplots(figsize=(5, 4))
    sc = ax.scatter(1e3 * v, f, c=_col(prog, "t")[on], s=2, cmap="viridis")
    fig.colorbar(sc, label="t [s]")
    ax.set_xlabel("velocity along the force axis [mm/s]")
    ax.set_ylabel("force on the environment [N]")
    ax.grid(alpha=0.3)
    ax.set_title(f"{result['skill']}: {result['outcome']} ({result.get('failure_reason') or 'ok'})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


PLOTTERS = {"insertion": plot_insertion, "insertion_fsm": plot_insertion, "wiping": plot_wiping,
            "levering": plot_phase, "unscrewing": plot_phase}
