"""Suite-wide: the servers that tests start record their sessions (server.recorder)
into the default data folder unless told otherwise; point that default
($XDG_DATA_HOME/workcell-twin) at a temporary folder, so a test run never writes
into the user's own data folder."""

from __future__ import annotations

import os
import shutil
import tempfile

_made: list[str] = []


def pytest_configure(config):
    path = tempfile.mkdtemp(prefix="workcell-test-data-")
    _made.append(path)
    os.environ["XDG_DATA_HOME"] = path


def pytest_unconfigure(config):
    for path in _made:
        shutil.rmtree(path, ignore_errors=True)
