/* Workcell Twin console: the alarm list and the notes beside fields.
 *
 * WorkcellAlarms.say(severity, title, detail, {near}) adds an entry to a fixed
 * alarm bar at the foot of the window (it never moves the layout): time,
 * severity, text and an Acknowledge button. Errors stay until acknowledged;
 * info and ok entries acknowledge themselves after 8 s. The bar shows the
 * newest unacknowledged entries; "History" opens every entry of this tab (the
 * last 200), acknowledged or not. With `near` (an element), the text is also
 * written beside that control (data-testid="field-note"), until the control
 * succeeds (`clearNear`) or is used again. */
(() => {
  "use strict";

  const SHOWN = 3, KEEP = 200, AUTO_ACK_MS = 8000;
  const SEVERITY = { error: "error", warn: "warning", info: "info", ok: "ok" };
  const { esc } = window.WorkcellApi; // api.js
  const A = { entries: [], seq: 0, open: false };

  function bar() { return document.querySelector('[data-testid="alarms"]'); }

  function render() {
    const root = bar();
    if (!root) return;
    const live = A.entries.filter((e) => !e.acked);
    const shown = A.open ? A.entries : live.slice(0, SHOWN);
    root.dataset.open = String(A.open);
    root.dataset.count = String(live.length);
    root.querySelector('[data-testid="alarm-count"]').textContent =
      live.length ? `${live.length} unacknowledged` : "no unacknowledged alarms";
    root.querySelector('[data-testid="alarm-history"]').textContent = A.open ? "Hide history" : `History (${A.entries.length})`;
    root.querySelector('[data-testid="alarm-ack-all"]').disabled = !live.length;
    const more = A.open ? 0 : Math.max(0, live.length - SHOWN);
    root.querySelector(".alarm-rows").innerHTML = shown.map((e) =>
      `<li data-testid="message" data-kind="${e.kind}" data-acked="${e.acked}" data-id="${e.id}" class="alarm-row ${e.kind}">` +
      `<span class="when">${e.when}</span><span class="sev">${SEVERITY[e.kind] || e.kind}</span>` +
      `<b>${esc(e.title)}</b><span class="detail">${esc(e.detail)}</span>` +
      (e.acked ? `<span class="acked">acknowledged</span>` : `<button data-testid="alarm-ack" data-id="${e.id}">Acknowledge</button>`) +
      `</li>`).join("") + (more ? `<li class="more">+${more} more: History</li>` : "");
  }

  function ack(id) {
    for (const e of A.entries) if (id === undefined || e.id === id) e.acked = true;
    render();
  }

  function say(kind, title, detail = "", opts = {}) {
    const e = { id: ++A.seq, kind, title, detail: detail || "", when: new Date().toLocaleTimeString(), acked: false };
    A.entries.unshift(e);
    A.entries.length = Math.min(A.entries.length, KEEP);
    if (kind === "info" || kind === "ok") setTimeout(() => { e.acked = true; render(); }, AUTO_ACK_MS);
    if (opts.near) note(opts.near, kind, detail ? `${title}: ${detail}` : title);
    render();
    return e;
  }

  // a note beside a control: one per control, replaced by the next
  function note(el, kind, text) {
    const host = el.closest(".op, .pad, .field") || el.parentElement;
    let n = host.querySelector(':scope > [data-testid="field-note"]');
    if (!n) {
      n = document.createElement("div");
      n.dataset.testid = "field-note";
      host.appendChild(n);
    }
    n.className = `field-note ${kind}`;
    n.textContent = text;
  }

  function clearNear(el) {
    const host = el && (el.closest(".op, .pad, .field") || el.parentElement);
    const n = host && host.querySelector(':scope > [data-testid="field-note"]');
    if (n) n.remove();
  }

  function build() {
    const root = bar();
    root.innerHTML = `<div class="alarm-head"><b>Alarms</b> <span data-testid="alarm-count"></span>` +
      `<button class="small" data-testid="alarm-ack-all">Acknowledge all</button>` +
      `<button class="small" data-testid="alarm-history">History</button></div><ol class="alarm-rows"></ol>`;
    root.addEventListener("click", (ev) => {
      const b = ev.target.closest("button");
      if (!b) return;
      if (b.dataset.testid === "alarm-ack") ack(Number(b.dataset.id));
      else if (b.dataset.testid === "alarm-ack-all") ack();
      else if (b.dataset.testid === "alarm-history") { A.open = !A.open; render(); }
    });
    render();
  }

  window.WorkcellAlarms = { say, clearNear, build };
})();
