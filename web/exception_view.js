// One exception as the operator reads it (issue 9): the label path with a confidence bar per
// level, the magnitude estimate, novelty and why, the failure reason in words, the camera frame
// at the stop with a legend of the part tints, and the force plot of the last second.

import { fittedAxis, minSpanRange } from "./plots.js";
import { reasonWords } from "./words.js";

/** The frame's part tints: server/services/exceptions.py PART_TINT, index = core.exceptions.frame.PARTS. */
export const PART_TINT = [
  ["none", [0, 0, 0]], ["table", [0.55, 0.55, 0.55]], ["fixture", [0.2, 0.45, 0.9]],
  ["hole", [0.95, 0.6, 0.1]], ["peg", [0.15, 0.8, 0.3]], ["tool", [0.8, 0.2, 0.7]],
  ["gripper", [0.8, 0.2, 0.7]], ["mold", [0.2, 0.45, 0.9]], ["screws", [0.1, 0.1, 0.5]],
  ["ring base", [0.95, 0.55, 0.2]], ["wings", [0.95, 0.85, 0.2]], ["ears", [0.15, 0.8, 0.3]],
];
/** The parts each task's frames label (core.exceptions.frame): the legend names only those. */
const TASK_PARTS = {
  peg: ["table", "fixture", "hole", "peg", "tool"],
  ring: ["table", "gripper", "mold", "screws", "ring base", "wings", "ears"],
};
const LEVEL_NAMES = ["axis", "direction", "magnitude"];

function el(tag, props = {}, ...kids) {
  const e = Object.assign(document.createElement(tag), props);
  e.append(...kids.filter((k) => k != null));
  return e;
}

const rgb = (c) => `rgb(${c.map((v) => Math.round(v * 255)).join(",")})`;
const mm = (m) => (m == null || !Number.isFinite(m) ? "–" : `${(m * 1000).toFixed(1)} mm`);

/** The confidence bars: one row per level of the label path (A.4 §3.7: a child never above its parent). */
function confidenceBars(ctx) {
  const box = el("div", { className: "exc-bars" });
  const levels = (ctx && ctx.levels) || [];
  const conf = (ctx && ctx.confidence) || [];
  levels.forEach((name, i) => {
    const c = conf[i];
    const ok = c != null && Number.isFinite(c);
    const bar = el("span", { className: "bar" }, el("span", { className: "fill" }));
    bar.firstChild.style.width = ok ? `${Math.round(c * 100)}%` : "0";
    const row = el("div", { className: "exc-bar" }, el("span", { className: "lvl", textContent: `${i + 1} ${LEVEL_NAMES[i] || ""}` }),
      el("b", { textContent: name || "–" }), bar, el("span", { className: "pct", textContent: ok ? `${(c * 100).toFixed(0)} %` : "n/a" }));
    row.dataset.level = i + 1;
    row.dataset.confidence = ok ? c : "";
    box.append(row);
  });
  if (!levels.length) box.append(el("p", { className: "hint", textContent: "no confidences: the exception was not classified" }));
  return box;
}

function frameBox(exc) {
  if (!exc.has_frame) return el("p", { className: "hint", textContent: "no camera frame was captured at the stop" });
  const img = el("img", { className: "exc-frame", alt: `camera frame of exception ${exc.id}`,
    src: `/api/exceptions/${exc.id}/frame.png` });
  const shown = TASK_PARTS[String(exc.skill || "").startsWith("ring") ? "ring" : "peg"];
  const legend = el("ul", { className: "exc-legend" },
    ...PART_TINT.filter(([name]) => shown.includes(name)).map(([name, c]) => {
      const sw = el("span", { className: "swatch" });
      sw.style.background = rgb(c);
      return el("li", {}, sw, name);
    }));
  return el("figure", { className: "exc-figure" }, img,
    el("figcaption", { className: "hint", textContent: "depth at the stop (near: bright), part masks tinted:" }), legend);
}

/** uPlot of the wrist force over the last second before the stop (t relative to the stop, s). */
function forcePlot(box, exc) {
  const h = exc.ft_history || {};
  const t = h.t || [], f = h.force || [];
  if (!t.length) { box.append(el("p", { className: "hint", textContent: "no F/T history recorded" })); return null; }
  const t0 = exc.t;
  const data = [t.map((x) => x - t0), f.map((v) => v[0]), f.map((v) => v[1]), f.map((v) => v[2]),
    f.map((v) => Math.hypot(v[0], v[1], v[2]))];
  const opts = {
    title: "Wrist force, last second before the stop (N, base frame)", width: Math.max(300, box.clientWidth || 420), height: 170,
    scales: { x: { time: false }, y: { range: minSpanRange(2) } },
    axes: [{ label: "t − t_stop (s)" }, fittedAxis("")],
    legend: { live: false },
    series: [{}, { label: "fx", stroke: "#d62728", width: 1.5 }, { label: "fy", stroke: "#2ca02c", width: 1.5 },
      { label: "fz", stroke: "#1f77b4", width: 1.5 }, { label: "|f|", stroke: "#444", width: 1.5 }],
  };
  return new uPlot(opts, data, box);
}

/** The label path in words (A.4 §3.7's three levels): "axis x, direction −, magnitude ≈ 6.2 mm
 * (class x-6); confidence per level 99 %, 97 %, 41 %". Magnitude: the classifier's continuous
 * estimate (the expected value over the magnitude classes), the class: its most probable bin. */
export function labelWords(exc) {
  const ctx = exc.context || {};
  const lv = ctx.levels || String(exc.label_path || "").split(" / ");
  if (!exc.label_path) return "not classified: no label";
  if (lv[0] === "no_error") return "no error found in the board's pose (level 1: no_error)";
  const parts = [`axis ${lv[0]}`];
  if (lv[1]) parts.push(`direction ${lv[1].endsWith("-") ? "−" : "+"}`);
  if (exc.magnitude_m != null) parts.push(`magnitude ≈ ${Math.abs(exc.magnitude_m * 1000).toFixed(1)} mm${lv[2] ? ` (class ${lv[2]}: the most likely 1 mm bin)` : ""}`);
  else if (lv[2]) parts.push(`magnitude class ${lv[2]}`);
  const conf = (ctx.confidence || []).map((c) => (c == null || !Number.isFinite(c) ? "n/a" : `${(c * 100).toFixed(0)} %`));
  return `${parts.join(", ")}; confidence per level ${conf.join(", ") || "n/a"} — the board sits that far off where the skill believed it`;
}

/** Why the model calls it novel, short: the first reasons in words, the rest folded away. */
function noveltyBox(exc) {
  const ctx = exc.context || {};
  if (exc.novel == null) return el("span", { textContent: "–" });
  if (!exc.novel) return el("span", { textContent: "known (inside what the model was trained on)" });
  const why = ctx.why_novel || [];
  const feats = why.filter((w) => / outside the training/.test(w));
  const other = why.filter((w) => !/ outside the training/.test(w));
  const head = [...other.map((w) => w.replace(/level-(\d) confidence/, "confidence at level $1")),
    feats.length ? `${feats.length} measurement${feats.length > 1 ? "s" : ""} outside what the model was trained on` : ""].filter(Boolean);
  const box = el("span", { textContent: `novel — ${head.join("; ") || "outside the training data"}` });
  if (feats.length) {
    const d = el("details", { className: "exc-why" }, el("summary", { textContent: "which" }),
      el("ul", {}, ...feats.map((w) => el("li", { textContent: w.replace(/_/g, " ") }))));
    box.append(" ", d);
  }
  return box;
}

/** Render ExceptionDetail ``exc`` into ``box`` (replacing what was there). */
export function renderException(box, exc) {
  const ctx = exc.context || {};
  const words = labelWords(exc);
  const facts = el("dl", { className: "state exc-facts" },
    el("dt", { textContent: "label" }), el("dd", { className: "exc-label", title: words, textContent: exc.label_path || `not classified${exc.context_error ? `: ${exc.context_error}` : ""}` }),
    el("dt", { textContent: "in words" }), el("dd", { className: "exc-words", textContent: words }),
    el("dt", { textContent: "magnitude" }), el("dd", { className: "exc-mag", textContent: mm(exc.magnitude_m) }),
    el("dt", { textContent: "novelty" }), el("dd", { className: `exc-novel${exc.novel ? " bad" : ""}` }, noveltyBox(exc)),
    el("dt", { textContent: "why it stopped" }), el("dd", { className: "exc-reason", textContent: reasonWords(exc.reason) }),
    el("dt", { textContent: "skill, t" }), el("dd", { textContent: exc.t_skill == null ? `${exc.skill}, stopped at t = ${exc.t.toFixed(2)} s (sim)`
      : `${exc.skill}, stopped ${exc.t_skill.toFixed(2)} s into the attempt (the cell's sim clock: ${exc.t.toFixed(2)} s)` }),
    el("dt", { textContent: "classified in" }), el("dd", { textContent: exc.classify_ms != null ? `${exc.classify_ms.toFixed(1)} ms` : "–" }));
  const plot = el("div", { className: "exc-plot" });
  const cols = el("div", { className: "exc-cols" }, el("div", {}, facts, confidenceBars(ctx), plot), frameBox(exc));
  box.replaceChildren(el("h3", { textContent: `Exception ${exc.id} (${exc.status.replace(/_/g, " ")})` }), cols);
  box.dataset.exception = exc.id;
  forcePlot(plot, exc);
}
