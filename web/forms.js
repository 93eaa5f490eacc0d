// A form generated from a skill's parameter JSON schema (pydantic's model_json_schema()).

function resolve(schema, node) {
  if (node && node.$ref) return schema.$defs[node.$ref.split("/").pop()];
  if (node && node.anyOf) return node.anyOf.find((n) => n.type !== "null") || node;
  return node;
}

export function buildForm(form, schema) {
  form.replaceChildren();
  const props = schema.properties || {};
  const required = new Set(schema.required || []);
  for (const [name, raw] of Object.entries(props)) {
    const p = resolve(schema, raw);
    const label = document.createElement("label");
    label.append(`${p.title || raw.title || name}`);
    let input;
    if (p.enum) {
      input = document.createElement("select");
      for (const v of p.enum) input.append(new Option(String(v), JSON.stringify(v)));
      input.dataset.kind = "enum";
    } else if (p.type === "boolean") {
      input = document.createElement("input");
      input.type = "checkbox";
      input.dataset.kind = "boolean";
    } else if (p.type === "number" || p.type === "integer") {
      input = document.createElement("input");
      input.type = "number";
      input.dataset.kind = p.type;
      // bounds are shown, not enforced here: the server's 422 message is the one the operator sees
      const lo = p.minimum ?? p.exclusiveMinimum, hi = p.maximum ?? p.exclusiveMaximum;
      input.step = p.type === "integer" ? "1" : "any";
      input.title = [p.description, lo !== undefined || hi !== undefined ? `range ${lo ?? "−∞"} … ${hi ?? "∞"}` : ""]
        .filter(Boolean).join(" — ");
    } else if (p.type === "array") {
      input = document.createElement("input");
      input.dataset.kind = "json";
      input.title = "JSON array, e.g. [0.1, 0.2]";
    } else {
      input = document.createElement("input");
      input.dataset.kind = "string";
      input.title = p.description || "";
    }
    input.name = name;
    const def = raw.default ?? p.default;
    if (def !== undefined) {
      if (input.dataset.kind === "boolean") input.checked = !!def;
      else if (input.dataset.kind === "enum") input.value = JSON.stringify(def);
      else if (input.dataset.kind === "json") input.value = JSON.stringify(def);
      else input.value = String(def);
    }
    if (!required.has(name)) input.dataset.optional = "1";
    label.append(input);
    const err = document.createElement("span");
    err.className = "field-error";
    err.dataset.for = name;
    label.append(err);
    form.append(label);
  }
}

// The form's values as the JSON the API expects; values the browser cannot parse are sent as
// typed, so the server's validation message names them.
export function readForm(form) {
  const out = {};
  for (const input of form.querySelectorAll("input, select")) {
    const k = input.dataset.kind, v = input.value;
    if (k === "boolean") out[input.name] = input.checked;
    else if (k === "enum") out[input.name] = JSON.parse(v);
    else if (v === "" && input.dataset.optional) continue;
    else if (k === "number" || k === "integer") out[input.name] = v === "" || isNaN(Number(v)) ? v : Number(v);
    else if (k === "json") { try { out[input.name] = JSON.parse(v); } catch (_) { out[input.name] = v; } }
    else out[input.name] = v;
  }
  return out;
}

// Put each field's message from a 422 next to its input.
export function showFieldErrors(form, detail) {
  clearFieldErrors(form);
  for (const d of Array.isArray(detail) ? detail : []) {
    const name = String(d.field || "").replace(/^params\./, "").split(".")[0];
    const span = form.querySelector(`.field-error[data-for="${CSS.escape(name)}"]`);
    const input = form.querySelector(`[name="${CSS.escape(name)}"]`);
    if (span) span.textContent = d.msg + (d.allowed ? ` (${d.allowed})` : "");
    if (input) input.classList.add("invalid");
  }
}

export function clearFieldErrors(form) {
  form.querySelectorAll(".field-error").forEach((s) => (s.textContent = ""));
  form.querySelectorAll(".invalid").forEach((i) => i.classList.remove("invalid"));
}
