"""A controller plus a target is a Program that runs until replaced (the loop contract of
:mod:`core.control.base`).

``target`` is a :class:`CartesianTarget` or a callable ``t -> CartesianTarget`` (t: seconds since
the program started), e.g. a circle. ``on_input({"target": {"p": [...], "R": [[...]], ...}})``
replaces a fixed target from operator input.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

import numpy as np

from core.control.pose import CartesianTarget
from core.observation import Observation


class CartesianController(Protocol):
    name: str

    def start(self, obs: Observation) -> None: ...

    def compute(self, obs: Observation, target: CartesianTarget) -> np.ndarray: ...

    def info(self) -> dict[str, float | str]: ...


class ControllerProgram:
    """Runs ``controller`` on ``target`` forever (status stays "running")."""

    def __init__(self, controller: CartesianController,
                 target: CartesianTarget | Callable[[float], CartesianTarget] | None = None,
                 name: str | None = None):
        self.controller = controller
        if isinstance(target, CartesianTarget):
            target.checked()
        self.target = target
        self.name = name or controller.name
        self._t0 = 0.0
        self._current: CartesianTarget | None = None

    def start(self, obs: Observation) -> None:
        self._t0 = obs.t
        if self.target is None:
            self.target = CartesianTarget.hold(obs)
        self.controller.start(obs)

    def tick(self, obs: Observation) -> np.ndarray:
        tgt = self.target
        if not isinstance(tgt, CartesianTarget):
            tgt = tgt(obs.t - self._t0)
        self._current = tgt
        return self.controller.compute(obs, tgt)

    def status(self) -> str:
        return "running"

    def info(self) -> dict[str, float | str]:
        return self.controller.info()

    def result(self) -> dict[str, Any]:
        return {}

    def on_input(self, payload: dict[str, Any]) -> None:
        tgt = payload.get("target")
        if tgt is None:
            return
        cur = self._current or (self.target if isinstance(self.target, CartesianTarget) else None)
        fields = {k: (np.asarray(v, dtype=float) if v is not None else None) for k, v in tgt.items()
                  if k in ("p", "R", "twist", "accel", "wrench_ff", "f_d")}
        if cur is not None:
            base = {k: getattr(cur, k) for k in ("p", "R", "twist", "accel", "wrench_ff", "f_d")}
            base.update(fields)
            fields = base
        self.target = CartesianTarget(**fields).checked()
