// The dashboard: wires the REST API, the telemetry WebSocket, the plots and the 3D view.

import { api, ApiError, setToken, token, wsUrl } from "./api.js";
import { buildForm, clearFieldErrors, readForm, showFieldErrors } from "./forms.js";
import { LivePlot } from "./plots.js";

const $ = (id) => document.getElementById(id);
const FINAL = new Set(["succeeded", "failed", "aborted"]);
const WS_FIELDS = "p_tcp,v_tcp,wrench_ext,program,fault,loop,mode,contacts,scene";
const state = { skills: [], activeRun: null, historyOffset: 0, lastT: null, scene: null, taskPicked: false };

function say(el, text, kind = "info") { el.textContent = text; el.className = `msg ${kind}`; }

// ---- plots ----------------------------------------------------------------------------------
const plots = {
  force: new LivePlot($("plot-force"), "External force (N)", [
    { label: "fx", color: "#d62728" }, { label: "fy", color: "#2ca02c" }, { label: "fz", color: "#1f77b4" },
    { label: "|f|", color: "#444" }]),
  z: new LivePlot($("plot-z"), "TCP z (mm)", [{ label: "z", color: "#1f77b4" }]),
  speed: new LivePlot($("plot-speed"), "TCP speed (mm/s)", [{ label: "|v|", color: "#9467bd" }]),
  tank: new LivePlot($("plot-tank"), "Tank energies (J)", [
    { label: "tank_imp", color: "#ff7f0e" }, { label: "tank_frc", color: "#17becf" }]),
  rho: new LivePlot($("plot-rho"), "Shaping variables", [
    { label: "rho_align", color: "#8c564b" }, { label: "rho_frc", color: "#e377c2" },
    { label: "rho_imp", color: "#7f7f7f" }, { label: "rho_c", color: "#bcbd22" }]),
};

// for diagnostics and the browser tests (the plots' cost after an hour of data)
window.reconcell = { plots };

function onSnapshot(s) {
  if (state.lastT !== null && s.t < state.lastT) Object.values(plots).forEach((p) => p.clear()); // scene reset
  state.lastT = s.t;
  const scene = JSON.stringify(s.scene);
  if (state.scene !== null && scene !== state.scene) loadFaults().catch(() => {}); // a run or a reset changed it
  state.scene = scene;
  const w = s.wrench_ext || [], v = s.v_tcp || [], info = (s.program && s.program.info) || {};
  plots.force.push(s.t, [w[0], w[1], w[2], Math.hypot(w[0], w[1], w[2])]);
  plots.z.push(s.t, [s.p_tcp ? s.p_tcp[2] * 1000 : null]);
  plots.speed.push(s.t, [Math.hypot(v[0], v[1], v[2]) * 1000]);
  plots.tank.push(s.t, [info.tank_imp, info.tank_frc]);
  plots.rho.push(s.t, [info.rho_align, info.rho_frc, info.rho_imp, info.rho_c]);
  $("simtime").textContent = s.t.toFixed(2);
  $("mode").textContent = s.mode || (s.loop && s.loop.mode) || "–";
  if (s.loop) { // the loop's RTF is per 50 ms window (catch-up bursts show as spikes): smooth it
    state.rtf = state.rtf === undefined ? s.loop.rtf : 0.9 * state.rtf + 0.1 * s.loop.rtf;
    $("rtf").textContent = state.rtf.toFixed(2);
  }
  const p = s.program || {};
  $("prog-name").textContent = `${p.name || "–"} (${p.status || "–"})`;
  $("prog-run").textContent = p.run_id ?? "–";
  $("bt-node").textContent = info.bt_node ?? "–";
  $("contact-state").textContent = info.contact_state ?? "–";
  $("n-contacts").textContent = (s.contacts || []).length;
  const f = $("fault");
  f.classList.toggle("hidden", !s.fault);
  if (s.fault) f.textContent = `STOPPED: ${s.fault.reason}`;
}

function drawLoop() { Object.values(plots).forEach((p) => p.draw()); requestAnimationFrame(drawLoop); }

// ---- telemetry WebSocket (reconnects) -------------------------------------------------------
function connect() {
  const ws = new WebSocket(wsUrl("/ws/telemetry", { rate: 30, fields: WS_FIELDS }));
  const conn = $("conn");
  ws.onopen = () => { conn.textContent = "live"; conn.className = "pill ok"; };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.error) { conn.textContent = msg.error; conn.className = "pill bad"; return; }
    if (msg.t !== undefined) onSnapshot(msg);
  };
  ws.onclose = (ev) => {
    conn.textContent = ev.reason ? `disconnected: ${ev.reason}` : "disconnected — retrying";
    conn.className = "pill bad";
    setTimeout(connect, 1500);
  };
}

// ---- skills ---------------------------------------------------------------------------------
function currentSkill() { return state.skills.find((s) => s.name === $("skill-select").value); }

function showSkill() {
  const s = currentSkill();
  if (!s) { $("skill-desc").textContent = "No skills registered."; return; }
  $("skill-desc").textContent = s.description + (s.scene_task ? ` (scene: ${s.scene_task})` : "");
  buildForm($("skill-form"), s.parameters);
  say($("skill-msg"), "");
}

async function loadSkills() {
  state.skills = await api("GET", "/api/skills");
  const sel = $("skill-select");
  sel.replaceChildren(...state.skills.map((s) => new Option(s.name, s.name)));
  showSkill();
}

async function runSkill() {
  const s = currentSkill(), form = $("skill-form"), msg = $("skill-msg");
  if (!s) return;
  clearFieldErrors(form);
  try {
    const run = await api("POST", `/api/skills/${encodeURIComponent(s.name)}/runs`, { params: readForm(form) });
    say(msg, `run ${run.id}: ${run.status}…`);
    setActive(run.id);
    loadHistory();
    watchRun(run.id);
  } catch (e) {
    if (e.status === 422) showFieldErrors(form, e.detail);
    say(msg, e.message, "error");
  }
}

async function watchRun(id) {
  const msg = $("skill-msg");
  for (;;) {
    let run;
    try { run = await api("GET", `/api/runs/${id}`); } catch (e) { say(msg, e.message, "error"); return; }
    if (FINAL.has(run.status)) {
      const dur = run.t_end != null && run.t_start != null ? ` in ${(run.t_end - run.t_start).toFixed(2)} s` : "";
      say(msg, `run ${id} ${run.status}${dur}${run.reason ? ` — ${run.reason}` : ""}`,
        run.status === "succeeded" ? "ok" : "error");
      setActive(null);
      loadHistory();
      return;
    }
    say(msg, `run ${id}: ${run.status}…`);
    await new Promise((r) => setTimeout(r, 250));
  }
}

function setActive(id) {
  state.activeRun = id;
  $("abort-btn").disabled = id === null;
  $("run-btn").disabled = id !== null;
}

async function abortRun() {
  if (state.activeRun === null) return;
  try { await api("POST", `/api/runs/${state.activeRun}/abort`); }
  catch (e) { say($("skill-msg"), e.message, "error"); }
}

// ---- history --------------------------------------------------------------------------------
async function loadHistory() {
  let page;
  try { page = await api("GET", `/api/runs?offset=${state.historyOffset}&limit=10`); }
  catch (e) { $("history-page").textContent = e.message; return; }
  const rows = page.items.map((r) => {
    const tr = document.createElement("tr");
    const dur = r.t_end != null && r.t_start != null ? `${(r.t_end - r.t_start).toFixed(2)} s` : "";
    const note = r.reason || (r.result && r.result.outcome) || "";
    for (const [txt, cls] of [[r.id], [r.skill], [r.status, `s-${r.status}`], [dur], [note]]) {
      const td = document.createElement("td");
      td.textContent = txt;
      if (cls) td.className = cls;
      tr.append(td);
    }
    return tr;
  });
  $("history").tBodies[0].replaceChildren(...rows);
  const last = Math.min(page.offset + page.limit, page.total);
  $("history-page").textContent = page.total ? `${page.offset + 1}–${last} of ${page.total}` : "no runs yet";
  $("history-prev").disabled = page.offset === 0;
  $("history-next").disabled = last >= page.total;
  const active = page.items.find((r) => !FINAL.has(r.status));
  if (active && state.activeRun === null && page.offset === 0) { setActive(active.id); watchRun(active.id); }
}

// ---- faults ---------------------------------------------------------------------------------
async function loadFaults() {
  const f = await api("GET", "/api/faults");
  const sc = f.scene;
  $("scene-label").textContent = `scene ${sc.task}, tool ${sc.tool}`;
  $("perturb-btn").disabled = sc.fixtures.length === 0;
  const task = $("task");
  if (!task.options.length) task.replaceChildren(...sc.tasks.map((t) => new Option(t, t)));
  // follow the cell's scene, unless the operator has picked another one to reset to: a scene
  // change arriving over the telemetry must not overwrite that choice
  if (!state.taskPicked) task.value = sc.task;
  const fixture = $("fixture");
  const keep = fixture.value;  // likewise the fixture picked for the next perturbation
  fixture.replaceChildren(...sc.fixtures.map((x) => new Option(x, x)));
  if (sc.fixtures.includes(keep)) fixture.value = keep;
  $("fault-list").replaceChildren(...f.items.slice(0, 5).map((x) => {
    const li = document.createElement("li");
    li.textContent = x.kind === "reset" ? `reset → ${x.task}` :
      `${x.fixture} moved by (${(x.dx * 1000).toFixed(1)}, ${(x.dy * 1000).toFixed(1)}) mm`;
    return li;
  }));
}

async function inject(body) {
  const msg = $("fault-msg");
  say(msg, "applying…");
  try {
    await api("POST", "/api/faults", body);
    await loadFaults();
    say(msg, body.kind === "reset" ? `scene reset to ${body.task}` : `${body.fixture} moved`, "ok");
  } catch (e) { say(msg, e.message, "error"); }
}

// ---- start ----------------------------------------------------------------------------------
async function main() {
  $("skill-select").onchange = showSkill;
  $("run-btn").onclick = runSkill;
  $("abort-btn").onclick = abortRun;
  $("history-refresh").onclick = loadHistory;
  $("history-prev").onclick = () => { state.historyOffset = Math.max(0, state.historyOffset - 10); loadHistory(); };
  $("history-next").onclick = () => { state.historyOffset += 10; loadHistory(); };
  $("perturb-btn").onclick = () => {
    const mm = (id) => { const v = $(id).value; return v === "" || isNaN(Number(v)) ? v : Number(v) / 1000; };
    inject({ kind: "perturb_fixture", fixture: $("fixture").value, dx: mm("dx"), dy: mm("dy") });
  };
  $("task").onchange = () => { state.taskPicked = true; };
  $("reset-btn").onclick = async () => {
    await inject({ kind: "reset", task: $("task").value });
    state.taskPicked = false;  // from now on the select follows the cell's scene again
    loadFaults().catch(() => {});
  };
  $("token").value = token();
  $("token").onchange = (e) => setToken(e.target.value);

  const health = await api("GET", "/api/health");
  $("auth").classList.toggle("hidden", !health.auth_required);
  // ?view=0 leaves the 3D view out (weak machines: software WebGL takes the page's CPU)
  const wantView = new URLSearchParams(location.search).get("view") !== "0";
  if (health.viewer_port && wantView) $("viewer").src = `${location.protocol}//${location.hostname}:${health.viewer_port}/`;
  else $("viewer").replaceWith(Object.assign(document.createElement("p"), { className: "hint", textContent: wantView ? "3D view disabled on the server." : "3D view hidden (?view=0)." }));
  connect();
  requestAnimationFrame(drawLoop);
  await Promise.all([loadSkills(), loadHistory(), loadFaults()]);
  setInterval(() => { if (state.activeRun === null) loadHistory(); }, 5000);
}

main().catch((e) => say($("skill-msg"), e instanceof ApiError ? e.message : String(e), "error"));
