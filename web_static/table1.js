/* Workcell Twin console: Table 1, a campaign's rows beside the paper's figures.
 *
 * WorkcellTable1.render(ctx, result) fills the table and its chart from a campaign's
 * result (GET /api/jobs/{id}); a row whose 95% interval misses the paper's figure is
 * marked. WorkcellTable1.parseSet(text) reads the form's overrides, "key=value, ...",
 * into the `set` of POST /api/campaigns (numbers, booleans and JSON values typed). */
(() => {
  "use strict";

  function parseSet(text) {
    const out = {};
    for (const part of text.split(/[,;\n]+/)) {
      const s = part.trim();
      if (!s) continue;
      const i = s.indexOf("=");
      if (i < 1) throw new Error(`"${s}" is not key=value`);
      const key = s.slice(0, i).trim(), raw = s.slice(i + 1).trim();
      let v = raw;
      if (/^(true|false)$/i.test(raw)) v = raw.toLowerCase() === "true";
      else if (raw !== "" && !Number.isNaN(Number(raw))) v = Number(raw);
      else if (/^[[{"]/.test(raw)) { try { v = JSON.parse(raw); } catch { v = raw; } }
      out[key] = v;
    }
    return out;
  }

  function render(ctx, result) {
    const { T, esc, f2 } = ctx;
    const rows = result.rows || [];
    T("table1").tBodies[0].innerHTML = rows.map((r) => {
      const p = r.paper;
      const ci = r.success_rate_ci95 ? `${(100 * r.success_rate_ci95[0]).toFixed(1)}–${(100 * r.success_rate_ci95[1]).toFixed(1)}%` : "–";
      const ins = (r.error_um && r.error_um.insertion) || {};
      const paperRate = p && p.attempted ? p.successful / p.attempted : null;
      const outside = paperRate != null && r.success_rate_ci95 && (paperRate < r.success_rate_ci95[0] || paperRate > r.success_rate_ci95[1]);
      const mark = outside ? ` class="disagrees" title="the paper's ${(100 * paperRate).toFixed(0)}% lies outside the twin's 95% interval"` : "";
      return `<tr data-testid="table1-row" data-agrees="${!outside}"${mark}><td>${outside ? "⚠ " : ""}${esc(r.label)}</td><td>${r.clearance_um}</td><td>${r.chamfer ? "yes" : "no"}</td>` +
        `<td>${r.successful} / ${r.attempted}</td><td>${(100 * r.success_rate).toFixed(1)}%</td><td>${ci}</td>` +
        `<td>${p ? `${p.successful} / ${p.attempted}` : "–"}</td><td>${p && p.attempted ? `${((100 * p.successful) / p.attempted).toFixed(0)}%` : "–"}</td>` +
        `<td>${f2(ins.mean)}</td><td>${f2(ins.p95)}</td><td>${f2(ins.max)}</td><td>${r.cycle_s ? f2(r.cycle_s.total) : "–"}</td></tr>`;
    }).join("") || `<tr class="empty"><td colspan="12">the campaign returned no rows</td></tr>`;
    window.WorkcellCharts.campaign(T("campaign-errors"), rows);
  }

  window.WorkcellTable1 = { render, parseSet };
})();
