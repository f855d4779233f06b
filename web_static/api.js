/* Workcell Twin console: the one HTTP helper of both panels (console.js, playback.js).
 *
 * WorkcellApi.call(method, path, body, {onUnauthorized}) sends JSON with the bearer token
 * of this tab (sessionStorage "workcell-token") on anything but GET, and answers
 * {data, res}; an error answer (an RFC 9457 problem) or an unreachable server throws
 * WorkcellApi.ApiError, whose .problem is the problem body. WorkcellApi.viewerFrame(url)
 * is the address at which to embed a 3D view; WorkcellApi.esc(text) escapes text for HTML. */
(() => {
  "use strict";

  class ApiError extends Error {
    constructor(problem) { super(problem.detail || problem.title); this.problem = problem; }
  }

  async function call(method, path, body, opts = {}) {
    const headers = { Accept: "application/json, application/problem+json" };
    const token = sessionStorage.getItem("workcell-token") || "";
    if (body !== undefined) headers["Content-Type"] = "application/json";
    if (token && method !== "GET") headers.Authorization = `Bearer ${token}`;
    let res;
    try {
      res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
    } catch (err) {
      throw new ApiError({ title: "Cannot reach the server", detail: `${method} ${path}: ${err.message || err}`, status: 0 });
    }
    const text = await res.text();
    let data = null;
    if (text) {
      try { data = JSON.parse(text); } catch { data = { detail: text.slice(0, 300) }; }
    }
    if (!res.ok) {
      const p = data && data.title ? data : { title: `HTTP ${res.status} ${res.statusText}`, detail: (data && data.detail) || "", status: res.status };
      if (res.status === 401 && opts.onUnauthorized) opts.onUnauthorized();
      throw new ApiError(p);
    }
    return { data, res };
  }

  const LOOPBACK = ["127.0.0.1", "localhost", "::1", "[::1]"];

  // The address of a 3D view to embed, for the viser server at `url` (what the API reports).
  // It is viser's own page, served by this server at /viewer/ with the console's key handler
  // added (Escape engages the e-stop from inside the view too), connected to that viser server.
  // On this machine it is loaded under the other loopback name (localhost <-> 127.0.0.1):
  // another site, so the browser renders it in a process of its own and a busy 3D view
  // (software WebGL) cannot slow the console's buttons, e-stop included. A console opened
  // from another machine reaches both on the host it came from.
  // Where WebGL runs in software (no GPU: SwiftShader, llvmpipe), every pixel of every frame of
  // a motion costs CPU (drawn, then read back for the software compositor); the view then
  // renders at this fraction of the window's pixel ratio (viser's own `fixedDpr`), which keeps
  // it responsive while a module moves (README: 0.5 fell to 32 frames/s on a busy host).
  const SOFTWARE_DPR = 0.35;
  let software;

  function softwareWebGL() {
    if (software === undefined) {
      try {
        const gl = document.createElement("canvas").getContext("webgl");
        const ext = gl && gl.getExtension("WEBGL_debug_renderer_info");
        const name = gl ? String(gl.getParameter(ext ? ext.UNMASKED_RENDERER_WEBGL : gl.RENDERER)) : "";
        software = /swiftshader|llvmpipe|softpipe|software/i.test(name);
        gl && gl.getExtension("WEBGL_lose_context")?.loseContext();
      } catch { software = false; }
    }
    return software;
  }

  function viewerFrame(url) {
    try {
      const v = new URL(url);
      const here = location.hostname;
      const host = LOOPBACK.includes(here) ? (here === "localhost" ? "127.0.0.1" : "localhost") : here;
      if (LOOPBACK.includes(v.hostname) || !LOOPBACK.includes(here)) v.hostname = host;
      const page = new URL("/viewer/", location.href);
      page.hostname = host;
      page.searchParams.set("websocket", `${v.protocol === "https:" ? "wss" : "ws"}://${v.host}`);
      if (softwareWebGL()) page.searchParams.set("fixedDpr", String(SOFTWARE_DPR * (window.devicePixelRatio || 1)));
      return page.toString();
    } catch { return url; }
  }

  // text for innerHTML: the five characters HTML gives meaning to, escaped
  const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));

  window.WorkcellApi = { call, ApiError, viewerFrame, esc };
})();
