# Production-shaped deployment: PostgreSQL, a one-shot migration + seeding step, two API replicas
# behind a reverse proxy (nginx, deploy/nginx.conf).
# (Docker cannot run on the development machines; tests/test_deployment.py checks this file.)
#
# Secrets are not written here: compose reads them from the environment or from `.env` beside this
# file (git-ignored; `cp .env.example .env` and fill it in). Every one is required (`:?`): a missing
# value stops `docker compose up` with its message instead of starting with an empty password.
# Images are pinned to exact release tags (see the Dockerfile for pinning digests too).
x-database-url: &database-url
  FIDELITY_DATABASE_URL: postgresql+psycopg://fidelity:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}@db:5432/fidelity

services:
  db:
    image: postgres:15.13-bookworm
    environment:
      POSTGRES_USER: fidelity
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}
      POSTGRES_DB: fidelity
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U fidelity -d fidelity"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  migrate:
    build: .
    image: fidelity-service:0.1.0
    command: ["sh", "-c", "fidelity db upgrade && fidelity settings seed"]
    environment:
      <<: *database-url
    depends_on:
      db:
        condition: service_healthy
    restart: "no"  # one-shot: the api starts only after it exited 0

  # two API replicas behind the proxy (not published: only the proxy is); the same settings each
  api-1: &api
    build: .
    image: fidelity-service:0.1.0
    command: ["fidelity", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "4"]
    environment:
      <<: *database-url
      FIDELITY_API_KEYS: ${FIDELITY_API_KEYS:?set FIDELITY_API_KEYS in .env (comma-separated ingest keys)}
      FIDELITY_ADMIN_TOKEN: ${FIDELITY_ADMIN_TOKEN:?set FIDELITY_ADMIN_TOKEN in .env}
      FIDELITY_RECOMPUTE_INTERVAL_S: "600"
      FIDELITY_POLICY_MIN_INSTALLS: "20"
      # the proxy is the only peer (the replicas are not published); it names the client in
      # X-Forwarded-For (set, not appended: nothing a client writes there gets through)
      FIDELITY_TRUSTED_PROXIES: "10.0.0.0/8,172.16.0.0/12,192.168.0.0/16"
      FIDELITY_TRUSTED_PROXY_HEADER: "X-Forwarded-For"
      # the replicas below (api-1, api-2): each process (replica x its --workers) keeps this share
      # of the per-source settings and per-key limits; per-install and failed-credential limits
      # are shared in PostgreSQL (service/fleet_limits.py). Change it with the replicas.
      FIDELITY_REPLICAS: "2"
    depends_on:
      migrate:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=2)"]
      interval: 10s
      timeout: 3s
      retries: 5
      start_period: 20s
    restart: unless-stopped

  api-2: *api

  # the reverse proxy in front (deploy/nginx.conf): reads each request whole (buffered, timed,
  # bounded) before a replica sees it, and spreads requests over both replicas
  proxy:
    image: nginx:1.27.5-bookworm
    volumes:
      - ./deploy/nginx.conf:/etc/nginx/nginx.conf:ro
    ports:
      - "8000:8000"
    depends_on:
      api-1:
        condition: service_healthy
      api-2:
        condition: service_healthy
    healthcheck:
      test: ["CMD-SHELL", "kill -0 $$(cat /var/run/nginx.pid)"]
      interval: 10s
      timeout: 3s
      retries: 5
    restart: unless-stopped
volumes:
  pgdata:
