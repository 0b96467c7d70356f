// The operator prompt as a modal dialog: it opens when the status carries a prompt (the
// machine waits in state "awaiting"; nothing moves until confirmed) and closes when the
// prompt has gone.  Confirm sends POST /api/confirm with the prompt's id.
import { el, fmt, post } from "./core.js";

export function watchPrompt(stream) {
  const dlg = document.getElementById("prompt-dialog");
  const button = document.getElementById("prompt-confirm");
  const error = document.getElementById("prompt-error");
  let shown = null;
  dlg.addEventListener("cancel", (e) => e.preventDefault()); // Esc does not dismiss a prompt

  button.addEventListener("click", async () => {
    if (!shown) return;
    button.disabled = true;
    error.textContent = "";
    try {
      await post("/api/confirm", { id: shown });
    } catch (e) {
      error.textContent = e.message;
      button.disabled = false;
    }
  });

  stream.on("status", (st) => {
    const p = st.state === "awaiting" ? st.prompt : null;
    if (!p) {
      if (dlg.open) dlg.close();
      shown = null;
      return;
    }
    if (p.id === shown) return;
    shown = p.id;
    dlg.dataset.kind = p.kind;
    document.getElementById("prompt-title").textContent = `Operator prompt: ${p.kind.replace(/_/g, " ")}`;
    document.getElementById("prompt-text").textContent = p.text;
    document.getElementById("prompt-values").replaceChildren(el("tbody", {},
      Object.entries(p.values || {}).map(([k, v]) => el("tr", {}, el("th", { text: k }), el("td", { text: fmt(v, 3) })))));
    error.textContent = "";
    button.disabled = false;
    if (!dlg.open) dlg.showModal();
    button.focus();
  });
}
