/* Workcell Twin console: the one HTTP helper of both panels (console.js, playback.js).
 *
 * WorkcellApi.call(method, path, body, {onUnauthorized}) sends JSON with the bearer token
 * of this tab (sessionStorage "workcell-token") on anything but GET, and answers
 * {data, res}; an error answer (an RFC 9457 problem) or an unreachable server throws
 * WorkcellApi.ApiError, whose .problem is the problem body. */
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

  window.WorkcellApi = { call, ApiError };
})();
