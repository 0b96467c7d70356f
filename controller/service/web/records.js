// The records page: past runs with their result (GET /api/records); one record's summary
// and inspection report (GET /api/records/NAME: the sync error, the ISO 1328-1 class per
// quantity) with the inspection's profile, helix and pitch charts and the motion plot as
// PNGs drawn by the server (GET /api/records/NAME/inspection.png, motion.png).
import { api, duration, el, fmt, get, table } from "./core.js";

export function mountRecords(root, ctx, name) {
  if (name) return mountRecord(root, name);
  const body = el("tbody", {});
  root.append(el("section", { class: "panel wide" }, el("h2", { text: "Records" }),
    el("table", { class: "grid", id: "r-list" },
      el("thead", {}, el("tr", {}, ["record", "job", "part", "result", "cycle time", "written"].map((t) => el("th", { text: t })))), body)));
  get("/api/records").then((r) => {
    const rows = [...r.records].sort((a, b) => (b.modified_unix_s || 0) - (a.modified_unix_s || 0));
    body.replaceChildren(...rows.map((rec) => {
      const res = rec.result;
      const outcome = rec.open ? "being written" : !res ? (rec.error || "—") : res.completed ? (rec.dry_run ? "dry run" : "completed") : `stopped: ${res.stop_reason || "?"}`;
      return el("tr", { dataset: { record: rec.name } },
        el("td", {}, rec.open ? rec.name : el("a", { href: `#/records/${encodeURIComponent(rec.name)}`, text: rec.name })),
        el("td", { text: rec.job || "" }),
        el("td", { text: rec.part ? `${rec.part.part} of ${rec.part.parts}` : "" }),
        el("td", { class: res && res.completed ? "ok" : "", text: outcome }),
        el("td", { class: "num", text: res ? duration(res.cycle_time_s) : "" }),
        el("td", { text: rec.modified_unix_s ? new Date(rec.modified_unix_s * 1000).toLocaleString() : "" }));
    }));
  }).catch((e) => body.replaceChildren(el("tr", {}, el("td", { class: "error", text: e.message }))));
  return null;
}

function mountRecord(root, name) {
  const box = el("div", { id: "r-detail" }, el("p", { class: "muted", text: "reading and inspecting the record…" }));
  root.append(el("section", { class: "panel wide" },
    el("div", { class: "row" }, el("a", { href: "#/records", text: "← records" }), el("h2", { text: name })), box));
  const urls = [];
  get(`/api/records/${encodeURIComponent(name)}`).then(async (d) => {
    const s = d.summary, res = d.result || {};
    const parts = [el("div", { class: "columns" },
      table([
        ["result", res.completed ? "completed" : `stopped: ${res.stop_reason || "?"}`, ""],
        ["part", d.part ? `${d.part.part} of ${d.part.parts}` : "", ""],
        ["cycle time", duration(res.cycle_time_s), ""],
        ["cycles", s.cycles, ""],
      ]),
      table([
        ["sync error cutting, max", s.cutting.max_um, "µm"],
        ["sync error cutting, RMS", s.cutting.rms_um, "µm"],
        ["sync error coupled, max", s.coupled.max_um, "µm"],
        ["sync error in the stop, max", s.stop.max_um, "µm"],
      ]))];
    const ins = d.inspection;
    if (ins) {
      const iso = ins.iso1328_2013;
      parts.push(el("h3", { id: "r-class", text: `ISO 1328-1:2013 class ${iso.overall_class}` }),
        el("p", { class: "muted", text: `graded by ${iso.graded_by.join(", ")}; ${iso.rounding}` }),
        el("table", { class: "grid", id: "r-classes" },
          el("thead", {}, el("tr", {}, ["quantity", "measured, µm", "class", `tolerance of class ${iso.overall_class}, µm`].map((t) => el("th", { text: t })))),
          el("tbody", {}, Object.entries(iso.classes).map(([q, c]) => el("tr", {},
            el("th", { text: q }),
            el("td", { class: "num", text: fmt(q === "F_r" ? ins.summary.runout_um : (ins.summary.worst || {})[q], 2) }),
            el("td", { class: "num", text: String(c) }),
            el("td", { class: "num", text: fmt(tolerance(iso.tolerances_of_overall_class_um, q), 1) }))))),
        ...iso.out_of_range.map((n) => el("p", { class: "muted", text: `outside ISO 1328-1's range: ${n}` })));
    } else {
      parts.push(el("p", { id: "r-class", class: "muted", text: d.inspection_note || "no inspection" }));
    }
    const charts = el("div", { class: "charts" });
    parts.push(charts);
    box.replaceChildren(...parts);
    for (const chart of ins ? ["inspection", "motion"] : ["motion"]) {
      const img = el("img", { id: `r-${chart}`, alt: chart === "inspection"
        ? `profile, helix and pitch charts of ${name}` : `sync error and axis velocities of ${name}` });
      charts.append(el("figure", {}, img, el("figcaption", { text: chart === "inspection" ? "inspection: profile, helix, pitch" : "motion: sync error and velocities" })));
      try {
        const r = await api("GET", `/api/records/${encodeURIComponent(name)}/${chart}.png`);
        const url = URL.createObjectURL(r.data);
        urls.push(url);
        img.src = url;
      } catch (e) {
        img.replaceWith(el("p", { class: "error", text: `${chart} chart: ${e.message}` }));
      }
    }
  }).catch((e) => box.replaceChildren(el("p", { class: "error", text: e.message })));
  return () => urls.forEach((u) => URL.revokeObjectURL(u));
}

function tolerance(tols, q) {
  // ISO 1328-1 names a tolerance after its quantity with a T: F_a -> F_aT, f_pt -> f_pT
  if (tols[`${q}T`] !== undefined) return tols[`${q}T`];
  const k = Object.keys(tols).find((t) => t.toLowerCase() === q.toLowerCase());
  return k === undefined ? null : tols[k];
}
