/* Workcell Twin console: the jog pads, one per module.
 *
 * WorkcellPads.build(ctx, pad) fills a <div class="pad" data-module="..."> with its keys
 * (a step along +-x, +-y, +-z; the gripper's theta axis by +-1 deg), the step sizes, a speed, a go-to target and a preview
 * line: as a target is typed, or a key hovered, GET /api/modules/{m}/jog/check says
 * where the jog would go and whether an interlock would refuse it (nothing moves).
 * `ctx` is the console's: its state S, T(testid), command(), api(), f2(), renderPose(). */
(() => {
  "use strict";

  const STEPS = [0.01, 0.1, 1, 10];

  function build(ctx, pad) {
    const { S, T, say, command, api, f2, renderPose } = ctx;

    function buildPad(pad) {
      const m = pad.dataset.module;
      const key = (axis, sign, label, col, row) =>
        `<button data-motion data-testid="jog-${m}-${axis}${sign}" data-axis="${axis}" data-sign="${sign}" style="grid-column:${col};grid-row:${row}" title="${axis} ${sign} one step">${label}</button>`;
      pad.innerHTML = `<h4>${m} <span data-testid="jog-${m}-pos">–</span></h4>` +
        `<div class="keys">${key("y", "+", "+Y", 2, 1)}${key("x", "-", "−X", 1, 2)}${key("x", "+", "+X", 3, 2)}${key("y", "-", "−Y", 2, 3)}` +
        `${key("z", "+", "+Z", 5, 1)}${key("z", "-", "−Z", 5, 3)}` +
        (m === "gripper" ? ["+", "-"].map((sg, i) => `<button data-motion data-testid="jog-${m}-theta${sg}" data-theta="${sg}" ` +
          `style="grid-column:7;grid-row:${1 + 2 * i}" title="turn the theta axis ${sg}1 deg (a prismatic part turns with it)">${sg === "+" ? "+θ" : "−θ"}</button>`).join("") : "") +
        `</div>` +
        `<div class="opts"><span class="steps" role="group" aria-label="step">${STEPS.map((s) =>
          `<button data-testid="jog-${m}-step-${s}" data-step="${s}" aria-pressed="${s === S.step[m]}">${s}</button>`).join("")}</span>` +
        `<label>mm · speed <input type="number" data-testid="jog-${m}-speed" min="0.01" step="any" placeholder="max"> mm/s</label></div>` +
        `<div class="goto"><label>go to</label>${["x", "y", "z"].map((k) =>
          `<input type="number" step="any" data-testid="jog-${m}-goto-${k}" placeholder="${k} mm">`).join("")}` +
        `<button data-motion data-testid="jog-${m}-go">Go</button></div>` +
        `<div class="preview" data-testid="jog-${m}-preview"></div>`;
      pad.querySelectorAll("[data-step]").forEach((b) => {
        b.onclick = () => {
          S.step[m] = Number(b.dataset.step);
          pad.querySelectorAll("[data-step]").forEach((o) => o.setAttribute("aria-pressed", String(o === b)));
        };
      });
      const stepOf = (b) => ({ [`d${b.dataset.axis}_mm`]: (b.dataset.sign === "+" ? 1 : -1) * S.step[m] });
      pad.querySelectorAll("[data-axis]").forEach((b) => {
        b.onclick = () => jog(m, stepOf(b), `Jog ${m} ${b.dataset.axis}${b.dataset.sign}${S.step[m]} mm`);
        b.onmouseenter = () => preview(m, stepOf(b));  // where this key would take the module
        b.onmouseleave = () => preview(m, gotoBody(m));
      });
      pad.querySelectorAll("[data-theta]").forEach((b) => {
        const body = () => ({ dtheta_deg: b.dataset.theta === "+" ? 1 : -1 });
        b.onclick = () => jog(m, body(), `Turn ${m} theta ${b.dataset.theta}1 deg`);
        b.onmouseenter = () => preview(m, body());
        b.onmouseleave = () => preview(m, gotoBody(m));
      });
      for (const k of ["x", "y", "z"]) T(`jog-${m}-goto-${k}`).addEventListener("input", () => preview(m, gotoBody(m)));
      T(`jog-${m}-go`).onclick = () => {
        const body = gotoBody(m);
        if (!Object.keys(body).length) { say("error", `Go to (${m})`, "type at least one coordinate (x, y or z in mm)", T(`jog-${m}-go`)); return; }
        jog(m, body, `Move ${m} to ${Object.entries(body).map(([k, v]) => `${k[0]} ${v}`).join(", ")}`);
      };
    }

    function gotoBody(m) {
      const body = {};
      for (const k of ["x", "y", "z"]) {
        const v = T(`jog-${m}-goto-${k}`).value;
        if (v !== "") body[`${k}_mm`] = Number(v);
      }
      return body;
    }

    // ask the server's interlocks about a jog before it is sent (GET .../jog/check: nothing moves)
    const previewTimers = {}, asked = {};
    function preview(m, body) {
      clearTimeout(previewTimers[m]);
      const ask = (asked[m] = (asked[m] || 0) + 1); // a late answer to an older question is dropped
      const el = T(`jog-${m}-preview`);
      if (!Object.keys(body).length || S.estop) { el.textContent = ""; el.dataset.state = ""; return; }
      previewTimers[m] = setTimeout(async () => {
        const q = new URLSearchParams(Object.entries(body).map(([k, v]) => [k, String(v)]));
        try {
          const { data } = await api("GET", `/api/modules/${m}/jog/check?${q}`);
          if (ask !== asked[m]) return;
          const t = data.target_mm;
          el.dataset.state = data.allowed ? "ok" : "refused";
          const th = data.target_theta_deg == null ? "" : ` θ ${f2(data.target_theta_deg)}°`;
          el.textContent = `→ ${f2(t.x)}, ${f2(t.y)}, ${f2(t.z)} mm${th}: ` +
            (data.allowed ? "clear" : `an interlock would refuse it: ${data.reason}`);
        } catch (err) {
          if (ask !== asked[m]) return;
          el.dataset.state = "unknown";
          el.textContent = err.problem ? `(${err.problem.title}: ${err.problem.detail})` : "";
        }
      }, 200);
    }

    async function jog(m, body, label) {
      const speed = T(`jog-${m}-speed`).value;
      if (speed !== "" && body.dtheta_deg == null) body.speed_mm_s = Number(speed);
      const pose = await command(label, "POST", `/api/modules/${m}/jog`, body, T(`jog-${m}`));
      if (pose && pose.reported_mm) renderPose(m, pose);
      preview(m, gotoBody(m)); // from where it is now
    }

    buildPad(pad);
  }

  window.WorkcellPads = { build };
})();
