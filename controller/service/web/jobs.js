// The jobs page: the list of jobs (GET /api/jobs); one job's setup sheet (GET
// /api/jobs/NAME/sheet: ratio, differential, swivel, centre distance, span, the cutting data
// and the time estimate); forms for the job, its gear and its hob, generated from the JSON
// Schema and saved through the profile API with the server's 422 problems shown inline;
// Load and Start.
import { api, duration, el, fmt, get, post, table } from "./core.js";
import { buildForm } from "./form.js";

const schemas = {};

export function mountJobs(root, ctx, name) {
  if (name) return mountJob(root, ctx, name);
  const list = el("ul", { class: "job-list", id: "j-list" });
  root.append(el("section", { class: "panel wide" }, el("h2", { text: "Jobs" }), list));
  get("/api/jobs").then((r) => {
    list.replaceChildren(...r.jobs.map((j) => el("li", {},
      el("a", { href: `#/jobs/${encodeURIComponent(j.name)}`, text: j.name }),
      el("span", { class: "muted", text: j.source === "built-in" ? " built-in" : ` ${j.source}` }),
      r.loaded && (r.loaded === j.name) ? el("span", { class: "badge ok", text: "loaded" }) : null)));
  }).catch((e) => list.replaceChildren(el("li", { class: "error", text: e.message })));
  return null;
}

function mountJob(root, ctx, name) {
  const message = el("p", { id: "j-message", role: "status" });
  const say = (text, cls = "") => { message.textContent = text; message.className = cls; };
  const sheetBox = el("div", { id: "j-sheet", class: "sheet" }, el("p", { class: "muted", text: "computing the setup sheet…" }));
  const tabs = el("div", { class: "tabs", role: "tablist" });
  const editor = el("div", { id: "j-editor" });
  const load = async () => { await post("/api/job", { job: name }); };
  root.append(
    el("section", { class: "panel wide" },
      el("div", { class: "row" }, el("a", { href: "#/jobs", text: "← jobs" }), el("h2", { text: name }),
        el("button", { type: "button", class: "big", id: "j-load", text: "Load", onclick: async () => {
          try { await load(); say(`${name} loaded`); } catch (e) { say(e.body.problems ? e.body.problems.map((p) => `${p.key}: ${p.rule}`).join("; ") : e.message, "error"); }
        } }),
        el("button", { type: "button", class: "big go", id: "j-start", text: "Start", onclick: async () => {
          try {
            await load();
            await new Promise((res) => setTimeout(res, 200)); // the job is taken over at the next cycle
            await post("/api/cycle/start", { unattended: false });
            location.hash = "#/machine";
          } catch (e) { say(e.message, "error"); }
        } })),
      message, sheetBox),
    el("section", { class: "panel wide" }, tabs, editor));

  get(`/api/jobs/${encodeURIComponent(name)}/sheet`).then((s) => {
    sheetBox.replaceChildren(el("p", { id: "j-title", text: s.job }),
      el("ul", { id: "j-warnings", class: "warnings" }, s.warnings.map((w) => el("li", { text: `${w.key}: ${w.message}` }))),
      ...sheetTables(s));
    const kinds = ["job", "gear", "hob"];
    tabs.replaceChildren(...kinds.map((kind) => el("button", {
      type: "button", role: "tab", class: "tab", id: `tab-${kind}`,
      text: `${kind}: ${s.profiles[kind].name}`,
      onclick: () => {
        for (const t of tabs.children) t.setAttribute("aria-selected", String(t.id === `tab-${kind}`));
        openEditor(editor, s.profiles[kind]);
      },
    })));
  }).catch((e) => {
    const problems = e.body && e.body.problems;
    sheetBox.replaceChildren(el("p", { class: "error", text: problems ? problems.map((p) => `${p.file}: ${p.key}: ${p.rule}`).join("\n") : e.message }));
  });
  return null;
}

function sheetTables(s) {
  const st = s.setup, c = s.cutting, g = st.gear, h = st.hob;
  const geometry = table([
    ["table : hob ratio (exact)", st.ratio.exact, "C rev per B rev"],
    ["differential", st.differential_rad_per_mm, "rad/mm of Z"],
    ["shift term", st.shift_rad_per_mm, "rad/mm of Y"],
    ["swivel angle", st.swivel_angle_deg, "deg"],
    ["shaft angle", st.shaft_angle_deg, "deg"],
    ["centre distance", st.center_distance_mm, "mm"],
    ["span", g.span_mm !== undefined ? g.span_mm : null, g.span_teeth !== undefined ? `mm over ${g.span_teeth} teeth` : "mm"],
    ["contact ratio", st.contact_ratio, ""],
    ["normal base pitch", st.normal_base_pitch_mm, "mm"],
    ["method / feed", `${st.method} / ${st.feed_direction}`, ""],
    ["hob starts / gear teeth", `${h.starts} / ${g.teeth}`, ""],
  ]);
  geometry.id = "j-geometry";
  const cuts = el("table", { class: "grid", id: "j-cutting" },
    el("thead", {}, el("tr", {}, ["cut", "depth mm", "hob rpm", "table rpm", "v_c m/min", "feed mm/rev", "feed mm/min", "Z start → end mm", "X mm", "pass"].map((t) => el("th", { text: t })))),
    el("tbody", {}, c.cuts.map((k) => el("tr", {},
      el("td", { text: k.name }), el("td", { class: "num", text: fmt(k.depth_mm, 2) }), el("td", { class: "num", text: fmt(k.hob_rpm, 1) }),
      el("td", { class: "num", text: fmt(k.table_rpm, 3) }), el("td", { class: "num", text: fmt(k.cutting_speed_m_per_min, 1) }),
      el("td", { class: "num", text: fmt(k.feed_mm_per_rev, 2) }), el("td", { class: "num", text: fmt(k.feed_mm_per_min, 1) }),
      el("td", { class: "num", text: `${fmt(k.z_start_mm, 2)} → ${fmt(k.z_end_mm, 2)}` }), el("td", { class: "num", text: fmt(k.x_depth_mm, 3) }),
      el("td", { class: "num", text: duration(k.time_s) })))));
  const times = table([
    ["approach = overrun", c.cuts[0].approach_mm, "mm"],
    ["X touch / clear", `${fmt(c.x_touch_mm, 3)} / ${fmt(c.x_clear_mm, 3)}`, "mm"],
    ["parts", c.parts, ""],
    ["cutting time per part", duration(c.time_per_part_s), "axial passes at 100 %"],
    ["cutting time, whole job", duration(c.time_total_s), "axial passes at 100 %"],
  ]);
  times.id = "j-times";
  return [el("div", { class: "columns" }, geometry, times), cuts];
}

async function openEditor(box, ref) {
  box.replaceChildren(el("p", { class: "muted", text: `loading ${ref.kind} ${ref.name}…` }));
  if (ref.source === "path") {
    box.replaceChildren(el("p", { text: `${ref.path} is not in a profile folder: edit the file, or save a copy in the profile folder.` }));
    return;
  }
  try {
    schemas[ref.kind] = schemas[ref.kind] || await get(`/api/schema/${ref.kind}`);
    const doc = await get(`/api/profiles/${ref.kind}/${encodeURIComponent(ref.name)}`);
    showEditor(box, ref.kind, doc, schemas[ref.kind]);
  } catch (e) {
    box.replaceChildren(el("p", { class: "error", text: e.message }));
  }
}

function showEditor(box, kind, doc, schema) {
  const form = buildForm(schema, doc.data, doc.inherited);
  const builtIn = doc.source === "built-in";
  let etag = builtIn ? null : doc.etag;
  let savedName = builtIn ? null : doc.name;
  const nameInput = el("input", { type: "text", id: "p-name", value: builtIn ? `${doc.name}-local` : doc.name, "aria-label": "profile name" });
  const status = el("p", { id: "p-status", role: "status" });
  const save = el("button", { type: "button", class: "big go", id: "p-save", text: "Save", onclick: async () => {
    const { data, errors } = form.collect();
    if (errors.length) { form.showProblems(errors); status.textContent = "not saved: fix the marked fields"; status.className = "error"; return; }
    const target = nameInput.value.trim();
    const headers = target === savedName && etag ? { "If-Match": etag } : {};
    save.disabled = true;
    status.textContent = "saving…";
    status.className = "";
    try {
      const r = await api("PUT", `/api/profiles/${kind}/${encodeURIComponent(target)}`, { data }, headers);
      form.clearProblems();
      etag = r.data.etag;
      savedName = target;
      status.textContent = `saved: ${kind} ${target} (local profile folder)`;
      status.className = "ok";
    } catch (e) {
      status.className = "error";
      if (e.status === 422) {
        const unplaced = form.showProblems(e.body.problems);
        status.textContent = `not saved: ${e.body.problems.length} problem(s)${unplaced.length ? " (listed above the form)" : ""}`;
      } else if (e.status === 409) {
        status.textContent = `not saved: ${e.message} — reload the profile, merge, and save again`;
      } else {
        status.textContent = `not saved: ${e.message}`;
      }
    } finally {
      save.disabled = false;
    }
  } });
  box.replaceChildren(
    el("div", { class: "row editor-head" },
      el("label", { for: "p-name", text: `${kind} name` }), nameInput, save,
      builtIn ? el("span", { class: "muted", text: "built-in profiles are read-only: saving writes a local copy under this name" }) : null),
    status, form.node);
}
