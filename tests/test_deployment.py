"""The deployment files: what can be checked without a Docker engine."""

from __future__ import annotations

from pathlib import Path

import yaml

from service.config import ServiceSettings

ROOT = Path(__file__).resolve().parents[1]


def _compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_compose_has_database_migration_and_api() -> None:
    c = _compose()
    assert set(c["services"]) == {"db", "migrate", "api"}
    assert c["services"]["api"]["depends_on"]["migrate"]["condition"] == "service_completed_successfully"
    assert c["services"]["migrate"]["depends_on"]["db"]["condition"] == "service_healthy"
    assert "fidelity db upgrade" in " ".join(c["services"]["migrate"]["command"])
    assert "--workers" in c["services"]["api"]["command"]


def test_compose_environment_is_what_the_app_reads() -> None:
    fields = {f"FIDELITY_{name.upper()}" for name in ServiceSettings.model_fields}
    for name in ("migrate", "api"):
        env = _compose()["services"][name]["environment"]
        unknown = set(env) - fields
        assert not unknown, (name, unknown)
        assert env["FIDELITY_DATABASE_URL"].startswith("postgresql+psycopg://")
    db = _compose()["services"]["db"]["environment"]
    url = _compose()["services"]["api"]["environment"]["FIDELITY_DATABASE_URL"]
    assert f"{db['POSTGRES_USER']}:{db['POSTGRES_PASSWORD']}@db:5432/{db['POSTGRES_DB']}" in url


def test_compose_values_parse_as_settings(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    env = _compose()["services"]["api"]["environment"]
    for k, v in env.items():
        if not str(v).startswith("${"):
            monkeypatch.setenv(k, str(v))
    monkeypatch.setenv("FIDELITY_API_KEYS", "a,b")
    s = ServiceSettings()
    assert s.api_keys == ["a", "b"] and s.recompute_interval_s == 600


def test_dockerfile_installs_the_project_and_serves() -> None:
    text = (ROOT / "Dockerfile").read_text()
    for pkg in ("fidelity", "device_profiles", "simulator", "service"):
        assert f"COPY {pkg} ./{pkg}" in text
    assert "pip install" in text and '"fidelity", "serve"' in text
