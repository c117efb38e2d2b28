"""The Python client against the client protocol's test vectors (`docs/protocol/vectors.json`), the
cases a port to another engine's language runs too: a fake clock and sleep, and a scripted HTTP
transport (`httpx.MockTransport`), beside the real-server tests of test_client_library.py.

Each case is the protocol's own statement; a case this client fails is a bug in one of them."""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any

import httpx
import pytest

from client import analytics_queue, settings_client
from client.analytics_queue import AnalyticsQueue
from client.session_report import HIST_EDGES_MS, histogram
from client.settings_client import SettingsClient, backoff_s, bundled_defaults
from client.state_dir import atomic_write_json

from .fake_clock import START, FakeClock

VECTORS = json.loads((Path(__file__).resolve().parents[1] / "docs" / "protocol" / "vectors.json").read_text())


def _scripted(answers: list[dict[str, Any]], clock: FakeClock | None,
              seen: list[httpx.Request]) -> httpx.MockTransport:
    queue = list(answers)

    def handle(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        assert queue, f"more requests than the case scripts: {request.url}"
        a = queue.pop(0)
        if clock is not None and "takes_s" in a:  # an attempt lasts until its own timeout at most
            timeout = request.extensions.get("timeout", {}).get("read") or a["takes_s"]
            clock.t += min(a["takes_s"], timeout)
        if a.get("error") == "connect":
            raise httpx.ConnectError("connection refused", request=request)
        if a.get("error") == "timeout":
            raise httpx.ReadTimeout("timed out", request=request)
        return httpx.Response(a["status"], headers=a.get("headers", {}), json=a.get("body"))

    return httpx.MockTransport(handle)


def _in(value: float, rng: list[float]) -> bool:
    return rng[0] - 1e-9 <= value <= rng[1] + 1e-9


@pytest.mark.parametrize("case", VECTORS["backoff"], ids=lambda c: f"attempt-{c['attempt']}")
def test_backoff_vectors(case: dict[str, Any]) -> None:
    rng = random.Random(case["attempt"])
    for _ in range(200):
        wait = backoff_s(case["attempt"], case["base_s"], case["cap_s"], rng)
        assert _in(wait, [case["min_s"], case["max_s"]])


@pytest.mark.parametrize("case", VECTORS["settings"], ids=lambda c: c["name"][:60])
def test_settings_vectors(case: dict[str, Any], tmp_path: Path) -> None:
    d = VECTORS["settings_defaults"]
    cfg = {**d["config"], **case.get("config", {})}
    params = d["request"]["params"]
    (tmp_path / "install_id").write_text(params["install_id"])
    clock, seen = FakeClock(), []
    base_url = cfg.pop("base_url", "http://fidelity.test")
    sc = SettingsClient(base_url, str(tmp_path), params["gpu"], params["device_model"], clock=clock,
                        sleep=clock.sleep, rng=random.Random(0),
                        transport=_scripted(case["responses"], clock, seen), **cfg)
    assert sc.params == params  # the cache key is exactly the request's parameters
    if case["cache"] is not None:
        c = case["cache"]
        atomic_write_json(sc.cache_path, {
            "key": {**params, **c.get("key", {})}, "body": c["body"], "etag": c["etag"],
            "fetched_at": START - c["fetched_ago_s"], "failures": c.get("failures", 0),
            "retry_at": START + c["retry_in_s"] if "retry_in_s" in c else 0.0})
    s = sc.fetch()
    e = case["expect"]
    assert s.source == e["source"]
    assert len(seen) == sc.requests == e["requests"]
    for r in seen:
        assert r.url.path == d["request"]["path"] and dict(r.url.params) == params
    for key in ("tier", "target_fps", "settings_version", "supported"):
        if key in e:
            assert getattr(s, key) == e[key], key
    if s.source == "bundled":
        b = d["bundled"]
        assert (s.tier, s.target_fps, s.settings_version) == (b["tier"], b["target_fps"], b["settings_version"])
        assert bundled_defaults().tier == b["tier"]
    if "if_none_match" in e:
        assert [r.headers.get("if-none-match") for r in seen] == e["if_none_match"]
    if "sleeps_s" in e:
        assert len(clock.sleeps) == len(e["sleeps_s"]) and all(map(_in, clock.sleeps, e["sleeps_s"]))
    if "elapsed_max_s" in e:
        assert clock.t - START <= e["elapsed_max_s"] + 1e-9
    if "error_contains" in e:
        assert e["error_contains"] in (s.error or "")
    cached = json.loads(sc.cache_path.read_text()) if sc.cache_path.exists() else {}
    if "cached_etag" in e:
        assert cached["etag"] == e["cached_etag"] and cached["key"] == params
    if "retry_in_s" in e:
        left = cached["retry_at"] - clock.t  # from the end of the fetch
        assert _in(left, e["retry_in_s"]), left
    if "failures" in e:
        assert cached["failures"] == e["failures"]


def _report(i: int) -> dict[str, Any]:
    return {"session_id": f"s-{i:04d}", "install_id": "inst-1"}


@pytest.mark.parametrize("case", VECTORS["queue"], ids=lambda c: c["name"][:60])
def test_queue_vectors(case: dict[str, Any], tmp_path: Path) -> None:
    seen: list[httpx.Request] = []
    answers = []
    for a in case["answers"]:  # duplicates are named by report index in the vectors
        if a.get("body") and "duplicates" in a["body"]:
            dups = [_report(i)["session_id"] for i in a["body"]["duplicates"]]
            a = {**a, "body": {**a["body"], "duplicates": dups}}
        answers.append(a)
    http = httpx.Client(transport=_scripted(answers, None, seen), base_url="http://fidelity.test")
    q = AnalyticsQueue(str(tmp_path / "queue"), "http://fidelity.test", "key", http=http)
    import os
    import time

    for i in range(case["reports"]):
        path = q.enqueue(_report(i))
        t = time.time() - 100 + i  # oldest first, in index order
        os.utime(path, (t, t))
    res = q.flush()
    e = case["expect"]
    assert len(res.uploaded) == e.get("uploaded", len(res.uploaded))
    assert len(res.duplicates) == e.get("duplicates", 0)
    assert len(res.rejected) == e["rejected"] and res.pending == e["pending"] == len(q.pending())
    if "batch_sizes" in e:
        assert [len(json.loads(r.content)["sessions"]) for r in seen] == e["batch_sizes"]
    if "rejected_index" in e:
        assert res.rejected == [_report(i)["session_id"] for i in e["rejected_index"]]
        assert all((tmp_path / "queue" / "rejected" / f"{sid}.error.txt").is_file() for sid in res.rejected)
    assert all(r.headers["x-api-key"] == "key" and r.url.path == "/v1/analytics/sessions" for r in seen)


@pytest.mark.parametrize("case", VECTORS["histogram"], ids=lambda c: c["name"][:60])
def test_histogram_vectors(case: dict[str, Any]) -> None:
    h = histogram(case["intervals_ms"])
    assert h["edges_ms"] == list(HIST_EDGES_MS)
    got = {f"{edge:.1f}": n for edge, n in zip(h["edges_ms"], h["counts"], strict=True) if n}
    assert got == case["counts"]


def test_status_code_vectors() -> None:
    sc = VECTORS["status_codes"]
    assert set(sc["settings"]["retry"]) == settings_client.RETRYABLE
    assert set(sc["ingest"]["reject"]) == analytics_queue.REFUSED
    assert not set(sc["ingest"]["keep"]) & analytics_queue.REFUSED
