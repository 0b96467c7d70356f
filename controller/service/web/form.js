// A profile form generated from the profile's JSON Schema (GET /api/schema/{kind}): a
// fieldset per table, an input per key with its title (and unit), its description, its
// choices and bounds; [[arrays]] of tables with add and remove; optional tables switched on
// and off.  Every input carries the key's dotted name (gear.teeth, cuts[0].depth_mm), the
// name the server's problems use, so a 422's problems land next to their fields.
//
// The form checks only what it must to build JSON (a number is a number); every rule is
// the server's (PUT /api/profiles/...): it validates and answers 422 with its problems.
import { el } from "./core.js";

export function buildForm(schema, data, inherited) {
  const root = resolve(schema, schema.$defs ? schema.$defs.complete : schema);
  const fields = []; // {key, collect(): [present, value] } of the top level
  const node = el("div", { class: "profile-form" });
  const tables = objectBody(schema, root, data || {}, inherited || {}, "", fields);
  node.append(...tables);
  const summary = el("ul", { class: "problems", role: "alert" });
  node.prepend(summary);

  function collect() {
    const errors = [];
    const out = collectFields(fields, errors);
    return { data: out, errors };
  }

  function clearProblems() {
    summary.replaceChildren();
    for (const e of node.querySelectorAll(".field-error")) e.textContent = "";
    for (const f of node.querySelectorAll(".invalid")) f.classList.remove("invalid");
  }

  function showProblems(problems) {
    clearProblems();
    const unplaced = [];
    for (const p of problems) {
      const target = findField(node, p.key);
      if (target) {
        target.classList.add("invalid");
        const slot = target.querySelector(":scope > .field-error");
        slot.textContent = slot.textContent ? `${slot.textContent}; ${p.rule}` : p.rule;
      } else {
        unplaced.push(p);
      }
    }
    summary.replaceChildren(...unplaced.map((p) => el("li", { text: `${p.key}: ${p.rule}${p.file ? ` (${p.file})` : ""}` })));
    const first = node.querySelector(".invalid input, .invalid select");
    if (first) first.focus();
    return unplaced;
  }

  return { node, collect, showProblems, clearProblems };
}

function findField(node, key) {
  // the field itself, else the closest table the key lies in (a rule on a whole table)
  for (let k = key; k; k = k.replace(/(\.[^.[\]]+|\[\d+\])$/, "")) {
    const f = [...node.querySelectorAll("[data-key]")].find((n) => n.dataset.key === k);
    if (f && f.querySelector(":scope > .field-error")) return f;
    if (!/(\.[^.[\]]+|\[\d+\])$/.test(k)) break;
  }
  return null;
}

function resolve(schema, s) {
  let node = s;
  while (node && node.$ref) {
    const path = node.$ref.replace(/^#\//, "").split("/");
    node = path.reduce((o, p) => o[p], schema);
  }
  return node || {};
}

const join = (prefix, name) => (prefix ? `${prefix}.${name}` : name);

function objectBody(schema, s, data, inh, prefix, fields) {
  const out = [];
  const required = new Set(s.required || []);
  for (const [name, sub0] of Object.entries(s.properties || {})) {
    const sub = resolve(schema, sub0);
    const key = join(prefix, name);
    const value = data[name];
    const from = inh && typeof inh === "object" ? inh[name] : undefined;
    if (sub.type === "object" && sub.properties) {
      out.push(tableSet(schema, sub, value, from, key, name, fields, !required.has(name)));
    } else if (sub.type === "object" && sub.additionalProperties && typeof sub.additionalProperties === "object") {
      out.push(mapSet(schema, sub, value || {}, from || {}, key, name, fields));
    } else if (sub.type === "array" && sub.items && resolve(schema, sub.items).type === "object") {
      out.push(arraySet(schema, sub, value || [], from, key, name, fields));
    } else {
      const f = scalarField(schema, sub, value, from, key, name, required.has(name));
      fields.push(f);
      out.push(f.node);
    }
  }
  return out;
}

function tableSet(schema, s, data, inh, key, name, fields, optional) {
  const inner = [];
  const body = el("div", { class: "table-body" }, objectBody(schema, s, data || {}, inh || {}, key, inner));
  const set = el("fieldset", { class: "table", dataset: { key } },
    el("legend", { text: `[${key}]` }), el("span", { class: "field-error" }));
  let on = { checked: true };
  if (optional) {
    on = el("input", { type: "checkbox", "aria-label": `include [${key}]` });
    on.checked = data !== undefined;
    const sync = () => { body.hidden = !on.checked; };
    on.addEventListener("change", sync);
    sync();
    set.append(el("label", { class: "include" }, on, ` include [${key}]`));
  }
  set.append(body);
  fields.push({ key: name, collect: (errors) => (on.checked ? [true, collectFields(inner, errors)] : [false]), node: set });
  return set;
}

function mapSet(schema, s, data, inh, key, name, fields) {
  const item = resolve(schema, s.additionalProperties);
  const entries = [];
  const set = el("fieldset", { class: "table", dataset: { key } }, el("legend", { text: `[${key}]` }), el("span", { class: "field-error" }));
  for (const [k, v] of Object.entries(data)) {
    const inner = [];
    set.append(el("fieldset", { class: "table", dataset: { key: `${key}.${k}` } },
      el("legend", { text: `[${key}.${k}]` }), el("span", { class: "field-error" }),
      objectBody(schema, item, v || {}, inh[k] || {}, `${key}.${k}`, inner)));
    entries.push([k, inner]);
  }
  fields.push({
    key: name, node: set,
    collect: (errors) => [true, Object.fromEntries(entries.map(([k, inner]) => [k, collectFields(inner, errors)]))],
  });
  return set;
}

function arraySet(schema, s, data, inh, key, name, fields) {
  const item = resolve(schema, s.items);
  const list = el("div", { class: "array-items" });
  const set = el("fieldset", { class: "table", dataset: { key } }, el("legend", { text: `[[${key}]]` }), el("span", { class: "field-error" }), list);
  const rows = [];
  function renumber() {
    rows.forEach((r, i) => {
      r.set.querySelector("legend").textContent = `[[${key}]] ${i + 1}`;
      for (const n of r.set.querySelectorAll("[data-key]")) n.dataset.key = n.dataset.key.replace(new RegExp(`^${key.replace(/[.[\]]/g, "\\$&")}\\[\\d+\\]`), `${key}[${i}]`);
    });
  }
  function add(v) {
    const inner = [];
    const i = rows.length;
    const row = { inner, set: el("fieldset", { class: "table item", dataset: { key: `${key}[${i}]` } }, el("legend", {}), el("span", { class: "field-error" }),
      objectBody(schema, item, v || {}, {}, `${key}[${i}]`, inner)) };
    row.set.append(el("button", { type: "button", class: "small", text: "remove", onclick: () => {
      rows.splice(rows.indexOf(row), 1); row.set.remove(); renumber();
    } }));
    rows.push(row);
    list.append(row.set);
    renumber();
  }
  data.forEach(add);
  if (!data.length && Array.isArray(inh) && inh.length) {
    list.append(el("p", { class: "muted", text: `${inh.length} item(s) inherited from the extends chain; add items here to replace them` }));
  }
  set.append(el("button", { type: "button", class: "small", text: `add [[${key}]]`, onclick: () => add({}) }));
  fields.push({ key: name, node: set, collect: (errors) => [true, rows.map((r) => collectFields(r.inner, errors))] });
  return set;
}

function scalarField(schema, s, value, inh, key, name, required) {
  const title = s.title || name;
  const shown = inh !== undefined ? `inherited: ${Array.isArray(inh) ? inh.join(", ") : inh}` : s.default !== undefined ? String(s.default) : "";
  const hint = [s.description, bounds(s), s.default !== undefined ? `default ${JSON.stringify(s.default)}` : null].filter(Boolean).join("; ");
  let input, read;
  const items = s.items ? resolve(schema, s.items) : null;
  if (s.enum) {
    input = el("select", {}, el("option", { value: "", text: inh !== undefined ? `(${shown})` : required ? "(choose)" : `(default${s.default !== undefined ? `: ${s.default}` : ""})` }),
      s.enum.map((o) => el("option", { value: String(o), text: String(o) })));
    input.value = value === undefined ? "" : String(value);
    read = () => (input.value === "" ? [false] : [true, s.type === "integer" ? Number(input.value) : s.type === "number" ? Number(input.value) : input.value]);
  } else if (s.type === "boolean") {
    input = el("select", {}, el("option", { value: "", text: inh !== undefined ? `(${shown})` : `(default${s.default !== undefined ? `: ${s.default}` : ""})` }),
      el("option", { value: "true", text: "true" }), el("option", { value: "false", text: "false" }));
    input.value = value === undefined ? "" : String(value);
    read = () => (input.value === "" ? [false] : [true, input.value === "true"]);
  } else if (s.type === "array") {
    input = el("input", { type: "text", placeholder: shown || "comma-separated", value: Array.isArray(value) ? value.join(", ") : "" });
    read = (errors) => {
      const raw = input.value.trim();
      if (!raw) return [false];
      const parts = raw.split(",").map((p) => p.trim());
      if (items && (items.type === "integer" || items.type === "number")) {
        const nums = parts.map(Number);
        if (nums.some((n) => !Number.isFinite(n) || (items.type === "integer" && !Number.isInteger(n)))) {
          errors.push({ key, rule: `must be a list of ${items.type === "integer" ? "integers" : "numbers"}` });
          return [false];
        }
        return [true, nums];
      }
      return [true, parts];
    };
  } else if (s.type === "integer" || s.type === "number") {
    input = el("input", { type: "text", inputmode: "decimal", value: value === undefined ? "" : String(value), placeholder: shown });
    read = (errors) => {
      const raw = input.value.trim();
      if (!raw) return [false];
      const n = Number(raw);
      if (!Number.isFinite(n) || (s.type === "integer" && !Number.isInteger(n))) {
        errors.push({ key, rule: `must be ${s.type === "integer" ? "an integer" : "a number"}, got ${JSON.stringify(raw)}` });
        return [false];
      }
      return [true, n];
    };
  } else {
    input = el("input", { type: "text", value: value === undefined ? "" : String(value), placeholder: shown });
    read = () => (input.value === "" ? [false] : [true, input.value]);
  }
  input.name = key;
  input.id = `f-${key.replace(/[^A-Za-z0-9_-]/g, "_")}`;
  const node = el("div", { class: "field form-field", dataset: { key } },
    el("label", { for: input.id, text: `${title}${required ? " *" : ""}` }), input,
    el("span", { class: "hint", text: hint }), el("span", { class: "field-error", role: "alert" }));
  return { key: name, node, collect: read };
}

function bounds(s) {
  const lo = s.minimum !== undefined ? `≥ ${s.minimum}` : s.exclusiveMinimum !== undefined ? `> ${s.exclusiveMinimum}` : null;
  const hi = s.maximum !== undefined ? `≤ ${s.maximum}` : s.exclusiveMaximum !== undefined ? `< ${s.exclusiveMaximum}` : null;
  return [lo, hi].filter(Boolean).join(", ") || null;
}

function collectFields(fields, errors) {
  const out = {};
  for (const f of fields) {
    const [present, value] = f.collect(errors);
    if (present) out[f.key] = value;
  }
  return out;
}
