"""A bounded fuzz run of the OpenAPI document (schemathesis), against the app as `workcell serve`
builds it (the console's files at "/"): every operation, valid and invalid inputs, and every check
schemathesis has: no 5xx; each status, media type, header and body as documented; a method a path does
not take answers 405 with Allow; a request the document refuses is refused, and one it takes is taken
(tests/server/fuzz_checks.py: but for what only the scenario or the cell can refuse).

The event stream (GET /api/events) never ends by design; it is left out here
and tested in test_events.py and test_uvicorn.py."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import CHECKS, load_all_checks
from schemathesis.specs.openapi.checks import positive_data_acceptance

from server.app import create_app
from server.settings import STATIC_DIR, Settings
from tests.server.fuzz_checks import accepted_but_for_the_scenario

_tmp = tempfile.TemporaryDirectory(prefix="workcell-fuzz-")
APP = create_app(Settings(time_scale="instant", viewer=False, seed=3, static_dir=STATIC_DIR, max_campaign_trials=20,
                          allow_hosts=("testserver", "localhost"),
                          data_dir=Path(_tmp.name)))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP).exclude(path="/api/events")
#: per operation: about 3,700 requests in all, ~30 s on 2 cores; WORKCELL_FUZZ_EXAMPLES=N for more
EXAMPLES = int(os.environ.get("WORKCELL_FUZZ_EXAMPLES", "100"))
load_all_checks()
CHECKS_RUN = [c for c in CHECKS.get_all() if c is not positive_data_acceptance]
assert accepted_but_for_the_scenario in CHECKS_RUN


@pytest.fixture(scope="module", autouse=True)
def _cleanup():
    yield
    from schemathesis.python import asgi
    asgi.shutdown_lifespans()
    _tmp.cleanup()


@schema.parametrize()
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_the_server_answers_as_its_document_says(case):
    response = case.call()
    assert response.status_code < 500, f"{case.method} {case.formatted_path}: {response.status_code} {response.text}"
    case.validate_response(response, checks=CHECKS_RUN)
