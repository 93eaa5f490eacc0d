// The task card (issue 22): start a disassembly task run (the HCA: variant, seed), follow it as a
// strip of its steps (the current one highlighted; each with its tool, attempts, the contexts of
// its exceptions and how they were resolved), abort it, and answer a step the cell hands over
// with a correction of the step skill's parameters, or by guiding the tool onto the step's target
// by hand ("Guide by hand" starts a guidance run; "Use the tool's place" aims the step there). Task runs come from /ws/events
// ({"type": "task_run"}); while that socket is down the shown run is polled once a second. The
// device itself is in the 3D view (the hca scene).

import { api, ApiError } from "./api.js";
import { onEvents } from "./events.js";
import { loadFaults } from "./faults.js";
import { parseNumber } from "./units.js";

const $ = (id) => document.getElementById(id);
function say(el, text, kind = "info") { el.textContent = text; el.className = `msg ${kind}`; }
/** A request the server refused (its message says what is allowed) or a bad field, in the card's message line. */
function failed(e) { say($("task-msg"), e instanceof ApiError ? e.message : String(e), "error"); }
const ACTIVE = new Set(["queued", "running", "awaiting_operator"]);
const ctx = { tasks: [], run: null, wsOpen: false };

const CARD = `
  <h2>Task <small>a disassembly made of skills, every step's exceptions handled</small></h2>
  <div class="skill-row">
    <label>Task <select id="task-name"></select></label>
    <label>Device variant <select id="task-variant"></select></label>
    <label>Seed <input id="task-seed" type="text" inputmode="numeric" value="0" size="8"
      title="the device's placement in the vise and latch force are drawn from it"></label>
    <button id="task-run" type="button" class="primary">Run task</button>
    <button id="task-abort" type="button" class="danger" disabled>Abort task</button>
  </div>
  <p id="task-desc" class="hint"></p>
  <div class="skill-row">
    <label>Device fault <select id="task-fault"></select></label>
    <label>dx <input id="task-fault-dx" type="text" inputmode="decimal" value="7" size="5" title="misplaced: extra offset along base x, mm (within ±12)"> mm</label>
    <label>dy <input id="task-fault-dy" type="text" inputmode="decimal" value="0" size="5" title="misplaced: extra offset along base y, mm (within ±12)"> mm</label>
    <button id="task-fault-btn" type="button" title="the next task runs' devices carry it until it is undone in Fault injection">Inject</button>
  </div>
  <ol id="task-strip" class="task-strip"></ol>
  <p id="task-status" class="hint"></p>
  <form id="task-correct" class="hidden" novalidate>
    <label>Correction for <b id="task-correct-step"></b>
      <input id="task-correct-params" type="text" size="32" placeholder="f_d=20 or aim_dx=0.004, aim_dy=0 or t_hold=6"
        title="the step skill's parameters, name=value, comma-separated (SI units: m, N, s)"></label>
    <button id="task-correct-btn" type="button">Resume with it</button>
    <span class="hint">or show it:</span>
    <button id="task-guide-btn" type="button" title="a guidance run: drag the gizmo in the 3D view to put the tool on the step's target">Guide by hand</button>
    <button id="task-from-tool-btn" type="button" title="the step aims where the tool is now (its offset from the target's nominal place); the guidance run ends">Use the tool's place</button>
  </form>
  <p id="task-msg" class="msg" role="status" aria-live="polite"></p>`;

function stepItem(s, current) {
  const li = document.createElement("li");
  li.className = `task-step ${s.status}` + (s.name === current ? " current" : "");
  li.dataset.step = s.name;
  const atts = s.attempts.map((a) => `${a.resolution || "first"}: ${a.outcome}${a.context ? ` (${a.context})` : ""}`);
  li.innerHTML = `<b></b> <small></small><div class="task-att"></div><div class="task-res"></div>`;
  li.querySelector("b").textContent = s.name;
  li.querySelector("small").textContent = `${s.tool} · ${s.status}`;
  li.querySelector(".task-att").textContent = atts.join("; ");
  li.querySelector(".task-res").textContent = s.exceptions.length
    ? `exceptions: ${s.exceptions.join(", ")}` + (s.resolution ? ` → resolved by ${s.resolution}` : "") : "";
  return li;
}

function show(run) {
  ctx.run = run;
  const strip = $("task-strip");
  const task = ctx.tasks.find((t) => t.name === run.task);
  const steps = run.steps.length ? run.steps : (task ? task.steps.map((s) => ({ ...s, status: "pending", attempts: [], exceptions: [] })) : []);
  strip.replaceChildren(...steps.map((s) => stepItem(s, run.current_step)));
  const d = run.device_state || {};
  $("task-status").textContent = `task run ${run.id}: ${run.status}` + (run.reason ? ` — ${run.reason}` : "") +
    ` · ${run.cycle_time.toFixed(1)} s simulated` + ("battery_out" in d ? ` · battery out: ${d.battery_out ? "yes" : "no"}` : "") +
    (run.device.faults && run.device.faults.length ? ` · device faults: ${run.device.faults.join(", ")}` : "");
  // the task's replay: its steps' runs end to end on its clock (web/replay.js, /task-runs/ID)
  if (run.steps.some((s) => s.attempts && s.attempts.length)) {
    $("task-status").append(" · ", Object.assign(document.createElement("a"),
      { href: `/task-runs/${run.id}`, textContent: "Replay", id: "task-replay", target: "_blank" }));
  }
  $("task-abort").disabled = !ACTIVE.has(run.status);
  $("task-run").disabled = ACTIVE.has(run.status);
  const waiting = run.status === "awaiting_operator";
  $("task-correct").classList.toggle("hidden", !waiting);
  if (waiting) $("task-correct-step").textContent = run.current_step;
}

function parseParams(text) {
  const out = {};
  for (const part of text.split(",").map((x) => x.trim()).filter(Boolean)) {
    const m = part.match(/^([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.+)$/);
    if (!m) throw new Error(`"${part}" is not name=value`);
    const v = Number(m[2]);
    if (!Number.isFinite(v)) throw new Error(`${m[1]}: "${m[2]}" is not a number`);
    out[m[1]] = v;
  }
  return out;
}

async function start() {
  const seed = Number($("task-seed").value);
  if (!Number.isInteger(seed) || seed < 0) { say($("task-msg"), "seed: a whole number ≥ 0", "error"); return; }
  try {
    const run = await api("POST", `/api/tasks/${$("task-name").value}/runs`, { variant: $("task-variant").value, seed });
    say($("task-msg"), `task run ${run.id} started`);
    show(run);
  } catch (e) { failed(e); }
}

async function abort() {
  if (!ctx.run) return;
  try { show(await api("POST", `/api/task-runs/${ctx.run.id}/abort`)); say($("task-msg"), "aborted: the robot holds where it stopped"); }
  catch (e) { failed(e); }
}

async function correct() {
  if (!ctx.run) return;
  try {
    const params = parseParams($("task-correct-params").value);
    show(await api("POST", `/api/task-runs/${ctx.run.id}/correction`, { params }));
    say($("task-msg"), "correction sent: the step runs again with it");
  } catch (e) { failed(e); }
}

/** A device fault for the next task runs (POST /api/faults, kind device_fault): the step it aims at
 * comes from GET /api/tasks (each step's faults); dx, dy in mm for "misplaced". */
async function injectFault() {
  const fault = $("task-fault").value;
  if (!fault) { say($("task-msg"), "pick a device fault first", "error"); return; }
  const task = ctx.tasks.find((t) => t.name === $("task-name").value);
  const step = task.steps.find((s) => s.faults.includes(fault));
  const body = { kind: "device_fault", step: step.name, fault };
  if (fault === "misplaced") {
    for (const ax of ["dx", "dy"]) {
      const r = parseNumber($(`task-fault-${ax}`).value);
      if (r.error || r.empty || Math.abs(r.value) > 12) { say($("task-msg"), `${ax}: a number of mm within ±12`, "error"); return; }
      body[ax] = r.value / 1000;
    }
  }
  try {
    await api("POST", "/api/faults", body);
    say($("task-msg"), `device fault ${fault} (step ${step.name}) injected: the next task run's device has it`);
    await loadFaults(); // the fault list and the scene label show it
  } catch (e) { failed(e); }
}

async function guide() {
  try {
    const run = await api("POST", "/api/skills/guidance/runs", { params: {} });
    say($("task-msg"), `guidance run ${run.id}: drag the gizmo to put the tool on the ${ctx.run.current_step} step's target, then "Use the tool's place"`);
  } catch (e) { failed(e); }
}

async function fromTool() {
  if (!ctx.run) return;
  try {
    const text = $("task-correct-params").value.trim();
    const params = text ? parseParams(text) : {};
    show(await api("POST", `/api/task-runs/${ctx.run.id}/correction`, { params, from_tool: true }));
    say($("task-msg"), "the step runs again, aimed where you put the tool");
  } catch (e) { failed(e); }
}

function follow() {
  onEvents((m) => {
    if (m.type === "task_run" && m.task_run && (!ctx.run || m.task_run.id >= ctx.run.id)) show(m.task_run);
  }, (open) => { ctx.wsOpen = open; });
}

async function poll() {
  if (ctx.wsOpen || !ctx.run || !ACTIVE.has(ctx.run.status)) return;
  try { show(await api("GET", `/api/task-runs/${ctx.run.id}`)); } catch (_) { /* the connection pill shows it */ }
}

export async function initTasks() {
  const card = $("task-panel");
  if (!card) return;
  card.innerHTML = CARD;
  ctx.tasks = await api("GET", "/api/tasks");
  $("task-name").replaceChildren(...ctx.tasks.map((t) => new Option(t.name, t.name)));
  const pick = () => {
    const t = ctx.tasks.find((x) => x.name === $("task-name").value);
    $("task-variant").replaceChildren(...t.variants.map((v) => new Option(`${v.name}: ${v.description}`, v.name)));
    $("task-fault").replaceChildren(new Option("— pick one —", ""), ...t.steps.flatMap((st) => st.faults.map((f) => new Option(`${f} (step ${st.name})`, f))));
    $("task-desc").textContent = `${t.description}. Tools on the rack: ${t.rack.join(", ")}; a tool change costs ${t.tool_change_s} s.`;
    if (!ctx.run) show({ id: "–", task: t.name, status: "none", steps: [], current_step: null, device: {}, device_state: {}, cycle_time: 0, reason: null });
  };
  $("task-name").onchange = pick;
  pick();
  $("task-run").onclick = start;
  $("task-abort").onclick = abort;
  $("task-correct-btn").onclick = correct;
  $("task-guide-btn").onclick = guide;
  $("task-fault-btn").onclick = injectFault;
  $("task-from-tool-btn").onclick = fromTool;
  const last = await api("GET", "/api/task-runs?limit=1");
  if (last.items.length) show(last.items[0]);
  follow();
  setInterval(poll, 1000);
}
