// The machine page: state, job, part k of N, cut and pass progress, time left, coupling;
// the sync error as a number and a trend of the last minute of machine time; each axis
// with position, velocity and its enabled/fault badges; override sliders; alarms with
// their text and time; the cycle buttons, enabled as the state machine allows
// (GET /api/machine "legal").  Esc stops (POST /api/cycle/stop), on every page.
import { api, duration, el, fmt, post } from "./core.js";

const TREND_S = 60.0; // the sync-error trend shows this much machine time
const ALARMS_SHOWN = 8;
const BUTTONS = [
  // [command, label, route, class]
  ["home", "Home", "/api/home", ""],
  ["start", "Cycle start", "/api/cycle/start", "go"],
  ["hold", "Feed hold", "/api/cycle/hold", "hold"],
  ["resume", "Resume", "/api/cycle/resume", "go"],
  ["stop", "Stop (Esc)", "/api/cycle/stop", "stop"],
  ["reset", "Reset", "/api/reset", ""],
  ["estop", "E-stop", "/api/estop", "estop"],
];

export function mountMachine(root, ctx) {
  const m = ctx.machine;
  const v = {}; // the live fields, by name
  const field = (name, label, unit = "") =>
    el("div", { class: "field" }, el("span", { class: "label", text: label }),
      (v[name] = el("span", { class: "value", id: `m-${name}`, text: "—" })), unit ? el("span", { class: "unit", text: unit }) : null);

  const status = el("section", { class: "panel status", "aria-label": "state" },
    (v.state = el("div", { id: "m-state", class: "state-badge", text: "—" })),
    field("job", "job"),
    field("part", "part"),
    field("cut", "cut"),
    el("div", { class: "field" }, el("span", { class: "label", text: "pass" }),
      (v.passbar = el("progress", { id: "m-pass", max: "1", value: "0" })), (v.pass = el("span", { id: "m-pass-pct", class: "value small", text: "0 %" }))),
    field("time_left", "time left"),
    field("coupled", "coupling"),
    field("referenced", "referenced"));

  const canvas = el("canvas", { id: "m-trend", width: "420", height: "130", "aria-label": "sync error, last minute" });
  const sync = el("section", { class: "panel sync", "aria-label": "sync error" },
    el("div", { class: "field" }, el("span", { class: "label", text: "sync error" }),
      (v.sync = el("span", { id: "m-sync", class: "value big-number", text: "—" })), el("span", { class: "unit", text: "µm" })),
    el("div", { class: "field" }, el("span", { class: "label", text: "RMS 1 s" }),
      (v.rms = el("span", { id: "m-sync-rms", class: "value", text: "—" })), el("span", { class: "unit", text: "µm" })),
    canvas);

  const axisRows = {};
  const axes = el("section", { class: "panel axes", "aria-label": "axes" },
    el("table", { class: "grid", id: "m-axes" },
      el("thead", {}, el("tr", {}, ["axis", "position", "velocity", "drive"].map((h) => el("th", { text: h })))),
      el("tbody", {}, Object.entries(m.axes).map(([letter, a]) => {
        const r = { pos: el("td", { class: "num" }), vel: el("td", { class: "num" }), badge: el("td") };
        axisRows[letter] = r;
        return el("tr", { dataset: { axis: letter } }, el("th", { text: letter }), r.pos, r.vel, r.badge,
          el("td", { class: "unit", text: a.unit === "deg" ? "deg, deg/s" : "mm, mm/s" }));
      }))));

  const sliders = {};
  const overrides = el("section", { class: "panel overrides", "aria-label": "overrides" },
    ["feed", "hob"].map((name) => {
      const lo = m.overrides[`${name}_min`], hi = m.overrides[`${name}_max`];
      const input = el("input", { type: "range", id: `m-ovr-${name}`, min: lo, max: hi, step: "0.01", value: "1", "aria-label": `${name} override` });
      const label = el("span", { class: "value", text: "100 %" });
      sliders[name] = { input, label, dragging: false };
      input.addEventListener("pointerdown", () => { sliders[name].dragging = true; });
      input.addEventListener("input", () => { label.textContent = `${Math.round(input.value * 100)} %`; });
      input.addEventListener("change", async () => {
        sliders[name].dragging = false;
        try { await api("PUT", "/api/overrides", { [name]: Number(input.value) }); } catch (e) { say(e.message); }
      });
      return el("div", { class: "field slider" }, el("span", { class: "label", text: `${name} override` }), input, label);
    }));

  const buttons = {};
  const errorLine = el("p", { id: "m-error", class: "error", role: "alert" });
  const say = (text) => { errorLine.textContent = text; };
  const controls = el("section", { class: "panel controls", "aria-label": "cycle" },
    BUTTONS.map(([cmd, label, path, cls]) => (buttons[cmd] = el("button", {
      type: "button", class: `big ${cls}`, id: `b-${cmd}`, text: label, disabled: true,
      onclick: () => command(cmd, path),
    }))), errorLine);

  const alarmList = el("ol", { id: "m-alarms", class: "alarms" });
  const alarms = el("section", { class: "panel alarms-panel", "aria-label": "alarms" },
    el("h3", { text: "Alarms" }), alarmList);

  root.append(el("div", { class: "machine-grid" }, status, sync, axes, overrides, controls, alarms));

  async function command(cmd, path) {
    say("");
    try { await post(path); } catch (e) { say(e.message); }
  }

  // -- live data ---------------------------------------------------------------------
  const trend = [];
  let state = null;
  const offStatus = ctx.stream.on("status", (st) => {
    state = st.state;
    v.state.textContent = st.state;
    v.state.dataset.state = st.state;
    v.job.textContent = st.job || "none loaded";
    v.part.textContent = st.parts ? `${st.part} of ${st.parts}` : "—";
    v.cut.textContent = st.cut >= 0 ? String(st.cut + 1) : "—";
    v.passbar.value = st.pass_fraction;
    v.pass.textContent = `${Math.round(st.pass_fraction * 100)} %`;
    v.time_left.textContent = duration(st.time_left_s);
    v.coupled.textContent = st.coupled ? "coupled" : "uncoupled";
    v.coupled.dataset.on = st.coupled;
    v.referenced.textContent = st.referenced ? "yes" : "no";
    v.sync.textContent = fmt(st.sync_error_um, 3);
    v.rms.textContent = fmt(st.sync_error_rms_um, 3);
    for (const [letter, a] of Object.entries(st.axes)) {
      const r = axisRows[letter];
      if (!r) continue;
      r.pos.textContent = fmt(a.position, 3);
      r.vel.textContent = fmt(a.velocity, 3);
      const badges = [el("span", { class: `badge ${a.enabled ? "ok" : "off"}`, text: a.enabled ? "enabled" : "disabled" })];
      if (a.fault) badges.push(el("span", { class: "badge fault", title: a.fault, text: "fault" }));
      r.badge.replaceChildren(...badges);
    }
    for (const [name, s] of Object.entries(sliders)) {
      s.input.disabled = !legal("set_override");
      if (!s.dragging && document.activeElement !== s.input) {
        s.input.value = st.overrides[name];
        s.label.textContent = `${Math.round(st.overrides[name] * 100)} %`;
      }
    }
    for (const [cmd, b] of Object.entries(buttons)) b.disabled = !legal(cmd) || (cmd === "start" && !st.job);
    if (trend.length && st.t_s < trend[trend.length - 1][0]) trend.length = 0; // a restarted clock
    trend.push([st.t_s, st.sync_error_um]);
    while (trend.length && trend[0][0] < st.t_s - TREND_S) trend.shift();
    draw(canvas, trend);
  });

  const shown = [];
  const offLog = ctx.stream.on("log", (e) => {
    if (e.kind !== "alarm") return;
    shown.unshift(e);
    shown.length = Math.min(shown.length, ALARMS_SHOWN);
    alarmList.replaceChildren(...shown.map((a) => el("li", { class: "alarm" },
      el("time", { text: a.time_unix_s ? new Date(a.time_unix_s * 1000).toLocaleTimeString() : "" }),
      el("span", { class: "muted", text: ` t = ${fmt(a.t_s, 2)} s ` }),
      el("span", { text: a.axis ? `${a.axis}: ${a.message}` : a.message }))));
  });
  if (ctx.stream.status) ctx.stream.emit("status", ctx.stream.status);

  function legal(cmd) {
    return state !== null && (m.legal[cmd] || []).includes(state);
  }

  const onKey = (e) => {
    if (e.key === "Escape" && legal("stop")) {
      e.preventDefault();
      command("stop", "/api/cycle/stop");
    }
  };
  window.addEventListener("keydown", onKey);
  return () => { offStatus(); offLog(); window.removeEventListener("keydown", onKey); };
}

function draw(canvas, trend) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth || canvas.width, h = canvas.clientHeight || canvas.height;
  if (canvas.width !== Math.round(w * dpr)) { canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr); }
  const g = canvas.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  const css = getComputedStyle(canvas);
  const left = 44, bottom = 16;
  const peak = Math.max(0.5, ...trend.map((p) => Math.abs(p[1])));
  const scale = Math.pow(10, Math.floor(Math.log10(peak)));
  const top = Math.ceil(peak / scale) * scale;
  const tEnd = trend.length ? trend[trend.length - 1][0] : 0;
  const x = (t) => left + (w - left - 4) * (1 - (tEnd - t) / TREND_S);
  const y = (e) => (h - bottom) / 2 - (e / top) * ((h - bottom) / 2 - 4);
  g.strokeStyle = css.getPropertyValue("--grid") || "#888";
  g.fillStyle = css.color;
  g.font = "11px sans-serif";
  g.lineWidth = 1;
  g.beginPath(); g.moveTo(left, y(0)); g.lineTo(w, y(0)); g.stroke();
  g.fillText(`+${top}`, 2, y(top) + 8);
  g.fillText("0 µm", 2, y(0) + 4);
  g.fillText(`−${top}`, 2, y(-top));
  g.fillText("−60 s", left, h - 3);
  g.fillText("now", w - 26, h - 3);
  g.strokeStyle = css.getPropertyValue("--trace") || "#2a7";
  g.lineWidth = 1.5;
  g.beginPath();
  trend.forEach(([t, e], i) => (i ? g.lineTo(x(t), y(e)) : g.moveTo(x(t), y(e))));
  g.stroke();
}
