/* Workcell Twin operator console: plain JS, no build step.
 *
 * Talks only to the documented HTTP API (issue 3): GET /api/cell for the whole
 * state, GET /api/events (SSE) for everything that happens, POST for commands,
 * jobs polled at their Location. Every API error is an RFC 9457 problem and is
 * shown as its title and detail. */
(() => {
  "use strict";

  const T = (id) => document.querySelector(`[data-testid="${id}"]`);
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  const { esc } = window.WorkcellApi; // api.js
  const f3 = (v) => (v == null || Number.isNaN(v) ? "–" : Number(v).toFixed(3));
  const f2 = (v) => (v == null || Number.isNaN(v) ? "–" : Number(v).toFixed(2));
  const MODULES = ["gripper", "sniffer"];
  const BEAMS = ["M", "N", "P"];
  const TERMINAL = ["succeeded", "failed", "cancelled"];
  const QUIET = new Set(["motion", "switch", "path", "dwell", "wait", "job_progress"]);

  const S = {
    token: sessionStorage.getItem("workcell-token") || "",
    lastSeq: 0, es: null, reconnecting: false,
    cell: null, viewerUrl: undefined, holes: -1,
    blocked: { gripper: {}, sniffer: {} },
    insertions: [], seenInsertions: new Set(), shots: [],
    clearance: 25, margin: 12.5,
    step: { gripper: 1, sniffer: 1 },
    refreshing: false, refreshAgain: false, lastRefresh: 0, moving: null, jobKind: {}, cmdGen: 0,
    jobNames: {}, following: new Set(), serverStopped: false, estop: false, stoppedMidCycle: false, recovery: null, campaignJob: null, sweepJob: null,
    resetArmed: null, resetArmedAt: 0, scenarioRows: {}, closeupKey: null, closeupHoles: null,
  };

  // ---- the API ---------------------------------------------------------------------------
  const { ApiError } = window.WorkcellApi;  // api.js: the one HTTP helper of both panels
  const api = (method, path, body) =>
    window.WorkcellApi.call(method, path, body, { onUnauthorized: () => { T("token-box").hidden = false; } });

  // ---- messages: the alarm bar (alarms.js) and notes beside fields --------------------------
  const Alarms = window.WorkcellAlarms;
  const say = (kind, title, detail, near) => Alarms.say(kind, title, detail, { near });

  // the API's words for a client (which request to send) become the console's (which button)
  function plainDetail(p) {
    let d = String(p.detail || "");
    if (String(p.type || "").endsWith("/estop")) {
      d = d.replace(/;?\s*(motion is refused until POST|release it \(POST)[^]*$/, "");
      d += `${d ? "; " : ""}press Release to allow motion again, then Recover if a cycle was left part way`;
    }
    return d;
  }

  function problem(context, p, near) {
    const title = p.title || "Error";
    say("error", context ? `${context}: ${title}` : title, plainDetail(p), near);
  }

  async function command(label, method, path, body, near) {
    setBusy(label);
    try {
      const { data } = await api(method, path, body);
      S.cmdGen += 1; // a snapshot requested before this answer may be older than it
      if (near) Alarms.clearNear(near);
      return data;
    } catch (err) {
      if (err.problem) problem(label, err.problem, near); else say("error", label, String(err), near);
      return null;
    } finally {
      setBusy(null);
      refreshSoon();
    }
  }

  async function job(label, path, body, onProgress, onDone, near, onStart) {
    const j = await command(label, "POST", path, body, near);
    if (!j) return null;
    if (onStart) onStart(j);
    say("info", `${label}: queued as ${jobName(j)}`, "");
    return follow(label, j, onProgress, onDone, near);
  }

  // poll a job at its Location until it ends; its result goes to onDone
  async function follow(label, j, onProgress, onDone, near) {
    if (S.following.has(j.job_id)) return "followed"; // (a reload's or a reconnect's second look)
    S.following.add(j.job_id);
    try { return await followLoop(label, j, onProgress, onDone, near); } finally { S.following.delete(j.job_id); }
  }

  async function followLoop(label, j, onProgress, onDone, near) {
    const loc = j.location || `/api/jobs/${j.job_id}`;
    for (;;) {
      let cur;
      try { cur = (await api("GET", loc)).data; } catch (err) { problem(label, err.problem || { title: String(err) }); return "lost"; }
      onProgress(cur);
      showJob(cur);
      if (TERMINAL.includes(cur.status)) {
        if (cur.status === "succeeded") onDone(cur.result);
        else problem(`${label} ${cur.status}`, cur.error || { title: `the job ${cur.status}`, detail: "" }, near);
        refreshSoon();
        return cur.status;
      }
      await sleep(250);
    }
  }

  function setBusy(label) {
    if (label) T("busy").textContent = `${label}…`;
  }

  function showBusy(busy) {
    const moving = S.moving ? `${S.moving.module} moving (${S.moving.category || "motion"})` : "";
    T("busy").textContent = busy ? (moving ? `${busy}: ${moving}` : busy) : (moving || "idle");
  }

  // a job's name for people: "insertion 3", "campaign 1" (its id stays in the event log's tooltips)
  // (the server numbers each kind's jobs, so every tab gives a job the same name)
  function jobName(j) {
    const kind = j.kind || S.jobKind[j.job_id];
    if (!kind) return "a job"; // its kind not heard yet: named once it is
    if (!S.jobNames[j.job_id] && j.number) S.jobNames[j.job_id] = `${kind} ${j.number}`;
    return S.jobNames[j.job_id] || kind;
  }

  function showJob(j) {
    const p = j.progress || {};
    const frac = p.fraction;
    const pct = frac != null ? ` ${(100 * frac).toFixed(0)}%` : "";
    const phase = p.phase ? ` · ${p.phase}` : "";
    T("job-status").textContent = `${jobName(j)}: ${j.status}${pct}${phase}`;
    const bar = T("job-progress");
    bar.hidden = TERMINAL.includes(j.status);
    if (frac != null) bar.value = frac; else bar.removeAttribute("value"); // no fraction: indeterminate
  }

  // ---- the whole state -------------------------------------------------------------------
  async function refresh() {
    if (S.refreshing) { S.refreshAgain = true; return; }
    S.refreshing = true;
    const gen = S.cmdGen;
    try {
      const { data } = await api("GET", "/api/cell");
      if (gen === S.cmdGen) render(data);
      else S.refreshAgain = true; // a command answered meanwhile: read again rather than go back
    } catch (err) {
      if (err.problem && err.problem.status) problem("Reading the cell", err.problem);
    } finally {
      S.refreshing = false;
      S.lastRefresh = performance.now();
      if (S.refreshAgain) { S.refreshAgain = false; setTimeout(refresh, 150); }
    }
  }

  let refreshTimer = null;
  function refreshSoon() {
    if (refreshTimer) return;
    const wait = Math.max(0, 200 - (performance.now() - S.lastRefresh));
    refreshTimer = setTimeout(() => { refreshTimer = null; refresh(); }, wait);
  }

  function render(c) {
    S.cell = c;
    T("cell-id").textContent = `${c.scenario_name || c.scenario} · seed ${c.seed}`;
    if (c.t_s != null) T("sim-time").textContent = c.t_s.toFixed(2);
    T("time-scale").textContent = c.time_scale === "instant" ? "instant" : `×${c.time_scale}`;
    for (const m of MODULES) {
      const p = c.modules[m];
      if (p) renderPose(m, p);
    }
    const truly = c.parts.holding_true && c.parts.holding_true !== c.parts.holding ? ` (truly ${c.parts.holding_true})` : "";
    T("gripper-holding").textContent = `holds: ${c.parts.holding}${truly}`;
    T("sniffer-mount").textContent = c.modules.sniffer && c.modules.sniffer.mount === "gripper" ? "(on the gripper)" : "";
    for (const b of BEAMS) {
      S.blocked.gripper[b] = false; S.blocked.sniffer[b] = false;
      setBeam(b, c.beams[b].broken);
    }
    setReading(c.sniffer_reading);
    T("pegs-left").textContent = c.parts.pegs_left;
    T("holes-state").textContent = c.holes.map((h) => `${h.hole} ${h.filled ? "filled" : "empty"}`).join(" · ");
    T("calibrated").textContent = c.calibration ? `yes (${c.calibration.module})` : "no";
    S.recovery = c.recovery || null;
    // the server's word that a stop left the cell part way: taken as it rises (so a reload offers
    // Recover again), not at every refresh after (so "Leave as is" stays dismissed)
    const stopped = Boolean(S.recovery && S.recovery.stopped);
    if (stopped && !S.serverStopped) S.stoppedMidCycle = true;
    S.serverStopped = stopped;
    setEstop(c.estop && c.estop.engaged);
    if (!c.busy) S.moving = null;
    showBusy(c.busy);
    const sel = T("hole-select");
    const fresh = c.holes.length !== S.holes;
    const keep = fresh ? null : sel.value;
    S.holes = c.holes.length;
    sel.innerHTML = c.holes.map((h) => `<option value="${h.hole}">hole ${h.hole} (${h.filled ? "filled" : "empty"})</option>`).join("");
    const firstEmpty = c.holes.find((h) => !h.filled);
    if (keep !== null && keep !== "" && Number(keep) < S.holes) sel.value = keep;
    else if (firstEmpty) sel.value = String(firstEmpty.hole);
    nextStep(c);
    if (c.viewer_url !== S.viewerUrl) { // first load, or a restarted server with its viewer elsewhere
      S.viewerUrl = c.viewer_url;
      T("viewer-note").hidden = Boolean(c.viewer_url);
      T("viewer").src = c.viewer_url ? window.WorkcellApi.viewerFrame(c.viewer_url) : "about:blank";
    }
    renderLocalizations(c.estimates || {});
    renderCalibration(c.calibration);
    drawCloseup();
  }

  function renderPose(m, p) {
    const r = p.reported_mm, t = p.true_mm;
    for (const k of ["x", "y", "z"]) {
      T(`${m}-reported-${k}`).textContent = f3(r[k]);
      T(`${m}-true-${k}`).textContent = f3(t[k]);
    }
    T(`${m}-off-x`).textContent = f3(t.x - r.x);
    T(`${m}-off-y`).textContent = f3(t.y - r.y);
    const pos = T(`jog-${m}-pos`);
    if (pos) pos.textContent = `${f2(r.x)}, ${f2(r.y)}, ${f2(r.z)}`;
  }

  function setBeam(b, broken) {
    const el = T(`beam-${b}`);
    el.dataset.state = broken ? "broken" : "made";
    el.textContent = `${b} ${broken ? "broken" : "made"}`;
  }

  function setReading(r) {
    const el = T("sniffer-reading");
    el.dataset.state = r;
    el.textContent = String(r).replace(/_/g, " ");
  }

  // ---- the e-stop: the latched alarm, greyed controls, then recovery ------------------------
  const ESTOP_REASON = "greyed: the e-stop is engaged (press Release first)";

  function setEstop(on) {
    if (on && !S.estop) S.stoppedMidCycle = true; // whatever was running may be left part way
    S.estop = Boolean(on);
    const el = T("estop-state");
    el.dataset.engaged = on ? "true" : "false";
    el.textContent = on ? "E-STOP ENGAGED" : "e-stop released";
    document.body.dataset.estop = String(S.estop);
    // every control that moves the cell is greyed, and says why
    document.querySelectorAll("[data-motion]").forEach((b) => {
      if (b.closest(".latched")) return;
      b.disabled = S.estop;
      if (S.estop) { b.dataset.title ??= b.title || ""; b.title = ESTOP_REASON; } else if (b.dataset.title !== undefined) {
        b.title = b.dataset.title; delete b.dataset.title;
      }
    });
    showLatched();
  }

  function leftWords(r) {
    const parts = [];
    for (const m of r.lowered || []) {
      const z = S.cell && S.cell.modules[m] ? ` (z ${f2(S.cell.modules[m].reported_mm.z)} mm)` : "";
      parts.push(`the ${m} is down${z}`);
    }
    if (r.holding && r.holding !== "none") parts.push(`the gripper holds a ${r.holding}`);
    return parts.join(", ");
  }

  function showLatched() {
    const box = T("estop-alarm"), r = S.recovery || {};
    const recover = !S.estop && S.stoppedMidCycle && r.needed;
    box.hidden = !S.estop && !recover;
    box.dataset.state = S.estop ? "engaged" : "recover";
    const left = r.needed ? leftWords(r) : "";
    if (S.estop) {
      T("estop-alarm-title").textContent = "E-STOP ENGAGED";
      T("estop-alarm-detail").textContent = `every motion stopped; jogs and operations are greyed until you press Release` +
        (left ? `. Left mid-cycle: ${left}.` : ".");
    } else if (recover) {
      T("estop-alarm-title").textContent = "Released: a cycle was left part way";
      T("estop-alarm-detail").textContent = `${left}. Recover raises both tools and puts the part back; ` +
        "Abort and home also sends both modules home.";
    }
    T("estop-alarm-release").hidden = !S.estop;
    for (const id of ["recover", "recover-home", "recovery-dismiss"]) T(id).hidden = S.estop || !recover;
  }

  async function recover(home) {
    const label = home ? "Abort and home" : "Recover";
    const r = await command(label, "POST", "/api/cell/recover", { home }, T("recover"));
    if (r) {
      S.stoppedMidCycle = false;
      say("ok", `${label}: done`, (r.did || []).join("; "));
      showLatched();
    }
  }

  function errCell(e) {
    return e && e.error_um ? `${f2(e.error_um.x)}, ${f2(e.error_um.y)}` : "–";
  }

  // an estimate's standard deviation from its own fit (radial, and per axis in the tooltip)
  function sigmaCell(rep) {
    const g = rep && rep.sigma_um;
    return g ? `<span title="σx ${f2(g.x)} µm, σy ${f2(g.y)} µm">± ${f2(g.radial)}</span>` : "–";
  }

  function renderLocalizations(est) {
    const rows = [];
    for (const [key, rep] of Object.entries(est)) {
      if (!rep || !rep.estimate || !rep.error_um || key === "insertion") continue;
      const label = key.startsWith("hole:") ? `hole ${key.slice(5)}` : key;
      rows.push(`<tr data-testid="loc-${esc(label.replace(" ", "-"))}"><td>${esc(label)}</td>` +
        `<td>${f3(rep.estimate.x_mm)}, ${f3(rep.estimate.y_mm)}</td><td>${f3(rep.truth.x_mm)}, ${f3(rep.truth.y_mm)}</td>` +
        `<td>${f2(rep.error_um.x)}, ${f2(rep.error_um.y)}</td><td>${f2(rep.error_um.radial)}</td>` +
        `<td data-testid="sigma">${sigmaCell(rep)}</td>` +
        `<td>${rep.diameter ? f2(rep.diameter.error_um) : rep.angle ? `${f2(rep.angle.error_mrad)} mrad` : "–"}</td></tr>`);
    }
    T("localizations").tBodies[0].innerHTML = rows.join("") || `<tr class="empty"><td colspan="7">nothing localized since the last reset</td></tr>`;
  }

  function renderCalibration(cal) {
    const body = T("calibration").tBodies[0];
    if (!cal) { body.innerHTML = `<tr class="empty"><td colspan="6">beams not calibrated</td></tr>`; return; }
    body.innerHTML = BEAMS.map((b) => {
      const x = cal.beams[b];
      return `<tr><td>${b}</td><td>${x.angle_deg.toFixed(4)}</td><td>${x.true_angle_deg.toFixed(4)}</td>` +
        `<td>${x.angle_error_mrad.toFixed(3)}</td><td>${f2(x.offset_error_um)}</td><td>${f2(x.residual_rms_um)}</td></tr>`;
    }).join("");
  }

  // ---- the event stream ------------------------------------------------------------------
  function setConn(state, text) {
    const el = T("sse-status");
    el.dataset.state = state;
    el.textContent = text || `events: ${state}`;
  }

  function connect(since) {
    const url = since ? `/api/events?since=${since}` : "/api/events";
    const es = new EventSource(url);
    S.es = es;
    es.onopen = () => { setConn("open"); refreshSoon(); };
    es.onmessage = (m) => {
      let ev;
      try { ev = JSON.parse(m.data); } catch { return; }
      onEvent(ev);
    };
    es.onerror = () => {
      if (S.es !== es) return;
      es.close();
      S.es = null;
      setConn("lost", "events: lost, reconnecting");
      reconnect();
    };
  }

  async function reconnect() {
    if (S.reconnecting) return;
    S.reconnecting = true;
    let wait = 500;
    for (;;) {
      await sleep(wait);
      try {
        const { data: h } = await api("GET", "/api/health");
        if (h.last_event_seq < S.lastSeq) { // a new server: its numbering starts again
          say("info", "The server restarted", "reloading the cell's state");
          S.lastSeq = 0;
          connect(0);
        } else {
          connect(S.lastSeq);
        }
        S.reconnecting = false;
        refreshSoon();
        loadHistory(); // a restarted server has its own
        return;
      } catch {
        wait = Math.min(5000, wait * 1.6);
      }
    }
  }

  function onEvent(ev) {
    if (ev.seq) S.lastSeq = Math.max(S.lastSeq, ev.seq);
    window.dispatchEvent(new CustomEvent("workcell:event", { detail: ev })); // the playback panel listens
    log(ev);
    if (typeof ev.t_s === "number") T("sim-time").textContent = ev.t_s.toFixed(2);
    switch (ev.type) {
      case "switch":
        if (ev.sensor === "beam") {
          const b = ev.beam;
          S.blocked[ev.tool || "gripper"][b] = ev.state === "broken";
          setBeam(b, S.blocked.gripper[b] || S.blocked.sniffer[b]);
        } else if (ev.sensor === "sniffer") {
          setReading(ev.state);
        }
        break;
      case "motion":
        S.moving = { module: ev.module, category: ev.category };
        showBusy(S.cell && S.cell.busy);
        refreshSoon();
        break;
      case "estop":
        setEstop(ev.engaged);
        if (ev.engaged) say("error", "E-stop engaged", "every motion stopped; press Release to allow motion again");
        else say("ok", "E-stop released", "motion is allowed again");
        refreshSoon();
        break;
      case "estop_stop":
        S.moving = null;
        S.stoppedMidCycle = true;
        say("error", `${ev.module} stopped by the e-stop`, `at ${ev.at_mm.map(f3).join(", ")} mm, t = ${f2(ev.t_s)} s`);
        refreshSoon();
        break;
      case "job":
        S.jobKind[ev.job_id] = ev.kind;
        showJob(ev);
        break;
      case "job_progress":
        showJob({ ...ev, kind: S.jobKind[ev.job_id], status: "running" });
        break;
      case "insertion_result":
        addInsertion(ev);
        break;
      case "reset":
        S.blocked = { gripper: {}, sniffer: {} };
        S.stoppedMidCycle = false;
        clearInsertions(); // a new cell: the last one's insertions are not its own
        say("info", "Cell reset", `scenario ${ev.scenario}, seed ${ev.seed}`);
        refreshSoon();
        break;
      case "command_result": case "error":
        S.moving = null;
        refreshSoon();
        break;
      case "estimate": case "calibration": case "pick": case "grasp":
        refreshSoon();
        break;
      case "history_gap":
        say("info", "Some events were missed", `events ${ev.from_seq}–${ev.to_seq} are no longer kept; the state was reloaded`);
        refreshSoon();
        break;
      default:
        break;
    }
  }

  function summary(ev) {
    const parts = [];
    if (ev.module) parts.push(ev.module);
    if (ev.command) parts.push(ev.command);
    if (ev.sensor) parts.push(`${ev.sensor}${ev.beam ? " " + ev.beam : ""} ${ev.state}`);
    if (ev.what) parts.push(ev.what);
    if (ev.type === "motion") parts.push(`→ ${ev.to_mm.map(f2).join(", ")} (${f2(ev.duration_s)} s)`);
    if (ev.type === "job") parts.push(`${ev.kind} ${ev.status}`);
    if (ev.hole != null) parts.push(`hole ${ev.hole}`);
    if (ev.error_um && ev.error_um.radial != null) parts.push(`error ${f2(ev.error_um.radial)} µm`);
    if (ev.outcome) parts.push(ev.outcome.inserted ? "inserted" : "missed");
    if (ev.type === "insertion") parts.push(`${ev.inserted ? "inserted" : "missed"} ${f2(ev.radial_error_um)} µm`);
    if (ev.problem) parts.push(`${ev.problem.title}: ${ev.problem.detail}`);
    if (ev.type === "estop") parts.push(ev.engaged ? "engaged" : "released");
    return parts.join(" · ");
  }

  function log(ev) {
    if (QUIET.has(ev.type) && !T("log-motion").checked) return;
    const ol = T("event-log");
    const li = document.createElement("li");
    li.className = `ev-${ev.type}`;
    li.innerHTML = `<span class="seq">${ev.seq || ""}</span><span class="t">${typeof ev.t_s === "number" ? ev.t_s.toFixed(3) : ""}</span>` +
      `<span class="ty">${esc(ev.type)}</span>${esc(summary(ev))}`;
    li.title = JSON.stringify(ev).slice(0, 2000);
    ol.prepend(li);
    while (ol.children.length > 400) ol.lastChild.remove();
  }

  // ---- insertions and plots ----------------------------------------------------------------
  function insertionRow(rep, n) {
    const o = rep.outcome;
    const tr = document.createElement("tr");
    tr.dataset.testid = "insertion-row";
    // each estimate's radial error, ± the sigma its own fit predicts (where it gives one)
    const radial = (e) => (e && e.error_um ? f2(e.error_um.radial) + (e.sigma_um ? ` ± ${f2(e.sigma_um.radial)}` : "") : "–");
    const why = o.declined ? ` title="declined: ${esc(o.declined)}"` : "";
    const word = o.inserted ? "inserted" : (o.attempted === false ? "declined" : "missed");
    tr.innerHTML = `<td>${n}</td><td>${rep.hole}</td>` +
      `<td class="${o.inserted ? "ok" : "bad"}" data-testid="insertion-outcome"${why}>${word}</td>` +
      `<td>${f2(o.radial_error_um)}</td><td>${f2(o.margin_um)}</td><td data-testid="target-error"${rep.target && rep.target.p_miss != null ? ` title="predicted P(miss) ${rep.target.p_miss}"` : ""}>${radial(rep.target)}</td>` +
      `<td>${radial(rep.hole_estimate)}</td><td>${radial(rep.peg_estimate)}</td><td>${radial(rep.sniffer_estimate)}</td>` +
      `<td>${rep.cycle_s ? f2(rep.cycle_s.total) : "–"}</td><td class="split">${window.WorkcellSplit.bar(rep.cycle_s)}</td>`;
    return tr;
  }

  // an insertion's identity: its number since the reset (two into one hole can share a target)
  function keyOf(rep) { return rep.n != null ? `n${rep.n}` : `${rep.hole}|${rep.target && JSON.stringify(rep.target.estimate)}`; }

  // one insertion's report: a row, a shot on the scatter, the histograms; `quiet` for history
  function addInsertion(rep, quiet = false) {
    const key = keyOf(rep);
    if (S.seenInsertions.has(key)) return;
    S.seenInsertions.add(key);
    S.insertions.push(rep);
    const o = rep.outcome;
    if (o.clearance_um) S.clearance = o.clearance_um;
    if (o.margin_um) S.margin = o.margin_um;
    if (o.attempted !== false && o.miss_um && o.miss_um[0] != null) S.shots.push({ hole: rep.hole, x: o.miss_um[0], y: o.miss_um[1], inserted: o.inserted });
    const body = T("insertion-results").tBodies[0];
    body.querySelectorAll("tr.empty").forEach((e) => e.remove());
    const tr = insertionRow(rep, S.insertions.length);
    if (!quiet) tr.className = "fresh";
    body.prepend(tr);
    if (!quiet) {
      say(o.inserted ? "ok" : "error", `Insertion into hole ${rep.hole}: ${o.inserted ? "inserted" : (o.declined ? "declined" : "missed")}`,
        o.declined ? `the strategy declined: ${o.declined}` : `peg axis ${f2(o.radial_error_um)} µm from the hole's (margin ${f2(o.margin_um)} µm)`);
    }
    drawPlots();
  }

  function clearInsertions() {
    S.insertions = []; S.shots = []; S.seenInsertions = new Set();
    T("insertion-results").tBodies[0].innerHTML =
      `<tr class="empty"><td colspan="11">no insertion yet: calibrate the beams, pick a hole, press Insert</td></tr>`;
    drawPlots();
  }

  // everything a panel shows that lives on the server, read again: after a load, a reset, a reconnect
  async function loadHistory() {
    try {
      const reports = [];
      for (let cursor = null, first = true; first || cursor; first = false) { // every page, oldest first
        const { data } = await api("GET", `/api/insertions?limit=1000${cursor ? `&cursor=${cursor}` : ""}`);
        reports.push(...data.insertions);
        cursor = data.next_cursor;
      }
      clearInsertions();
      for (const rep of reports) addInsertion(rep, true);
    } catch (err) {
      if (err.problem) problem("Reading the insertions", err.problem);
    }
    try {
      // the newest jobs' summaries (a page, newest first: no results; a job's own GET has its result)
      const { data } = await api("GET", "/api/jobs?limit=200");
      for (const j of data.jobs) { S.jobKind[j.job_id] = j.kind; jobName(j); }
      const campaigns = data.jobs.filter((j) => j.kind === "campaign");
      // a cell job running when the page loaded: its progress shown, its result taken, as if pressed here
      const cellJob = data.jobs.find((j) => j.kind === "insertion" && !TERMINAL.includes(j.status));
      if (cellJob) follow(jobName(cellJob), cellJob, () => {}, (res) => res && addInsertion(res));
      const last = campaigns.find((j) => j.status === "succeeded");
      const done = last && (await api("GET", last.location)).data;
      if (done) { window.WorkcellTable1.render(ctxOf(), done.result); campaignStatus(done); }
      const running = campaigns.find((j) => !TERMINAL.includes(j.status));
      if (running && !S.campaignJob) followCampaign(running);
    } catch (err) {
      if (err.problem) problem("Reading the jobs", err.problem);
    }
  }

  function drawPlots() {
    const Ch = window.WorkcellCharts;
    Ch.scatter(T("scatter"), S.shots, S.clearance, S.margin);
    const pick = (f) => S.insertions.map(f).filter((v) => typeof v === "number");
    const rad = (e) => (e && e.error_um ? e.error_um.radial : undefined);
    const box = T("histograms");
    const kinds = [["insertion (peg miss)", (r) => r.outcome.radial_error_um, S.margin],
      ["hole estimate", (r) => rad(r.hole_estimate)], ["peg estimate", (r) => rad(r.peg_estimate)],
      ["sniffer estimate", (r) => rad(r.sniffer_estimate)]];
    if (box.children.length !== kinds.length) box.innerHTML = kinds.map(() => `<div class="chart" data-testid="histogram"></div>`).join("");
    kinds.forEach(([title, f, ref], i) => Ch.histogram(box.children[i], title, pick(f), ref));
    drawCloseup();
  }

  // the close-up of a hole's last sniff (its estimate from the cell's state)
  function drawCloseup() {
    const est = (S.cell && S.cell.estimates) || {};
    const holes = Object.keys(est).filter((k) => k.startsWith("hole:") && est[k] && est[k].edges_mm);
    const sel = T("closeup-hole");
    const want = sel.value;
    const options = holes.join(",");
    if (options !== S.closeupHoles || !sel.options.length) sel.innerHTML = holes.length ? holes.map((k) => `<option value="${esc(k)}">${esc(k.replace(":", " "))}</option>`).join("")
      : `<option value="">no hole sniffed yet</option>`;
    if (options !== S.closeupHoles) {
      S.closeupHoles = options;
      if (holes.includes(want)) sel.value = want; else if (holes.length) sel.value = holes[holes.length - 1];
    }
    const rep = est[sel.value];
    const el = T("closeup");
    const key = rep ? `${sel.value}|${JSON.stringify(rep.estimate)}|${(rep.path_mm || []).length}|${T("closeup-magnify").checked}` : "";
    if (key === S.closeupKey) return; // the same sniff: keep the chart (and its zoom) as it is
    S.closeupKey = key;
    if (!rep) { el.innerHTML = `<p class="hint">Localize a hole (or insert) to see its sniff here.</p>`; return; }
    const mag = T("closeup-magnify");
    window.WorkcellCharts.closeup(el, rep, mag.checked ? Number(mag.dataset.factor) : 1);
  }

  // ---- controls ------------------------------------------------------------------------------
  // what the console's other files (pads.js, table1.js) use of it
  const ctxOf = () => ({ S, T, say, command, api, f2, esc, renderPose });

  function localizationSaid(label, rep) {
    if (rep && rep.error_um) say("ok", `${label}: done`, `error ${f2(rep.error_um.x)}, ${f2(rep.error_um.y)} µm (radial ${f2(rep.error_um.radial)} µm)`);
  }

  function wire() {
    document.querySelectorAll(".pad").forEach((pad) => window.WorkcellPads.build(ctxOf(), pad));
    T("estop").onclick = async () => {
      const r = await command("E-stop", "POST", "/api/estop");
      if (r) setEstop(true);
    };
    T("estop-release").onclick = async () => {
      const r = await command("Release the e-stop", "POST", "/api/estop/release");
      if (r) setEstop(false);
    };
    // Escape engages the e-stop from anywhere on the console; inside the 3D view its own
    // frame script does the same (web_static/viewer-frame.js) and tells us here
    document.addEventListener("keydown", (e) => {
      if (e.key === "Escape" && !e.repeat) T("estop").click();
    }, true);
    window.addEventListener("message", (e) => {
      const frame = T("viewer").src && new URL(T("viewer").src, location.href).origin;
      if (e.origin !== frame || !e.data || e.data.workcell !== "estop") return;
      setEstop(true);
      say("error", "E-stop from the 3D view", "Escape pressed inside the view");
    });
    T("estop-alarm-release").onclick = () => T("estop-release").click();
    T("recover").onclick = () => recover(false);
    T("recover-home").onclick = () => recover(true);
    T("recovery-dismiss").onclick = () => { S.stoppedMidCycle = false; showLatched(); };
    T("calibrate").onclick = async () => {
      const pts = T("calibrate-points").value;
      const body = { module: T("calibrate-module").value };
      if (pts !== "") body.points_per_beam = Number(pts);
      const rep = await command("Calibrate beams", "POST", "/api/calibration/beams", body, T("calibrate"));
      if (rep) say("ok", "Beams calibrated", BEAMS.map((b) => `${b}: ${rep.beams[b].angle_error_mrad.toFixed(3)} mrad, ${f2(rep.beams[b].offset_error_um)} µm`).join(" · "));
    };
    T("localize-sniffer").onclick = async () => localizationSaid("Localize sniffer", await command("Localize sniffer", "POST", "/api/localize/sniffer", undefined, T("localize-sniffer")));
    T("localize-peg").onclick = async () => localizationSaid("Localize peg", await command("Localize peg", "POST", "/api/localize/peg", undefined, T("localize-peg")));
    T("localize-hole").onclick = async () => {
      const hole = Number(T("hole-select").value);
      localizationSaid(`Localize hole ${hole}`, await command(`Localize hole ${hole}`, "POST", "/api/localize/hole", { hole }, T("localize-hole")));
    };
    T("put-back").onclick = () => command("Put back", "POST", "/api/modules/gripper/put-back", undefined, T("put-back"));
    T("insert").onclick = () => {
      const hole = Number(T("hole-select").value);
      job(`Insert into hole ${hole}`, "/api/insertions", { hole }, () => {}, (res) => res && addInsertion(res), T("insert"));
    };
    T("campaign-run").onclick = () => {
      let set;
      try { set = window.WorkcellTable1.parseSet(T("campaign-set").value); } catch (err) { say("error", "Campaign overrides", err.message, T("campaign-set")); return; }
      const body = trialsRequest("campaign", { scenario: T("campaign-scenario").value, set });
      let mine = null;
      job(`Campaign ${body.scenario}`, "/api/campaigns", body, campaignStatus, campaignDone, T("campaign-run"),
        (j) => { mine = j; S.campaignJob = j; T("campaign-cancel").disabled = false; })
        .then((status) => {
          campaignEnded(mine);
          if (status === null) T("campaign-status").textContent = "refused (see the note above)";
        });
    };
    for (const form of ["campaign", "sweep"]) {
      T(`${form}-cancel`).onclick = async () => {
        const j = S[`${form}Job`];
        if (j) await command(`Cancel ${jobName(j)}`, "DELETE", `/api/jobs/${j.job_id}`, undefined, T(`${form}-cancel`));
      };
    }
    T("sweep-run").onclick = runSweep;
    for (const id of ["campaign-trials", "campaign-scenario"]) T(id).addEventListener("input", campaignTotal);
    // a reset loses the cell (its truth, calibration, insertions): the first press arms it, the second confirms
    T("reset").onclick = async () => {
      const b = T("reset");
      if (!S.resetArmed || performance.now() - S.resetArmedAt < 400) { // (a double-click does not confirm)
        if (!S.resetArmed) {
          b.textContent = "Confirm reset";
          b.classList.add("armed");
          S.resetArmed = setTimeout(disarmReset, 5000);
          S.resetArmedAt = performance.now();
        }
        return;
      }
      disarmReset();
      const seed = T("reset-seed").value;
      const r = await command("Reset", "POST", "/api/cell/reset", seed === "" ? {} : { seed: Number(seed) }, b);
      if (r) render(r);
    };
    T("log-clear").onclick = () => { T("event-log").innerHTML = ""; };
    T("closeup-hole").onchange = drawCloseup;
    T("closeup-magnify").onchange = drawCloseup;
    T("token-save").onclick = () => {
      S.token = T("token").value.trim();
      sessionStorage.setItem("workcell-token", S.token);
      T("token-box").hidden = true;
      say("info", "Token set", "commands will carry it");
    };
  }

  function disarmReset() {
    clearTimeout(S.resetArmed);
    S.resetArmed = null;
    T("reset").textContent = "Reset cell";
    T("reset").classList.remove("armed");
  }

  // a campaign's or a sweep's progress in its form ("campaign-…" or "sweep-…")
  function trialsStatus(form, j) {
    const p = j.progress || {};
    if (p.fraction != null) T(`${form}-progress`).value = p.fraction;
    const done = p.done_trials ?? (j.status === "succeeded" ? p.total_trials : 0);
    T(`${form}-status`).textContent = `${jobName(j)} ${j.status}: ${done ?? 0} / ${p.total_trials ?? "?"} trials in all` +
      (j.elapsed_s != null ? ` · ${f2(j.elapsed_s)} s` : "");
  }

  function campaignStatus(j) { trialsStatus("campaign", j); }

  // a campaign's or a sweep's request from its form (the campaign form's seed for both); its
  // progress reset, and its Run greyed: one job at a time from each form
  function trialsRequest(form, body) {
    if (T(`${form}-trials`).value !== "") body.trials = Number(T(`${form}-trials`).value);
    if (T("campaign-seed").value !== "") body.seed = Number(T("campaign-seed").value);
    T(`${form}-progress`).value = 0;
    T(`${form}-status`).textContent = "starting…";
    T(`${form}-run`).disabled = true;
    return body;
  }

  // a sweep's plot shown, and its three files linked (GET /api/sweeps/{id}/sweep.png, …)
  function sweepDone(res) {
    const f = res.files || {};
    T("sweep-plot").src = f.png;
    T("sweep-plot").hidden = !f.png;
    T("sweep-files").innerHTML = ["png", "json", "csv"].filter((k) => f[k])
      .map((k) => `<a href="${esc(f[k])}" data-testid="sweep-file-${k}" download>sweep.${k}</a>`).join(" · ");
    T("sweep-files").hidden = false;
    say("ok", "Sweep done", `${(res.points || []).length} points`);
  }

  function runSweep() {
    const vary = T("sweep-vary").value.split(";").map((v) => v.trim()).filter(Boolean);
    const body = trialsRequest("sweep", { scenario: T("campaign-scenario").value, vary });
    job(`Sweep ${body.scenario}`, "/api/sweeps", body, (j) => trialsStatus("sweep", j), sweepDone, T("sweep-vary"),
      (j) => { S.sweepJob = j; T("sweep-cancel").disabled = false; })
      .then((status) => {
        S.sweepJob = null;
        T("sweep-cancel").disabled = true;
        T("sweep-run").disabled = false;
        if (status === null) T("sweep-status").textContent = "refused (see the note beside the axes)";
      });
  }

  function campaignDone(res) {
    window.WorkcellTable1.render(ctxOf(), res);
    say("ok", "Campaign done", `${(res.rows || []).length} row(s)`);
  }

  // reload while a campaign runs: follow it again, with its Cancel
  function followCampaign(j) {
    S.campaignJob = j;
    T("campaign-cancel").disabled = false;
    T("campaign-run").disabled = true;
    follow(`Campaign ${j.params && j.params.scenario}`, j, campaignStatus, campaignDone).then(() => campaignEnded(j));
  }

  function campaignEnded(j) {
    if (j && S.campaignJob && S.campaignJob.job_id !== j.job_id) return; // another one runs now
    S.campaignJob = null;
    T("campaign-cancel").disabled = true;
    T("campaign-run").disabled = false;
  }

  function campaignTotal() {
    const rows = S.scenarioRows[T("campaign-scenario").value] || 1;
    const n = Number(T("campaign-trials").value) || 0;
    T("campaign-total").textContent = rows > 1 && n > 0 ? `× ${rows} rows = ${(rows * n).toLocaleString()} trials` : "";
  }

  // what to do next, from the cell's state
  function nextStep(c) {
    const empty = c.holes.filter((h) => !h.filled);
    let text;
    if (S.estop) text = "The e-stop is engaged: press Release, then Recover if a cycle was left part way.";
    else if (S.stoppedMidCycle && c.recovery && c.recovery.needed) {
      text = "A cycle was left part way: press Recover (or Abort and home) above before the next insertion.";
    } else if (!c.calibration) text = "Start here: Calibrate beams (the gripper carries its pin through the cross-beam).";
    else if (!empty.length) text = "Every hole is filled: Reset cell for a new one, or run a campaign.";
    else if (c.parts.pegs_left === 0) text = "The bin is empty: Reset cell, or run a campaign.";
    else text = `Next: pick an empty hole (${empty.map((h) => h.hole).join(", ")}) and press Insert; ` +
      "the sniffer is localized and the hole sniffed on the way.";
    T("next-step").textContent = text;
  }

  async function loadScenarios() {
    try {
      const { data } = await api("GET", "/api/scenarios");
      const sel = T("campaign-scenario");
      const valid = data.scenarios.filter((x) => x.valid);
      for (const x of valid) S.scenarioRows[x.name] = Math.max(1, (x.rows || []).length);
      sel.innerHTML = valid.map((x) => `<option>${esc(x.name)}</option>`).join("");
      sel.value = data.current || data.default;
      campaignTotal();
    } catch (err) {
      if (err.problem) problem("Listing scenarios", err.problem);
    }
  }

  async function start() {
    Alarms.build();
    T("split-legend").innerHTML = window.WorkcellSplit.legend();
    wire();
    drawPlots();
    try {
      const { data: h } = await api("GET", "/api/health");
      if (h.token_required && !S.token) T("token-box").hidden = false;
      S.lastSeq = h.last_event_seq || 0;
    } catch (err) {
      problem("Connecting", err.problem || { title: String(err) });
    }
    connect(S.lastSeq);
    await refresh();
    await loadScenarios();
    loadHistory();
    setInterval(() => { if (!S.es) refreshSoon(); }, 3000);
  }

  window.workcell = { state: S, refresh };
  start();
})();
