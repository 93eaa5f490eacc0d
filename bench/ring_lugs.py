"""Why the copper ring's lugs are jointed bodies, not MuJoCo flex (models/tools.py ``ring_builder``,
models/CONTACT.md §11): cost per step and stability of one 12 g ring standing on its two lugs on a
TIGHT_FIT block, pushed down with 10 N after 0.5 s, 3 s at 1 ms (implicitfast, Newton, elliptic,
noslip 10: the cell's solver settings). Lugs as hinge bodies (the cell's model) against lugs as flex
shells (``flexcomp`` grids, 2 × 4 and 2 × 8 vertices each, copper E = 117 GPa, 0.8 mm thick, the two
top vertices pinned to the ring).

    python -m bench.ring_lugs        # one line per variant
"""
import time

import mujoco
import numpy as np

T = 'solref="0.002 1" solimp="0.99 0.999 0.0001 0.5 2"'
HEAD = f'''<mujoco><option timestep="0.001" integrator="implicitfast" cone="elliptic" solver="Newton" noslip_iterations="10"/>
<worldbody><geom name="floor" type="box" size=".05 .05 .01" pos="0 0 -.01" {T}/>
<body name="ring" pos="0 0 0.0145"><joint type="slide" axis="0 0 1"/><geom type="cylinder" size=".014 .004" mass="0.008" {T}/>'''

HINGE = f'''<body pos="0.022 0 0.004"><joint name="e0" type="hinge" axis="0 1 0" stiffness="1.8" damping="0.01" armature="2e-5" range="-.4 .4"/>
<geom type="box" size=".00125 .0025 .007" pos=".00125 0 -.0065" mass="0.0012" {T}/></body>
<body pos="-0.022 0 0.004"><joint name="e1" type="hinge" axis="0 1 0" stiffness="1.8" damping="0.01" armature="2e-5" range="-.4 .4"/>
<geom type="box" size=".00125 .0025 .007" pos="-.00125 0 -.0065" mass="0.0012" {T}/></body>'''

def flex(n):
    return f'''<flexcomp name="lug{{k}}" type="grid" dim="2" count="2 {n} 1" spacing="0.005 {0.014/(n-1):.5f} 1" pos="{{x}} 0 -0.003" xyaxes="0 1 0 0 0 -1" radius="0.0004" mass="0.0012">
<contact {T} selfcollide="none"/><edge equality="false"/><elasticity young="1.17e11" poisson="0.34" thickness="0.0008" damping="0.001"/>
<pin id="0 {n}"/></flexcomp>'''

TAIL = '''</body></worldbody><actuator><motor joint="{j}" gear="1"/></actuator></mujoco>'''

def run(xml, label, push=10.0, n=3000):
    try:
        m = mujoco.MjModel.from_xml_string(xml)
    except Exception as e:
        print(label, "does not compile:", str(e)[:200]); return
    d = mujoco.MjData(m)
    z = []
    t = time.process_time()
    for i in range(n):
        d.ctrl[0] = -push if i > 500 else 0.0
        mujoco.mj_step(m, d)
        z.append(d.qpos[0])
    cpu = (time.process_time() - t) / n * 1e6
    z = np.array(z)
    print(f"{label}: nv {m.nv}, {cpu:.0f} µs/step, ring height change under 10 N {1e3*(z[-1]-z[400]):+.3f} mm, "
          f"jitter (sd of the last 500 steps) {1e6*z[-500:].std():.2f} µm, finite {np.isfinite(d.qpos).all()}, ncon {d.ncon}")

def main() -> int:
    slide = HEAD.replace('<joint type="slide"', '<joint name="s" type="slide"')
    run(slide + HINGE + TAIL.format(j="s"), "hinged lugs")
    for n in (4, 8):
        f = flex(n)
        run(slide + f.replace("{k}", "0").replace("{x}", "0.0225") + f.replace("{k}", "1").replace("{x}", "-0.0225")
            + TAIL.format(j="s"), f"flex lugs, 2x{n} vertices each")
    return 0

if __name__ == "__main__":
    raise SystemExit(main())
