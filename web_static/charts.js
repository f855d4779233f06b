/* Workcell Twin console: the charts, drawn with uPlot (web_static/vendor/uplot, 1.6.32, MIT).
 *
 * Every chart has labelled axes in µm (or s), zooms by dragging a box (double-click
 * resets), and a CSV button that downloads exactly what it shows:
 *   scatter(el, shots, clearance, margin)   each insertion's true miss, peg axis minus hole axis
 *   histogram(el, title, values, ref)       radial errors of one estimate, with a reference line
 *   campaign(el, rows)                      p95 and mean error of each estimate, per Table 1 row,
 *                                           beside each row's insertion margin
 *   closeup(el, rep, magnify)               a hole's sniff: the path, its edge points P0, P1, ..., the
 *                                           fitted and the true circle, centred on the truth,
 *                                           and the fitted centre's 1-sigma ellipse (own fit)
 * uPlot draws series over an ascending x; circles, paths and reference lines are drawn
 * in its `draw` hook at the chart's own scale (valToPos), so they zoom with it. */
(() => {
  "use strict";

  const U = window.uPlot;
  const C = { blue: "#1f6fd1", green: "#18a050", red: "#d42a2a", amber: "#e39a16", grey: "#8a93a3", ink: "#1d2330",
    purple: "#b0309a" };
  const ROWS = ["#1f6fd1", "#e39a16", "#18a050", "#9b59b6", "#d42a2a", "#00a2c7"];
  const UM = "µm";
  const f2 = (v) => (v == null || Number.isNaN(v) ? "" : Number(v).toFixed(2));
  const charts = new WeakMap();

  // ---- plumbing ----------------------------------------------------------------------------
  function mount(el, opts, data, csv) {
    const old = charts.get(el);
    if (old) old.destroy();
    el.innerHTML = "";
    const u = new U(opts, data, el);
    charts.set(el, u);
    el.dataset.points = String(data.slice(1).reduce((n, s) => n + s.filter((v) => v != null).length, 0));
    el.dataset.axes = (opts.axes || []).map((a) => a.label).join(" | "); // (drawn on the canvas: said here too)
    el.setAttribute("aria-label", `${opts.title || csv.name.replace(/\.csv$/, "")}: ${el.dataset.axes}`);
    const b = document.createElement("button");
    b.className = "small csv";
    b.dataset.testid = "csv";
    b.textContent = "CSV";
    b.title = "download what this chart shows";
    b.onclick = () => download(csv.name, [csv.header, ...csv.rows].map((r) => r.join(",")).join("\n") + "\n");
    el.appendChild(b);
    return u;
  }

  function download(name, text) {
    const a = document.createElement("a");
    a.href = URL.createObjectURL(new Blob([text], { type: "text/csv" }));
    a.download = name;
    document.body.appendChild(a);
    a.click();
    setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 0);
  }

  const zoom2d = { drag: { x: true, y: true, uni: 20 }, points: { show: false } };
  const axis = (label, extra = {}) => ({ label, labelSize: 18, size: 44, stroke: C.ink, grid: { stroke: "#eef0f4" },
    ticks: { stroke: "#d9dee7" }, ...extra });

  function circle(u, cx, cy, r, stroke, dash = []) {
    const ctx = u.ctx;
    const x = u.valToPos(cx, "x", true), y = u.valToPos(cy, "y", true);
    const rx = Math.abs(u.valToPos(cx + r, "x", true) - x), ry = Math.abs(u.valToPos(cy + r, "y", true) - y);
    ctx.save();
    ctx.strokeStyle = stroke; ctx.lineWidth = 1.5 * devicePixelRatio; ctx.setLineDash(dash.map((d) => d * devicePixelRatio));
    ctx.beginPath(); ctx.ellipse(x, y, rx, ry, 0, 0, 2 * Math.PI); ctx.stroke();
    ctx.restore();
  }

  // an ellipse in data units (semi-axes a, b; a's angle from x in degrees), as a polyline
  function ellipse(u, cx, cy, a, b, angleDeg, stroke) {
    const t = (angleDeg * Math.PI) / 180, c = Math.cos(t), s = Math.sin(t);
    const pts = Array.from({ length: 65 }, (_, i) => {
      const w = (i / 64) * 2 * Math.PI, x = a * Math.cos(w), y = b * Math.sin(w);
      return [cx + c * x - s * y, cy + s * x + c * y];
    });
    polyline(u, pts, stroke, 2);
  }

  function polyline(u, pts, stroke, width = 1) {
    if (pts.length < 2) return;
    const ctx = u.ctx;
    ctx.save();
    ctx.strokeStyle = stroke; ctx.lineWidth = width * devicePixelRatio;
    ctx.beginPath();
    pts.forEach(([x, y], i) => {
      const px = u.valToPos(x, "x", true), py = u.valToPos(y, "y", true);
      if (i) ctx.lineTo(px, py); else ctx.moveTo(px, py);
    });
    ctx.stroke();
    ctx.restore();
  }

  function text(u, s, x, y, color, align = "left") {
    const ctx = u.ctx;
    ctx.save();
    ctx.fillStyle = color; ctx.font = `${11 * devicePixelRatio}px system-ui, sans-serif`; ctx.textAlign = align;
    ctx.fillText(s, x, y);
    ctx.restore();
  }

  // a dashed reference line at v on the "x" or "y" scale, across the plot, with its label
  function rule(u, scale, v, stroke, label) {
    const ctx = u.ctx, d = devicePixelRatio, at = u.valToPos(v, scale, true);
    const { left, top, width, height } = u.bbox;
    ctx.save();
    ctx.strokeStyle = stroke; ctx.setLineDash([5 * d, 3 * d]); ctx.lineWidth = d;
    ctx.beginPath();
    if (scale === "y") { ctx.moveTo(left, at); ctx.lineTo(left + width, at); } else { ctx.moveTo(at, top); ctx.lineTo(at, top + height); }
    ctx.stroke();
    ctx.restore();
    if (!label) return;
    if (scale === "y") text(u, label, left + width - 4 * d, at - 4 * d, stroke, "right");
    else text(u, label, at + 4 * d, top + 12 * d, stroke);
  }

  // a chart's x values must ascend: points sorted by x, each series null where not its own
  function byX(points, groups) {
    const p = points.slice().sort((a, b) => a.x - b.x);
    return [p.map((q) => q.x), ...groups.map((g) => p.map((q) => (g(q) ? q.y : null)))];
  }

  const dots = (label, color, size = 7) => ({ label, stroke: color, fill: color, paths: () => null,
    points: { show: true, size, fill: color, stroke: color }, value: (u, v) => (v == null ? "–" : `${f2(v)} ${UM}`) });

  // ---- the charts ----------------------------------------------------------------------------
  function scatter(el, shots, clearance, margin) {
    const r = clearance / 2;
    let R = Math.max(r * 1.3, margin * 1.15);
    for (const s of shots) R = Math.max(R, 1.15 * Math.hypot(s.x, s.y));
    const size = Math.max(220, Math.min(el.clientWidth || 300, 340));
    const data = shots.length ? byX(shots, [(s) => s.inserted, (s) => !s.inserted]) : [[0], [null], [null]];
    return mount(el, {
      width: size, height: size, cursor: zoom2d, legend: { show: true },
      scales: { x: { time: false, range: [-R, R] }, y: { range: [-R, R] } },
      axes: [axis(`x miss (${UM})`), axis(`y miss (${UM})`)],
      series: [{ label: "x", value: (u, v) => (v == null ? "–" : `${f2(v)} ${UM}`) }, dots("inserted", C.green), dots("missed", C.red)],
      hooks: { draw: [(u) => {
        circle(u, 0, 0, r, C.blue);
        if (Math.abs(margin - r) > 1e-6) circle(u, 0, 0, margin, C.blue, [4, 3]);
        text(u, `clearance ${clearance} ${UM} (radius ${f2(r)})${Math.abs(margin - r) > 1e-6 ? `; dashed: inserts within ${f2(margin)} ${UM}` : ""}`,
          u.bbox.left + 4 * devicePixelRatio, u.bbox.top + 12 * devicePixelRatio, C.blue);
      }] },
    }, data, { name: "insertion-misses.csv", header: ["n", "hole", "x_um", "y_um", "inserted"],
      rows: shots.map((s, i) => [i + 1, s.hole, s.x, s.y, s.inserted]) });
  }

  function histogram(el, title, values, ref) {
    const bins = 10;
    const hi = Math.max(...values, ref || 0, 1e-9) * 1.05;
    const w = hi / bins;
    const centres = Array.from({ length: bins }, (_, i) => (i + 0.5) * w);
    const counts = new Array(bins).fill(0);
    for (const v of values) counts[Math.min(bins - 1, Math.floor(v / w))] += 1;
    const width = Math.max(150, Math.min((el.clientWidth || 200) - 2, 300));
    return mount(el, {
      width, height: 150, title, cursor: zoom2d, legend: { show: false },
      scales: { x: { time: false, range: [0, hi] }, y: { range: (u, lo, top) => [0, Math.max(1, top)] } },
      axes: [axis(`radial error (${UM})`, { size: 34 }), axis("count", { size: 34 })],
      series: [{}, { label: "count", stroke: C.blue, fill: "rgba(31,111,209,0.45)", paths: U.paths.bars({ size: [0.92, 60] }),
        points: { show: false } }],
      hooks: { draw: [(u) => { if (ref) rule(u, "x", ref, C.red, `${f2(ref)} ${UM}`); }] },
    }, [centres, counts], { name: `${title.replace(/\W+/g, "-")}.csv`, header: ["radial_error_um"],
      rows: values.map((v) => [v]) });
  }

  const KINDS = ["sniffer", "hole", "peg", "insertion"];

  function campaign(el, rows) {
    const margins = [...new Set(rows.map((r) => r.margin_um).filter((v) => typeof v === "number"))];
    const x = KINDS.map((_, i) => i);
    const series = [{ label: "estimate", value: (u, v) => KINDS[v] || "" }];
    const data = [x];
    rows.forEach((r, i) => {
      const col = ROWS[i % ROWS.length];
      series.push({ label: `${r.label} p95`, stroke: col, width: 2, points: { show: true, size: 8, fill: col },
        value: (u, v) => (v == null ? "–" : `${f2(v)} ${UM}`) });
      data.push(KINDS.map((k) => (r.error_um && r.error_um[k] ? r.error_um[k].p95 : null)));
      series.push({ label: `${r.label} mean`, stroke: col, dash: [4, 3], width: 1, points: { show: true, size: 5 },
        value: (u, v) => (v == null ? "–" : `${f2(v)} ${UM}`) });
      data.push(KINDS.map((k) => (r.error_um && r.error_um[k] ? r.error_um[k].mean : null)));
    });
    const csvRows = [];
    for (const r of rows) for (const k of KINDS) {
      const e = (r.error_um || {})[k];
      if (e) csvRows.push([JSON.stringify(r.label), k, e.mean, e.p95, e.max]);
    }
    return mount(el, {
      width: Math.max(420, Math.min(el.clientWidth || 900, 1100)), height: 230, cursor: zoom2d,
      scales: { x: { time: false, range: [-0.3, 3.3] }, y: { range: (u, lo, hi) => [0, Math.max(hi, ...margins, 0) * 1.1] } },
      axes: [axis("estimate", { values: (u, splits) => splits.map((v) => (Number.isInteger(v) ? KINDS[v] || "" : "")),
        splits: () => x }), axis(`radial error (${UM})`)],
      series,
      hooks: { draw: [(u) => margins.forEach((m) => rule(u, "y", m, C.red, `insertion margin ${f2(m)} ${UM}` +
        (margins.length > 1 ? ` (${rows.filter((r) => r.margin_um === m).map((r) => r.label).join(", ")})` : "")))] },
    }, data, { name: "campaign-errors.csv", header: ["row", "estimate", "mean_um", "p95_um", "max_um"], rows: csvRows });
  }

  // a hole's sniff in µm from its true centre: the strategy's frame (the sniffer's reported
  // positions), where the fitted circle and the truth's place are both known
  function closeup(el, rep, magnify = 1) {
    const t = rep.truth, e = rep.estimate;
    const um = (p) => [(p[0] - t.x_mm) * 1e3, (p[1] - t.y_mm) * 1e3];
    const path = (rep.path_mm || []).map(um);
    const edges = (rep.edges_mm || []).map((p) => um([p.x_mm, p.y_mm]));
    // a round hole: its true and fitted circles; a prism's: none drawn (its walls are the edge points')
    const round = !!rep.diameter;
    const far = Math.max(1, ...edges.map(([x, y]) => Math.hypot(x, y)));
    const rTrue = round ? (rep.diameter.truth_mm / 2) * 1e3 : far, rFit = round ? (rep.diameter.estimate_mm / 2) * 1e3 : far;
    const err = um([e.x_mm, e.y_mm]);
    const el_ = rep.ellipse_um && rep.sigma_um ? rep.ellipse_um : null; // the centre's 1-sigma ellipse, µm
    const shown = [err[0] * magnify, err[1] * magnify]; // the fitted centre's offset, magnified
    let R = Math.max(rTrue, rFit) * 1.25;
    for (const p of path) R = Math.max(R, Math.abs(p[0]), Math.abs(p[1]));
    R = Math.min(R * 1.05, rTrue * 2.2);
    const pts = edges.map(([x, y], i) => ({ x, y, i }));
    const size = Math.max(240, Math.min(el.clientWidth || 320, 360));
    const bar = Math.pow(10, Math.floor(Math.log10(R))); // a scale bar of 10^k µm
    return mount(el, {
      width: size, height: size, cursor: zoom2d,
      scales: { x: { time: false, range: [-R, R] }, y: { range: [-R, R] } },
      axes: [axis(`x from the true centre (${UM})`), axis(`y (${UM})`)],
      series: [{ label: "x", value: (u, v) => (v == null ? "–" : `${f2(v)} ${UM}`) }, dots(`edge points P0-P${Math.max(0, pts.length - 1)}`, C.amber, 9)],
      hooks: { draw: [(u) => {
        polyline(u, path, "rgba(24,160,80,0.8)", 1);
        if (round) {
          circle(u, 0, 0, rTrue, C.ink);
          circle(u, shown[0], shown[1], rFit, C.blue, [5, 3]);
        }
        polyline(u, [[0, 0], shown], C.red, 2);
        if (el_) ellipse(u, shown[0], shown[1], el_.major * magnify, el_.minor * magnify, el_.angle_deg, C.purple);
        pts.forEach((p) => text(u, `P${p.i}`, u.valToPos(p.x, "x", true) + 5 * devicePixelRatio,
          u.valToPos(p.y, "y", true) - 5 * devicePixelRatio, C.amber));
        const x0 = u.bbox.left + 10 * devicePixelRatio, y0 = u.bbox.top + u.bbox.height - 12 * devicePixelRatio;
        const len = Math.abs(u.valToPos(bar, "x", true) - u.valToPos(0, "x", true));
        const ctx = u.ctx;
        ctx.save(); ctx.strokeStyle = C.ink; ctx.lineWidth = 3 * devicePixelRatio;
        ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x0 + len, y0); ctx.stroke(); ctx.restore();
        text(u, `${bar} ${UM}`, x0, y0 - 6 * devicePixelRatio, C.ink);
        text(u, `black: true hole · blue dashed: fitted${magnify > 1 ? ` (its offset ×${magnify})` : ""} · ` +
          `red: error ${f2(Math.hypot(...err))} ${UM}`, u.bbox.left + 4 * devicePixelRatio, u.bbox.top + 12 * devicePixelRatio, C.ink);
        if (el_) text(u, `purple: 1σ of the fitted centre, from its own fit (σ ${f2(rep.sigma_um.radial)} ${UM}` +
          `${magnify > 1 ? `, ×${magnify}` : ""})`, u.bbox.left + 4 * devicePixelRatio, u.bbox.top + 26 * devicePixelRatio, C.purple);
      }] },
    }, pts.length ? byX(pts, [() => true]) : [[0], [null]], { name: `hole-${rep.hole}-closeup.csv`,
      header: ["what", "x_um", "y_um"], rows: [...edges.map((p, i) => [`P${i}`, p[0], p[1]]), ["fitted_centre", err[0], err[1]],
        ...(rep.sigma_um ? [["sigma_centre", rep.sigma_um.x, rep.sigma_um.y]] : []),
        ["true_centre", 0, 0], ["fitted_radius", rFit, ""], ["true_radius", rTrue, ""], ...path.map((p) => ["path", p[0], p[1]])] });
  }

  window.WorkcellCharts = { scatter, histogram, campaign, closeup };
})();
