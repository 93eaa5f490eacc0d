"""The contract between the 1 kHz loop and whatever drives the robot (a controller, a skill)."""

from __future__ import annotations

from typing import Any, Literal, Protocol

import numpy as np

from core.observation import Observation

ProgramStatus = Literal["running", "succeeded", "failed"]


class Program(Protocol):
    """Something the cell ticks every 1 ms until it is no longer ``running``.

    ``tick`` returns the desired joint torque (7,), Nm, gravity included; the cell applies the
    Panda's torque and torque-rate limits afterwards and refuses non-finite output (it then holds
    position and reports why). ``info`` is the live state for telemetry (numbers or short
    strings: ``bt_node``, ``contact_state``, ``rho_align``, ``tank_imp`` …). ``on_input`` receives
    operator input sent through the command queue (e.g. guidance targets), inside the loop.
    """

    name: str

    def start(self, obs: Observation) -> None: ...

    def tick(self, obs: Observation) -> np.ndarray: ...

    def status(self) -> ProgramStatus: ...

    def info(self) -> dict[str, float | str]: ...

    def result(self) -> dict[str, Any]: ...

    def on_input(self, payload: dict[str, Any]) -> None: ...
