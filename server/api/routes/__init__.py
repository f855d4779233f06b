"""One router per resource; `ROUTERS` is the order in which the app includes them."""

from . import (
    calibration,
    campaigns,
    cell,
    estop,
    events,
    health,
    insertions,
    jobs,
    localize,
    modules,
    playback,
    scenarios,
    sessions,
    sweeps,
    viewer_frame,
)

ROUTERS = [health.router, cell.router, scenarios.router, modules.router, calibration.router, localize.router,
           insertions.router, campaigns.router, sweeps.router, jobs.router, estop.router, events.router,
           sessions.router, playback.router, viewer_frame.router]
