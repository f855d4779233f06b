"""The OpenAPI document: short, stable operation ids a generated client can call
its functions by (FastAPI's default, `get_job_api_jobs__job_id__get`, is
neither), and jobs typed by their kind."""

from __future__ import annotations

import re

import pytest

pytestmark = pytest.mark.anyio

STABLE = [  # renaming one breaks every generated client: change it on purpose only
    "health", "get_cell", "cell_reset", "cell_recover", "list_scenarios", "get_scenario", "modules_jog",
    "modules_jog_check",
    "modules_pick", "modules_put_back", "calibrate", "get_calibration", "localize_sniffer", "localize_peg",
    "localize_hole", "insert", "list_insertions", "campaign", "sweep", "sweep_file", "list_jobs", "jobs_cancel_all",
    "get_job",
    "cancel_job", "get_estop", "estop_engage", "estop_release", "events", "events_history", "list_sessions",
    "get_session", "delete_session", "session_events", "export_session", "playback_get_state", "playback_start",
    "playback_timeline", "playback_pause", "playback_resume", "playback_seek", "playback_step", "playback_speed",
    "playback_loop", "playback_stop"]


async def test_operation_ids_are_short_unique_and_stable(client):
    doc = (await client.get("/openapi.json")).json()
    ids = [op["operationId"] for item in doc["paths"].values() for op in item.values()]
    assert len(set(ids)) == len(ids)
    assert all(re.fullmatch(r"[a-z][a-z_]{2,24}", i) for i in ids), ids
    assert sorted(ids) == sorted(STABLE)


async def test_a_job_is_typed_by_its_kind(client):
    """GET /api/jobs/{id} answers one of three job models, told apart by `kind`,
    each with its own result schema (not an untyped dict)."""
    doc = (await client.get("/openapi.json")).json()
    schema = doc["paths"]["/api/jobs/{job_id}"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]
    mapping = schema["discriminator"]["mapping"]
    assert schema["discriminator"]["propertyName"] == "kind"
    assert set(mapping) == {"insertion", "campaign", "sweep"}
    models = doc["components"]["schemas"]
    results = {}
    for kind, ref in mapping.items():
        job = models[ref.rsplit("/", 1)[1]]
        assert job["properties"]["kind"]["const"] == kind
        results[kind] = [alt.get("$ref", "").rsplit("/", 1)[-1] for alt in job["properties"]["result"]["anyOf"]]
    assert results == {"insertion": ["InsertionResult", ""], "campaign": ["CampaignResult", ""],
                       "sweep": ["SweepResult", ""]}
    assert {"inserted", "radial_error_um"} <= set(models["Outcome"]["properties"])


# ---- the document and the server agree (issue 29, item 8) -----------------------------------------------
def _operations(doc: dict):
    for path, item in doc["paths"].items():
        for method, op in item.items():
            yield path, method, op


def _concrete(path: str) -> str:
    return path.replace("{module}", "gripper").replace("{job_id}", "nojob").replace("{name}", "x") \
        .replace("{session_id}", "nosession")


@pytest.mark.parametrize("raw", [b'{"hole": "\x80"}', b"[" * 100_000, b"\xff\xfe\xfd"])
async def test_a_body_that_is_not_json_is_a_documented_422_on_every_operation_with_a_body(client, problem, raw):
    doc = (await client.get("/openapi.json")).json()
    with_body = [(p, m, op) for p, m, op in _operations(doc) if "requestBody" in op]
    assert len(with_body) >= 11
    for path, method, op in with_body:
        assert "application/problem+json" in op["responses"]["422"]["content"], (method, path)
        r = await client.request(method, _concrete(path), content=raw, headers={"content-type": "application/json"})
        body = problem(r, 422, "validation-error")
        assert body["errors"][0]["type"] == "json_invalid", (method, path, body)


async def test_another_method_on_a_path_answers_405_with_allow_where_the_console_is_served(app_with, problem):
    """The console's files are mounted at "/": a GET of a POST-only path reached them (404)."""
    from server.settings import STATIC_DIR
    async with app_with(static_dir=STATIC_DIR) as c:
        doc = (await c.get("/openapi.json")).json()
        assert "405" in doc["info"]["description"] and "Allow" in doc["info"]["description"]
        paths = 0
        for path, item in doc["paths"].items():
            other = [m for m in ("get", "post", "delete", "put", "patch") if m not in item]
            for method in other:
                r = await c.request(method, _concrete(path))
                problem(r, 405)
                allow = {m.lower() for m in r.headers["allow"].split(", ")}
                assert set(item) <= allow, (method, path, r.headers["allow"])
            paths += bool(other)
        assert paths >= 18
        assert (await c.get("/")).status_code == 200  # the console itself
        problem(await c.get("/api/no-such-thing"), 404)


async def test_jog_check_declares_the_limits_it_enforces(client, problem):
    doc = (await client.get("/openapi.json")).json()
    query, = [p for p in doc["paths"]["/api/modules/{module}/jog/check"]["get"]["parameters"] if p["in"] == "query"]
    params = query["schema"]["properties"]
    assert params["speed_mm_s"]["minimum"] == 0.01 and params["speed_mm_s"]["maximum"] == 10_000
    assert params["dx_mm"]["maximum"] == 2000 and params["x_mm"]["minimum"] == -5000
    assert params["theta_deg"]["maximum"] == 360
    problem(await client.get("/api/modules/gripper/jog/check", params={"dx_mm": 1, "speed_mm_s": 0.001}), 422)
    assert (await client.get("/api/modules/gripper/jog/check", params={"dx_mm": 1, "speed_mm_s": 0.01})
            ).status_code == 200


async def test_an_integer_bound_is_written_as_an_exact_integer(client):
    r = await client.get("/openapi.json")
    seed = r.json()["components"]["schemas"]["ResetRequest"]["properties"]["seed"]["anyOf"][0]
    assert seed == {"type": "integer", "minimum": 0, "exclusiveMaximum": 2**63}
    assert '"exclusiveMaximum":9223372036854775808' in r.text and "e+18" not in r.text

    def floats(node):
        if isinstance(node, dict):
            if node.get("type") == "integer":
                yield from (k for k, v in node.items() if isinstance(v, float))
            for v in node.values():
                yield from floats(v)
        elif isinstance(node, list):
            for v in node:
                yield from floats(v)
    assert list(floats(r.json())) == []


async def test_an_integral_float_is_an_integer(client, problem):
    """JSON Schema counts 29.0 as an integer: so does the server (29.5 and true it refuses)."""
    r = await client.post("/api/cell/reset", json={"seed": 29.0})
    assert r.status_code == 200, r.text
    assert (await client.get("/api/health")).json()["seed"] == 29
    for seed in (29.5, True, "29", 2.0**63, float("1e300")):
        problem(await client.post("/api/cell/reset", json={"seed": seed}), 422, "validation-error")
    r = await client.post("/api/campaigns", json={"scenario": "paper-1993", "trials": 3.0, "seed": 1.0})
    assert r.status_code == 202, r.text
    problem(await client.post("/api/campaigns", json={"scenario": "paper-1993", "trials": 3.5}), 422)


async def test_the_bearer_token_is_documented_as_the_server_asks_for_it(client, app_with):
    doc = (await client.get("/openapi.json")).json()  # no token: nothing asks for one
    assert not [(p, m) for p, m, op in _operations(doc) if "security" in op]
    assert "securitySchemes" not in doc.get("components", {})
    async with app_with(token="t0ken") as c:
        doc = (await c.get("/openapi.json")).json()
        secured = {(p, m) for p, m, op in _operations(doc) if op.get("security") == [{"HTTPBearer": []}]}
        changing = {(p, m) for p, m, _ in _operations(doc) if m in ("post", "delete")}
        assert secured == changing - {("/api/estop", "post")}
        assert (await c.post("/api/estop")).status_code == 200  # anyone may stop the cell
        assert (await c.post("/api/estop/release")).status_code == 401


JOGS = [{"dx_mm": 1}, {"dx_mm": 1, "dz_mm": 2, "speed_mm_s": 5}, {"x_mm": 400, "y_mm": None}, {"z_mm": 50},
        {"dtheta_deg": 5}, {"theta_deg": 0, "speed_mm_s": 5}, {"dx_mm": 1, "x_mm": None, "theta_deg": None},
        {}, {"speed_mm_s": 5}, {"dx_mm": None}, {"dx_mm": 1, "x_mm": 2}, {"dy_mm": 1, "dtheta_deg": 2},
        {"z_mm": 1, "theta_deg": 2}, {"dtheta_deg": 1, "theta_deg": 2}, {"dx_mm": 1, "y_mm": 2, "theta_deg": 3}]


async def test_the_jog_bodys_one_kind_rule_is_in_the_document(client):
    """A step, a target, a turn or a turn to: the document refuses what the server refuses."""
    import jsonschema
    doc = (await client.get("/openapi.json")).json()
    check = jsonschema.Draft202012Validator(doc["components"]["schemas"]["JogRequest"])
    verdicts = []
    for body in JOGS:
        r = await client.post("/api/modules/gripper/jog", json=body)
        verdicts.append((body, check.is_valid(body), r.status_code != 422))
    assert all(doc_ok == server_ok for _, doc_ok, server_ok in verdicts), verdicts
    assert sum(ok for _, ok, _ in verdicts) == 7


async def test_jog_check_has_the_one_kind_rule_in_the_document(client):
    """Its query's fields depend on each other: one exploded form object (the same query string on the
    wire) whose schema has the rule, as the body's has."""
    import jsonschema
    doc = (await client.get("/openapi.json")).json()
    params = doc["paths"]["/api/modules/{module}/jog/check"]["get"]["parameters"]
    query, = [p for p in params if p["in"] == "query"]
    assert (query["style"], query["explode"], query["required"]) == ("form", True, True)
    assert query["schema"]["not"] == doc["components"]["schemas"]["JogRequest"]["not"]
    check = jsonschema.Draft202012Validator(query["schema"])
    verdicts = []
    for body in JOGS:
        given = {k: v for k, v in body.items() if v is not None}  # (a query has no nulls)
        r = await client.get("/api/modules/gripper/jog/check", params=given)
        verdicts.append((given, check.is_valid(given), r.status_code != 422))
    assert all(doc_ok == server_ok for _, doc_ok, server_ok in verdicts), verdicts


SETS = [{"hole.clearance_um": 30}, {"a.b_2.C": [1, "x", None, True]}, {"x": [[[[]]]]}, {"x": [[["s"]]]}, {"x": None},
        {"x": -1e12}, {"x": 1e13}, {"bad path": 1}, {"a..b": 1}, {"1a": 1}, {"a\n": 1}, {"x": {"y": 1}},
        {"x": "s" * 1001}, {"x": [1] * 101}, {"x": [[[[1]]]]}, {"x": [[{"y": 1}]]}, {f"k{i}": 1 for i in range(65)}]


async def test_a_campaigns_overrides_are_checked_as_the_document_says(client):
    """`set`: dotted paths, and values of the kinds and sizes the server takes (what a scenario makes of
    them is its own refusal: an unknown path, a value out of range)."""
    import jsonschema
    doc = (await client.get("/openapi.json")).json()
    check = jsonschema.Draft202012Validator(doc["components"]["schemas"]["CampaignRequest"]["properties"]["set"])
    verdicts = []
    for overrides in SETS:  # (an unknown scenario: nothing runs)
        r = await client.post("/api/campaigns", json={"scenario": "no-such-scenario", "set": overrides})
        refused = r.status_code == 422 and r.json()["type"] == "/problems/validation-error"
        verdicts.append((str(overrides)[:40], check.is_valid(overrides), not refused))
    assert all(doc_ok == server_ok for _, doc_ok, server_ok in verdicts), verdicts
    assert sum(ok for _, ok, _ in verdicts) == 6


async def test_a_422_says_which_refusals_are_the_documents_and_which_the_scenarios(client):
    """(tests/server/fuzz_checks.py leaves a scenario's or the cell's 422 to them, as this says.)"""
    doc = (await client.get("/openapi.json")).json()
    for path in ("/api/campaigns", "/api/sweeps", "/api/modules/{module}/jog"):
        text = doc["paths"][path]["post"]["responses"]["422"]["description"]
        assert all(kind in text for kind in ("validation-error", "invalid-scenario", "invalid-request")), text


VARIES = ["hole.clearance_um=10:40:2", " hole.clearance_um = 10,20 ", "hole.clearance_um=\n10", "=1",
          "hole.clearance_um=", "hole.clearance_um=  ", "hole clearance_um=1", "0=1", "hole.clearance_um"]


async def test_a_sweeps_axes_have_their_form_in_the_document(client):
    """What the twin reads as an axis matches the document's pattern; what does not, it refuses."""
    import jsonschema
    doc = (await client.get("/openapi.json")).json()
    check = jsonschema.Draft202012Validator(doc["components"]["schemas"]["SweepRequest"]["properties"]["vary"])
    verdicts = []
    for axis in VARIES:
        r = await client.post("/api/sweeps", json={"scenario": "paper-1993", "trials": 1, "vary": [axis]})
        verdicts.append((axis, check.is_valid([axis]), r.status_code == 202))
    await client.delete("/api/jobs")
    assert all(doc_ok == server_ok for _, doc_ok, server_ok in verdicts), verdicts
    assert sum(ok for _, ok, _ in verdicts) == 3
