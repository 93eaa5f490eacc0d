// The fault panel and the scene label: fixture offsets are absolute (from the nominal pose),
// entered in mm and sent in m; each active fault can be undone on its own where the server can.

import { api } from "./api.js";
import { parseNumber } from "./units.js";
import { offsetWords } from "./words.js";

const $ = (id) => document.getElementById(id);
const LIMIT_MM = 50; // PerturbFixture.dx/dy: within ±0.05 m
const st = { taskPicked: false, canUndo: false, scene: null };

function say(text, kind = "info") { const el = $("fault-msg"); el.textContent = text; el.className = `msg ${kind}`; }

export function setCanUndo(v) { st.canUndo = v; }
export function currentScene() { return st.scene; }

function activeOffsets(sc) {
  return Object.entries(sc.fixture_offsets || {}).filter(([, d]) => d && (d[0] || d[1]));
}

/** The scene label above the 3D view: task, tool and every fixture that is not at its nominal pose. */
export function showScene(sc) {
  st.scene = sc;
  const offs = activeOffsets(sc);
  const label = $("scene-label");
  label.textContent = `scene ${sc.task}, tool ${sc.tool}` + (sc.device ? `, ${sc.device}` : "") + (offs.length ? ` — fault: ${offsetWords(offs)}` : "");
  label.classList.toggle("faulted", offs.length > 0);
  $("perturb-btn").disabled = sc.fixtures.length === 0;
  const task = $("task");
  if (!task.options.length && sc.tasks) task.replaceChildren(...sc.tasks.map((t) => new Option(t, t)));
  // follow the cell's scene, unless the operator picked another one to reset to
  if (!st.taskPicked) task.value = sc.task;
  const fixture = $("fixture");
  const keep = fixture.value;
  fixture.replaceChildren(...sc.fixtures.map((x) => new Option(x, x)));
  if (sc.fixtures.includes(keep)) fixture.value = keep;
}

export async function loadFaults() {
  const f = await api("GET", "/api/faults");
  showScene(f.scene);
  const offs = new Map(activeOffsets(f.scene));
  // faults since the last reset, newest first; one per fixture is in force (offsets are absolute)
  const items = [], inForce = new Set();
  for (const x of f.items) {
    if (x.kind === "reset") { items.push([x, false]); break; }
    // the server says which are in force where it can (FaultOut.active); else the newest per fixture
    const live = "active" in x ? x.active : offs.has(x.fixture) && !inForce.has(x.fixture);
    if (live) inForce.add(x.fixture);
    items.push([x, live]);
  }
  $("fault-list").replaceChildren(...items.slice(0, 6).map(([x, live]) => {
    const li = document.createElement("li");
    const when = new Date(x.created_at).toLocaleTimeString([], { hour12: false });
    const d = x.detail || {};
    const mm = (v) => ((v || 0) * 1000).toFixed(1);
    const what = x.kind === "device_fault" ? `device fault ${d.fault} (step ${d.step})` + (d.fault === "misplaced" ? `, (${mm(d.dx)}, ${mm(d.dy)}) mm` : "")
      : x.kind === "tool_fault" ? `tool fault: a ${d.part || "nominal"} part held (${mm(d.dx)}, ${mm(d.dy)}) mm off`
      : `${x.fixture} set to (${mm(x.dx)}, ${mm(x.dy)}) mm from nominal`;
    li.textContent = x.kind === "reset" ? `${when} reset to ${x.task} (all fixtures nominal)` :
      `${when} ${what}` + (live ? "" : x.undone_at ? " (undone)" : " (replaced)");
    if (live && st.canUndo) {
      const b = Object.assign(document.createElement("button"), { type: "button", className: "small undo", textContent: "undo" });
      b.dataset.fault = x.id;
      b.onclick = () => undo(x);
      li.append(" ", b);
    }
    return li;
  }));
}

async function undo(x) {
  say("undoing…");
  try {
    await api("DELETE", `/api/faults/${x.id}`);
    await loadFaults();
    say(`${x.fixture}: fault ${x.id} undone`, "ok");
  } catch (e) { say(e.message, "error"); }
}

function readMm(id, name) {
  const el = $(id);
  el.classList.remove("invalid");
  const r = parseNumber(el.value);
  let why = r.error || (r.empty ? "enter a value" : "");
  if (!why && Math.abs(r.value) > LIMIT_MM) why = `${r.value} mm is outside the allowed range [−${LIMIT_MM}, ${LIMIT_MM}] mm`;
  if (why) { el.classList.add("invalid"); return { error: `${name}: ${why}` }; }
  return { value: r.value / 1000 };
}

async function inject(body, done) {
  say("applying…");
  try {
    await api("POST", "/api/faults", body);
    await loadFaults();
    say(done, "ok");
  } catch (e) {
    // the API speaks metres; say it in the form's mm
    const field = Array.isArray(e.detail) && e.detail[0] ? String(e.detail[0].field || "") : "";
    if (field === "dx" || field === "dy") { $(field).classList.add("invalid"); say(`${field}: must be within [−${LIMIT_MM}, ${LIMIT_MM}] mm`, "error"); }
    else say(e.message, "error");
  }
}

export function wireFaults() {
  $("perturb-btn").onclick = () => {
    const dx = readMm("dx", "dx"), dy = readMm("dy", "dy");
    const bad = [dx.error, dy.error].filter(Boolean);
    if (bad.length) { say(bad.join("; "), "error"); return; }
    const fx = $("fixture").value;
    // echoed as read (a decimal comma is a decimal point: "-6,5" → −6.5 mm)
    const mmTxt = (m) => (m * 1000).toFixed(1);
    inject({ kind: "perturb_fixture", fixture: fx, dx: dx.value, dy: dy.value },
      `${fx} set to (${mmTxt(dx.value)}, ${mmTxt(dy.value)}) mm from nominal`);
  };
  // a field the operator fixed loses its stale error at once (the message goes with it)
  for (const id of ["dx", "dy"]) $(id).addEventListener("input", () => {
    if (!$(id).classList.contains("invalid")) return;
    $(id).classList.remove("invalid");
    const m = $("fault-msg");
    if (m.classList.contains("error") && m.textContent.includes(`${id}:`)) say("");
  });
  $("task").onchange = () => { st.taskPicked = true; };
  $("reset-btn").onclick = async () => {
    await inject({ kind: "reset", task: $("task").value }, `scene reset to ${$("task").value}`);
    st.taskPicked = false; // from now on the select follows the cell's scene again
  };
}
