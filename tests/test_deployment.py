"""The deployment files: what can be checked without a Docker engine (none runs on the development
machines). The compose file, the Dockerfile, .dockerignore, and the lock files the set-up and the
image install from."""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
import yaml
from packaging.markers import Marker
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from service.config import ServiceSettings

ROOT = Path(__file__).resolve().parents[1]
# an exact release (major.minor at least, e.g. postgres:15.13-bookworm, python:3.11.13-slim) or a digest
PINNED = re.compile(r"^[\w./-]+(:\d+\.\d+(\.\d+)?(-[a-z0-9.]+)*)?(@sha256:[0-9a-f]{64})?$")
VARIABLE = re.compile(r"\$\{(\w+)(?::([?-])([^}]*))?\}")


def _compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def interpolate(value: str, env: dict[str, str]) -> str:
    """Compose's variable substitution for the forms the file uses: ${VAR}, ${VAR:-default},
    ${VAR:?message} (an error when VAR is unset or empty)."""

    def one(m: re.Match[str]) -> str:
        name, op, arg = m.group(1), m.group(2), m.group(3)
        got = env.get(name, "")
        if not got and op == "?":
            raise KeyError(f"{name}: {arg}")
        return got or (arg if op == "-" else "")

    return VARIABLE.sub(one, value)


def _env(service: str, env: dict[str, str]) -> dict[str, str]:
    return {k: interpolate(str(v), env) for k, v in _compose()["services"][service]["environment"].items()}


SECRETS = {"POSTGRES_PASSWORD": "pw-0123", "FIDELITY_API_KEYS": "a,b", "FIDELITY_ADMIN_TOKEN": "tok"}


APIS = ("api-1", "api-2")


def test_compose_has_database_migration_and_api() -> None:
    c = _compose()
    assert set(c["services"]) == {"db", "migrate", *APIS, "proxy"}
    for api in APIS:
        assert c["services"][api]["depends_on"]["migrate"]["condition"] == "service_completed_successfully"
        assert "--workers" in c["services"][api]["command"]
    assert c["services"]["migrate"]["depends_on"]["db"]["condition"] == "service_healthy"
    assert "fidelity db upgrade" in " ".join(c["services"]["migrate"]["command"])


def _nginx() -> str:
    return (ROOT / "deploy" / "nginx.conf").read_text()


def _directive(conf: str, name: str) -> list[str]:
    return re.findall(rf"^\s*{name}\s+([^;]+);", conf, re.M)


def test_compose_puts_a_pinned_reverse_proxy_in_front_of_two_replicas() -> None:
    """Only the proxy is published; it reads requests whole (buffered, timed, bounded) before a
    replica sees them, spreads them over both replicas, and names the client in the header the
    replicas trust from it (set, not appended). Its limits are the service's own."""
    c = _compose()
    proxy = c["services"]["proxy"]
    assert proxy["image"].startswith("nginx:") and PINNED.match(proxy["image"])
    assert [v.split(":")[1] for v in proxy["volumes"]] == ["/etc/nginx/nginx.conf"]
    assert proxy["ports"] and all("ports" not in c["services"][a] for a in APIS)
    assert {d for d, cond in proxy["depends_on"].items() if cond["condition"] == "service_healthy"} == set(APIS)
    assert c["services"]["api-1"] == c["services"]["api-2"]  # replicas: the same service twice
    conf = _nginx()
    assert conf.count("{") == conf.count("}")
    upstream = re.search(r"upstream fidelity_api \{([^}]*)\}", conf)
    assert upstream and {f"{a}:8000" for a in APIS} <= set(re.findall(r"server\s+(\S+)", upstream.group(1)))
    cfg = ServiceSettings()
    assert _directive(conf, "proxy_request_buffering") == ["on"]
    assert int(_directive(conf, "client_max_body_size")[0]) == cfg.max_body_bytes
    assert float(_directive(conf, "client_header_timeout")[0].rstrip("s")) <= cfg.header_timeout_s
    assert float(_directive(conf, "client_body_timeout")[0].rstrip("s")) <= cfg.body_timeout_s
    assert _directive(conf, "limit_conn") and _directive(conf, "limit_req")
    # the proxy's settings limit is the service's fleet limit, which the replicas share out
    zone = re.search(r"limit_req_zone \S+ zone=settings:\S+ rate=(\d+)r/s;", conf)
    assert zone and float(zone.group(1)) == cfg.rate_source_per_s
    assert re.search(rf"limit_req zone=settings burst={cfg.rate_source_burst:g} nodelay;", conf)
    assert int(_env("api-1", SECRETS)["FIDELITY_REPLICAS"]) == len(APIS)
    env = _env("api-1", SECRETS)
    header = env["FIDELITY_TRUSTED_PROXY_HEADER"]
    assert f"proxy_set_header {header} $remote_addr" in conf  # set: a client's own entries are dropped
    assert ServiceSettings(trusted_proxies=env["FIDELITY_TRUSTED_PROXIES"].split(",")).trusted_proxies


def test_compose_environment_is_what_the_app_reads() -> None:
    fields = {f"FIDELITY_{name.upper()}" for name in ServiceSettings.model_fields}
    for name in ("migrate", *APIS):
        env = _env(name, SECRETS)
        unknown = set(env) - fields
        assert not unknown, (name, unknown)
        assert env["FIDELITY_DATABASE_URL"].startswith("postgresql+psycopg://")
    db = _env("db", SECRETS)
    assert db["POSTGRES_PASSWORD"] == SECRETS["POSTGRES_PASSWORD"]
    for name in ("migrate", *APIS):  # the one password, from the one variable, on both sides
        url = _env(name, SECRETS)["FIDELITY_DATABASE_URL"]
        assert f"{db['POSTGRES_USER']}:{db['POSTGRES_PASSWORD']}@db:5432/{db['POSTGRES_DB']}" in url


def test_compose_writes_no_secret_and_requires_each() -> None:
    text = (ROOT / "docker-compose.yml").read_text()
    c = _compose()
    for name, svc in c["services"].items():
        for key, value in (svc.get("environment") or {}).items():
            value = str(value)
            if re.search(r"PASSWORD|TOKEN|KEYS|SECRET", key):
                assert re.fullmatch(r"\$\{\w+:\?[^}]*\}", value), f"{name}.{key} is written in the file"
            for user_pw in re.findall(r"://[^/@\s]*:([^@\s]*)@", value):  # a password inside a URL
                assert re.fullmatch(r"\$\{\w+:\?[^}]*\}", user_pw), f"{name}.{key}: password in the URL"
    for var in SECRETS:  # none may be left unset: compose stops with the message instead
        with pytest.raises(KeyError, match=var):
            for name in c["services"]:
                _env(name, {k: v for k, v in SECRETS.items() if k != var})
    # where the values come from: a git-ignored, docker-ignored .env, described by .env.example
    example = (ROOT / ".env.example").read_text()
    for var in set(VARIABLE.findall(text)):
        assert re.search(rf"^{var[0]}=$", example, re.M), f"{var[0]} missing (or filled in) in .env.example"
    assert ".env" in (ROOT / ".gitignore").read_text().split()
    assert ".env" in (ROOT / ".dockerignore").read_text().split()


def test_compose_values_parse_as_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    for k, v in _env("api-1", SECRETS).items():
        monkeypatch.setenv(k, v)
    s = ServiceSettings()
    assert s.api_keys == ["a", "b"] and s.recompute_interval_s == 600 and s.admin_token == "tok"


def test_compose_images_pinned_restart_policies_and_healthchecks() -> None:
    c = _compose()
    for name, svc in c["services"].items():
        if "build" not in svc:  # pulled: an exact release or a digest, never a moving tag
            image = svc["image"]
            assert PINNED.match(image) and ":" in image and "latest" not in image, f"{name}: {image}"
        one_shot = any(d.get("condition") == "service_completed_successfully"
                       for other in c["services"].values() for dep, d in (other.get("depends_on") or {}).items()
                       if dep == name)
        if one_shot:  # runs once, to completion; a restart would run it again
            assert svc["restart"] == "no", name
        else:  # long-running: back after a crash or a host reboot, and watched
            assert svc["restart"] in ("always", "unless-stopped", "on-failure"), name
            assert svc["healthcheck"]["test"], name


def _dockerfile() -> str:
    return (ROOT / "Dockerfile").read_text()


def _packages() -> list[str]:
    with (ROOT / "pyproject.toml").open("rb") as fh:
        include = tomllib.load(fh)["tool"]["setuptools"]["packages"]["find"]["include"]
    return [p.rstrip("*") for p in include]


def test_dockerfile_installs_every_package_from_the_lock_and_serves() -> None:
    text = _dockerfile()
    for pkg in _packages():  # what `fidelity` imports at start: a package left out breaks the image
        assert f"COPY {pkg} ./{pkg}" in text, pkg
    assert "pip install --no-cache-dir --require-hashes -r requirements-runtime.lock" in text
    assert "pip install --no-cache-dir --no-deps" in text  # the project itself adds no unpinned package
    assert text.index("requirements-runtime.lock") < text.index("COPY fidelity")  # cached dependency layer
    assert '"fidelity", "serve"' in text and "USER nobody" in text


def test_dockerfile_base_image_is_pinned_and_it_has_a_healthcheck() -> None:
    text = _dockerfile()
    bases = re.findall(r"^FROM\s+(\S+)", text, re.M)
    assert bases
    for image in bases:
        assert PINNED.match(image) and re.search(r":\d+\.\d+\.\d+|@sha256:", image), image
    check = re.search(r"^HEALTHCHECK\s+(.*)", text.replace("\\\n", " "), re.M)  # continuation lines joined
    assert check and "CMD" in check.group(1) and "/healthz" in check.group(1)


def test_dockerignore_keeps_history_environments_and_secrets_out() -> None:
    ignored = [line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()
               if line.strip() and not line.startswith("#")]
    for entry in (".git", ".venv", ".env", "*.sqlite3*", "**/__pycache__"):
        assert entry in ignored, entry
    copied = re.findall(r"^COPY\s+(.+?)\s+\S+$", _dockerfile(), re.M)
    for src in " ".join(copied).split():  # nothing the Dockerfile copies may be ignored
        assert src not in ignored, src


# -- the lock files --------------------------------------------------------------------------------
def parse_lock(path: Path) -> list[tuple[str, str, Marker | None, list[str]]]:
    """(name, version, marker, hashes) of each pin of a hashed `uv pip compile` output."""
    text = re.sub(r"\\\n\s*", " ", path.read_text())
    pins = []
    for line in text.splitlines():
        line = line.split(" #")[0].strip()
        if not line or line.startswith("#"):
            continue
        m = re.fullmatch(r"([\w.\-]+)==(\S+?)(?:\s*;\s*(.+?))?((?:\s+--hash=sha256:[0-9a-f]{64})*)", line)
        assert m, f"{path.name}: not a hashed pin: {line[:120]}"
        marker = Marker(m.group(3)) if m.group(3) else None
        pins.append((canonicalize_name(m.group(1)), m.group(2), marker, m.group(4).split()))
    return pins


def _here(pins: list[tuple[str, str, Marker | None, list[str]]]) -> dict[str, str]:
    """The pins that apply to this interpreter and platform."""
    return {n: v for n, v, mk, _ in pins if mk is None or mk.evaluate()}


def _pyproject() -> dict:
    with (ROOT / "pyproject.toml").open("rb") as fh:
        return tomllib.load(fh)


def test_lock_files_pin_every_dependency_with_hashes() -> None:
    project = _pyproject()
    runtime = [Requirement(r) for r in project["project"]["dependencies"]]
    dev = [Requirement(r) for r in project["project"]["optional-dependencies"]["dev"]]
    build = [Requirement(r) for r in project["build-system"]["requires"]]
    full, rt = parse_lock(ROOT / "requirements.lock"), parse_lock(ROOT / "requirements-runtime.lock")
    for pins in (full, rt):
        assert all(hashes for *_, hashes in pins)  # every pin checked by hash (pip --require-hashes)
    here_full, here_rt = _here(full), _here(rt)
    for req in runtime + dev + build:  # the venv's lock: the project, its dev tools, its build backend
        name = canonicalize_name(req.name)
        assert name in here_full, req
        assert req.specifier.contains(here_full[name], prereleases=True), (req, here_full[name])
    for req in runtime + build:  # the image's lock: the same less the dev tools
        name = canonicalize_name(req.name)
        assert name in here_rt and req.specifier.contains(here_rt[name], prereleases=True), req
    assert not {"pytest", "ruff", "schemathesis"} & set(here_rt)  # (pyyaml is uvicorn[standard]'s too)
    # one resolution: every runtime pin is the venv's pin (what the tests ran is what ships)
    # (a pin the venv needs everywhere, e.g. colorama for mkdocs-material, may be the image's on one
    # platform only: same version, a narrower marker)
    full_pins = {(n, v, str(mk)) for n, v, mk, _ in full}
    everywhere = {(n, v) for n, v, mk, _ in full if mk is None}
    assert {(n, v, str(mk)) for n, v, mk, _ in rt if (n, v) not in everywhere} <= full_pins


def test_the_environment_was_installed_from_the_lock() -> None:
    """What `make test` runs in is what requirements.lock says (the Makefile installs it with
    --require-hashes, then the project with --no-deps); a stale .venv: run `make test`."""
    wrong = {}
    for name, version in _here(parse_lock(ROOT / "requirements.lock")).items():
        try:
            got = metadata.version(name)
        except metadata.PackageNotFoundError:
            got = None
        if got != version:
            wrong[name] = (got, version)
    assert not wrong, f"installed vs locked: {wrong}"
