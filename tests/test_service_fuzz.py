"""Property-based fuzzing of every operation in the live server's OpenAPI schema (schemathesis).

One real `fidelity serve` per backend (SQLite, PostgreSQL). Every operation and method of
/openapi.json gets positive (schema-conforming) and negative (schema-violating) generated
requests, once with the valid ingest key and admin bearer token (so the validation behind auth
runs) and once with whatever auth headers schemathesis generates. The property: no 5xx, ever
(schemathesis' `not_a_server_error`). The API deliberately answers 401/403/404/413/422, so no
other schemathesis check runs; the auth outcomes are asserted separately below.

schemathesis' own pytest integration (`schemathesis.pytest.from_fixture`) does not run under the
pytest installed here (it reads the private `Function._nodeid`, gone in pytest 9), so each
operation's hypothesis strategy is driven by `@given` inside a plain test instead."""

from __future__ import annotations

from collections import Counter
from typing import Any

import pytest
import requests
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error

from .servers import ADMIN_TOKEN, API_KEY, HTTP, Server, histogram_for, served, session_report

MAX_EXAMPLES = 40
AUTH = {"x-api-key": API_KEY, "authorization": f"Bearer {ADMIN_TOKEN}"}
EVERY_OPERATION = {
    "GET /v1/settings", "POST /v1/analytics/sessions", "PUT /v1/admin/gpus/{gpu}/settings",
    "DELETE /v1/admin/gpus/{gpu}/settings", "GET /v1/admin/gpus", "POST /v1/admin/recompute",
    "GET /v1/dashboard", "GET /healthz", "GET /readyz", "HEAD /healthz", "HEAD /readyz",
    *(ROLLOUTS := {"POST /v1/admin/gpus/{gpu}/rollouts", "GET /v1/admin/rollouts",
                   "GET /v1/admin/rollouts/{rollout_id}", "POST /v1/admin/rollouts/{rollout_id}/promote",
                   "POST /v1/admin/rollouts/{rollout_id}/abort"}),
    *(RELEASES := {"GET /v1/admin/releases", "PUT /v1/admin/releases/{app_version}",
                   "DELETE /v1/admin/releases/{app_version}"}),
}
# operations whose only inputs are free-form optional headers (or none): no request violates
# their schema, so negative generation is unsatisfiable for them (hypothesis says so)
NOTHING_TO_NEGATE = {"GET /v1/admin/gpus", "POST /v1/admin/recompute", "GET /healthz", "GET /readyz",
                     "HEAD /healthz", "HEAD /readyz", "GET /v1/admin/releases"}
PROTECTED = {"POST /v1/analytics/sessions", "PUT /v1/admin/gpus/{gpu}/settings",
             "DELETE /v1/admin/gpus/{gpu}/settings", "GET /v1/admin/gpus", "POST /v1/admin/recompute",
             "GET /v1/dashboard", *ROLLOUTS, *RELEASES}
TIERS = ["very-low", "low", "medium", "high", "ultra"]  # simulator.workload's tier names
KNOWN_GPUS = ["adreno-530", "Adreno (TM) 530", "mali-g77mp11", "mali-g71mp8"]  # exact names
# derandomized: CI sees the same examples every run (a failure reproduces); widen by hand with
# more examples when hunting
FUZZ = settings(max_examples=MAX_EXAMPLES, deadline=None, database=None, derandomize=True,
                suppress_health_check=list(HealthCheck), report_multiple_bugs=False)


@pytest.fixture(scope="module")
def api_schema(running_server: Server) -> Any:
    schema = schemathesis.openapi.from_url(f"{running_server.url}/openapi.json", timeout=10)
    schema.config.update(base_url=running_server.url, request_timeout=30)
    schema.config.output.sanitization.update(enabled=False)  # test credentials: show the reproduction
    return schema


def _operations(schema: Any) -> list[Any]:
    return [result.ok() for result in schema.get_all_operations()]


def _report_semantics(report: Any, tier: str, sv: dict | None) -> None:
    """Satisfy in place what the schema cannot say: the settings the server served (GPU, tier,
    version, target), an average FPS that the histogram and the display allow, a battery that
    does not rise while not charging, thermal samples within the session. The generated ids,
    device, OS, probe, charging flag and thermal values stay as generated."""
    if not isinstance(report, dict):
        return
    if report.get("final_tier") is not None:
        report["final_tier"] = tier
    if sv is None or not all(k in report for k in ("duration_s", "battery_start_pct", "battery_end_pct")):
        if "tier" in report:
            report["tier"] = tier
        return
    target = int(sv["target_fps"])
    duration = report["duration_s"] if isinstance(report["duration_s"], int | float) else 900.0
    duration = min(max(float(duration), 60.0), 86400.0)
    fps = target * 0.99
    report.update(gpu=sv["gpu"], tier=sv["tier"], settings_version=sv["settings_version"],
                  target_fps=target, duration_s=duration, avg_fps=fps,
                  frame_time_histogram=histogram_for(fps, duration))
    if isinstance(report.get("app_version"), str):
        report["app_version"] = None
    start, end = report["battery_start_pct"], report["battery_end_pct"]
    if isinstance(start, int | float) and isinstance(end, int | float):
        report["battery_start_pct"], report["battery_end_pct"] = max(start, end), max(start, end)
    if isinstance(report.get("thermal"), list):
        report["thermal"] = [t for t in report["thermal"]
                             if isinstance(t, dict) and isinstance(t.get("t_s"), int | float)
                             and t["t_s"] <= duration]


def _meaningful_for(url: str) -> Any:
    def meaningful(pair: tuple[schemathesis.Case, tuple[str, str]]) -> schemathesis.Case:
        """A positive case made to pass the semantic checks too, so the code behind them runs
        (ingest's insert and rollups, an override on a real GPU) instead of stopping at a 422."""
        case, (tier, gpu) = pair
        body = case.body
        if isinstance(body, dict):
            sv = served(url)  # fresh: the fuzzed overrides change what is served
            for report in body["sessions"] if isinstance(body.get("sessions"), list) else [body]:
                _report_semantics(report, tier, sv)
        if "gpu" in (case.path_parameters or {}):
            case.path_parameters = {**case.path_parameters, "gpu": gpu}
        return case

    return meaningful


def _drive(strategy: st.SearchStrategy[schemathesis.Case], http: requests.Session, codes: Counter[int]) -> None:
    @given(case=strategy)
    @FUZZ
    def run(case: schemathesis.Case) -> None:
        response = case.call(session=http, timeout=30)
        codes[response.status_code] += 1
        case.validate_response(response, checks=[not_a_server_error])
        assert response.status_code < 500, response.text[:300]

    run()


def _fuzz(schema: Any, fixed_headers: dict[str, str] | None,
          url: str) -> tuple[dict[str, Counter[int]], list[str]]:
    """Every operation x both generation modes; returns status codes seen and the 5xx found."""
    seen: dict[str, Counter[int]] = {}
    failures: list[str] = []
    with requests.Session() as http:
        for operation in _operations(schema):
            codes = seen.setdefault(operation.label, Counter())
            for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
                if mode is GenerationMode.NEGATIVE and operation.label in NOTHING_TO_NEGATE:
                    continue
                strategy = operation.as_strategy(generation_mode=mode, headers=fixed_headers)
                if mode is GenerationMode.POSITIVE:  # half as generated, half semantically valid
                    strategy = st.one_of(strategy, st.tuples(strategy, st.tuples(
                        st.sampled_from(TIERS), st.sampled_from(KNOWN_GPUS))).map(_meaningful_for(url)))

                try:
                    _drive(strategy, http, codes)
                except (Exception, BaseExceptionGroup) as exc:  # every operation's failures, not the first
                    failures.append(f"{operation.label} [{mode.value}]: {type(exc).__name__}: "
                                    f"{str(exc)[:2000]}")
    return seen, failures


def test_the_schema_lists_every_endpoint(api_schema: Any) -> None:
    """Guards the fuzz tests against silently fuzzing fewer operations than the API has."""
    assert {op.label for op in _operations(api_schema)} == EVERY_OPERATION


@pytest.mark.both_backends
def test_no_server_errors_authenticated(api_schema: Any, running_server: Server) -> None:
    seen, failures = _fuzz(api_schema, AUTH, running_server.url)
    assert not failures, "\n\n".join(failures)
    assert set(seen) == EVERY_OPERATION
    for label in EVERY_OPERATION:  # operations with no inputs to vary are called just once
        least = 1 if label in NOTHING_TO_NEGATE else MAX_EXAMPLES
        assert sum(seen[label].values()) >= least, (label, seen[label])
    for label in PROTECTED:  # the credentials got through: validation behind auth was exercised
        assert seen[label][401] + seen[label][403] < sum(seen[label].values()), (label, seen[label])
    for label in ("POST /v1/analytics/sessions", "PUT /v1/admin/gpus/{gpu}/settings"):
        assert seen[label][200] > 0 and seen[label][422] > 0, (label, seen[label])


# SQLite only (conftest.py): every generated key and token is refused by the auth dependencies
# before any query, so the backend is never reached
def test_no_server_errors_with_generated_auth_headers(api_schema: Any, running_server: Server) -> None:
    seen, failures = _fuzz(api_schema, None, running_server.url)
    assert not failures, "\n\n".join(failures)
    for label in PROTECTED:  # generated keys and tokens never get in
        ok = {code: n for code, n in seen[label].items() if 200 <= code < 300}
        assert not ok, (label, seen[label])
        assert seen[label][401] + seen[label][403] > 0, (label, seen[label])


@pytest.mark.both_backends
@pytest.mark.parametrize("field", ["gpu", "device_model", "os"])
def test_nul_characters_are_a_422_not_a_500(running_server: Server, field: str) -> None:
    """Found by the fuzzing above: PostgreSQL text cannot hold NUL, so a report with one in a
    string was a 500 there (and stored as is into SQLite); now both refuse it up front."""
    r = HTTP.post(f"{running_server.url}/v1/analytics/sessions", headers={"X-Api-Key": API_KEY},
                   json=session_report(f"nul-{field}", served(running_server.url), **{field: "Adreno\x00 530"}))
    assert r.status_code == 422, r.text
    assert "NUL" in r.text
    pin = HTTP.put(f"{running_server.url}/v1/admin/gpus/adreno-530/settings",
                    headers={"Authorization": f"Bearer {ADMIN_TOKEN}"},
                    json={"tier": "low", "target_fps": 30, "reason": "launch\x00"})
    assert pin.status_code == 422, pin.text
