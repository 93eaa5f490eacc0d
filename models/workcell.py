"""Assemble the workcell for a task: the Panda on its table, one tool, the fixtures asked for.

Frames: world = robot base (``_base``), z up; the table top is the plane z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from models import contact, panda
from models.cell_camera import add_cell_camera
from models.devices import hca
from models.fixtures import FIXTURES
from models.tools import TOOLS, ToolFault, faulted_peg

#: The fixtures and tool each task uses, so "insertion with object C" yields both.
TASK_SCENES: dict[str, tuple[str, tuple[str, ...]]] = {
    "insertion_A": ("peg_A", ("peg_board",)),
    "insertion_B": ("peg_B", ("peg_board",)),
    "insertion_C": ("peg_C", ("peg_board",)),
    "insertion_D": ("peg_D", ("peg_board",)),
    "levering": ("lever", ("lid",)),
    "unscrewing": ("screwdriver", ("screw",)),
    "wiping": ("wiper", ("wiping_surface",)),
    "hca": ("pusher", ("hca",)),
    "hca_lever": ("lever", ("hca",)),
    "hca_battery": ("suction", ("hca",)),
    "ring": ("ring_gripper", ("ring_pallet",)),
    "free": ("none", ()),
}
#: the device's state in a device scene: what the earlier steps of its task leave (a step's skill
#: run on its own starts from there)
TASK_DEVICES: dict[str, hca.DeviceConfig] = {
    "hca_lever": hca.DeviceConfig(pin_released=True),
    "hca_battery": hca.DeviceConfig(pin_released=True, lid_off=True),
}

# the devices are fixtures too (built from SceneConfig.device, see build_spec)
FIXTURES.setdefault("hca", hca.HCA)

CAMERA_SITE = "flange_camera"
FT_SITE = "ft_site"
TCP_SITE = "tcp"


@dataclass(frozen=True)
class SceneConfig:
    """What to build. ``fixture_offsets`` moves a fixture by (dx, dy) in m: the fault-injection hook."""

    tool: str = "none"
    fixtures: tuple[str, ...] = ()
    fixture_offsets: dict[str, tuple[float, float]] = field(default_factory=dict)
    timestep: float = contact.TIMESTEP
    #: the grasped part sits wrong or is wrong/deformed (models.tools.ToolFault); peg tools only
    tool_fault: ToolFault | None = None
    #: the device in the vise (models.devices.hca.DeviceConfig) when the scene has one; None: nominal
    device: hca.DeviceConfig | None = None

    def __post_init__(self):
        if self.tool not in TOOLS:
            raise ValueError(f"unknown tool {self.tool!r}; known tools: {', '.join(sorted(TOOLS))}")
        for f in self.fixtures:
            if f not in FIXTURES:
                raise ValueError(f"unknown fixture {f!r}; known fixtures: {', '.join(sorted(FIXTURES))}")
        for f, off in self.fixture_offsets.items():
            if f not in self.fixtures:
                raise ValueError(f"offset for fixture {f!r}, which is not in the scene {self.fixtures}")
            if len(off) != 2 or not all(np.isfinite(off)) or max(abs(v) for v in off) > 0.1:
                raise ValueError(f"offset of {f!r} must be two finite numbers within ±0.1 m, got {off}")
        if self.device is not None and "hca" not in self.fixtures:
            raise ValueError("a device config needs the 'hca' fixture in the scene")
        if self.tool_fault is not None:
            faulted_peg(self.tool, self.tool_fault)  # raises for a tool it does not apply to
        if not 1e-4 <= self.timestep <= 2e-3:
            raise ValueError(f"timestep must be within [0.0001, 0.002] s, got {self.timestep}")

    @classmethod
    def for_task(cls, task: str, **kw) -> "SceneConfig":
        if task not in TASK_SCENES:
            raise ValueError(f"unknown task scene {task!r}; known: {', '.join(sorted(TASK_SCENES))}")
        tool, fixtures = TASK_SCENES[task]
        if task in TASK_DEVICES and "device" not in kw:
            kw["device"] = TASK_DEVICES[task]
        return cls(tool=tool, fixtures=fixtures, **kw)

    def with_offset(self, fixture: str, dx: float, dy: float) -> "SceneConfig":
        offsets = dict(self.fixture_offsets)
        offsets[fixture] = (dx, dy)
        return replace(self, fixture_offsets=offsets)

    def with_tool_fault(self, fault: ToolFault | None) -> "SceneConfig":
        return replace(self, fixture_offsets=dict(self.fixture_offsets), tool_fault=fault)

    def with_device(self, device: hca.DeviceConfig | None, tool: str | None = None) -> "SceneConfig":
        """The same scene with ``device`` in the vise (and ``tool`` on the flange, if given)."""
        return replace(self, fixture_offsets=dict(self.fixture_offsets), device=device, tool=tool or self.tool)


def _robot_spec() -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_string(panda.panda_urdf())
    spec.compiler.fusestatic = False  # keep the tool a body of its own, for the F/T sensor
    for i, name in enumerate(panda.JOINT_NAMES):
        j = spec.joint(name)
        j.damping = [float(panda.JOINT_DAMPING[i]), 0.0, 0.0]  # MuJoCo 4: [linear, 2nd, 3rd order]
        j.armature = float(panda.ARMATURE[i])
        j.frictionloss = 0.0
        lim = float(panda.TORQUE_LIMITS[i])
        spec.add_actuator(name=f"motor{i + 1}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          ctrllimited=True, ctrlrange=[-lim, lim], gainprm=[1] + [0] * 9,
                          biasprm=[0] * 10)
    for g in spec.geoms:  # robot meshes: visual + collision with the world, group 1
        g.group = 1
        g.rgba = [0.92, 0.92, 0.94, 1]
    return spec


def build_spec(config: SceneConfig) -> mujoco.MjSpec:
    spec = _robot_spec()
    o = spec.option
    o.timestep = config.timestep
    o.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    o.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    o.solver = mujoco.mjtSolver.mjSOL_NEWTON
    o.noslip_iterations = contact.NOSLIP_ITERATIONS
    spec.visual.global_.offwidth = 640

    world = spec.worldbody
    table = world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.8, 0.8, 0.02],
                           pos=[0.3, 0, -0.02], rgba=[0.55, 0.45, 0.35, 1])
    table.friction = [contact.TABLE_FRICTION, 0.005, 0.0001]
    world.add_light(pos=[0.5, 0, 2.0], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])

    flange = spec.body(panda.FLANGE_BODY)
    tool = TOOLS[config.tool]
    tool_body = flange.add_body(name="tool")
    if config.tool_fault is not None:
        faulted_peg(config.tool, config.tool_fault)(tool_body)
    else:
        tool.build_geoms(tool_body)
    tool_body.add_site(name=FT_SITE, pos=[0, 0, 0], size=[0.005] * 3)
    tool_body.add_site(name=TCP_SITE, pos=list(tool.tcp_offset), size=[0.004] * 3, rgba=[1, 0, 0, 1])
    # The flange camera looks along the tool z axis from beside the tool (xyaxes of a MuJoCo
    # camera: it looks along its -z, so flip z).
    tool_body.add_site(name=CAMERA_SITE, pos=[0.06, 0.0, 0.01], size=[0.004] * 3,
                       rgba=[0, 0, 1, 1])
    spec.add_sensor(name="ft_force", type=mujoco.mjtSensor.mjSENS_FORCE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_SITE)
    spec.add_sensor(name="ft_torque", type=mujoco.mjtSensor.mjSENS_TORQUE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_SITE)
    for i in range(7):
        spec.add_sensor(name=f"tau_j{i + 1}", type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
                        objtype=mujoco.mjtObj.mjOBJ_ACTUATOR, objname=f"motor{i + 1}")

    for name in config.fixtures:
        if name == "hca":
            hca.build(spec, config.device or hca.DeviceConfig())
            continue
        dx, dy = config.fixture_offsets.get(name, (0.0, 0.0))
        FIXTURES[name].build(spec, np.array([dx, dy]))
    if "peg_board" in config.fixtures or "ring_pallet" in config.fixtures:
        # the insertion's sensor module with the fixed camera (A.4 §3.1)
        add_cell_camera(spec)
    spec.add_key(name="home", qpos=list(panda.Q_HOME) + [0.0] * (spec.compile().nq - 7))
    return spec


def build_workcell(config: SceneConfig) -> mujoco.MjModel:
    """Compile the scene. Joint and actuator order: panda_joint1..7 first, fixture joints after."""
    return build_spec(config).compile()
