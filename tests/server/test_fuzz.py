"""A bounded fuzz run of the OpenAPI document (schemathesis): every operation,
valid and invalid inputs, and no answer is a 5xx. Also checks each response
against its documented schema and media type.

The event stream (GET /api/events) never ends by design; it is left out here
and tested in test_events.py and test_uvicorn.py."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import content_type_conformance, response_schema_conformance

from server.app import create_app
from server.settings import Settings

_tmp = tempfile.TemporaryDirectory(prefix="workcell-fuzz-")
APP = create_app(Settings(time_scale="instant", viewer=False, seed=3, static_dir=None, max_campaign_trials=20,
                          allow_hosts=("testserver", "localhost"),
                          data_dir=Path(_tmp.name)))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP).exclude(path="/api/events")
#: per operation: several hundred requests in all; WORKCELL_FUZZ_EXAMPLES=150 runs over 5,000
EXAMPLES = int(os.environ.get("WORKCELL_FUZZ_EXAMPLES", "20"))


@pytest.fixture(scope="module", autouse=True)
def _cleanup():
    yield
    from schemathesis.python import asgi
    asgi.shutdown_lifespans()
    _tmp.cleanup()


@schema.parametrize()
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_no_server_errors(case):
    response = case.call()
    assert response.status_code < 500, f"{case.method} {case.formatted_path}: {response.status_code} {response.text}"
    case.validate_response(response, checks=[not_a_server_error, content_type_conformance,
                                             response_schema_conformance])
