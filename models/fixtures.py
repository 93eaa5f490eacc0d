"""Fixtures on the table. Each builds itself into the world at its nominal pose plus an (dx, dy)
offset, m. Geoms of fixtures are in group 0 (the camera sees groups 0 and 3)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from models import contact


class FixtureRuntime:
    """A fixture bound to a compiled model: ground-truth readouts and per-tick fixture behaviour
    (e.g. the push-to-start screwdriver turning the screw). The default does nothing."""

    def state(self, d: mujoco.MjData) -> dict[str, float]:
        return {}

    def pre_step(self, d: mujoco.MjData) -> None:
        pass


@dataclass(frozen=True)
class Fixture:
    name: str
    description: str
    #: nominal position of the fixture's reference point in the base frame, m
    origin: tuple[float, float, float]
    builder: Callable[[mujoco.MjSpec, np.ndarray], None]
    binder: Callable[[mujoco.MjModel], FixtureRuntime] = lambda m: FixtureRuntime()

    def build(self, spec: mujoco.MjSpec, offset_xy: np.ndarray) -> None:
        self.builder(spec, np.array(self.origin) + np.array([offset_xy[0], offset_xy[1], 0.0]))

    def bind(self, m: mujoco.MjModel) -> FixtureRuntime:
        return self.binder(m)


def _plate(spec: mujoco.MjSpec, pos: np.ndarray) -> None:
    body = spec.worldbody.add_body(name="plate", pos=list(pos))
    g = body.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.15, 0.15, 0.01],
                      pos=[0, 0, -0.01], rgba=[0.4, 0.45, 0.5, 1])
    g.friction = [contact.FIXTURE_FRICTION, 0.005, 0.0001]


FIXTURES: dict[str, Fixture] = {
    "plate": Fixture("plate", "flat 30x30 cm plate, top at z=0.10 m", (0.5, 0.0, 0.10), _plate),
}
