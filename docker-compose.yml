# Production-shaped deployment: PostgreSQL, a one-shot migration + seeding step, the API.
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

  api:
    build: .
    image: fidelity-service:0.1.0
    command: ["fidelity", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "4"]
    environment:
      <<: *database-url
      FIDELITY_API_KEYS: ${FIDELITY_API_KEYS:?set FIDELITY_API_KEYS in .env (comma-separated ingest keys)}
      FIDELITY_ADMIN_TOKEN: ${FIDELITY_ADMIN_TOKEN:?set FIDELITY_ADMIN_TOKEN in .env}
      FIDELITY_RECOMPUTE_INTERVAL_S: "600"
      FIDELITY_POLICY_MIN_INSTALLS: "20"
    ports:
      - "8000:8000"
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

volumes:
  pgdata:
