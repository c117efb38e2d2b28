"""The OpenAPI schema as game-client teams integrate against it: security schemes, every status
code the code can answer, a summary and examples on every operation, every report field described
with its unit; and the HTTP conventions it documents (HEAD on the probes, If-None-Match: *)."""

from __future__ import annotations

from typing import Any

import httpx
import pytest

from .servers import HTTP, Server

SCHEMES = {"ApiKey": ("apiKey", "X-Api-Key"), "AdminToken": ("http", "bearer"),
           "DashboardToken": ("http", "bearer")}
SECURITY = {"POST /v1/analytics/sessions": "ApiKey", "GET /v1/dashboard": "DashboardToken",
            "PUT /v1/admin/gpus/{gpu}/settings": "AdminToken",
            "DELETE /v1/admin/gpus/{gpu}/settings": "AdminToken", "GET /v1/admin/gpus": "AdminToken",
            "POST /v1/admin/recompute": "AdminToken",
            **dict.fromkeys(("GET /v1/admin/releases", "PUT /v1/admin/releases/{app_version}",
                             "DELETE /v1/admin/releases/{app_version}"), "AdminToken"),
            **dict.fromkeys(("POST /v1/admin/gpus/{gpu}/rollouts", "GET /v1/admin/rollouts",
                             "GET /v1/admin/rollouts/{rollout_id}",
                             "POST /v1/admin/rollouts/{rollout_id}/promote",
                             "POST /v1/admin/rollouts/{rollout_id}/abort"), "AdminToken")}
CODES = {"POST /v1/analytics/sessions": {"200", "401", "403", "409", "413", "422", "429", "503"},
         "GET /v1/dashboard": {"200", "401", "403", "404", "422"},
         "PUT /v1/admin/gpus/{gpu}/settings": {"200", "401", "403", "404", "413", "422"},
         "DELETE /v1/admin/gpus/{gpu}/settings": {"200", "401", "403", "404", "422"},
         "GET /v1/admin/gpus": {"200", "401", "403"}, "POST /v1/admin/recompute": {"200", "401", "403"},
         "GET /v1/admin/releases": {"200", "401", "403"},
         "PUT /v1/admin/releases/{app_version}": {"200", "401", "403", "413", "422"},
         "DELETE /v1/admin/releases/{app_version}": {"200", "401", "403", "404", "409", "422"},
         "GET /v1/settings": {"200", "304", "422", "429"}, "GET /readyz": {"200", "503"},
         "HEAD /readyz": {"200", "503"}, "GET /healthz": {"200"}, "HEAD /healthz": {"200"},
         # staged rollouts (issue 15)
         "POST /v1/admin/gpus/{gpu}/rollouts": {"201", "401", "403", "404", "409", "413", "422"},
         "GET /v1/admin/rollouts": {"200", "401", "403", "422"},
         "GET /v1/admin/rollouts/{rollout_id}": {"200", "401", "403", "404", "422"},
         "POST /v1/admin/rollouts/{rollout_id}/promote": {"200", "401", "403", "404", "409", "413", "422"},
         "POST /v1/admin/rollouts/{rollout_id}/abort": {"200", "401", "403", "404", "409", "413", "422"}}
# a route behind a token may answer 429 (failed tokens of one source used up)
CODES = {k: v | {"429"} if "401" in v else v for k, v in CODES.items()}
UNITS = {"duration_s": "seconds", "avg_fps": "FPS", "target_fps": "FPS", "probe_fps": "FPS",
         "battery_start_pct": "percent", "battery_end_pct": "percent", "t_s": "seconds",
         "edges_ms": "milliseconds"}


@pytest.fixture(scope="module")
def spec(running_server: Server) -> dict[str, Any]:
    return dict(HTTP.get(f"{running_server.url}/openapi.json").json())


def _operations(spec: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {f"{m.upper()} {p}": op for p, ops in spec["paths"].items() for m, op in ops.items()}


def test_credentials_are_security_schemes_not_header_parameters(spec: dict[str, Any]) -> None:
    schemes = spec["components"]["securitySchemes"]
    for name, (kind, detail) in SCHEMES.items():
        assert schemes[name]["type"] == kind, name
        assert (schemes[name].get("name") or schemes[name].get("scheme")) == detail, name
        assert schemes[name]["description"]
    ops = _operations(spec)
    for label, op in ops.items():
        headers = [p["name"].lower() for p in op.get("parameters", []) if p["in"] == "header"]
        assert "x-api-key" not in headers and "authorization" not in headers, label
        want = SECURITY.get(label)
        assert op.get("security") == ([{want: []}] if want else None), label


def test_every_status_code_is_documented(spec: dict[str, Any]) -> None:
    ops = _operations(spec)
    assert set(ops) == set(CODES)
    for label, op in ops.items():
        assert set(op["responses"]) == CODES[label], label
    ingest = ops["POST /v1/analytics/sessions"]["responses"]
    assert "Retry-After" in ingest["429"]["headers"] and "Retry-After" in ingest["503"]["headers"]
    assert ingest["409"]["content"]["application/json"]["example"]["conflicts"]


def test_every_operation_has_a_summary_and_examples(spec: dict[str, Any]) -> None:
    for label, op in _operations(spec).items():
        assert op.get("summary"), label
        answer = op["responses"].get("200") or op["responses"]["201"]  # 201: a rollout started
        content = answer["content"]["application/json"]
        assert content.get("example") or content["examples"], label  # one or the other, never both
        assert not ("example" in content and "examples" in content), label
        body = op.get("requestBody", {}).get("content", {}).get("application/json", {})
        params = [p for p in op.get("parameters", []) if p.get("example") is not None or p.get("examples")]
        assert body.get("examples") or params or "Example request" in op.get("description", ""), label
        assert "Example request" in op.get("description", ""), label  # a ready-to-run line on each


def test_every_report_field_is_described_with_its_unit(spec: dict[str, Any]) -> None:
    schemas = spec["components"]["schemas"]
    for model in ("SessionReportIn", "Histogram", "ThermalSample"):
        for name, prop in schemas[model]["properties"].items():
            desc = prop.get("description", "")
            assert desc, (model, name)
            if name in UNITS:
                assert UNITS[name] in desc, (model, name, desc)


def test_head_on_the_probes_and_if_none_match_star(running_server: Server) -> None:
    for path in ("/healthz", "/readyz"):
        r = httpx.head(f"{running_server.url}{path}")
        assert r.status_code == 200 and r.content == b"", path
    r = HTTP.get(f"{running_server.url}/v1/settings", params={"gpu": "Adreno (TM) 530"},
                  headers={"If-None-Match": "*"})
    assert r.status_code == 304 and r.headers["etag"]


def test_every_body_route_answers_413_as_documented_and_settings_declare_if_none_match(
        spec: dict[str, Any], running_server: Server) -> None:
    """The body limit is middleware, so it answers on every route that takes a body (not only
    ingest): the schema says so on each, and the server does answer 413 on an admin route."""
    from .servers import ADMIN

    bodies = [label for label, op in _operations(spec).items() if "requestBody" in op]
    assert len(bodies) >= 5 and all("413" in _operations(spec)[b]["responses"] for b in bodies)
    r = HTTP.put(f"{running_server.url}/v1/admin/gpus/adreno-530/settings", headers=ADMIN,
                  content=b'{"tier": "' + b"x" * 3_000_000 + b'"}')
    assert r.status_code == 413 and "request body over" in r.json()["detail"]
    headers = [p for p in _operations(spec)["GET /v1/settings"]["parameters"] if p["in"] == "header"]
    assert [p["name"] for p in headers] == ["If-None-Match"]


def test_settings_examples_show_a_supported_and_an_unsupported_answer(spec: dict[str, Any],
                                                                       running_server: Server) -> None:
    """Both answers a game must handle, each as the server gives it (every field, and valid)."""
    from service.schemas import SettingsOut

    answer = _operations(spec)["GET /v1/settings"]["responses"]["200"]
    examples = answer["content"]["application/json"]["examples"]
    assert set(examples) == {"supported", "unsupported"}
    for name, gpu in (("supported", "Adreno (TM) 530"), ("unsupported", "Mali-400 MP")):
        example = examples[name]["value"]
        assert SettingsOut.model_validate(example).model_dump(mode="json") == example, name
        real = HTTP.get(f"{running_server.url}/v1/settings", params={"gpu": gpu}).json()
        assert set(example) == set(real) and example["supported"] is real["supported"], (name, real)
        assert (example["profile"], example["match"], example["via"], example["configuration"]) == (
            real["profile"], real["match"], real["via"], real["configuration"]), (name, real)
    unsupported = examples["unsupported"]["value"]
    assert unsupported["tier"] is None and unsupported["reason"] == real["reason"]


def test_ingest_documents_both_body_shapes_and_the_dashboard_its_window(spec: dict[str, Any]) -> None:
    ops = _operations(spec)
    body = ops["POST /v1/analytics/sessions"]["requestBody"]["content"]["application/json"]
    refs = {s["$ref"].rsplit("/", 1)[-1] for s in body["schema"]["oneOf"]}
    assert refs == {"SessionReportIn", "SessionBatchIn"} and set(body["examples"]) == {"one report", "a batch"}
    assert "both: the later start" in ops["GET /v1/dashboard"]["description"]


def test_every_example_is_valid_against_its_own_schema(spec: dict[str, Any]) -> None:
    """Mock servers and contract tools take the examples at their word: each answer's and each
    body's example must be an instance of the schema beside it (FastAPI dropped every null from
    them, so a started rollout's example lacked its required `ended_at`; the dashboard's edges held
    a "..."), checked as JSON Schema 2020-12 against the document's own components."""
    import jsonschema_rs  # schemathesis' validator

    checked = 0
    for label, op in _operations(spec).items():
        contents = [(f"{label} {status}", r.get("content", {}).get("application/json"))
                    for status, r in op.get("responses", {}).items()]
        contents.append((f"{label} body", op.get("requestBody", {}).get("content", {}).get("application/json")))
        for where, content in contents:
            if not content or "schema" not in content:
                continue
            schema = {**content["schema"], "components": spec["components"]}
            validator = jsonschema_rs.Draft202012Validator(schema)
            values = ([content["example"]] if "example" in content else
                      [e["value"] for e in content.get("examples", {}).values()])
            for value in values:
                errors = [f"{'/'.join(map(str, e.instance_path))}: {e.message}"
                          for e in validator.iter_errors(value)]
                assert not errors, (where, errors[:3])
                checked += 1
    assert checked >= 25  # every operation's success answer at least, and the bodies
