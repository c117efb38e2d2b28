"""The quality service: per-GPU settings at game start, session analytics in, a policy that
learns better settings from them, the dashboard JSON; SQLite embedded, PostgreSQL in production."""
