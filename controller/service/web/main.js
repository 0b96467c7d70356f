// The HMI's entry: one status stream for every page, a hash router (#/machine, #/jobs,
// #/jobs/NAME, #/records, #/records/NAME) and the operator prompt, which comes up on any
// page.
import { get, Stream } from "./core.js";
import { mountMachine } from "./machine.js";
import { mountJobs } from "./jobs.js";
import { mountRecords } from "./records.js";
import { watchPrompt } from "./prompt.js";

const stream = new Stream();
const ctx = { stream, machine: null };
let unmount = () => {};

function route() {
  const [page, ...rest] = (location.hash.replace(/^#\/?/, "") || "machine").split("/");
  const arg = rest.length ? decodeURIComponent(rest.join("/")) : null;
  for (const a of document.querySelectorAll("nav a")) a.classList.toggle("here", a.dataset.page === page);
  unmount();
  const root = document.getElementById("page");
  root.replaceChildren();
  const mount = { machine: mountMachine, jobs: mountJobs, records: mountRecords }[page] || mountMachine;
  unmount = mount(root, ctx, arg) || (() => {});
  document.body.dataset.page = page;
}

async function start() {
  stream.on("link", (up) => {
    const b = document.getElementById("link");
    b.textContent = up ? "online" : "offline";
    b.className = `badge ${up ? "ok" : "off"}`;
  });
  ctx.machine = await get("/api/machine");
  document.getElementById("machine-name").textContent = ctx.machine.name;
  watchPrompt(stream);
  stream.run();
  window.addEventListener("hashchange", route);
  route();
}

start();
