/* Workcell Twin console: the playback panel (recorded sessions, played back like a video).
 *
 * Its own section of the console (index.html: <section data-testid="playback-panel">),
 * its own script: it builds its DOM inside that section and talks only to the API:
 * GET /api/sessions, POST /api/playback {session, speed, start_s, loop}, the controls
 * /api/playback/{pause,resume,seek,step,speed,loop,stop}, GET /api/playback (the state at
 * the playhead: recorded poses, beams, estimates, results, event log) and
 * GET /api/playback/timeline (event markers for the scrubber). The recording plays in a
 * 3D view of its own (a second viewer); the live cell is never touched. */
(() => {
  "use strict";

  const root = document.querySelector('[data-testid="playback-panel"]');
  if (!root) return;
  const SPEEDS = [[0.125, "1/8×"], [0.25, "1/4×"], [0.5, "1/2×"], [1, "1×"], [2, "2×"], [4, "4×"], [8, "8×"]];
  const { esc } = window.WorkcellApi; // api.js
  const f3 = (v) => (v == null || Number.isNaN(Number(v)) ? "–" : Number(v).toFixed(3));
  const f2 = (v) => (v == null || Number.isNaN(Number(v)) ? "–" : Number(v).toFixed(2));
  const P = { state: null, timeline: null, dragging: false, timer: null, epoch: 0, chain: Promise.resolve(), viewer: null };

  root.innerHTML = `
    <h2>Playback <small>recorded sessions, replayed in a 3D view of their own; the live cell is not touched</small></h2>
    <div class="pb-row">
      <label>session <select data-testid="pb-session"><option value="">(no recordings)</option></select></label>
      <button data-testid="pb-refresh" title="List the recordings again">↻</button>
      <button data-testid="pb-load" class="primary">Load &amp; play</button>
      <span class="pb-info" data-testid="pb-session-info"></span>
      <a data-testid="pb-export-mcap" class="pb-link" hidden>MCAP</a>
      <a data-testid="pb-export-html" class="pb-link" hidden>viser page</a>
    </div>
    <div class="pb-row pb-controls">
      <button data-testid="pb-step-back" title="Back to the previous event">◀ prev</button>
      <button data-testid="pb-play" title="Play / pause">▶ Play</button>
      <button data-testid="pb-step" title="On to the next event">next ▶</button>
      <label>speed <select data-testid="pb-speed">${SPEEDS.map(([v, t]) => `<option value="${v}"${v === 1 ? " selected" : ""}>${t}</option>`).join("")}</select></label>
      <label><input type="checkbox" data-testid="pb-loop"> loop</label>
      <button data-testid="pb-stop" title="End the playback">■ Stop</button>
      <span class="pb-clock"><b data-testid="pb-time">–</b> / <span data-testid="pb-duration">–</span> s</span>
      <span class="pb-status" data-testid="pb-status" data-state="stopped">stopped</span>
    </div>
    <div class="pb-timeline" data-testid="pb-timeline">
      <div class="pb-markers" data-testid="pb-markers"></div>
      <input type="range" data-testid="pb-scrubber" min="0" max="1" step="0.001" value="0" disabled>
      <div class="pb-lanes" data-testid="pb-lanes"></div>
    </div>
    <div class="pb-legend" data-testid="pb-legend"></div>
    <div class="pb-legend" data-testid="pb-lane-legend"></div>
    <div class="pb-message" data-testid="pb-message" hidden></div>
    <div class="pb-body">
      <div class="pb-frame"><iframe data-testid="pb-viewer" title="3D view of the recording" src="about:blank"></iframe>
        <div class="pb-note" data-testid="pb-viewer-note">Load a recording to see it here.</div></div>
      <div class="pb-side">
        <table class="pb-poses"><thead><tr><th>module</th><th></th><th>x mm</th><th>y mm</th><th>z mm</th></tr></thead><tbody>
          ${["gripper", "sniffer"].map((m) => `
          <tr><th rowspan="2">${m}</th><td>reported</td>${"xyz".split("").map((k) => `<td data-testid="pb-${m}-reported-${k}">–</td>`).join("")}</tr>
          <tr><td>true</td>${"xyz".split("").map((k) => `<td data-testid="pb-${m}-true-${k}">–</td>`).join("")}</tr>`).join("")}
        </tbody></table>
        <div class="chips">beams ${["M", "N", "P"].map((b) => `<span class="chip beam" data-testid="pb-beam-${b}" data-state="made">${b}</span>`).join("")}
          sniffer <span class="chip" data-testid="pb-sniffer-reading">–</span>
          holds <b data-testid="pb-holding">–</b> · pegs <b data-testid="pb-pegs">–</b></div>
        <div class="pb-now">command: <b data-testid="pb-command">–</b></div>
        <h3>Results as they were</h3>
        <ol class="pb-list" data-testid="pb-insertions"></ol>
        <table class="pb-est" data-testid="pb-estimates"><thead><tr><th>estimate</th><th>radial err µm</th><th>at s</th></tr></thead><tbody></tbody></table>
        <h3>Event log at the playhead</h3>
        <ol class="events pb-log" data-testid="pb-log"></ol>
      </div>
    </div>`;
  const $ = (id) => root.querySelector(`[data-testid="${id}"]`);

  async function api(method, path, body) {  // api.js: the one HTTP helper of both panels
    try {
      return (await window.WorkcellApi.call(method, path, body)).data;
    } catch (err) {
      const p = err.problem;
      throw new Error(p && p.title ? `${p.title}: ${p.detail}` : String(err.message || err));
    }
  }

  function message(text) {
    const el = $("pb-message");
    el.textContent = text || "";
    el.hidden = !text;
  }

  // controls run one after another (none is dropped); a poll that began before one ended is not drawn
  function act(method, path, body) {
    const run = async () => {
      P.epoch += 1;
      try {
        const st = await api(method, path, body);
        message("");
        if (st && "status" in st) render(st);
        return st;
      } catch (err) {
        message(err.message);
        return null;
      } finally {
        P.epoch += 1;
      }
    };
    P.chain = P.chain.then(run, run);
    return P.chain;
  }

  // ---- sessions ------------------------------------------------------------------------------
  async function listSessions(keep) {
    try {
      const data = await api("GET", "/api/sessions?limit=200"); // the newest 200, newest first
      const sel = $("pb-session");
      const want = keep || sel.value;
      const rows = data.sessions.filter((s) => !s.error);
      sel.innerHTML = rows.length ? rows.map((s) => `<option value="${esc(s.id)}">${esc(s.id)} · ${esc(s.scenario)} seed ${s.seed} · ${f2(s.duration_s)} s · ${s.event_count} ev${s.live ? " · recording now" : s.cut ? " · cut" : ""}</option>`).join("")
        : '<option value="">(no recordings)</option>';
      if (want && rows.some((s) => s.id === want)) sel.value = want;
      else if (rows.length) sel.value = rows[0].id;
      showExports();
    } catch (err) {
      message(err.message);
    }
  }

  function showExports() {
    const id = $("pb-session").value;
    for (const [key, fmt] of [["pb-export-mcap", "mcap"], ["pb-export-html", "html"]]) {
      const a = $(key);
      a.hidden = !id;
      if (id) a.href = `/api/sessions/${encodeURIComponent(id)}/export?format=${fmt}`;
    }
  }

  // ---- rendering -----------------------------------------------------------------------------
  // markers closer than this fraction of the timeline are one marker, with their count
  const CLUSTER = 0.006;
  const KINDS = { command: "command", estimate: "estimate", calibration: "estimate", insertion: "insertion",
    insertion_result: "insertion", error: "error", refused: "error", estop: "e-stop", estop_stop: "e-stop",
    reset: "reset", pick: "pick" };

  function clusters(markers, dur) {
    const out = [];
    for (const m of markers) {
      const last = out[out.length - 1];
      if (last && (m.t_s - last.t0) / dur <= CLUSTER) last.items.push(m);
      else out.push({ t0: m.t_s, items: [m] });
    }
    return out;
  }

  function renderMarkers(tl) {
    const box = $("pb-markers");
    const dur = tl.duration_s || 1;
    const groups = clusters(tl.markers, dur);
    box.innerHTML = groups.map((g) => {
      const kinds = [...new Set(g.items.map((m) => KINDS[m.type] || "other"))];
      const kind = ["error", "e-stop", "insertion"].find((k) => kinds.includes(k)) || kinds[0];
      const title = g.items.slice(0, 8).map((m) => `${f3(m.t_s)} s: ${m.label}`).join("\n") + (g.items.length > 8 ? `\n+${g.items.length - 8} more` : "");
      const last = g.items[g.items.length - 1].t_s; // a click seeks past all of them
      return `<span class="pb-mark" data-kind="${esc(kind)}" data-type="${esc(g.items[0].type)}" data-t="${last}" data-n="${g.items.length}" ` +
        `style="left:${(100 * g.t0) / dur}%" title="${esc(title)}">${g.items.length > 1 ? `<i>${g.items.length}</i>` : ""}</span>`;
    }).join("");
    box.dataset.count = String(tl.markers.length);
    for (const el of box.querySelectorAll(".pb-mark")) el.onclick = () => act("POST", "/api/playback/seek", { t_s: Number(el.dataset.t) });
    const seen = [...new Set(tl.markers.map((m) => KINDS[m.type] || "other"))];
    $("pb-legend").innerHTML = seen.length ? "markers: " + seen.map((k) => `<span class="pb-key" data-kind="${esc(k)}"></span>${esc(k)}`).join(" ") : "";
    renderLanes(tl, dur);
  }

  // one lane per module: when it moved, and for what (the cycle's split, as it happened)
  function renderLanes(tl, dur) {
    const box = $("pb-lanes");
    const lanes = tl.lanes || {};
    const cats = new Set();
    box.innerHTML = Object.entries(lanes).map(([m, spans]) => `<div class="pb-lane" data-testid="pb-lane-${esc(m)}"><span class="pb-lane-name">${esc(m)}</span><div class="pb-lane-track">` +
      spans.map(([a, b, c]) => {
        cats.add(c);
        return `<span class="pb-span" data-cat="${esc(c)}" style="left:${(100 * a) / dur}%;width:${Math.max(0.15, (100 * (b - a)) / dur)}%" title="${esc(m)} ${esc(c)}: ${f2(a)}–${f2(b)} s"></span>`;
      }).join("") + "</div></div>").join("");
    $("pb-lane-legend").innerHTML = cats.size ? "lanes: " + [...cats].map((c) => `<span class="pb-span-key" data-cat="${esc(c)}"></span>${esc(c.replace(/_/g, " "))}`).join(" ") : "";
  }

  function render(st) {
    P.state = st;
    const loaded = st.status !== "stopped";
    $("pb-status").textContent = st.status + (st.session ? ` · ${st.session}` : "");
    $("pb-status").dataset.state = st.status;
    $("pb-play").textContent = st.status === "playing" ? "❚❚ Pause" : "▶ Play";
    $("pb-play").dataset.state = st.status;
    $("pb-time").textContent = loaded ? f3(st.t_s) : "–";
    $("pb-duration").textContent = loaded ? f3(st.duration_s) : "–";
    if (loaded) {  // stopped: keep what the user picked for the next load
      $("pb-loop").checked = !!st.loop;
      $("pb-speed").value = String(st.speed);
    }
    const sc = $("pb-scrubber");
    sc.disabled = !loaded;
    if (loaded) {
      sc.max = String(st.duration_s || 0);
      if (!P.dragging) sc.value = String(st.t_s);
    }
    const url = st.viewer_url || null;
    if (url !== P.viewer) {
      P.viewer = url;
      $("pb-viewer").src = url ? window.WorkcellApi.viewerFrame(url) : "about:blank";
    }
    $("pb-viewer-note").hidden = !!url;
    if (loaded && !url) $("pb-viewer-note").textContent = st.viewer_error ? `No 3D view: ${st.viewer_error}` : "No 3D view (the server runs without a viewer).";
    const at = st.at;
    if (!at) return clearSide();
    for (const m of ["gripper", "sniffer"]) {
      const pose = at.modules[m];
      "xyz".split("").forEach((k, i) => {
        $(`pb-${m}-reported-${k}`).textContent = f3(pose.reported_mm[i]);
        $(`pb-${m}-true-${k}`).textContent = f3(pose.true_mm[i]);
      });
    }
    for (const [b, broken] of Object.entries(at.beams)) {
      const chip = $(`pb-beam-${b}`);
      chip.dataset.state = broken ? "broken" : "made";
      chip.textContent = `${b} ${broken ? "broken" : "made"}`;
    }
    $("pb-sniffer-reading").textContent = at.sniffer_reading.replace(/_/g, " ");
    $("pb-sniffer-reading").dataset.state = at.sniffer_reading;
    $("pb-holding").textContent = at.holding;
    $("pb-pegs").textContent = at.pegs_left;
    $("pb-command").textContent = at.command ? at.command.command : "idle";
    $("pb-insertions").innerHTML = at.insertions.length ? at.insertions.map((r) => `<li class="${r.inserted ? "ok" : "bad"}">hole ${r.hole}: ${r.inserted ? "inserted" : "MISSED"}, ${f2(r.radial_error_um)} µm radial <small>at ${f2(r.t_s)} s</small></li>`).join("")
      : '<li class="empty">no insertion yet at this time</li>';
    $("pb-estimates").querySelector("tbody").innerHTML = Object.entries(at.estimates).map(([k, e]) => `<tr data-key="${esc(k)}"><td>${esc(k)}</td><td>${e.error_um && e.error_um.radial != null ? f2(e.error_um.radial) : "–"}</td><td>${f2(e.t_s)}</td></tr>`).join("");
    $("pb-log").innerHTML = at.log.slice().reverse().map((e) => `<li data-index="${e.index}" data-type="${esc(e.type)}"><span class="t">${f3(e.t_s)}</span> ${esc(e.text)}</li>`).join("");
  }

  function clearSide() {
    for (const el of root.querySelectorAll('.pb-poses td[data-testid], [data-testid="pb-holding"], [data-testid="pb-pegs"], [data-testid="pb-command"], [data-testid="pb-sniffer-reading"]')) el.textContent = "–";
    for (const b of ["M", "N", "P"]) { $(`pb-beam-${b}`).dataset.state = "made"; $(`pb-beam-${b}`).textContent = b; }
    $("pb-insertions").innerHTML = "";
    $("pb-estimates").querySelector("tbody").innerHTML = "";
    $("pb-log").innerHTML = "";
  }

  async function refresh() {
    try {
      const epoch = P.epoch;
      const st = await api("GET", "/api/playback");
      if (epoch === P.epoch && epoch % 2 === 0) render(st);  // no control ran meanwhile
      if (st.status !== "stopped" && (!P.timeline || P.timeline.session !== st.session)) {
        P.timeline = await api("GET", "/api/playback/timeline");
        renderMarkers(P.timeline);
      } else if (st.status === "stopped" && P.timeline) {
        P.timeline = null;
        renderMarkers({ duration_s: 1, markers: [], lanes: {} });
      }
    } catch (err) {
      message(err.message);
    }
    clearTimeout(P.timer);
    P.timer = setTimeout(refresh, P.state && P.state.status === "playing" ? 200 : 1000);
  }

  // ---- controls ------------------------------------------------------------------------------
  $("pb-refresh").onclick = () => listSessions();
  $("pb-session").onchange = showExports;
  $("pb-load").onclick = async () => {
    const session = $("pb-session").value;
    if (!session) return message("No recording to play: the server has not recorded any session yet.");
    P.timeline = null;
    const st = await act("POST", "/api/playback", { session, speed: Number($("pb-speed").value), start_s: 0, loop: $("pb-loop").checked });
    if (st) refresh();
  };
  $("pb-play").onclick = () => {
    const s = P.state && P.state.status;
    if (!s || s === "stopped") return $("pb-load").onclick();
    return act("POST", s === "playing" ? "/api/playback/pause" : "/api/playback/resume").then(refresh);
  };
  $("pb-step").onclick = () => act("POST", "/api/playback/step", { direction: 1 });
  $("pb-step-back").onclick = () => act("POST", "/api/playback/step", { direction: -1 });
  $("pb-speed").onchange = () => {
    if (P.state && P.state.status !== "stopped") act("POST", "/api/playback/speed", { speed: Number($("pb-speed").value) });
  };
  $("pb-loop").onchange = () => {
    if (P.state && P.state.status !== "stopped") act("POST", "/api/playback/loop", { loop: $("pb-loop").checked });
  };
  $("pb-stop").onclick = () => act("POST", "/api/playback/stop").then(refresh);
  const sc = $("pb-scrubber");
  sc.addEventListener("input", () => {
    P.dragging = true;
    $("pb-time").textContent = f3(sc.value);
  });
  sc.addEventListener("change", async () => {
    await act("POST", "/api/playback/seek", { t_s: Math.min(Number(sc.value), Number(sc.max)) });
    P.dragging = false;
  });

  // a reset starts a new recording: list it (console.js passes on the live events)
  window.addEventListener("workcell:event", (e) => {
    if (e.detail && e.detail.type === "reset") setTimeout(() => listSessions(), 300);
  });
  setInterval(() => { if (!P.state || P.state.status !== "playing") listSessions(); }, 15000);

  listSessions();
  refresh();
})();
