"""What schemathesis checks of this server, beside its own checks: a request the document takes is
taken, but for what only the scenario or the cell can refuse.

`positive_data_acceptance` wants any request the document takes answered 2xx (or 401, 403, 404, 409,
429). The document cannot say what only the scenario or the cell knows: a `set` path the scenario has
not got, a value out of a parameter's range, a speed above its axis limit, a turn of a module with no
theta axis. Those the server refuses with a 422 of their own types (`invalid-scenario`,
`invalid-request`, as the document's 422 says); a 422 `validation-error` is the document's own refusal,
and it answers no request the document takes.

For the CLI: SCHEMATHESIS_HOOKS=tests.server.fuzz_checks, then
`--checks all --exclude-checks positive_data_acceptance` (the one here runs with them)."""

from __future__ import annotations

import schemathesis
from schemathesis.specs.openapi.checks import positive_data_acceptance

VALIDATION_ERROR = "/problems/validation-error"


def _problem_type(response) -> str | None:
    try:
        body = response.json()
    except Exception:
        return None
    return body.get("type") if isinstance(body, dict) else None


@schemathesis.check
def accepted_but_for_the_scenario(ctx, response, case):
    """positive_data_acceptance, but a 422 that is not a validation-error (the scenario's or the cell's
    refusal) counts as taken."""
    if response.status_code == 422 and _problem_type(response) != VALIDATION_ERROR:
        return None
    return positive_data_acceptance(ctx, response, case)
