/* Workcell Twin console: where an insertion's cycle went, as a stacked bar.
 *
 * The cycle's split (`cycle_s` of an insertion's report, or a campaign row's
 * means) has the gripper's lane, which spans the whole cycle (localization of
 * the peg in passing, pick/place/transport, waiting for the sniffer), and the
 * sniffer's lane (sniffing the hole), which runs beside it: the two do not
 * add up, so they are drawn as two lanes on one time axis, not one stack. */
(() => {
  "use strict";

  const PARTS = [
    { key: "localization", lane: 0, color: "#1f6fd1", label: "peg localization" },
    { key: "transport", lane: 0, color: "#8fb4e6", label: "pick, place, transport" },
    { key: "wait", lane: 0, color: "#e39a16", label: "gripper waits for the sniffer" },
    { key: "sniffing", lane: 1, color: "#18a050", label: "sniffing the hole (sniffer)" },
  ];
  const num = (v) => (typeof v === "number" && Number.isFinite(v) ? v : 0);

  function bar(c, width = 170) {
    if (!c || !num(c.total)) return "–";
    const total = Math.max(num(c.total), num(c.sniffing));
    const k = (width - 2) / total, h = 9;
    const x = [1, 1];
    let out = `<svg data-testid="cycle-split" xmlns="http://www.w3.org/2000/svg" width="${width}" height="${2 * h + 3}" ` +
      `viewBox="0 0 ${width} ${2 * h + 3}" role="img" aria-label="cycle split">`;
    for (const p of PARTS) {
      const v = num(c[p.key]);
      if (v <= 0) continue;
      const w = v * k;
      out += `<rect data-part="${p.key}" x="${x[p.lane].toFixed(1)}" y="${1 + p.lane * (h + 1)}" width="${w.toFixed(1)}" ` +
        `height="${h}" fill="${p.color}"><title>${p.label}: ${v.toFixed(2)} s</title></rect>`;
      x[p.lane] += w;
    }
    return `${out}</svg>`;
  }

  function legend() {
    return `gripper lane: ${PARTS.filter((p) => p.lane === 0).map(sw).join(" ")} · sniffer lane: ` +
      `${PARTS.filter((p) => p.lane === 1).map(sw).join(" ")}`;
  }

  function sw(p) {
    return `<span class="sw" style="background:${p.color}"></span>${p.label}`;
  }

  window.WorkcellSplit = { bar, legend };
})();
