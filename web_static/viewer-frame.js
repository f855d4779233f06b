/* Runs inside the embedded 3D view (GET /viewer/, viser's page served by this server).
 *
 * Escape engages the e-stop from here too, whatever has the keyboard inside the view:
 * the listener is on the window in the capture phase, so it runs before viser's own.
 * It posts to this server directly (the e-stop needs no token and no body) and tells the
 * console, so the console says where the stop came from.
 *
 * window.__workcellFrames counts animation frames, for the console's frame-rate test. */
(() => {
  "use strict";
  window.addEventListener("keydown", (e) => {
    if (e.key !== "Escape" || e.repeat) return;
    e.preventDefault();
    e.stopPropagation();
    fetch("/api/estop", { method: "POST" }).catch(() => {});
    try { window.parent.postMessage({ workcell: "estop", from: "3d-view" }, "*"); } catch { /* no parent */ }
  }, true);
  window.__workcellFrames = 0;
  const tick = () => { window.__workcellFrames += 1; requestAnimationFrame(tick); };
  requestAnimationFrame(tick);
})();
