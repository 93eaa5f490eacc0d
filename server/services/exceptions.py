"""Exceptions: the records the cell files when a skill fails, their context, and their frames.

The cell makes the record in the loop's process, in the tick the skill failed, and sends it
with the run's end event (core.cell.cell.Cell._exception_record). Here it is classified once
(core.exceptions.context: features + the PCT ensemble, in the monitor thread, measured
``classify_ms``) and stored whole in one transaction with the run's ``exception_id``, before
the run service closes the run. This service observes the end event; it never claims it.

On the exception's clock (issue 10 "Speed": the inbox on screen < 1 s after the stop) nothing
slow is left: the model is loaded and warmed at server start (``start``, in the background; an
exception that comes first waits for it), the filed exception is published whole (the
ExceptionDetail the inbox shows, no GET needed), and its camera frame is encoded as PNG once, in
a worker thread after that event, for GET …/frame.png to send.
"""

from __future__ import annotations

import io
import logging
import math
import threading
import time
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import func, select

from core.exceptions.cli import SHIPPED_MODELS
from core.exceptions.features import FEATURE_NAMES, features
from core.exceptions.frame import CELL_D435I
from core.exceptions.labels import estimated_offset
from core.exceptions.record import ExceptionRecord
from core.json_safe import json_safe
from server.db import Database, ExceptionRow, RunRow, pack_arrays, unpack_arrays
from server.errors import not_found
from server.schemas import ExceptionDetail

log = logging.getLogger("reconcell.server")

#: statuses of an exception. ``unresolved``: the run ended failed with it (nothing resolved it)
EXCEPTION_STATUSES = ("unresolved", "awaiting_operator", "resolving", "correcting", "resolved")


def split_record(d: dict[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """ExceptionRecord.to_dict() → (arrays for npz, plain values for JSON). Inverse: join_record."""
    arrays: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {}
    for k, v in d.items():
        if k == "frame":
            if v is None:
                meta["frame"] = None
                continue
            meta["frame"] = {}
            for fk, fv in v.items():
                if isinstance(fv, np.ndarray):
                    arrays[f"frame.{fk}"] = fv
                else:
                    meta["frame"][fk] = fv
        elif isinstance(v, np.ndarray):
            arrays[k] = v
        else:
            meta[k] = v
    return arrays, meta


def join_record(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> dict[str, Any]:
    d = {k: v for k, v in meta.items() if k != "frame"}
    d.update({k: v for k, v in arrays.items() if not k.startswith("frame.")})
    fr = meta.get("frame")
    if fr is not None:
        d["frame"] = {**fr, **{k[6:]: v for k, v in arrays.items() if k.startswith("frame.")}}
    else:
        d["frame"] = None
    return d


def record_task(rec: ExceptionRecord) -> str:
    """The task a record's context model must have been trained for: ``ring`` for the copper
    ring's skills, else ``insertion_<object>`` (the insertion's default object is A)."""
    if rec.skill.startswith("ring"):
        return "ring"
    return f"insertion_{(rec.params or {}).get('object', 'A')}"


class ExceptionService:
    """``model_path``: the context model file; None: the shipped peg-board models
    (core/exceptions/cli.py SHIPPED_MODELS: objects A and D). ``extra_models``: more model files
    beside it. A record is classified by the model trained for its task (:func:`record_task`,
    read from the model file's ``task``); one whose task no model has keeps its record, with the
    reason in words."""

    def __init__(self, door, db: Database, model_path: str | Path | None = None,
                 extra_models: tuple[str | Path, ...] = ()):
        self.door, self.db = door, db
        paths = [Path(model_path)] if model_path is not None else list(SHIPPED_MODELS)
        self.model_paths = paths + [Path(p) for p in extra_models]
        #: the first model: the one a record is classified by when no model names its task
        #: (a model file without a task, or a single model for another object: the reason says so)
        self.model_path = self.model_paths[0]
        self._models: dict[Path, Any] = {}
        self._errors: dict[Path, str] = {}
        self._model_lock = threading.Lock()
        #: set once the models are loaded and warmed (or known missing): ``start``'s background load
        self.model_ready = threading.Event()
        self.model_load_ms: float | None = None
        self._warm_thread: threading.Thread | None = None
        #: exception id → its frame's PNG (or the Future encoding it); the newest FRAME_CACHE kept
        self._frames: OrderedDict[int, Future | bytes] = OrderedDict()
        self._frames_lock = threading.Lock()
        self._encoder: ThreadPoolExecutor | None = None

    # ---- life ---------------------------------------------------------------------------------
    def start(self) -> None:
        """Load and warm the context models in the background: the server starts at once, and
        the first exception does not pay a model's load (seconds) on its way to the operator."""
        self._encoder = ThreadPoolExecutor(1, thread_name_prefix="reconcell-frame-png")
        self._warm_thread = threading.Thread(target=self._warm, name="reconcell-model-load", daemon=True)
        self._warm_thread.start()

    def stop(self) -> None:
        if self._warm_thread is not None:
            self._warm_thread.join(timeout=30)  # a load cannot be interrupted; it ends by itself
        if self._encoder is not None:
            self._encoder.shutdown(wait=True, cancel_futures=True)

    def _warm(self) -> None:
        t0 = time.perf_counter()
        try:
            for path in self.model_paths:
                m = self.model(path)  # holds the models' lock while loading: a classification waits
                # the first prediction sets up what later ones reuse (the trees' input checks)
                if m is not None:
                    x = np.zeros(len(FEATURE_NAMES))
                    m.decide(m.predict_proba(x[None])[0], x)
            # the frame's encoder is imported: not on the first exception's clock
            render_frame(np.zeros((2, 2), np.float32), np.zeros((2, 2), np.int8))
        except Exception:  # a warm-up that fails leaves the work to the first exception
            log.exception("warming the exception models")
        finally:
            self.model_load_ms = (time.perf_counter() - t0) * 1e3
            self.model_ready.set()
        if self._models:
            log.info("exception models %s loaded and warmed in %.0f ms",
                     ", ".join(p.name for p in self._models), self.model_load_ms)

    # ---- the classifier -----------------------------------------------------------------------
    def model(self, path: Path | None = None):
        """The context model in ``path`` (default: the first), loaded once; None (and
        ``model_error`` says why) if it cannot be."""
        path = self.model_path if path is None else Path(path)
        with self._model_lock:
            if path not in self._models and path not in self._errors:
                # scikit-learn: 16 s at import (python -X importtime, 2 cores at load 25); here it
                # loads in the warm-up thread (start), so the server serves before it is in
                from core.exceptions.context import ModelFileError, PCTEnsemble
                try:
                    # the shipped models are the peg board's, on the fixed cell camera's frames
                    self._models[path] = PCTEnsemble.load(path, camera=CELL_D435I.name)
                except ModelFileError as e:
                    self._errors[path] = str(e)
                    log.warning("%s", e)
            return self._models.get(path)

    @property
    def model_error(self) -> str | None:
        """Why the first model could not be loaded, or None."""
        self.model()
        return self._errors.get(self.model_path)

    def model_for(self, rec: ExceptionRecord) -> tuple[Any, str | None]:
        """(the model for ``rec``'s task, None) or (None, why there is none)."""
        task = record_task(rec)
        loaded = [(p, self.model(p)) for p in self.model_paths]
        for _, m in loaded:
            if m is not None and getattr(m, "meta", {}).get("task") == task:
                return m, None
        first = loaded[0][1]
        if first is not None and getattr(first, "meta", {}).get("task") is None:
            return first, None  # a model that names no task (hand-made) classifies whatever comes
        have = {getattr(m, "meta", {}).get("task"): p for p, m in loaded if m is not None}
        if not have:
            return None, self._errors.get(self.model_path, f"no exception-context model loaded ({self.model_path})")
        tasks = ", ".join(f"{t} ({p.name})" for t, p in have.items())
        if task == "ring" or "ring" in have:
            kind = "ring" if "ring" in have else "peg"
            return None, (f"the exception-context model {self.model_path} is for the {kind} task, not skill "
                          f"{rec.skill!r}" + (f" (models loaded: {tasks})" if len(have) > 1 else ""))
        return None, (f"no exception-context model for {task} (object {task.rsplit('_', 1)[-1]}); models loaded: "
                      f"{tasks}; train one with `reconcell dataset exceptions --object "
                      f"{task.rsplit('_', 1)[-1]}` and `reconcell exceptions train`")

    def classify(self, record_dict: dict) -> tuple[dict | None, dict | None, str | None, float]:
        """(context, features by name, why not classified, wall ms) of one record."""
        t0 = time.perf_counter()
        try:
            rec = ExceptionRecord.from_dict(record_dict)
        except Exception as e:
            return None, None, f"unreadable record ({type(e).__name__}: {e})", 0.0
        m, why = self.model_for(rec)
        if m is None and record_task(rec) == "ring":
            # another hierarchy and features: the peg board's features do not describe a ring
            return None, None, why, 0.0
        try:
            x = features(rec, m.means if m is not None else None)
            feats = {n: (None if not math.isfinite(v) else float(v)) for n, v in zip(FEATURE_NAMES, x)}
            ctx = m.classify_features(rec, x).to_dict() if m is not None else None
        except Exception as e:  # a record the features cannot handle must not lose the exception
            log.exception("classifying an exception")
            return None, None, f"classification failed ({type(e).__name__}: {e})", 0.0
        ms = (time.perf_counter() - t0) * 1e3
        return json_safe(ctx), feats, why, ms

    # ---- the monitor's hooks ------------------------------------------------------------------
    def on_event(self, ev: dict) -> bool:
        """File the exception a run's end event carries (observes; the run service closes it)."""
        rec = ev.get("exception")
        if not rec:
            return False
        ev["classify_t0"] = time.perf_counter()  # the loop's "classification → strategy start" counts from here
        if ev.get("t_start") is not None:  # when this attempt's program began (sim s): the stop's time into it
            rec = {**rec, "t_start": float(ev["t_start"])}
        row = self.file(rec, ev.get("run_id"), stopped_wall=ev.get("wall"))
        ev["exception_id"] = row.id  # for the exception loop's handler, next in line
        return False

    def on_tick(self, now: float) -> None:
        pass

    def on_cell_error(self, err) -> None:
        pass

    def file(self, record_dict: dict, run_id: int | None, status: str = "unresolved",
             stopped_wall: float | None = None) -> ExceptionRow:
        """Classify, store (one transaction), publish the whole ExceptionDetail, then encode the
        frame in the background. ``stopped_wall``: time.time() of the failing tick (the cell's)."""
        ctx, feats, err, ms = self.classify(record_dict)
        arrays, meta = split_record(record_dict)
        with self.db.begin() as s:
            run = s.get(RunRow, run_id) if run_id is not None else None
            row = ExceptionRow(
                run_id=run.id if run is not None else None, skill=str(meta.get("skill", "?")),
                reason=str(meta.get("reason", "unknown")), status=status, t=float(meta.get("t", 0.0)),
                label_path=ctx["path"] if ctx else None, novel=ctx["novel"] if ctx else None,
                magnitude_m=ctx["magnitude_m"] if ctx else None, context=ctx, context_error=err,
                features=feats, classify_ms=ms, record_meta=json_safe(meta), record=pack_arrays(arrays),
                stopped_wall=float(stopped_wall) if stopped_wall is not None else None)
            s.add(row)
            s.flush()
            if run is not None:
                run.exception_id = row.id
                run.exception_ids = [*(run.exception_ids or []), row.id]
        self.door.bus.publish({"type": "exception", "exception": self.detail_json(row, arrays)})
        self._encode_frame_later(row.id, arrays)
        return row

    def detail_json(self, row: ExceptionRow, arrays: dict[str, np.ndarray] | None = None) -> dict:
        """ExceptionDetail of ``row`` as JSON (what GET /api/exceptions/{id} answers)."""
        return ExceptionDetail.model_validate(self.out(row, detail=True, arrays=arrays)).model_dump(mode="json")

    # ---- requests -----------------------------------------------------------------------------
    def get(self, exc_id: int) -> ExceptionRow:
        row = self.db.get(ExceptionRow, exc_id)
        if row is None:
            raise not_found(f"exception {exc_id}")
        return row

    def list(self, offset: int, limit: int, status: str | None = None, skill: str | None = None):
        with self.db.read() as s:
            q = select(ExceptionRow)
            cq = select(func.count()).select_from(ExceptionRow)
            if status:
                q, cq = q.where(ExceptionRow.status == status), cq.where(ExceptionRow.status == status)
            if skill:
                q, cq = q.where(ExceptionRow.skill == skill), cq.where(ExceptionRow.skill == skill)
            rows = s.scalars(q.order_by(ExceptionRow.id.desc()).offset(offset).limit(limit)).all()
            return rows, int(s.scalar(cq))

    def record(self, row: ExceptionRow) -> dict:
        return join_record(unpack_arrays(row.record), row.record_meta)

    def out(self, row: ExceptionRow, detail: bool = False, arrays: dict[str, np.ndarray] | None = None) -> dict:
        """ExceptionOut as a dict; ``detail`` adds the F/T of the last second (100 Hz). ``arrays``:
        the record's arrays when the caller has them (else unpacked from the row)."""
        meta = row.record_meta or {}
        d = {"id": row.id, "run_id": row.run_id, "skill": row.skill, "reason": row.reason,
             "status": row.status, "t": row.t,
             "t_skill": row.t - meta["t_start"] if meta.get("t_start") is not None else None,
             "label_path": row.label_path, "novel": row.novel,
             "magnitude_m": row.magnitude_m, "context": row.context, "context_error": row.context_error,
             "classify_ms": row.classify_ms, "created_at": row.created_at, "params": meta.get("params") or {},
             "faults": meta.get("faults") or {}, "has_frame": meta.get("frame") is not None,
             "resolution": row.resolution, "stopped_wall": row.stopped_wall}
        if detail:
            arrays = unpack_arrays(row.record) if arrays is None else arrays
            h = np.asarray(arrays.get("ft_history_base", np.zeros((0, 7))), float).reshape(-1, 7)
            h = h[::10]  # 1 kHz → 100 Hz
            d["features"] = row.features
            d["ft_history"] = {"t": h[:, 0].round(4).tolist(), "force": h[:, 1:4].round(4).tolist(),
                               "moment": h[:, 4:7].round(5).tolist()}
            for k in ("wrench_task", "dp_tcp_task", "drot_tcp_task", "p_tcp_base", "p_task_base", "q"):
                if k in arrays:
                    d[k] = np.asarray(arrays[k], float).round(6).tolist()
        return d

    def sensed_fixture(self, exc_id: int) -> dict[str, Any] | None:
        """Where the cell puts the fixture at exception ``exc_id``, from what it sensed (the
        classifier reads the F/T and the record frame's sensed masks; no ground truth): the skill's
        target ``aim`` (m, base), the board offset ``offset`` (3,) m the label and the magnitude
        estimate stand for, and ``estimate`` = aim + offset, where the hole is believed to be now
        (both None without an axis or a magnitude). For the 3D view. None if there is no such
        exception or its record has no target. (The frame's own "hole" pixels are no estimate of
        the target hole: at −6 mm the peg hides it and the pixels are a neighbouring hole's.)"""
        try:
            row = self.get(exc_id)
        except Exception:  # not found: nothing to draw
            return None
        aim = unpack_arrays(row.record).get("p_task_base")
        if aim is None:
            return None
        aim = np.asarray(aim, float).reshape(3)
        off = estimated_offset(row.label_path, row.magnitude_m)
        return {"aim": aim, "offset": off, "estimate": None if off is None else aim + off}

    def frame_png(self, exc_id: int) -> bytes:
        """The stop's depth image (near: bright) with the part masks tinted, as PNG; encoded once
        (at filing, in the background), so the inbox's request finds it ready or nearly so."""
        with self._frames_lock:
            png = self._frames.get(exc_id)
        if isinstance(png, Future):
            try:
                png = png.result(timeout=10)
            except Exception:  # encoded again below, from the stored record
                log.exception("encoding the frame of exception %s", exc_id)
                png = None
        if isinstance(png, bytes):
            return png
        row = self.get(exc_id)
        arrays = unpack_arrays(row.record)
        if "frame.depth" not in arrays:
            raise not_found(f"a camera frame of exception {exc_id}")
        png = render_frame(arrays["frame.depth"], arrays.get("frame.parts"))
        self._keep_frame(exc_id, png)
        return png

    def _encode_frame_later(self, exc_id: int, arrays: dict[str, np.ndarray]) -> None:
        if "frame.depth" not in arrays or self._encoder is None:
            return
        try:
            fut = self._encoder.submit(render_frame, arrays["frame.depth"], arrays.get("frame.parts"))
        except RuntimeError:  # shutting down: encoded on request instead
            return
        self._keep_frame(exc_id, fut)
        fut.add_done_callback(lambda f: self._keep_frame(exc_id, f.result()) if f.exception() is None else None)

    def _keep_frame(self, exc_id: int, png: "Future | bytes") -> None:
        with self._frames_lock:
            self._frames[exc_id] = png
            self._frames.move_to_end(exc_id)
            while len(self._frames) > FRAME_CACHE:
                self._frames.popitem(last=False)


#: frames kept encoded (the inbox shows the newest; the run page may show older ones)
FRAME_CACHE = 16

#: RGB tint per part index of core.exceptions.frame.PARTS (none, table, fixture, hole, peg, tool; the
#: ring's gripper, mold, screws, ring base, wings, ears)
PART_TINT = np.array([[0, 0, 0], [0.55, 0.55, 0.55], [0.2, 0.45, 0.9], [0.95, 0.6, 0.1],
                      [0.15, 0.8, 0.3], [0.8, 0.2, 0.7], [0.8, 0.2, 0.7], [0.2, 0.45, 0.9],
                      [0.1, 0.1, 0.5], [0.95, 0.55, 0.2], [0.95, 0.85, 0.2], [0.15, 0.8, 0.3]])


def render_frame(depth: np.ndarray, parts: np.ndarray | None, scale: int = 1) -> bytes:
    """PNG of the depth (near: bright) with the parts tinted, ``scale``× the camera's pixels (the
    dashboard scales the native 160×120 up itself, image-rendering: pixelated: 3.6 ms to encode,
    a 3× copy took 15 ms)."""
    from PIL import Image  # Pillow (matplotlib's own PNG writer): no figure machinery to import
    d = np.asarray(depth, float)
    ok = np.isfinite(d)
    g = np.zeros_like(d)
    if ok.any():
        lo, hi = np.percentile(d[ok], [1, 99])
        g[ok] = 1.0 - np.clip((d[ok] - lo) / max(hi - lo, 1e-6), 0.0, 1.0) * 0.8
    rgb = np.repeat(g[..., None], 3, axis=2)
    if parts is not None:
        p = np.clip(np.asarray(parts, int), 0, len(PART_TINT) - 1)
        tinted = p > 0
        rgb[tinted] = 0.45 * rgb[tinted] + 0.55 * PART_TINT[p[tinted]] * g[tinted][:, None].clip(0.4, 1)
    rgb = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    buf = io.BytesIO()
    Image.fromarray((rgb.clip(0, 1) * 255 + 0.5).astype(np.uint8), "RGB").save(buf, format="PNG", compress_level=1)
    return buf.getvalue()
