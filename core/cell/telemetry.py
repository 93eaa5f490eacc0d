"""Per-tick loop records in a preallocated ring buffer (≥ 10 s at 1 kHz).

One writer (the loop) and any number of readers. A reader copies rows up to the published
count; capacity keeps ``margin`` seconds beyond what may be read so the rows being copied are
never the ones being overwritten.
"""

from __future__ import annotations

import mujoco
import numpy as np

from core.jit import kernel

#: Column layout: name -> width. Program info keys listed in INFO_FIELDS are recorded when a
#: program reports them (NaN otherwise).
CORE_FIELDS: tuple[tuple[str, int], ...] = (
    ("t", 1), ("q", 7), ("dq", 7), ("tau", 7), ("p_tcp", 3), ("v_tcp", 6), ("wrench_ext", 6),
    ("quat_tcp", 4),  # TCP orientation (w, x, y, z), base: recorded corrections need it
)
INFO_FIELDS: tuple[str, ...] = (
    "rho_align", "rho_frc", "rho_imp", "rho_c", "tank_imp", "tank_frc", "contact_state_code",
    "f_d_z", "lambda_z", "h_align",
    "phase_code", "s", "resume_s",  # core.control.retrace: retrace 0 / free 1, arc lengths on the path, m
)


#: What the ring stores in quat_tcp's place: the TCP rotation matrix, row-major. The quaternion
#: is computed from it when rows are read (:func:`mat2quat`, the numbers mju_mat2Quat gives):
#: in the tick, mju_mat2Quat cost ≈ 1 µs (its call and the two views it needs), storing 9 numbers
#: 0.3 µs.
STORED_AS = {"quat_tcp": ("R_tcp", 9)}


def _layout():
    cols, i = {}, 0
    for name, w in CORE_FIELDS:
        name, w = STORED_AS.get(name, (name, w))
        cols[name] = slice(i, i + w)
        i += w
    for name in INFO_FIELDS:
        cols[name] = slice(i, i + 1)
        i += 1
    return cols, i


#: stored column name -> its slice of a ring row (R_tcp in quat_tcp's place); WIDTH: row width
COLUMNS, WIDTH = _layout()
#: the fields a reader gets, in order (quat_tcp, not R_tcp)
FIELDS: tuple[str, ...] = tuple(name for name, _ in CORE_FIELDS) + INFO_FIELDS
_INFO_START = COLUMNS[INFO_FIELDS[0]].start
# _write_row's first columns (compile-time constants): q and dq are adjacent, so the loop's
# [q; q̇] goes in as one piece
_T, _Q_DQ, _TAU, _P, _V, _W, _R = (COLUMNS[k].start for k in ("t", "q", "tau", "p_tcp", "v_tcp", "wrench_ext", "R_tcp"))
assert COLUMNS["dq"].start == COLUMNS["q"].stop
_HIDDEN = frozenset(stored for stored, _ in STORED_AS.values())  # stored, not a field of its own


def mat2quat(R: np.ndarray) -> np.ndarray:
    """(n, 9) row-major rotation matrices → (n, 4) unit quaternions (w, x, y, z): mju_mat2Quat's
    cases (the largest of |w|, |x|, |y|, |z| from the trace and diagonal) and its final
    normalisation, with the same operations in the same order, so the same numbers bit for bit
    (tests/test_loop_shortcuts.py checks it against mju_mat2Quat)."""
    m = [R[:, k] for k in range(9)]
    q = np.empty((R.shape[0], 4))
    w_big = m[0] + m[4] + m[8] > 0
    x_big = ~w_big & (m[0] > m[4]) & (m[0] > m[8])
    y_big = ~w_big & ~x_big & (m[4] > m[8])
    z_big = ~(w_big | x_big | y_big)
    with np.errstate(divide="ignore", invalid="ignore"):  # each case is computed for every row
        s = 0.5 * np.sqrt(1 + m[0] + m[4] + m[8])
        cases = [(w_big, (s, 0.25 * (m[7] - m[5]) / s, 0.25 * (m[2] - m[6]) / s, 0.25 * (m[3] - m[1]) / s))]
        s = 0.5 * np.sqrt(1 + m[0] - m[4] - m[8])
        cases.append((x_big, (0.25 * (m[7] - m[5]) / s, s, 0.25 * (m[1] + m[3]) / s, 0.25 * (m[2] + m[6]) / s)))
        s = 0.5 * np.sqrt(1 - m[0] + m[4] - m[8])
        cases.append((y_big, (0.25 * (m[2] - m[6]) / s, 0.25 * (m[1] + m[3]) / s, s, 0.25 * (m[5] + m[7]) / s)))
        s = 0.5 * np.sqrt(1 - m[0] - m[4] + m[8])
        cases.append((z_big, (0.25 * (m[3] - m[1]) / s, 0.25 * (m[2] + m[6]) / s, 0.25 * (m[5] + m[7]) / s, s)))
    for rows, comps in cases:
        for k in range(4):
            q[rows, k] = comps[k][rows]
    norm = np.sqrt((q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1]) + (q[:, 2] * q[:, 2] + q[:, 3] * q[:, 3]))
    tiny = norm < mujoco.mjMINVAL
    scale = ~tiny & (np.abs(norm - 1) > mujoco.mjMINVAL)
    q[scale] *= (1 / norm[scale])[:, None]
    q[tiny] = (1.0, 0.0, 0.0, 0.0)
    return q


@kernel
def _write_row(buf, meta, i, count, t, q_dq, tau, p, v, w, R):
    """Row ``i`` of the ring ``buf`` ← t, [q; q̇] (14,), τ (7,), p_tcp (3,), v_tcp (6,),
    wrench_ext (6,), R_tcp (3, 3) row-major (the info columns are the caller's); then the
    published row count ``meta[0]`` ← ``count``, once the row is whole."""
    row = buf[i]
    row[_T] = t
    for j in range(14):
        row[_Q_DQ + j] = q_dq[j]
    for j in range(7):
        row[_TAU + j] = tau[j]
    for j in range(3):
        row[_P + j] = p[j]
    for j in range(6):
        row[_V + j] = v[j]
        row[_W + j] = w[j]
    for r in range(3):
        for c in range(3):
            row[_R + 3 * r + c] = R[r, c]
    meta[0] = count


class TelemetryBuffer:
    """``shm``: a multiprocessing SharedMemory of :meth:`nbytes` bytes to hold the rows and the
    row count, so a loop in another process writes what this process reads (ProcessCell)."""

    def __init__(self, seconds: float = 10.0, dt: float = 0.001, margin: float = 2.0, shm=None):
        self.dt = dt
        self.readable = int(round(seconds / dt))
        self.capacity = self.readable + int(round(margin / dt))
        if shm is None:
            self._meta = np.zeros(1, dtype=np.int64)
            self._buf = np.full((self.capacity, WIDTH), np.nan)
        else:
            self._meta = np.ndarray((1,), dtype=np.int64, buffer=shm.buf)
            self._buf = np.ndarray((self.capacity, WIDTH), dtype=np.float64, buffer=shm.buf, offset=8)
        self._shm = shm
        self._n = int(self._meta[0])  # the writer's own count; readers use the published one
        self._info = np.full(len(INFO_FIELDS), np.nan)
        # per ring row: 1 if its INFO_FIELDS may hold numbers, 0 if they are all NaN already. A row
        # without info is then NaN-filled only when it held some (0.3 µs a tick for programs that
        # report none). All 0 at first: every ring starts NaN (a shared one: create_shared).
        self._row_info = bytearray(self.capacity)

    @classmethod
    def create_shared(cls, seconds: float = 10.0, dt: float = 0.001, margin: float = 2.0) -> "TelemetryBuffer":
        """A ring in new shared memory (``.shm``; the creator unlinks it), NaN-filled like a
        ring of this process's, for a writer in another process to attach to with ``shm=``.
        (New shared memory is zeros: a writer would otherwise leave 0.0 in the info columns of
        rows without info — or pay a NaN fill every tick of the first lap to avoid it.)"""
        from multiprocessing import shared_memory

        shm = shared_memory.SharedMemory(create=True, size=cls.nbytes(seconds, dt, margin))
        ring = cls(seconds, dt, margin, shm=shm)
        ring._buf.fill(np.nan)
        return ring

    @property
    def shm(self):
        """The shared memory holding the ring (None: this process's own)."""
        return self._shm

    @staticmethod
    def nbytes(seconds: float = 10.0, dt: float = 0.001, margin: float = 2.0) -> int:
        return 8 + (int(round(seconds / dt)) + int(round(margin / dt))) * WIDTH * 8

    @property
    def _count(self) -> int:
        """Rows written in total, as published (after each row is complete)."""
        return int(self._meta[0])

    @property
    def fields(self) -> list[str]:
        return list(FIELDS)

    def write_tick(self, t: float, q_dq: np.ndarray, tau: np.ndarray, p_tcp: np.ndarray, v_tcp: np.ndarray,
                   wrench_ext: np.ndarray, R_tcp: np.ndarray, info: dict) -> None:
        """The loop's row, field by field straight into the ring, and published (one compiled
        call): ``q_dq`` (14,) [q; q̇], ``R_tcp`` (3, 3), read back as quat_tcp; ``info``: the
        program's live values, of which INFO_FIELDS are kept."""
        n = self._n
        i = n % self.capacity
        if info:
            vals = self._info
            vals.fill(np.nan)
            for k, name in enumerate(INFO_FIELDS):
                v = info.get(name)
                if v is not None:
                    vals[k] = v
            self._buf[i, _INFO_START:] = vals
            self._row_info[i] = 1
        elif self._row_info[i]:
            self._buf[i, _INFO_START:] = np.nan
            self._row_info[i] = 0
        _write_row(self._buf, self._meta, i, n + 1, t, q_dq, tau, p_tcp, v_tcp, wrench_ext, R_tcp)
        self._n = n + 1

    def clear(self) -> None:
        self._n = 0
        self._meta[0] = 0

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
        """Rows with sim time ≥ ``t`` still in the readable window (unknown ``fields`` are left
        out). The time column is read first and only the rows kept are copied."""
        end = self._count
        n = max(0, min(end, self.readable))
        idx = np.arange(end - n, end) % self.capacity
        idx = idx[self._buf[idx, _T] >= t - 1e-12]
        names = None if fields is None else [f for f in fields if f in FIELDS]
        return self._split(self._buf[idx], names)

    @staticmethod
    def _split(rows: np.ndarray, fields: list[str] | None) -> dict[str, np.ndarray]:
        names = FIELDS if fields is None else ["t", *[f for f in fields if f != "t"]]
        out = {}
        for name in names:
            if name == "quat_tcp":
                out[name] = mat2quat(rows[:, COLUMNS["R_tcp"]])
                continue
            if name not in COLUMNS or name in _HIDDEN:
                raise KeyError(f"unknown telemetry field {name!r}; known: {', '.join(FIELDS)}")
            col = rows[:, COLUMNS[name]]
            out[name] = col[:, 0] if col.shape[1] == 1 else col
        return out
