"""The quality service: per-GPU settings at game start, session analytics in (untrusted: checked,
rate limited, idempotent per install), rollups kept at ingest, a policy that learns better settings
per release from distinct installs, the dashboard JSON; SQLite embedded, PostgreSQL in production.

- `app` builds the FastAPI application from `routers/` (settings, analytics, admin, dashboard,
  health), with their dependencies in `deps` and the request guards in `middleware` and
  `http_protocol` (body size; header size and read timeout);
- `ingest` (plausibility), `ratelimit` (in memory), `fleet_limits` (across replicas), `rollups`
  (reports -> rollups and evidence, the rebuild), `policy`, `dashboard`, `retention`, `seed`: the
  logic, each calling `store` for every read and write (the only package that speaks SQL), over
  the tables of `tables` (migrations: `migrations/`);
- `ladder` (the game's tiers and their costs), `bins` (fixed histogram bins), `schemas` and
  `api_docs` (the HTTP contract), `config` (FIDELITY_* settings), `cli` (serve, db, analytics,
  settings seed, demo); `rollouts/` (staged rollouts: arms, the pre-registered plan, the
  evaluation, the demo's stories); `web/` (the dashboard's pages); `testing` (a real server on
  loopback and fresh PostgreSQL databases, for the tests and the benches).
"""
