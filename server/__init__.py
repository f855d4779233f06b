"""The Workcell Twin service: one process that hosts the interactive cell and
serves a REST API (with Server-Sent Events) for the operator console and any
HTTP client, with the 3D viewer beside it.

    from server.app import create_app
    from server.settings import Settings
    app = create_app(Settings(time_scale="instant", viewer=False))

Nothing is built at import time: the cell, the event bus, the job runner and the
viewer are made in the app's lifespan. The twin's core never imports this package
(`twin/cli.py` imports it lazily, for `workcell serve`).
"""
