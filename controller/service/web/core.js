// The HMI's plumbing: DOM building without HTML strings (every text goes in as text, so
// nothing from a profile or a record can inject markup), the API calls with the token,
// and the status stream (Server-Sent Events, read through fetch so that the token goes
// in a header and never in a URL).

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k === "text") node.textContent = String(v);
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (k === "dataset") Object.assign(node.dataset, v);
    else node.setAttribute(k, v === true ? "" : String(v));
  }
  for (const c of children.flat()) {
    if (c === undefined || c === null || c === false) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

export function fmt(x, digits = 3) {
  if (x === null || x === undefined) return "—";
  if (typeof x === "number") return Number.isFinite(x) ? x.toFixed(digits) : "—";
  return String(x);
}

export function duration(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return "—";
  const t = Math.max(0, Math.round(s));
  const m = Math.floor(t / 60);
  return m ? `${m} min ${String(t % 60).padStart(2, "0")} s` : `${t} s`;
}

export function table(rows, cls = "kv") {
  return el("table", { class: cls }, el("tbody", {}, rows.map(([k, v, unit]) =>
    el("tr", {}, el("th", { text: k }), el("td", { text: Number.isInteger(v) ? String(v) : fmt(v, 4) }), el("td", { class: "unit", text: unit || "" })))));
}

// -- the token ---------------------------------------------------------------------------
const TOKEN_KEY = "hobsync-token";
let tokenWaiters = null;

function authHeaders() {
  const t = sessionStorage.getItem(TOKEN_KEY);
  return t ? { Authorization: `Bearer ${t}` } : {};
}

function askToken() {
  if (!tokenWaiters) {
    tokenWaiters = new Promise((resolve) => {
      const dlg = document.getElementById("token-dialog");
      const form = document.getElementById("token-form");
      const input = document.getElementById("token-input");
      document.getElementById("token-error").textContent =
        sessionStorage.getItem(TOKEN_KEY) ? "the service refused that token" : "";
      input.value = "";
      form.addEventListener("submit", () => {
        sessionStorage.setItem(TOKEN_KEY, input.value.trim());
        tokenWaiters = null;
        resolve();
      }, { once: true });
      if (!dlg.open) dlg.showModal();
    });
  }
  return tokenWaiters;
}

// -- the API -----------------------------------------------------------------------------
export class ApiError extends Error {
  constructor(status, body) {
    super(body && body.error ? body.error : `HTTP ${status}`);
    this.status = status;
    this.body = body || {};
  }
}

export async function api(method, path, body, headers = {}) {
  for (;;) {
    const init = { method, headers: { ...authHeaders(), ...headers } };
    if (body !== undefined) {
      init.body = JSON.stringify(body);
      init.headers["Content-Type"] = "application/json";
    }
    const r = await fetch(path, init);
    if (r.status === 401) { await askToken(); continue; }
    const type = r.headers.get("content-type") || "";
    const data = type.includes("json") ? await r.json() : await r.blob();
    if (!r.ok) throw new ApiError(r.status, data instanceof Blob ? {} : data);
    return { data, etag: r.headers.get("etag"), status: r.status };
  }
}

export const get = (path) => api("GET", path).then((r) => r.data);
export const post = (path, body) => api("POST", path, body).then((r) => r.data);

export function problemText(p) {
  return `${p.file}: ${p.key}: ${p.rule}`;
}

// -- the status stream -------------------------------------------------------------------
const RECONNECT_S = 1.0;

export class Stream {
  constructor() {
    this.listeners = { status: [], log: [], link: [] };
    this.lastId = "0"; // from the start of the controller's (bounded) event log
    this.status = null;
  }
  on(kind, fn) { this.listeners[kind].push(fn); return () => this.off(kind, fn); }
  off(kind, fn) { this.listeners[kind] = this.listeners[kind].filter((f) => f !== fn); }
  emit(kind, data) { for (const f of this.listeners[kind]) { try { f(data); } catch (e) { console.error(e); } } }

  async run() {
    for (;;) {
      try {
        const r = await fetch("/api/events", { headers: { ...authHeaders(), "Last-Event-ID": this.lastId } });
        if (r.status === 401) { await askToken(); continue; }
        if (!r.ok || !r.body) throw new Error(`HTTP ${r.status}`);
        this.emit("link", true);
        await this.read(r.body.getReader());
      } catch (e) {
        console.warn("status stream:", e);
      }
      this.emit("link", false);
      await new Promise((res) => setTimeout(res, RECONNECT_S * 1000));
    }
  }

  async read(reader) {
    const decoder = new TextDecoder();
    let buf = "";
    for (;;) {
      const { value, done } = await reader.read();
      if (done) return;
      buf += decoder.decode(value, { stream: true });
      let cut;
      while ((cut = buf.search(/\r?\n\r?\n/)) >= 0) {
        const block = buf.slice(0, cut);
        buf = buf.slice(cut).replace(/^\r?\n\r?\n/, "");
        this.dispatch(block);
      }
    }
  }

  dispatch(block) {
    let event = "message", id = null;
    const data = [];
    for (const line of block.split(/\r?\n/)) {
      if (!line || line.startsWith(":")) continue;
      const i = line.indexOf(":");
      const field = i < 0 ? line : line.slice(0, i);
      const value = i < 0 ? "" : line.slice(i + 1).replace(/^ /, "");
      if (field === "event") event = value;
      else if (field === "data") data.push(value);
      else if (field === "id") id = value;
    }
    if (!data.length) return;
    if (id !== null) this.lastId = id;
    const parsed = JSON.parse(data.join("\n"));
    if (event === "status") this.status = parsed;
    if (event === "status" || event === "log") this.emit(event, parsed);
  }
}
