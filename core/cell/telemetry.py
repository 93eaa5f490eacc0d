"""Per-tick loop records in a preallocated ring buffer (≥ 10 s at 1 kHz).

One writer (the loop) and any number of readers. A reader copies rows up to the published
count; capacity keeps ``margin`` seconds beyond what may be read so the rows being copied are
never the ones being overwritten.
"""

from __future__ import annotations

import numpy as np

#: Column layout: name -> width. Program info keys listed in INFO_FIELDS are recorded when a
#: program reports them (NaN otherwise).
CORE_FIELDS: tuple[tuple[str, int], ...] = (
    ("t", 1), ("q", 7), ("dq", 7), ("tau", 7), ("p_tcp", 3), ("v_tcp", 6), ("wrench_ext", 6),
)
INFO_FIELDS: tuple[str, ...] = (
    "rho_align", "rho_frc", "rho_imp", "rho_c", "tank_imp", "tank_frc", "contact_state_code",
    "f_d_z", "lambda_z", "h_align",
)


def _layout():
    cols, i = {}, 0
    for name, w in CORE_FIELDS:
        cols[name] = slice(i, i + w)
        i += w
    for name in INFO_FIELDS:
        cols[name] = slice(i, i + 1)
        i += 1
    return cols, i


COLUMNS, WIDTH = _layout()
_INFO_START = COLUMNS[INFO_FIELDS[0]].start


class TelemetryBuffer:
    def __init__(self, seconds: float = 10.0, dt: float = 0.001, margin: float = 2.0):
        self.dt = dt
        self.readable = int(round(seconds / dt))
        self.capacity = self.readable + int(round(margin / dt))
        self._buf = np.full((self.capacity, WIDTH), np.nan)
        self._count = 0  # rows written in total (published after each write)
        self._info = np.full(len(INFO_FIELDS), np.nan)

    @property
    def fields(self) -> list[str]:
        return list(COLUMNS)

    def write(self, core_row: np.ndarray, info: dict) -> None:
        """``core_row``: the CORE_FIELDS values concatenated (width _INFO_START)."""
        row = self._buf[self._count % self.capacity]
        row[:_INFO_START] = core_row
        if info:
            vals = self._info
            vals.fill(np.nan)
            for k, name in enumerate(INFO_FIELDS):
                v = info.get(name)
                if v is not None:
                    vals[k] = v
            row[_INFO_START:] = vals
        else:
            row[_INFO_START:] = np.nan
        self._count += 1

    def clear(self) -> None:
        self._count = 0

    def last(self, n: int, fields: list[str] | None = None) -> dict[str, np.ndarray]:
        """The last ``n`` rows (at most the readable window), oldest first."""
        end = self._count
        n = max(0, min(n, end, self.readable))
        idx = np.arange(end - n, end) % self.capacity
        rows = self._buf[idx]
        return self._split(rows, fields)

    def window(self, seconds: float, fields: list[str] | None = None) -> dict[str, np.ndarray]:
        return self.last(int(round(seconds / self.dt)), fields)

    def since(self, t: float, fields: list[str] | None = None) -> dict[str, np.ndarray]:
        """Rows with sim time ≥ ``t`` still in the readable window."""
        data = self.last(self.readable, None)
        keep = data["t"] >= t - 1e-12
        out = {k: v[keep] for k, v in data.items()}
        return out if fields is None else {k: out[k] for k in ["t", *fields] if k in out}

    @staticmethod
    def _split(rows: np.ndarray, fields: list[str] | None) -> dict[str, np.ndarray]:
        names = COLUMNS if fields is None else ["t", *[f for f in fields if f != "t"]]
        out = {}
        for name in names:
            if name not in COLUMNS:
                raise KeyError(f"unknown telemetry field {name!r}; known: {', '.join(COLUMNS)}")
            col = rows[:, COLUMNS[name]]
            out[name] = col[:, 0] if col.shape[1] == 1 else col
        return out
