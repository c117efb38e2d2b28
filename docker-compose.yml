# Production-shaped deployment: PostgreSQL, a one-shot migration + seeding step, the API.
# (Docker cannot run on the development machines; tests/test_deployment.py checks this file.)
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: fidelity
      POSTGRES_PASSWORD: fidelity
      POSTGRES_DB: fidelity
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U fidelity -d fidelity"]
      interval: 5s
      timeout: 3s
      retries: 20

  migrate:
    build: .
    command: ["sh", "-c", "fidelity db upgrade && fidelity settings seed"]
    environment:
      FIDELITY_DATABASE_URL: postgresql+psycopg://fidelity:fidelity@db:5432/fidelity
    depends_on:
      db:
        condition: service_healthy
    restart: "no"

  api:
    build: .
    command: ["fidelity", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "4"]
    environment:
      FIDELITY_DATABASE_URL: postgresql+psycopg://fidelity:fidelity@db:5432/fidelity
      FIDELITY_API_KEYS: ${FIDELITY_API_KEYS:?set FIDELITY_API_KEYS (comma-separated ingest keys)}
      FIDELITY_ADMIN_TOKEN: ${FIDELITY_ADMIN_TOKEN:?set FIDELITY_ADMIN_TOKEN}
      FIDELITY_RECOMPUTE_INTERVAL_S: "600"
      FIDELITY_POLICY_MIN_INSTALLS: "20"
    ports:
      - "8000:8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      timeout: 3s
      retries: 5

volumes:
  pgdata:
