"""The simulation runtime: the Simulator (one tick at a time) and the Cell (its 1 kHz thread)."""

from core.cell.cell import Cell, CellConfig
from core.cell.commands import CommandError

__all__ = ["Cell", "CellConfig", "CommandError"]
